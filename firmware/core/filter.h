/*
 * filter.h - pivot angle estimate from pot readings: one Kalman filter per pivot.
 *
 * State x = [angle_rad, rate_rads], constant-velocity model with the steering
 * command as a control input u (rad/s, the pivot rate the last command is
 * expected to produce, see filter_command):
 *   x' = F x + B u,  F = [[1, dt], [0, 1]],  B = [dt, 0]',  H = [1, 0],
 *   R = cfg.r (rad^2),
 *   Q = [[q_angle*dt + q_rate*dt^3/3, q_rate*dt^2/2],
 *        [q_rate*dt^2/2,              q_rate*dt    ]]
 * i.e. continuous white-noise acceleration of density q_rate (rad^2/s^3)
 * integrated exactly over dt, plus a white-noise angle random walk of
 * density q_angle (rad^2/s). rate_rads is then the rate the command does not
 * explain. tests/kalman/gen_vectors.py builds the same F, B, H, Q, R for
 * filterpy.kalman.KalmanFilter.
 *
 * Readings outside the pot's valid band never reach the filter (the control
 * step treats them as a pot fault). Innovation gating: with y = z - angle_pred
 * and S = P_pred[0][0] + R, a reading with y^2 > gate^2 * S is rejected and
 * counted in `rejects`; the estimate then coasts on its prediction. After more
 * than FILTER_REJECT_RUN consecutive rejects the filter re-initialises on the
 * reading (a real jump, e.g. a slipped pot, is not ignored forever).
 *
 * float only, no allocation, no loops: every call is a fixed few dozen float
 * operations.
 */
#ifndef PIVOT_FILTER_H
#define PIVOT_FILTER_H

#include <math.h>
#include <stdbool.h>
#include <stdint.h>

/* Consecutive rejects tolerated; the next one re-initialises on the reading. */
#define FILTER_REJECT_RUN 10u
/* Rate variance ((rad/s)^2) given to the filter when it (re)initialises. */
#define FILTER_RATE_VAR0 1.0f

#if FILTER_REJECT_RUN < 1u || FILTER_REJECT_RUN > 254u
#error "FILTER_REJECT_RUN must fit consecutive_rejects (uint8_t)"
#endif

typedef struct {
    float angle_rad;
    float rate_rads;
    float p[2][2]; /* covariance, kept symmetric */
    float u_rads;  /* control input of the next predict: mean commanded rate */
    float cmd_rate_rads; /* modelled motor rate at the end of the last command */
    bool primed;   /* false: the next reading initialises the state */
    uint16_t rejects; /* gate rejections since reset; wraps */
    uint8_t consecutive_rejects;
} pivot_filter_t;

typedef struct {
    float q_angle; /* process noise density, angle (rad^2/s) */
    float q_rate;  /* process noise density, acceleration (rad^2/s^3) */
    float r;       /* measurement variance (rad^2), > 0 */
    float gate;    /* innovation gate in standard deviations, 0 = off */
    float u_rate;  /* pivot rate at full steering command (rad/s), 0 = no control input */
    float u_tau;   /* steering motor time constant (s) */
    float u_db;    /* steering motor deadband: |command| below it does not move (frac) */
    float u_decay_dt; /* optional: the dt for which u_decay is given (0 = none) */
    float u_decay;    /* exp(-u_decay_dt / u_tau), computed once per step by the caller */
} filter_cfg_t;

/* Results of filter_update. */
#define FILTER_USED 0      /* reading used (or, unprimed, initialised the state) */
#define FILTER_REJECTED 1  /* gate rejected it: counted in rejects, state predicted only */
#define FILTER_REINIT 2    /* rejected more than FILTER_REJECT_RUN times in a row:
                              state re-initialised on this reading (not counted) */
#define FILTER_EINVAL (-1) /* meas_rad not finite or r not > 0: state unchanged */

/* Zero state, unit covariance, not primed, counters cleared. Cannot fail. */
void filter_reset(pivot_filter_t *f);

/* Predict over dt_s with control input f->u_rads (dt_s <= 0 or not finite:
 * no prediction), then gate and correct with meas_rad. Returns FILTER_USED, FILTER_REJECTED, FILTER_REINIT
 * or FILTER_EINVAL (see above). Cost: bounded, ~40 float operations. */
int filter_update(pivot_filter_t *f, const filter_cfg_t *cfg, float meas_rad, float dt_s);

/* The steering command steer_cmd (in [-1, 1]) is applied for the next dt_s:
 * model the motor as a first-order lag (u_tau) toward u_rate * steer_cmd (0
 * while |steer_cmd| < u_db) and
 * set f->u_rads to its mean rate over dt_s (the next predict's control input).
 * u_rate = 0 (or bad input) gives u_rads = 0. Cannot fail; one expf. */
void filter_command(pivot_filter_t *f, const filter_cfg_t *cfg, float steer_cmd, float dt_s);

/* The dt- and cfg-only quantities of one control step, shared by the four
 * pivots' filter_update_step / filter_command_step (the control step's cost
 * bar: the same arithmetic as filter_update / filter_command without
 * re-deriving these per wheel). Built by filter_step_prepare. */
typedef struct {
    float dt;       /* predict interval: dt_s if > 0 and finite, else 0 */
    float q00;      /* Q for dt: q_angle*dt + q_rate*dt^3/3 */
    float q01;      /* q_rate*dt^2/2 */
    float q11;      /* q_rate*dt */
    float r;        /* measurement variance */
    float gate2;    /* gate^2, +inf when the gate is off */
    float u_rate;   /* command model: full-command rate */
    float u_db;     /* deadband */
    float a;        /* exp(-dt/u_tau) */
    float c;        /* u_tau * (1 - a) / dt: a step's mean-rate weight */
    bool update_ok; /* r > 0 and finite (else filter_update is FILTER_EINVAL) */
    bool cmd_ok;    /* u_rate > 0 and finite, dt_s > 0 and finite */
    bool lag;       /* u_tau > 0 */
} filter_step_t;

/* Build k for cfg and dt_s. decay: exp(-dt_s / cfg->u_tau) when the caller
 * has it (decay_known), else computed here (one expf) when u_tau > 0. */
static inline __attribute__((always_inline)) void
filter_step_prepare(filter_step_t *k, const filter_cfg_t *cfg, float dt_s, bool decay_known,
                    float decay)
{
    const bool dt_ok = dt_s > 0.0f && isfinite(dt_s);
    const float dt = dt_ok ? dt_s : 0.0f;
    const float qa = cfg->q_angle > 0.0f ? cfg->q_angle : 0.0f;
    const float qr = cfg->q_rate > 0.0f ? cfg->q_rate : 0.0f;
    const float dt2 = dt * dt;
    k->dt = dt;
    k->q00 = qa * dt + qr * dt2 * dt / 3.0f;
    k->q01 = qr * dt2 * 0.5f;
    k->q11 = qr * dt;
    k->r = cfg->r;
    k->update_ok = cfg->r > 0.0f && isfinite(cfg->r);
    k->gate2 = cfg->gate > 0.0f ? cfg->gate * cfg->gate : INFINITY;
    k->u_rate = cfg->u_rate;
    k->u_db = cfg->u_db;
    k->cmd_ok = cfg->u_rate > 0.0f && isfinite(cfg->u_rate) && dt_ok;
    k->lag = cfg->u_tau > 0.0f;
    k->a = 0.0f;
    k->c = 0.0f;
    if (k->cmd_ok && k->lag) {
        k->a = decay_known ? decay : expf(-dt_s / cfg->u_tau);
        k->c = cfg->u_tau * (1.0f - k->a) / dt_s;
    }
}

/* (Re)start the state on a reading: angle = the reading (variance r), rate 0
 * (variance FILTER_RATE_VAR0). Used at the first reading and after a run of
 * gate rejections. */
static inline void filter_start_at(pivot_filter_t *f, float meas_rad, float r)
{
    f->angle_rad = meas_rad;
    f->rate_rads = 0.0f;
    f->p[0][0] = r;
    f->p[0][1] = 0.0f;
    f->p[1][0] = 0.0f;
    f->p[1][1] = FILTER_RATE_VAR0;
    f->consecutive_rejects = 0;
}

/* filter_update with k prepared for its cfg and dt_s; k->update_ok and
 * meas_rad finite are the caller's to ensure. Same results. */
static inline int filter_update_step(pivot_filter_t *f, const filter_step_t *k, float meas_rad)
{
    const float r = k->r;
    if (!f->primed) {
        filter_start_at(f, meas_rad, r);
        f->primed = true;
        return FILTER_USED;
    }

    /* predict: x = F x, P = F P F' + Q */
    const float dt = k->dt;
    const float p00 = f->p[0][0];
    const float p01 = f->p[0][1];
    const float p11 = f->p[1][1];
    const float pp00 = p00 + dt * (2.0f * p01 + dt * p11) + k->q00;
    const float pp01 = p01 + dt * p11 + k->q01;
    const float pp11 = p11 + k->q11;
    const float u = isfinite(f->u_rads) ? f->u_rads : 0.0f;
    const float rate = f->rate_rads;
    const float angle = f->angle_rad + dt * (rate + u);

    /* gate on the innovation */
    const float y = meas_rad - angle;
    const float s = pp00 + r;
    if (y * y > k->gate2 * s) {
        if (f->consecutive_rejects >= FILTER_REJECT_RUN) {
            filter_start_at(f, meas_rad, r);
            return FILTER_REINIT;
        }
        f->consecutive_rejects++;
        f->rejects++;
        f->angle_rad = angle;
        f->p[0][0] = pp00;
        f->p[0][1] = pp01;
        f->p[1][0] = pp01;
        f->p[1][1] = pp11;
        return FILTER_REJECTED;
    }

    /* update: K = P H' / S, x += K y, P = (I - K H) P */
    const float k0 = pp00 / s;
    const float k1 = pp01 / s;
    const float p01n = (1.0f - k0) * pp01;
    f->angle_rad = angle + k0 * y;
    f->rate_rads = rate + k1 * y;
    f->p[0][0] = (1.0f - k0) * pp00;
    f->p[0][1] = p01n;
    f->p[1][0] = p01n;
    f->p[1][1] = pp11 - k1 * pp01;
    f->consecutive_rejects = 0;
    return FILTER_USED;
}

/* filter_command with k prepared for its cfg and dt_s. Same results. */
static inline void filter_command_step(pivot_filter_t *f, const filter_step_t *k, float steer_cmd)
{
    const float w0 = f->cmd_rate_rads;
    if (!k->cmd_ok || !isfinite(steer_cmd) || !isfinite(w0)) {
        f->u_rads = 0.0f;
        f->cmd_rate_rads = 0.0f;
        return;
    }
    const float target = fabsf(steer_cmd) < k->u_db ? 0.0f : k->u_rate * steer_cmd;
    if (!k->lag) {
        f->u_rads = target;
        f->cmd_rate_rads = target;
        return;
    }
    const float d = w0 - target;
    f->u_rads = target + d * k->c;
    f->cmd_rate_rads = target + d * k->a;
}

/* Filter bypassed (KF_ENABLE = 0): the estimate is the reading itself, rate 0;
 * the filter re-initialises on the next filter_update. Cannot fail. */
void filter_bypass(pivot_filter_t *f, float meas_rad);

#endif
