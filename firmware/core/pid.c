#include "pid.h"

#include <math.h>

void pid_reset(pid_state_t *s)
{
    s->integral = 0.0f;
    s->last_estimate_rad = 0.0f;
    s->primed = false;
}

static float clampf(float v, float lo, float hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

float pid_update(pid_state_t *s, const pid_gains_t *g, float setpoint_rad,
                 float estimate_rad, float dt_s, bool *at_limit)
{
    if (!isfinite(setpoint_rad) || !isfinite(estimate_rad) || !(dt_s > 0.0f)) {
        pid_reset(s);
        return 0.0f;
    }
    const float e = setpoint_rad - estimate_rad;
    const float rate = s->primed ? (estimate_rad - s->last_estimate_rad) / dt_s : 0.0f;
    s->last_estimate_rad = estimate_rad;
    s->primed = true;

    const float u_pd = g->kp * e - g->kd * rate;
    const float u_try = u_pd + s->integral + g->ki * e * dt_s;
    const bool saturating = (u_try > 1.0f && e > 0.0f) || (u_try < -1.0f && e < 0.0f);
    if (!saturating) {
        s->integral = clampf(s->integral + g->ki * e * dt_s, -g->imax, g->imax);
    }
    float u = clampf(u_pd + s->integral, -1.0f, 1.0f);

    const bool high = estimate_rad >= g->lim_rad && u > 0.0f;
    const bool low = estimate_rad <= -g->lim_rad && u < 0.0f;
    if (high || low) {
        u = 0.0f;
        if ((high && s->integral > 0.0f) || (low && s->integral < 0.0f)) {
            s->integral = 0.0f;
        }
        *at_limit = true;
    }
    return u;
}
