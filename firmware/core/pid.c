#include "pid.h"

void pid_reset(pid_state_t *s)
{
    s->integral = 0.0f;
    s->last_estimate_rad = 0.0f;
    s->primed = false;
}

float pid_update(pid_state_t *s, const pid_gains_t *g, float setpoint_rad,
                 float estimate_rad, float dt_s, bool *at_limit)
{
    pid_step_t k;
    pid_step_prepare(&k, g, dt_s);
    return pid_update_step(s, &k, setpoint_rad, estimate_rad, at_limit);
}
