#include "drive.h"

#include <math.h>

#define IN_TO_M 0.0254f

int drive_mode_valid(uint8_t mode)
{
    return (mode == DRIVE_MODE_CRAB || mode == DRIVE_MODE_SWERVE) ? 1 : 0;
}

void drive_reset(drive_state_t *s, const float angle_rad[PIVOT_WHEELS])
{
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        s->choice[k].chosen = false;
        s->choice[k].reversed = false;
        s->hold_rad[k] = angle_rad[k];
    }
}

void drive_configure(const drive_cfg_t *cfg)
{
    (void)cfg;
}

static float axis(float v)
{
    if (!isfinite(v)) {
        return 0.0f;
    }
    return v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
}

static void hold(drive_state_t *s, drive_out_t *out)
{
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        out->m[k].angle_rad = s->hold_rad[k];
        out->m[k].speed_frac = 0.0f;
    }
}

/* Wheel velocity vectors (body frame, fractions of full speed) -> module
 * states through the arc rule, one wheel at a time. */
static void to_module_states(drive_state_t *s, const drive_cfg_t *cfg,
                             const float vx[PIVOT_WHEELS], const float vy[PIVOT_WHEELS],
                             const float estimate_rad[PIVOT_WHEELS], drive_out_t *out)
{
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        const float speed = sqrtf(vx[k] * vx[k] + vy[k] * vy[k]);
        if (speed < 1e-6f) {
            out->m[k].angle_rad = s->hold_rad[k];
            out->m[k].speed_frac = 0.0f;
            continue;
        }
        out->m[k] = arc_select(&s->choice[k], atan2f(vy[k], vx[k]), speed,
                               estimate_rad[k], cfg->lim_rad);
        s->hold_rad[k] = out->m[k].angle_rad;
    }
}

/* Crab: every wheel moves in the stick's direction at max(|x|, |y|). */
static void crab(drive_state_t *s, const drive_cfg_t *cfg, float x, float y,
                 const float estimate_rad[PIVOT_WHEELS], drive_out_t *out)
{
    const float mag = fmaxf(fabsf(x), fabsf(y));
    const float phi = atan2f(-x, y) + orientation_yaw_rad(cfg->orientation);
    float vx[PIVOT_WHEELS];
    float vy[PIVOT_WHEELS];
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        vx[k] = mag * cosf(phi);
        vy[k] = mag * sinf(phi);
    }
    to_module_states(s, cfg, vx, vy, estimate_rad, out);
}

/* Swerve: v + omega x r per wheel, translation scaled as crab, |r| = 1 spins
 * the chassis at the rate that drives the wheels at full speed, then
 * desaturated into [-1, 1] keeping the ratios. */
static void swerve(drive_state_t *s, const drive_cfg_t *cfg, float x, float y, float r,
                   const float estimate_rad[PIVOT_WHEELS], drive_out_t *out)
{
    const float mag = fmaxf(fabsf(x), fabsf(y));
    const float phi = atan2f(-x, y) + orientation_yaw_rad(cfg->orientation);
    const float tx = (mag > 0.0f) ? mag * cosf(phi) : 0.0f;
    const float ty = (mag > 0.0f) ? mag * sinf(phi) : 0.0f;
    const float hx = 0.5f * cfg->wheel_base_in * IN_TO_M;
    const float hy = 0.5f * cfg->track_in * IN_TO_M;
    const float radius = sqrtf(hx * hx + hy * hy);
    const float omega = r / radius; /* fraction of full speed per metre */
    float vx[PIVOT_WHEELS];
    float vy[PIVOT_WHEELS];
    float vmax = 0.0f;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        const float rx = k_wheel_sx[k] * hx;
        const float ry = k_wheel_sy[k] * hy;
        vx[k] = tx - omega * ry;
        vy[k] = ty + omega * rx;
        vmax = fmaxf(vmax, sqrtf(vx[k] * vx[k] + vy[k] * vy[k]));
    }
    if (vmax > 1.0f) {
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            vx[k] /= vmax;
            vy[k] /= vmax;
        }
    }
    to_module_states(s, cfg, vx, vy, estimate_rad, out);
}

void drive_compute(drive_state_t *s, const drive_cfg_t *cfg, const joystick_t *js,
                   const float estimate_rad[PIVOT_WHEELS], drive_out_t *out)
{
    const float x = axis(js->x);
    const float y = axis(js->y);
    const float r = axis(js->r);
    out->arc_limited = false;
    const bool centre = fabsf(x) < cfg->deadband && fabsf(y) < cfg->deadband;
    switch (cfg->mode) {
    case DRIVE_MODE_SWERVE:
        if (centre && fabsf(r) < cfg->deadband) {
            hold(s, out);
        } else {
            swerve(s, cfg, centre ? 0.0f : x, centre ? 0.0f : y, r, estimate_rad, out);
        }
        break;
    case DRIVE_MODE_CRAB:
    default:
        if (centre) {
            hold(s, out);
        } else {
            crab(s, cfg, x, y, estimate_rad, out);
        }
        break;
    }
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        out->m[k].angle_rad = arc_clamp(out->m[k].angle_rad, cfg->lim_rad, &out->arc_limited);
    }
}
