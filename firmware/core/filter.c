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
