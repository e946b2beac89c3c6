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

void pid_reset(pid_state_t *s);

/* One update. dt_s > 0. *at_limit is set when the limit rule cut u.
 * Cannot fail; NaN inputs give u = 0 and reset the state. */
float pid_update(pid_state_t *s, const pid_gains_t *g, float setpoint_rad,
                 float estimate_rad, float dt_s, bool *at_limit);

#endif
