/*
 * host_api.c - a flat C API over the core for ctypes (tests/, bench/).
 * One app instance; the HAL's links are captured and discarded.
 */
#include <string.h>

#include "app.h"
#include "drive.h"
#include "filter.h"
#include "hal.h"

static app_t g_host;
static uint32_t g_host_mav_bytes;
static uint32_t g_host_can_frames;

int hal_mavlink_write(const uint8_t *buf, size_t len)
{
    (void)buf;
    g_host_mav_bytes += (uint32_t)len;
    return HAL_OK;
}

int hal_can_send(uint16_t id, const uint8_t *data, uint8_t dlc)
{
    (void)id;
    (void)data;
    (void)dlc;
    g_host_can_frames++;
    return HAL_OK;
}

/* Reset the whole controller to defaults. */
void host_reset(uint32_t rate_hz)
{
    app_init(&g_host, rate_hz);
}

/* Set a param by name; returns params_set's code or -1 for an unknown name. */
int host_param_set(const char *name, float value)
{
    const int i = params_find(name, (uint16_t)strlen(name));
    if (i < 0) {
        return PARAMS_EUNKNOWN;
    }
    const int rc = params_set(&g_host.params, (uint16_t)i, value);
    if (rc == 0) {
        control_apply_params(&g_host.ctl, &g_host.params);
    }
    return rc;
}

float host_param_get(const char *name)
{
    const int i = params_find(name, (uint16_t)strlen(name));
    return i < 0 ? 0.0f : params_get(&g_host.params, (uint16_t)i);
}

/* One control step (no links) with the app's failsafe flags given: joystick, pot
 * counts and inhibit (FLAG_STALL(k), FLAG_CAN_LOSS, FLAG_LINK_LOSS, ... as the app's
 * failsafes would raise them) in; everything out. */
void host_control_step_inhibit(float x, float y, float r, const uint16_t pots[4],
                               uint32_t inhibit, uint64_t now_us, float setpoint[4],
                               float estimate[4], float steer[4], float drive[4],
                               uint32_t *flags)
{
    control_in_t in;
    memset(&in, 0, sizeof in);
    in.js.x = x;
    in.js.y = y;
    in.js.r = r;
    memcpy(in.pot_counts, pots, sizeof in.pot_counts);
    in.pots_fresh = true;
    in.inhibit = inhibit;
    control_out_t out;
    control_step(&g_host.ctl, &g_host.params, &in, now_us, &out);
    memcpy(setpoint, out.setpoint_rad, sizeof out.setpoint_rad);
    memcpy(estimate, out.estimate_rad, sizeof out.estimate_rad);
    memcpy(steer, out.steer_cmd, sizeof out.steer_cmd);
    memcpy(drive, out.drive_cmd, sizeof out.drive_cmd);
    *flags = out.flags;
}

/* One control step (no links, no failsafe flags): joystick, pot counts in; everything out. */
void host_control_step(float x, float y, float r, const uint16_t pots[4], uint64_t now_us,
                       float setpoint[4], float estimate[4], float steer[4], float drive[4],
                       uint32_t *flags)
{
    host_control_step_inhibit(x, y, r, pots, 0u, now_us, setpoint, estimate, steer, drive,
                              flags);
}

/* The drive mode alone, with the current params: module states per wheel. */
void host_drive(float x, float y, float r, const float estimate[4], float angle[4],
                float speed[4], uint32_t *arc_limited)
{
    joystick_t js = {x, y, r};
    drive_out_t out;
    drive_compute(&g_host.ctl.drive, &g_host.ctl.drive_cfg, &js, estimate, &out);
    for (int k = 0; k < 4; k++) {
        angle[k] = out.m[k].angle_rad;
        speed[k] = out.m[k].speed_frac;
    }
    *arc_limited = out.arc_limited ? 1u : 0u;
}

void host_drive_reset(const float angle[4])
{
    drive_reset(&g_host.ctl.drive, angle);
}

/* Run one pivot filter from reset over n readings (cfg as filter_cfg_t:
 * q_angle, q_rate, r, gate; no command model). Per step i: dt_s[i], the
 * control input u_rads[i] (rad/s, NULL = none) and meas_rad[i] in; the
 * estimate, the rate, P[0][0] and filter_update's result out. Returns the
 * filter's reject count at the end. */
uint32_t host_filter_run(float q_angle, float q_rate, float r, float gate, uint32_t n,
                         const float *dt_s, const float *u_rads, const float *meas_rad,
                         float *angle_rad, float *rate_rads, float *var_rad2, int32_t *result)
{
    const filter_cfg_t cfg = {q_angle, q_rate, r, gate, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    pivot_filter_t f;
    filter_reset(&f);
    for (uint32_t i = 0; i < n; i++) {
        f.u_rads = (u_rads != NULL) ? u_rads[i] : 0.0f;
        result[i] = filter_update(&f, &cfg, meas_rad[i], dt_s[i]);
        angle_rad[i] = f.angle_rad;
        rate_rads[i] = f.rate_rads;
        var_rad2[i] = f.p[0][0];
    }
    return f.rejects;
}

/* Gate rejections of wheel k (0-based) in the controller since reset. */
uint32_t host_filter_rejects(int k)
{
    return (k >= 0 && k < PIVOT_WHEELS) ? g_host.ctl.filter[k].rejects : 0u;
}

/* The definition of param index i (PARAM_LIST order): name (17 bytes), kind
 * (PARAM_REAL 0, PARAM_INT 1), bounds and default. Returns 0, or -1 past the end. */
int host_param_def(uint16_t i, char name[17], uint8_t *kind, float *min, float *max,
                   float *def)
{
    const param_def_t *d = params_def(i);
    if (d == NULL) {
        return -1;
    }
    memcpy(name, d->name, sizeof d->name);
    *kind = d->kind;
    *min = d->min;
    *max = d->max;
    *def = d->def;
    return 0;
}
