#include "drive.h"

#include <math.h>

#include "fastmath.h"

#define IN_TO_M 0.0254f

/* CP of each physical wheel per bias: x-bias along the long axis, y-bias
 * motors outboard (wheels 1, 3 at +pi/2, wheels 2, 4 at -pi/2). */
static const float k_cp_rad[2][PIVOT_WHEELS] = {
    {0.0f, 0.0f, 0.0f, 0.0f},
    {0.5f * PIVOT_PI, -0.5f * PIVOT_PI, 0.5f * PIVOT_PI, -0.5f * PIVOT_PI}};

/* cos(CP_k - theta_o): +1 when wheel k at CP rolls toward the front of
 * orientation o with a positive rolling speed, -1 when it rolls away. */
static const float k_roll_sign[4][PIVOT_WHEELS] = {
    {1.0f, 1.0f, 1.0f, 1.0f},     /* o = 1, front N, CP 0 */
    {-1.0f, 1.0f, -1.0f, 1.0f},   /* o = 2, front E (-pi/2) */
    {-1.0f, -1.0f, -1.0f, -1.0f}, /* o = 3, front S, CP 0 */
    {1.0f, -1.0f, 1.0f, -1.0f}};  /* o = 4, front W (+pi/2) */

int drive_mode_valid(uint8_t mode)
{
    return (mode >= DRIVE_MODE_CRAB && mode <= DRIVE_MODE_SWERVE) ? 1 : 0;
}

int drive_table_index(float x)
{
    if (!isfinite(x)) {
        return DRIVE_TABLE_N / 2;
    }
    const float half = (float)(DRIVE_TABLE_N / 2);
    const float f = floorf(x * half + 0.5f);
    if (f < -half) {
        return 0;
    }
    if (f > half) {
        return DRIVE_TABLE_N;
    }
    return (int)f + DRIVE_TABLE_N / 2;
}

void drive_reset(drive_state_t *s, const float angle_rad[PIVOT_WHEELS])
{
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        s->choice[k].chosen = false;
        s->choice[k].reversed = false;
        s->hold_rad[k] = angle_rad[k];
    }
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
        /* <= 1: desaturated vectors can come back 1 ulp above it */
        const float norm = sqrtf(vx[k] * vx[k] + vy[k] * vy[k]);
        const float speed = fm_minf(norm, 1.0f);
        if (speed < 1e-6f) {
            out->m[k].angle_rad = s->hold_rad[k];
            out->m[k].speed_frac = 0.0f;
            continue;
        }
        out->m[k] = arc_select_inline(&s->choice[k], fm_atan2f(vy[k], vx[k]), speed,
                                      estimate_rad[k], cfg->lim_rad);
        s->hold_rad[k] = out->m[k].angle_rad;
    }
}

/* The stick's direction in the body frame as a unit vector: (y, -x) turned by
 * the orientation, a multiple of 90 degrees, so no trigonometry. (x, y) != 0. */
static void stick_direction(uint8_t orientation, float x, float y, float *ux, float *uy)
{
    const float n = sqrtf(x * x + y * y);
    const float fx = y / n;
    const float fy = -x / n;
    switch (orientation) {
    case 2: /* front E: turned by -90 deg */
        *ux = fy;
        *uy = -fx;
        break;
    case 3: /* front S */
        *ux = -fx;
        *uy = -fy;
        break;
    case 4: /* front W: +90 deg */
        *ux = -fy;
        *uy = fx;
        break;
    default:
        *ux = fx;
        *uy = fy;
        break;
    }
}

/* Crab: every wheel moves in the stick's direction at max(|x|, |y|): one
 * direction for all four, through each wheel's arc rule. */
static void crab(drive_state_t *s, const drive_cfg_t *cfg, float x, float y,
                 const float estimate_rad[PIVOT_WHEELS], drive_out_t *out)
{
    const float mag = fm_maxf(fabsf(x), fabsf(y));
    float ux;
    float uy;
    stick_direction(cfg->orientation, x, y, &ux, &uy);
    const float phi = fm_atan2f(uy, ux);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        out->m[k] = arc_select_inline(&s->choice[k], phi, mag, estimate_rad[k], cfg->lim_rad);
        s->hold_rad[k] = out->m[k].angle_rad;
    }
}

/* Swerve: v + omega x r per wheel, translation scaled as crab, |r| = 1 spins
 * the chassis at the rate that drives the wheels at full speed, then
 * desaturated into [-1, 1] keeping the ratios. */
static void swerve(drive_state_t *s, const drive_cfg_t *cfg, float x, float y, float r,
                   const float estimate_rad[PIVOT_WHEELS], drive_out_t *out)
{
    const float mag = fm_maxf(fabsf(x), fabsf(y));
    float tx = 0.0f;
    float ty = 0.0f;
    if (mag > 0.0f) {
        stick_direction(cfg->orientation, x, y, &tx, &ty);
        tx *= mag;
        ty *= mag;
    }
    const float hx = 0.5f * cfg->wheel_base_in * IN_TO_M;
    const float hy = 0.5f * cfg->track_in * IN_TO_M;
    const float radius = sqrtf(hx * hx + hy * hy);
    const float omega = r / radius; /* fraction of full speed per metre */
    float vx[PIVOT_WHEELS];
    float vy[PIVOT_WHEELS];
    /* the largest |v|^2 (sqrtf is monotonic: its root is the largest |v|) */
    float vmax2 = 0.0f;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        const float rx = k_wheel_sx[k] * hx;
        const float ry = k_wheel_sy[k] * hy;
        vx[k] = tx - omega * ry;
        vy[k] = ty + omega * rx;
        const float n2 = vx[k] * vx[k] + vy[k] * vy[k];
        vmax2 = fm_maxf(vmax2, n2);
    }
    const float vmax = sqrtf(vmax2);
    if (vmax > 1.0f) {
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            vx[k] /= vmax;
            vy[k] /= vmax;
        }
    }
    to_module_states(s, cfg, vx, vy, estimate_rad, out);
}

/* A drive-frame turn (relative order) onto the physical wheels:
 * alpha_k = CP_k + psi_j, rolling_k = sign_k * s_j * y. */
static void apply_turn(drive_state_t *s, const drive_cfg_t *cfg, const drive_turn_t *t,
                       float y, drive_out_t *out)
{
    const uint8_t o = (cfg->orientation >= 1u && cfg->orientation <= 4u) ? cfg->orientation : 1u;
    const uint8_t bias = (o == 2u || o == 4u) ? DRIVE_BIAS_Y : DRIVE_BIAS_X; /* drive_bias */
    for (uint8_t j = 0; j < PIVOT_WHEELS; j++) {
        const uint8_t k = wheel_of_relative(j, o);
        out->m[k].angle_rad = k_cp_rad[bias][k] + t->psi_rad[j];
        out->m[k].speed_frac = k_roll_sign[o - 1u][k] * t->speed[j] * y;
        s->hold_rad[k] = out->m[k].angle_rad;
    }
}

/* Snake and automobile: the steering law, from the table (the note's 21
 * ranges), evaluated exactly (continuous) or, for the benchmark baseline,
 * per wheel from the ICR. */
static void steer_turn(drive_state_t *s, const drive_cfg_t *cfg, float x, float y,
                       drive_out_t *out)
{
    const uint8_t bias = drive_bias(cfg->orientation);
    drive_turn_t t;
    int limited;
    if (cfg->steering == STEERING_CONTINUOUS) {
        limited = drive_turn(cfg->mode, bias, x, &t);
    } else if (cfg->steering == STEERING_DIRECT) {
        limited = drive_turn_direct(cfg->mode, bias, x, &t);
    } else {
        const int i = drive_table_index(x);
        t = *drive_table(cfg->mode, bias, i);
        limited = drive_table_limited(cfg->mode, bias, i);
    }
    if (limited == 1) {
        out->arc_limited = true;
    }
    apply_turn(s, cfg, &t, y, out);
}

/* Tank: pivots at CP, arcade mixing left = y + x, right = y - x (x > 0 turns
 * right), scaled back into [-1, 1] keeping the ratio. */
static void tank(drive_state_t *s, const drive_cfg_t *cfg, float x, float y, drive_out_t *out)
{
    float left = y + x;
    float right = y - x;
    const float m = fm_maxf(fabsf(left), fabsf(right));
    if (m > 1.0f) {
        left /= m;
        right /= m;
    }
    drive_turn_t t;
    for (int j = 0; j < PIVOT_WHEELS; j++) {
        t.psi_rad[j] = 0.0f;
    }
    t.speed[DRIVE_REL_RR] = right;
    t.speed[DRIVE_REL_FR] = right;
    t.speed[DRIVE_REL_RL] = left;
    t.speed[DRIVE_REL_FL] = left;
    apply_turn(s, cfg, &t, 1.0f, out);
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
    case DRIVE_MODE_SNAKE:
    case DRIVE_MODE_AUTO:
        steer_turn(s, cfg, x, y, out);
        break;
    case DRIVE_MODE_TANK:
        tank(s, cfg, x, y, out);
        break;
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
