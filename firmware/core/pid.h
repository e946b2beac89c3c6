/*
 * pid.h - one pivot's position controller.
 *
 * u = kp*e + integral - kd * d(estimate)/dt, clamped to [-1, 1].
 * The integral is bounded by imax and stops growing while u saturates in
 * the direction of e (no wind-up). At a limit (estimate beyond +/-lim) the
 * controller never pushes further into it: u is cut to 0 in that direction.
 */
#ifndef PIVOT_PID_H
#define PIVOT_PID_H

#include <math.h>
#include <stdbool.h>

typedef struct {
    float integral;
    float last_estimate_rad;
    bool primed;
} pid_state_t;

typedef struct {
    float kp;
    float ki;
    float kd;
    float imax;
    float lim_rad;
} pid_gains_t;

/* The gains of one control step with dt folded in (pid_step_prepare), for
 * pid_update_step: the four pivots share them. */
typedef struct {
    float kp;
    float ki_dt;  /* ki * dt */
    float kd_dt;  /* kd / dt */
    float imax;
    float lim_rad;
    bool dt_ok;   /* dt > 0 */
} pid_step_t;

void pid_reset(pid_state_t *s);

/* Fold dt_s into g for pid_update_step. Cannot fail. */
static inline __attribute__((always_inline)) void
pid_step_prepare(pid_step_t *k, const pid_gains_t *g, float dt_s)
{
    k->dt_ok = dt_s > 0.0f;
    k->kp = g->kp;
    k->ki_dt = g->ki * dt_s;
    k->kd_dt = k->dt_ok ? g->kd / dt_s : 0.0f;
    k->imax = g->imax;
    k->lim_rad = g->lim_rad;
}

/* pid_update with k prepared for its gains and dt_s: the same law (the
 * derivative as kd/dt times the estimate's change). Sets *at_limit when the
 * limit rule cut u (never clears it). */
static inline float pid_update_step(pid_state_t *s, const pid_step_t *k, float setpoint_rad,
                                    float estimate_rad, bool *at_limit)
{
    if (!isfinite(setpoint_rad) || !isfinite(estimate_rad) || !k->dt_ok) {
        s->integral = 0.0f;
        s->last_estimate_rad = 0.0f;
        s->primed = false;
        return 0.0f;
    }
    const float e = setpoint_rad - estimate_rad;
    const float d_est = s->primed ? estimate_rad - s->last_estimate_rad : 0.0f;
    s->last_estimate_rad = estimate_rad;
    s->primed = true;

    const float u_pd = k->kp * e - k->kd_dt * d_est;
    const float di = k->ki_dt * e;
    float integral = s->integral;
    const float u_try = u_pd + integral + di;
    const bool saturating = (u_try > 1.0f && e > 0.0f) || (u_try < -1.0f && e < 0.0f);
    if (!saturating) {
        integral += di;
        integral = integral < -k->imax ? -k->imax : (integral > k->imax ? k->imax : integral);
    }
    float u = u_pd + integral;
    u = u < -1.0f ? -1.0f : (u > 1.0f ? 1.0f : u);

    const bool high = estimate_rad >= k->lim_rad && u > 0.0f;
    const bool low = estimate_rad <= -k->lim_rad && u < 0.0f;
    if (high || low) {
        u = 0.0f;
        if ((high && integral > 0.0f) || (low && integral < 0.0f)) {
            integral = 0.0f;
        }
        *at_limit = true;
    }
    s->integral = integral;
    return u;
}

/* One update. dt_s > 0. *at_limit is set when the limit rule cut u.
 * Cannot fail; NaN inputs give u = 0 and reset the state. */
float pid_update(pid_state_t *s, const pid_gains_t *g, float setpoint_rad,
                 float estimate_rad, float dt_s, bool *at_limit);

#endif
