#include "filter.h"

#include <math.h>

void filter_reset(pivot_filter_t *f)
{
    f->angle_rad = 0.0f;
    f->rate_rads = 0.0f;
    f->p[0][0] = 1.0f;
    f->p[0][1] = 0.0f;
    f->p[1][0] = 0.0f;
    f->p[1][1] = 1.0f;
    f->u_rads = 0.0f;
    f->cmd_rate_rads = 0.0f;
    f->primed = false;
    f->rejects = 0;
    f->consecutive_rejects = 0;
}

static void init_on(pivot_filter_t *f, float meas_rad, float r)
{
    f->angle_rad = meas_rad;
    f->rate_rads = 0.0f;
    f->p[0][0] = r;
    f->p[0][1] = 0.0f;
    f->p[1][0] = 0.0f;
    f->p[1][1] = FILTER_RATE_VAR0;
    f->primed = true;
    f->consecutive_rejects = 0;
}

int filter_update(pivot_filter_t *f, const filter_cfg_t *cfg, float meas_rad, float dt_s)
{
    const float r = cfg->r;
    if (!isfinite(meas_rad) || !(r > 0.0f) || !isfinite(r)) {
        return FILTER_EINVAL;
    }
    if (!f->primed) {
        init_on(f, meas_rad, r);
        return FILTER_USED;
    }

    /* predict: x = F x, P = F P F' + Q */
    const float dt = (dt_s > 0.0f && isfinite(dt_s)) ? dt_s : 0.0f;
    const float qa = cfg->q_angle > 0.0f ? cfg->q_angle : 0.0f;
    const float qr = cfg->q_rate > 0.0f ? cfg->q_rate : 0.0f;
    const float dt2 = dt * dt;
    const float p00 = f->p[0][0];
    const float p01 = f->p[0][1];
    const float p11 = f->p[1][1];
    const float pp00 = p00 + dt * (2.0f * p01 + dt * p11) + qa * dt + qr * dt2 * dt / 3.0f;
    const float pp01 = p01 + dt * p11 + qr * dt2 * 0.5f;
    const float pp11 = p11 + qr * dt;
    const float u = isfinite(f->u_rads) ? f->u_rads : 0.0f;
    const float angle = f->angle_rad + dt * (f->rate_rads + u);
    const float rate = f->rate_rads;

    /* gate on the innovation */
    const float y = meas_rad - angle;
    const float s = pp00 + r;
    const float g = cfg->gate;
    if (g > 0.0f && y * y > g * g * s) {
        if (f->consecutive_rejects >= FILTER_REJECT_RUN) {
            init_on(f, meas_rad, r);
            return FILTER_REINIT;
        }
        f->consecutive_rejects++;
        f->rejects++;
        f->angle_rad = angle;
        f->rate_rads = rate;
        f->p[0][0] = pp00;
        f->p[0][1] = pp01;
        f->p[1][0] = pp01;
        f->p[1][1] = pp11;
        return FILTER_REJECTED;
    }

    /* update: K = P H' / S, x += K y, P = (I - K H) P */
    const float k0 = pp00 / s;
    const float k1 = pp01 / s;
    f->angle_rad = angle + k0 * y;
    f->rate_rads = rate + k1 * y;
    f->p[0][0] = (1.0f - k0) * pp00;
    f->p[0][1] = (1.0f - k0) * pp01;
    f->p[1][0] = f->p[0][1];
    f->p[1][1] = pp11 - k1 * pp01;
    f->consecutive_rejects = 0;
    return FILTER_USED;
}

void filter_command(pivot_filter_t *f, const filter_cfg_t *cfg, float steer_cmd, float dt_s)
{
    const float w0 = f->cmd_rate_rads;
    if (!(cfg->u_rate > 0.0f) || !isfinite(cfg->u_rate) || !isfinite(steer_cmd) ||
        !(dt_s > 0.0f) || !isfinite(dt_s) || !isfinite(w0)) {
        f->u_rads = 0.0f;
        f->cmd_rate_rads = 0.0f;
        return;
    }
    const float target = fabsf(steer_cmd) < cfg->u_db ? 0.0f : cfg->u_rate * steer_cmd;
    if (!(cfg->u_tau > 0.0f)) {
        f->u_rads = target;
        f->cmd_rate_rads = target;
        return;
    }
    const bool given = cfg->u_decay_dt > 0.0f && !(dt_s < cfg->u_decay_dt) &&
                       !(dt_s > cfg->u_decay_dt);
    const float a = given ? cfg->u_decay : expf(-dt_s / cfg->u_tau);
    f->u_rads = target + (w0 - target) * cfg->u_tau * (1.0f - a) / dt_s;
    f->cmd_rate_rads = target + (w0 - target) * a;
}

void filter_bypass(pivot_filter_t *f, float meas_rad)
{
    f->angle_rad = meas_rad;
    f->rate_rads = 0.0f;
    f->primed = false;
    f->consecutive_rejects = 0;
}
