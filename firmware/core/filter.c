#include "filter.h"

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

void filter_step_prepare(filter_step_t *k, const filter_cfg_t *cfg, float dt_s, bool decay_known,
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

int filter_update(pivot_filter_t *f, const filter_cfg_t *cfg, float meas_rad, float dt_s)
{
    filter_step_t k;
    filter_step_prepare(&k, cfg, dt_s, true, 0.0f); /* no command model needed */
    if (!isfinite(meas_rad) || !k.update_ok) {
        return FILTER_EINVAL;
    }
    return filter_update_step(f, &k, meas_rad);
}

void filter_command(pivot_filter_t *f, const filter_cfg_t *cfg, float steer_cmd, float dt_s)
{
    const bool given = cfg->u_decay_dt > 0.0f && !(dt_s < cfg->u_decay_dt) &&
                       !(dt_s > cfg->u_decay_dt);
    filter_step_t k;
    filter_step_prepare(&k, cfg, dt_s, given, cfg->u_decay);
    filter_command_step(f, &k, steer_cmd);
}

void filter_bypass(pivot_filter_t *f, float meas_rad)
{
    f->angle_rad = meas_rad;
    f->rate_rads = 0.0f;
    f->primed = false;
    f->consecutive_rejects = 0;
}
