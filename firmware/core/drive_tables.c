/*
 * drive_tables.c - the steering law of drive-logic.md and the tables built
 * from it: snake and automobile, x-bias and y-bias.
 *
 * A virtual wheel at the middle of the front axle is steered to
 * theta = sign(x)(pi/2)x^2. Snake: the ICR lies on the crosswise line through
 * the centre at R = (L/2) cot|theta|. Automobile: on the rear-axle line at
 * R_a = L cot|theta|. L is the wheel base along the drive direction, T the
 * track across it (x-bias L = GEO_BASE_IN, y-bias L = GEO_TRACK_IN).
 *
 * Everything is evaluated multiplied by sin(theta), so no cotangent and no
 * special case at theta = 0 (straight) or pi/2 (snake spins on the spot).
 * For a left turn with a = T/2, b = L/2 (snake) and c = cos, s = sin:
 *   p = b c + a s  (R + a, times s)      q = b c - a s  (R - a, times s)
 *   h = b s        (b, times s)
 *   psi(RR) = -atan2(h, p)   psi(FR) = atan2(h, p)   (outside wheels, 1.0)
 *   psi(RL) = -atan2(h, q)   psi(FL) = atan2(h, q)   (inside, V = |(q,h)|/|(p,h)|)
 * which is the note's D_i = K_v atan(b/(R + a)), D_(n-i) = -K_v atan2(b, R - a).
 * Automobile: the same with b replaced by L for the front wheels; rear wheels
 * stay at CP with speeds p/|(p,h)| (outside) and q/|(p,h)| (inside, signed).
 * Right turns mirror (left and right wheels swap, deviations negate).
 */
#include <math.h>

#include "fastmath.h"
#include <stddef.h>

#include "drive.h"

#define NOTE_BASE_IN 14.0f
#define NOTE_TRACK_IN 10.0f
#define BISECT_STEPS 40

typedef struct {
    float a;       /* half track, across the drive direction */
    float b;       /* half wheel base, along it */
    float base_in; /* wheel base along it (automobile) */
} bias_geom_t;

static bias_geom_t g_geom[2];
static drive_turn_t g_table[2][2][DRIVE_TABLE_SIZE];  /* [mode][bias][i] */
static bool g_table_limited[2][2][DRIVE_TABLE_SIZE];
static float g_theta_max[2][2] = {{0.5f * PIVOT_PI, 0.5f * PIVOT_PI},
                                  {0.5f * PIVOT_PI, 0.5f * PIVOT_PI}};

/* CP of each relative wheel (RR, RL, FL, FR) per bias. y-bias: the physical
 * wheel at each relative position is 2, 3, 4, 1 (orientation 2) or 4, 1, 2, 3
 * (orientation 4), motors outboard: -pi/2, +pi/2, -pi/2, +pi/2 either way. */
static const float k_rel_cp_rad[2][PIVOT_WHEELS] = {
    {0.0f, 0.0f, 0.0f, 0.0f},
    {-0.5f * PIVOT_PI, 0.5f * PIVOT_PI, -0.5f * PIVOT_PI, 0.5f * PIVOT_PI}};

static int mode_index(uint8_t mode)
{
    return mode == DRIVE_MODE_SNAKE ? 0 : (mode == DRIVE_MODE_AUTO ? 1 : -1);
}

uint8_t drive_bias(uint8_t orientation)
{
    return (orientation == 2u || orientation == 4u) ? DRIVE_BIAS_Y : DRIVE_BIAS_X;
}

/* Left turn (or straight) at theta with c = cos(theta), s = sin(theta). */
static void left_turn(int mi, const bias_geom_t *g, float c, float s, drive_turn_t *t)
{
    const float lb = (mi == 0) ? g->b : g->base_in;
    const float h = lb * s;
    const float p = lb * c + g->a * s;
    const float q = lb * c - g->a * s;
    const float psi_out = fm_atan2f(h, p);
    const float psi_in = fm_atan2f(h, q);
    const float d_out = sqrtf(p * p + h * h); /* >= min(lb, a) > 0 */
    const float d_in = sqrtf(q * q + h * h);
    const float inner = fm_minf(d_in / d_out, 1.0f); /* <= 1: rounding at |x| = 1 */
    if (mi == 0) {
        t->psi_rad[DRIVE_REL_RR] = -psi_out;
        t->psi_rad[DRIVE_REL_FR] = psi_out;
        t->psi_rad[DRIVE_REL_RL] = -psi_in;
        t->psi_rad[DRIVE_REL_FL] = psi_in;
        t->speed[DRIVE_REL_RR] = 1.0f;
        t->speed[DRIVE_REL_FR] = 1.0f;
        t->speed[DRIVE_REL_RL] = inner;
        t->speed[DRIVE_REL_FL] = inner;
    } else {
        t->psi_rad[DRIVE_REL_RR] = 0.0f;
        t->psi_rad[DRIVE_REL_RL] = 0.0f;
        t->psi_rad[DRIVE_REL_FR] = psi_out;
        t->psi_rad[DRIVE_REL_FL] = psi_in;
        t->speed[DRIVE_REL_FR] = 1.0f;
        t->speed[DRIVE_REL_FL] = inner;
        t->speed[DRIVE_REL_RR] = fm_minf(p / d_out, 1.0f);
        t->speed[DRIVE_REL_RL] = fm_maxf(fm_minf(q / d_out, 1.0f), -1.0f);
    }
}

/* A left turn into the same right turn: left and right swap, psi negates. */
static void mirror(drive_turn_t *t)
{
    const drive_turn_t l = *t;
    t->psi_rad[DRIVE_REL_RR] = -l.psi_rad[DRIVE_REL_RL];
    t->psi_rad[DRIVE_REL_RL] = -l.psi_rad[DRIVE_REL_RR];
    t->psi_rad[DRIVE_REL_FL] = -l.psi_rad[DRIVE_REL_FR];
    t->psi_rad[DRIVE_REL_FR] = -l.psi_rad[DRIVE_REL_FL];
    t->speed[DRIVE_REL_RR] = l.speed[DRIVE_REL_RL];
    t->speed[DRIVE_REL_RL] = l.speed[DRIVE_REL_RR];
    t->speed[DRIVE_REL_FL] = l.speed[DRIVE_REL_FR];
    t->speed[DRIVE_REL_FR] = l.speed[DRIVE_REL_FL];
}

static bool reachable(int mi, uint8_t bias, float theta, float lim_rad)
{
    drive_turn_t t;
    left_turn(mi, &g_geom[bias], cosf(theta), sinf(theta), &t);
    for (int side = 0; side < 2; side++) {
        for (int j = 0; j < PIVOT_WHEELS; j++) {
            if (fabsf(k_rel_cp_rad[bias][j] + t.psi_rad[j]) > lim_rad) {
                return false;
            }
        }
        mirror(&t);
    }
    return true;
}

/* |x| of a stick axis already checked by the caller; NaN gives 0 here too. */
static float theta_of(float x)
{
    float ax = fabsf(x);
    if (!(ax <= 1.0f)) {
        ax = (ax > 1.0f) ? 1.0f : 0.0f;
    }
    return 0.5f * PIVOT_PI * ax * ax;
}

/* The steering angle of the virtual wheel for stick x, held to the smallest
 * reachable turn of this mode and bias: 1 when that limit applied, 0 when not,
 * -1 for a mode without a turn table or a bad bias. */
static int turn_theta(uint8_t mode, uint8_t bias, float x, int *mi, float *theta)
{
    *mi = mode_index(mode);
    if (*mi < 0 || bias > DRIVE_BIAS_Y) {
        return -1;
    }
    *theta = theta_of(x);
    if (*theta > g_theta_max[*mi][bias]) {
        *theta = g_theta_max[*mi][bias];
        return 1;
    }
    return 0;
}

int drive_turn(uint8_t mode, uint8_t bias, float x, drive_turn_t *t)
{
    int mi;
    float theta;
    const int limited = turn_theta(mode, bias, x, &mi, &theta);
    if (limited < 0) {
        return -1;
    }
    /* theta in [0, pi/2]: both inside fm_cosf_small's range */
    left_turn(mi, &g_geom[bias], fm_maxf(fm_cosf_small(theta), 0.0f),
              fm_maxf(fm_cosf_small(0.5f * PIVOT_PI - theta), 0.0f), t);
    if (x > 0.0f) {
        mirror(t);
    }
    return limited;
}

int drive_turn_direct(uint8_t mode, uint8_t bias, float x, drive_turn_t *t)
{
    int mi;
    float theta;
    const int limited = turn_theta(mode, bias, x, &mi, &theta);
    if (limited < 0) {
        return -1;
    }
    const bias_geom_t *g = &g_geom[bias];
    /* wheel positions in the drive frame, relative order RR, RL, FL, FR */
    const float px[PIVOT_WHEELS] = {-g->b, -g->b, g->b, g->b};
    const float py[PIVOT_WHEELS] = {-g->a, g->a, g->a, -g->a};
    if (theta < 1e-6f) {
        for (int j = 0; j < PIVOT_WHEELS; j++) {
            t->psi_rad[j] = 0.0f;
            t->speed[j] = 1.0f;
        }
        return limited;
    }
    /* ICR of the left turn: (0, R) snake, (-b, R_a) automobile */
    const float lb = (mi == 0) ? g->b : g->base_in;
    const float icr_x = (mi == 0) ? 0.0f : -g->b;
    const float icr_y = lb / tanf(theta);
    float dist[PIVOT_WHEELS];
    for (int j = 0; j < PIVOT_WHEELS; j++) {
        const float vx = icr_y - py[j]; /* z x (p - icr) for a CCW turn */
        const float vy = px[j] - icr_x;
        float psi = atan2f(vy, vx);
        float sign = 1.0f;
        if (mi == 1 && j < 2 && vx < 0.0f) { /* automobile inside rear rolling backwards */
            psi -= PIVOT_PI;
            sign = -1.0f;
        }
        t->psi_rad[j] = psi;
        dist[j] = sign * sqrtf(vx * vx + vy * vy);
    }
    const float d_ref = dist[DRIVE_REL_FR];
    for (int j = 0; j < PIVOT_WHEELS; j++) {
        t->speed[j] = dist[j] / d_ref;
    }
    if (x > 0.0f) {
        mirror(t);
    }
    return limited;
}

static float size_in(float v, float fallback)
{
    return (isfinite(v) && v > 0.0f) ? v : fallback;
}

void drive_configure(const drive_cfg_t *cfg)
{
    const float base_in = size_in(cfg->wheel_base_in, NOTE_BASE_IN);
    const float track_in = size_in(cfg->track_in, NOTE_TRACK_IN);
    float lim = cfg->lim_rad;
    if (!(lim >= 0.5f * PIVOT_PI)) {
        lim = 0.5f * PIVOT_PI;
    }
    if (lim > POT_ARC_END_RAD) {
        lim = POT_ARC_END_RAD;
    }
    g_geom[DRIVE_BIAS_X].a = 0.5f * track_in;
    g_geom[DRIVE_BIAS_X].b = 0.5f * base_in;
    g_geom[DRIVE_BIAS_X].base_in = base_in;
    g_geom[DRIVE_BIAS_Y].a = 0.5f * base_in;
    g_geom[DRIVE_BIAS_Y].b = 0.5f * track_in;
    g_geom[DRIVE_BIAS_Y].base_in = track_in;
    for (int mi = 0; mi < 2; mi++) {
        const uint8_t mode = (mi == 0) ? DRIVE_MODE_SNAKE : DRIVE_MODE_AUTO;
        for (uint8_t bias = 0; bias < 2u; bias++) {
            /* angles grow with theta: bisect for the largest reachable one */
            float lo = 0.0f;
            float hi = 0.5f * PIVOT_PI;
            if (reachable(mi, bias, hi, lim)) {
                lo = hi;
            } else {
                for (int it = 0; it < BISECT_STEPS; it++) {
                    const float mid = 0.5f * (lo + hi);
                    if (reachable(mi, bias, mid, lim)) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
            }
            g_theta_max[mi][bias] = lo;
            for (int i = 0; i < DRIVE_TABLE_SIZE; i++) {
                const float x = (float)(i - DRIVE_TABLE_N / 2) / (float)(DRIVE_TABLE_N / 2);
                g_table_limited[mi][bias][i] = drive_turn(mode, bias, x, &g_table[mi][bias][i]) == 1;
            }
        }
    }
}

const drive_turn_t *drive_table(uint8_t mode, uint8_t bias, int i)
{
    const int mi = mode_index(mode);
    if (mi < 0 || bias > DRIVE_BIAS_Y || i < 0 || i > DRIVE_TABLE_N) {
        return NULL;
    }
    return &g_table[mi][bias][i];
}

int drive_table_limited(uint8_t mode, uint8_t bias, int i)
{
    const int mi = mode_index(mode);
    if (mi < 0 || bias > DRIVE_BIAS_Y || i < 0 || i > DRIVE_TABLE_N) {
        return -1;
    }
    return g_table_limited[mi][bias][i] ? 1 : 0;
}

float drive_theta_max_rad(uint8_t mode, uint8_t bias)
{
    const int mi = mode_index(mode);
    if (mi < 0 || bias > DRIVE_BIAS_Y) {
        return -1.0f;
    }
    return g_theta_max[mi][bias];
}
