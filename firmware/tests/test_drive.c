/* test_drive.c - drive modes against the note (drive-logic.md): the printed
 * D_i and V_i arrays as vectors, rigid-body consistency of every mode, the
 * side-sign rules through the control step, and the arc limit of the
 * automobile y-bias turn. Numbers are stated where they are used. */
#include <string.h>

#include "control.h"
#include "drive.h"
#include "geometry.h"
#include "params.h"
#include "unit.h"

static const double PI = 3.14159265358979323846;
static const double K_V = 5.0 / (1.5 * 3.14159265358979323846);    /* V/rad */
static const double K_C = 1024.0 / (1.5 * 3.14159265358979323846); /* counts/rad */
static const double D_TOL_V = 0.005;                                /* half the printed 0.01 */

/* drive-logic.md, the note's arrays. */
static const double k_d_print[2][DRIVE_TABLE_SIZE] = {
    {1.01, 0.82, 0.68, 0.55, 0.44, 0.33, 0.23, 0.14, 0.06, 0.02, 0.00,
     -0.02, -0.07, -0.17, -0.32, -0.56, -0.91, -1.34, -1.75, -2.08, -2.32},
    {0.66, 0.56, 0.48, 0.41, 0.34, 0.27, 0.20, 0.13, 0.06, 0.02, 0.00,
     -0.02, -0.07, -0.19, -0.40, -0.83, -1.48, -2.04, -2.36, -2.55, -2.68}};
static const double k_v_print[2][DRIVE_TABLE_N / 2 + 1] = {
    {1.00, 0.76, 0.60, 0.52, 0.53, 0.60, 0.71, 0.82, 0.91, 0.98, 1.00},
    {1.00, 0.75, 0.56, 0.41, 0.32, 0.36, 0.50, 0.67, 0.84, 0.96, 1.00}};

static drive_cfg_t cfg_of(uint8_t mode, uint8_t orientation, uint8_t steering)
{
    drive_cfg_t c;
    c.mode = mode;
    c.orientation = orientation;
    c.steering = steering;
    c.lim_rad = 130.0f * PIVOT_DEG2RAD;
    c.deadband = 0.05f;
    c.wheel_base_in = 14.0f;
    c.track_in = 10.0f;
    return c;
}

static void compute(const drive_cfg_t *c, float x, float y, float r, drive_out_t *out)
{
    drive_state_t s;
    const float zero[PIVOT_WHEELS] = {0.0f, 0.0f, 0.0f, 0.0f};
    drive_reset(&s, zero);
    const joystick_t js = {x, y, r};
    drive_compute(&s, c, &js, zero, out);
}

static double dmax(double a, double b)
{
    return a > b ? a : b;
}

/* ---- the note's arrays ------------------------------------------------------ */

static double g_worst_d_v = 0.0;
static double g_worst_v = 0.0;
static double g_worst_counts = 0.0;

static void check_d(double printed, double psi_rad, int bias, int i, const char *what)
{
    const double d_v = -K_V * psi_rad;       /* SP = CP + D (volts fall as alpha rises) */
    const double d_c = -K_C * psi_rad;       /* the same in counts */
    const double printed_c = printed * K_C / K_V;
    const double tol_c = D_TOL_V * K_C / K_V; /* 1.024 counts */
    g_worst_d_v = dmax(g_worst_d_v, fabs(d_v - printed));
    g_worst_counts = dmax(g_worst_counts, fabs(d_c - printed_c));
    if (fabs(d_v - printed) > D_TOL_V || fabs(d_c - printed_c) > tol_c) {
        fprintf(stderr, "bias %c %s i=%d: generated %.4f V (%.2f counts), printed %.2f V\n",
                bias == 0 ? 'x' : 'y', what, i, d_v, d_c, printed);
    }
    CHECK(fabs(d_v - printed) <= D_TOL_V);
    CHECK(fabs(d_c - printed_c) <= tol_c);
}

static void test_note_arrays(void)
{
    drive_cfg_t c = cfg_of(DRIVE_MODE_SNAKE, 1, STEERING_TABLE);
    drive_configure(&c);
    for (uint8_t bias = 0; bias < 2u; bias++) {
        for (int i = 0; i < DRIVE_TABLE_SIZE; i++) {
            const drive_turn_t *t = drive_table(DRIVE_MODE_SNAKE, bias, i);
            CHECK(t != NULL);
            if (t == NULL) {
                continue;
            }
            /* SP(rear-right) = CP + D_i, SP(front-right) = CP - D_i,
             * SP(rear-left) = CP - D_(n-i), SP(front-left) = CP + D_(n-i) */
            check_d(k_d_print[bias][i], t->psi_rad[DRIVE_REL_RR], bias, i, "D_i (rear-right)");
            check_d(k_d_print[bias][i], -t->psi_rad[DRIVE_REL_FR], bias, i, "D_i (front-right)");
            check_d(k_d_print[bias][DRIVE_TABLE_N - i], -t->psi_rad[DRIVE_REL_RL], bias, i,
                    "D_(n-i) (rear-left)");
            check_d(k_d_print[bias][DRIVE_TABLE_N - i], t->psi_rad[DRIVE_REL_FL], bias, i,
                    "D_(n-i) (front-left)");
            /* outside wheels 1.0, inside V_min(i, n-i) */
            const int m = i < DRIVE_TABLE_N - i ? i : DRIVE_TABLE_N - i;
            const double v = k_v_print[bias][m];
            const bool left = i <= DRIVE_TABLE_N / 2;
            const double in = left ? t->speed[DRIVE_REL_RL] : t->speed[DRIVE_REL_RR];
            const double in2 = left ? t->speed[DRIVE_REL_FL] : t->speed[DRIVE_REL_FR];
            const double out = left ? t->speed[DRIVE_REL_RR] : t->speed[DRIVE_REL_RL];
            g_worst_v = dmax(g_worst_v, dmax(fabs(in - v), fabs(in2 - v)));
            if (fabs(in - v) > 0.005) {
                fprintf(stderr, "bias %c V i=%d: generated %.4f, printed %.2f\n",
                        bias == 0 ? 'x' : 'y', i, in, v);
            }
            CHECK(fabs(in - v) <= 0.005);
            CHECK(fabs(in2 - v) <= 0.005);
            CHECK_NEAR(1.0, out, 1e-6);
            CHECK(drive_table_limited(DRIVE_MODE_SNAKE, bias, i) == 0);
        }
    }
    printf("note arrays: worst |D_gen - D_printed| %.5f V (%.3f counts, tol %.3f), "
           "worst |V_gen - V_printed| %.5f (tol 0.005): 42 D cells (each on 2 wheels), 22 V cells\n",
           g_worst_d_v, g_worst_counts, D_TOL_V * K_C / K_V, g_worst_v);

    /* The same through drive_compute, physical wheels: orientation 1 (pot #1 is
     * wheel 1, CP 2.50 V) and orientation 2 (rear-right is wheel 2, CP 4.17 V). */
    for (uint8_t o = 1; o <= 2u; o++) {
        const uint8_t bias = (uint8_t)(o - 1u);
        drive_cfg_t co = cfg_of(DRIVE_MODE_SNAKE, o, STEERING_TABLE);
        for (int i = 0; i < DRIVE_TABLE_SIZE; i++) {
            const float x = (float)(i - 10) / 10.0f;
            drive_out_t d;
            compute(&co, x, 1.0f, 0.0f, &d);
            const uint8_t k_rr = wheel_of_relative(DRIVE_REL_RR, o);
            const double cp_v = 2.5 - K_V * (bias == 0 ? 0.0 : -PI / 2.0);
            const double sp_v = 2.5 - K_V * (double)d.m[k_rr].angle_rad;
            CHECK(fabs((sp_v - cp_v) - k_d_print[bias][i]) <= D_TOL_V);
            const double sp_c = 512.0 - K_C * (double)d.m[k_rr].angle_rad;
            const double cp_c = 512.0 - K_C * (bias == 0 ? 0.0 : -PI / 2.0);
            CHECK(fabs((sp_c - cp_c) - k_d_print[bias][i] * K_C / K_V) <= D_TOL_V * K_C / K_V);
            /* the representative x of every range gives the same entry */
            drive_out_t e;
            const float x_lo = x - 0.049f;
            const float x_hi = x + 0.049f;
            compute(&co, i == 0 ? -1.0f : x_lo, 1.0f, 0.0f, &e);
            CHECK_NEAR(d.m[k_rr].angle_rad, e.m[k_rr].angle_rad, 0.0);
            compute(&co, i == DRIVE_TABLE_N ? 1.0f : x_hi, 1.0f, 0.0f, &e);
            CHECK_NEAR(d.m[k_rr].angle_rad, e.m[k_rr].angle_rad, 0.0);
        }
    }
    /* the range boundaries of the note */
    CHECK(drive_table_index(-1.0f) == 0);
    CHECK(drive_table_index(-0.951f) == 0);
    CHECK(drive_table_index(-0.95f) == 1);
    CHECK(drive_table_index(-0.051f) == 9);
    CHECK(drive_table_index(-0.05f) == 10);
    CHECK(drive_table_index(0.0f) == 10);
    CHECK(drive_table_index(0.049f) == 10);
    CHECK(drive_table_index(0.05f) == 11);
    CHECK(drive_table_index(0.95f) == 20);
    CHECK(drive_table_index(1.0f) == 20);
}

/* The geometry for any robot: an independent double-precision evaluation
 * from R = (L/2) cot(theta) for a 20 x 12 in robot. */
static void test_other_geometry(void)
{
    drive_cfg_t c = cfg_of(DRIVE_MODE_SNAKE, 1, STEERING_TABLE);
    c.wheel_base_in = 20.0f;
    c.track_in = 12.0f;
    c.lim_rad = 135.0f * PIVOT_DEG2RAD;
    drive_configure(&c);
    for (uint8_t bias = 0; bias < 2u; bias++) {
        const double L = bias == 0 ? 20.0 : 12.0;
        const double T = bias == 0 ? 12.0 : 20.0;
        const double a = T / 2.0, b = L / 2.0;
        for (int i = 0; i < 10; i++) {
            const double x = (i - 10) / 10.0;
            const double R = b / tan(PI / 2.0 * x * x);
            const drive_turn_t *t = drive_table(DRIVE_MODE_SNAKE, bias, i);
            CHECK_NEAR(-atan(b / (R + a)), t->psi_rad[DRIVE_REL_RR], 2e-6);
            CHECK_NEAR(atan2(b, R - a), t->psi_rad[DRIVE_REL_FL], 2e-6);
            CHECK_NEAR(sqrt((R - a) * (R - a) + b * b) / sqrt((R + a) * (R + a) + b * b),
                       t->speed[DRIVE_REL_RL], 2e-6);
            /* automobile: R_a = L cot(theta) from the long axis, on the rear axle */
            if (drive_table_limited(DRIVE_MODE_AUTO, bias, i) == 1) {
                continue; /* y-bias 12 x 20: the hardest turns are limited (test_auto_arc_limit) */
            }
            const double Ra = L / tan(PI / 2.0 * x * x);
            const drive_turn_t *u = drive_table(DRIVE_MODE_AUTO, bias, i);
            const double d_of = sqrt((Ra + a) * (Ra + a) + L * L);
            CHECK_NEAR(atan(L / (Ra + a)), u->psi_rad[DRIVE_REL_FR], 2e-6);
            CHECK_NEAR(atan2(L, Ra - a), u->psi_rad[DRIVE_REL_FL], 2e-6);
            CHECK_NEAR(sqrt((Ra - a) * (Ra - a) + L * L) / d_of, u->speed[DRIVE_REL_FL], 2e-6);
            CHECK_NEAR((Ra + a) / d_of, u->speed[DRIVE_REL_RR], 2e-6);
            CHECK_NEAR((Ra - a) / d_of, u->speed[DRIVE_REL_RL], 2e-6);
            CHECK_NEAR(0.0, u->psi_rad[DRIVE_REL_RR], 0.0);
        }
    }
}

/* ---- rigid-body consistency -------------------------------------------------- */

/* Least-squares chassis twist of the wheel velocity vectors (angle, signed
 * speed) at the wheel positions (inches); returns the largest residual. With
 * rolling_only, only each wheel's rolling component is fitted (skid steer:
 * tank's parallel wheels slip sideways by design). */
static double twist_residual(const drive_out_t *d, double base_in, double track_in,
                             bool rolling_only, double twist[3])
{
    double px[PIVOT_WHEELS], py[PIVOT_WHEELS], vx[PIVOT_WHEELS], vy[PIVOT_WHEELS];
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        px[k] = (double)k_wheel_sx[k] * base_in / 2.0;
        py[k] = (double)k_wheel_sy[k] * track_in / 2.0;
        vx[k] = (double)d->m[k].speed_frac * cos((double)d->m[k].angle_rad);
        vy[k] = (double)d->m[k].speed_frac * sin((double)d->m[k].angle_rad);
    }
    /* rows: wheel velocity component = A . (vx, vy, w) */
    double A[8][3], bvec[8];
    int n = 0;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        const double ca = cos((double)d->m[k].angle_rad), sa = sin((double)d->m[k].angle_rad);
        if (rolling_only) {
            A[n][0] = ca;
            A[n][1] = sa;
            A[n][2] = -py[k] * ca + px[k] * sa;
            bvec[n++] = (double)d->m[k].speed_frac;
        } else {
            A[n][0] = 1.0;
            A[n][1] = 0.0;
            A[n][2] = -py[k];
            bvec[n++] = vx[k];
            A[n][0] = 0.0;
            A[n][1] = 1.0;
            A[n][2] = px[k];
            bvec[n++] = vy[k];
        }
    }
    /* normal equations, 3 x 3, Cramer; a 1e-9 ridge keeps the direction
     * that parallel wheels cannot observe (tank's sideways speed) at 0 */
    double M[3][3] = {{0}}, r[3] = {0};
    for (int i = 0; i < n; i++) {
        for (int p = 0; p < 3; p++) {
            r[p] += A[i][p] * bvec[i];
            for (int q = 0; q < 3; q++) {
                M[p][q] += A[i][p] * A[i][q];
            }
        }
    }
    for (int p = 0; p < 3; p++) {
        M[p][p] += 1e-9;
    }
    const double det = M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) -
                       M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0]) +
                       M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]);
    if (fabs(det) < 1e-12) {
        return 1e9;
    }
    for (int c = 0; c < 3; c++) {
        double Mc[3][3];
        memcpy(Mc, M, sizeof Mc);
        for (int p = 0; p < 3; p++) {
            Mc[p][c] = r[p];
        }
        twist[c] = (Mc[0][0] * (Mc[1][1] * Mc[2][2] - Mc[1][2] * Mc[2][1]) -
                    Mc[0][1] * (Mc[1][0] * Mc[2][2] - Mc[1][2] * Mc[2][0]) +
                    Mc[0][2] * (Mc[1][0] * Mc[2][1] - Mc[1][1] * Mc[2][0])) / det;
    }
    double worst = 0.0;
    for (int i = 0; i < n; i++) {
        const double pred = A[i][0] * twist[0] + A[i][1] * twist[1] + A[i][2] * twist[2];
        worst = dmax(worst, fabs(pred - bvec[i]));
    }
    return worst;
}

static void test_rigid_body(void)
{
    static const uint8_t modes[] = {DRIVE_MODE_CRAB, DRIVE_MODE_SNAKE, DRIVE_MODE_AUTO,
                                    DRIVE_MODE_TANK, DRIVE_MODE_SWERVE};
    static const float rs[] = {0.0f, -1.0f, 0.4f};
    double worst = 0.0;
    int cases = 0;
    for (size_t mi = 0; mi < sizeof modes; mi++) {
        for (uint8_t o = 1; o <= 4u; o++) {
            for (uint8_t st = 0; st <= 1u; st++) {
                drive_cfg_t c = cfg_of(modes[mi], o, st);
                drive_configure(&c);
                for (int ix = 0; ix <= 16; ix++) {
                    for (int iy = 0; iy <= 16; iy++) {
                        for (size_t ir = 0; ir < (modes[mi] == DRIVE_MODE_SWERVE ? 3u : 1u); ir++) {
                            const float x = -1.0f + 0.125f * (float)ix;
                            const float y = -1.0f + 0.125f * (float)iy;
                            drive_out_t d;
                            compute(&c, x, y, rs[ir], &d);
                            double vmax = 0.0;
                            for (int k = 0; k < PIVOT_WHEELS; k++) {
                                vmax = dmax(vmax, fabs((double)d.m[k].speed_frac));
                                CHECK(fabsf(d.m[k].angle_rad) <= c.lim_rad);
                                if (fabsf(d.m[k].speed_frac) > 1.0f) {
                                    fprintf(stderr, "mode %u o %u x %.3f y %.3f wheel %d: speed %.7f\n",
                                            modes[mi], o, (double)x, (double)y, k + 1,
                                            (double)d.m[k].speed_frac);
                                }
                                CHECK(fabsf(d.m[k].speed_frac) <= 1.0f);
                            }
                            if (vmax <= 0.0) {
                                continue;
                            }
                            double tw[3];
                            const bool tank = modes[mi] == DRIVE_MODE_TANK;
                            const double res = twist_residual(&d, 14.0, 10.0, tank, tw) / vmax;
                            cases++;
                            worst = dmax(worst, res);
                            if (res >= 1e-6) {
                                fprintf(stderr, "mode %u o %u steering %u x %.3f y %.3f r %.1f: "
                                        "residual %.3g of max speed\n", modes[mi], o, st,
                                        (double)x, (double)y, (double)rs[ir], res);
                            }
                            CHECK(res < 1e-6);
                        }
                    }
                }
            }
        }
    }
    printf("rigid body: %d cases (5 modes x 4 orientations x 2 steerings x 17 x 17 sticks), "
           "worst residual %.3g of max speed (tank: rolling components)\n", cases, worst);
}

/* ---- sign rules and direction, through the control step ------------------------ */

static void settle(control_t *ctl, const params_t *p, float x, float y, control_out_t *out)
{
    /* pivots held exactly at the setpoints the drive mode asks for */
    control_in_t in;
    memset(&in, 0, sizeof in);
    in.js.x = x;
    in.js.y = y;
    in.pots_fresh = true;
    float sp[PIVOT_WHEELS] = {0.0f, 0.0f, 0.0f, 0.0f};
    for (int it = 0; it < 40; it++) {
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            const float c = POT_CENTER_COUNTS - POT_COUNTS_PER_RAD * sp[k];
            in.pot_counts[k] = (uint16_t)(c + 0.5f);
        }
        control_step(ctl, p, &in, (uint64_t)it * 5000u, out);
        memcpy(sp, out->setpoint_rad, sizeof sp);
    }
}

static void test_sign_rules(void)
{
    static const uint8_t modes[] = {DRIVE_MODE_SNAKE, DRIVE_MODE_AUTO, DRIVE_MODE_TANK};
    for (size_t mi = 0; mi < sizeof modes; mi++) {
        for (uint8_t o = 1; o <= 4u; o++) {
            for (int lft = -1; lft <= 1; lft += 2) {
                params_t p;
                params_defaults(&p);
                p.drive_mode = (float)modes[mi];
                p.orientation = (float)o;
                p.lft = (float)lft;
                control_t ctl;
                control_init(&ctl, &p);
                control_out_t out;
                settle(&ctl, &p, 0.0f, 1.0f, &out);
                const bool ybias = (o % 2u) == 0u;
                const float right = (ybias ? -1.0f : 1.0f) * (float)lft;
                for (uint8_t j = 0; j < PIVOT_WHEELS; j++) {
                    const uint8_t k = wheel_of_relative(j, o);
                    const bool is_right = j == DRIVE_REL_RR || j == DRIVE_REL_FR;
                    const float cp = ybias ? ((k % 2u) == 0u ? 0.5f : -0.5f) * PIVOT_PI : 0.0f;
                    CHECK_NEAR(cp, out.setpoint_rad[k], 1e-6);
                    CHECK_NEAR(is_right ? right : -right, out.drive_cmd[k], 1e-3);
                }
                CHECK((out.flags & FLAG_DRIVE_INTERLOCK) == 0u);
            }
        }
    }
}

static void test_direction(void)
{
    static const uint8_t modes[] = {DRIVE_MODE_SNAKE, DRIVE_MODE_AUTO, DRIVE_MODE_TANK,
                                    DRIVE_MODE_CRAB, DRIVE_MODE_SWERVE};
    for (size_t mi = 0; mi < sizeof modes; mi++) {
        for (uint8_t o = 1; o <= 4u; o++) {
            drive_cfg_t c = cfg_of(modes[mi], o, STEERING_CONTINUOUS);
            drive_configure(&c);
            const double th = (double)orientation_yaw_rad(o);
            drive_out_t d;
            double tw[3];
            /* straight: along the front the orientation picks */
            compute(&c, 0.0f, 0.8f, 0.0f, &d);
            twist_residual(&d, 14.0, 10.0, modes[mi] == DRIVE_MODE_TANK, tw);
            CHECK_NEAR(0.8 * cos(th), tw[0], 1e-5);
            CHECK_NEAR(0.8 * sin(th), tw[1], 1e-5);
            CHECK_NEAR(0.0, tw[2], 1e-6);
            if (modes[mi] == DRIVE_MODE_CRAB || modes[mi] == DRIVE_MODE_SWERVE) {
                /* crab and swerve: x > 0 strafes right (front turned -90 deg) */
                compute(&c, 0.6f, 0.0f, 0.0f, &d);
                twist_residual(&d, 14.0, 10.0, false, tw);
                CHECK_NEAR(0.6 * cos(th - PI / 2.0), tw[0], 1e-5);
                CHECK_NEAR(0.6 * sin(th - PI / 2.0), tw[1], 1e-5);
                continue;
            }
            /* x > 0 turns right (clockwise, yaw rate < 0) going forward */
            compute(&c, 0.5f, 0.8f, 0.0f, &d);
            twist_residual(&d, 14.0, 10.0, modes[mi] == DRIVE_MODE_TANK, tw);
            CHECK(tw[2] < -1e-3);
            CHECK(tw[0] * cos(th) + tw[1] * sin(th) > 0.1);
            compute(&c, -0.5f, 0.8f, 0.0f, &d);
            twist_residual(&d, 14.0, 10.0, modes[mi] == DRIVE_MODE_TANK, tw);
            CHECK(tw[2] > 1e-3);
        }
    }
    /* swerve: r = 1 alone spins counter-clockwise with every wheel at full speed */
    drive_cfg_t c = cfg_of(DRIVE_MODE_SWERVE, 1, STEERING_TABLE);
    drive_out_t d;
    double tw[3];
    compute(&c, 0.0f, 0.0f, 1.0f, &d);
    twist_residual(&d, 14.0, 10.0, false, tw);
    CHECK_NEAR(0.0, tw[0], 1e-6);
    CHECK_NEAR(0.0, tw[1], 1e-6);
    CHECK_NEAR(1.0 / sqrt(49.0 + 25.0), tw[2], 1e-6);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        CHECK_NEAR(1.0, fabsf(d.m[k].speed_frac), 1e-6);
    }
}

/* ---- the arc -------------------------------------------------------------------- */

static void test_auto_arc_limit(void)
{
    const float lim = 130.0f * PIVOT_DEG2RAD;
    for (uint8_t st = 0; st <= 1u; st++) {
        for (uint8_t o = 1; o <= 4u; o++) {
            drive_cfg_t c = cfg_of(DRIVE_MODE_AUTO, o, st);
            drive_configure(&c);
            for (int sgn = -1; sgn <= 1; sgn += 2) {
                drive_out_t d;
                compute(&c, (float)sgn, 1.0f, 0.0f, &d);
                float amax = 0.0f;
                for (int k = 0; k < PIVOT_WHEELS; k++) {
                    amax = fmaxf(amax, fabsf(d.m[k].angle_rad));
                }
                CHECK(amax <= lim);
                if ((o % 2u) == 0u) {
                    /* y-bias: limited to the smallest reachable radius, outside
                     * front pivot at the soft limit */
                    CHECK(d.arc_limited);
                    CHECK_NEAR(lim, amax, 1e-4);
                    const uint8_t k_of = wheel_of_relative(sgn > 0 ? DRIVE_REL_FL : DRIVE_REL_FR, o);
                    CHECK_NEAR(lim, fabsf(d.m[k_of].angle_rad), 1e-4);
                } else {
                    CHECK(!d.arc_limited); /* x-bias: 109.7 deg at most */
                    CHECK_NEAR(atan2(14.0, -5.0), amax, 1e-5);
                }
            }
        }
    }
    /* smallest reachable radius, y-bias (L = 10, T = 14): outside-front
     * deviation at most 130 - 90 = 40 deg: R_a = L / tan(40) - T/2 = 4.918 in */
    const double psi = (130.0 - 90.0) * PI / 180.0;
    const double ra_min = 10.0 / tan(psi) - 7.0;
    CHECK_NEAR(atan(10.0 / ra_min), drive_theta_max_rad(DRIVE_MODE_AUTO, DRIVE_BIAS_Y), 1e-5);
    CHECK_NEAR(PI / 2.0, drive_theta_max_rad(DRIVE_MODE_AUTO, DRIVE_BIAS_X), 1e-6);
    CHECK_NEAR(PI / 2.0, drive_theta_max_rad(DRIVE_MODE_SNAKE, DRIVE_BIAS_X), 1e-6);
    CHECK_NEAR(PI / 2.0, drive_theta_max_rad(DRIVE_MODE_SNAKE, DRIVE_BIAS_Y), 1e-6);
    /* the table ranges past the limit are flagged, the others not */
    int limited = 0;
    for (int i = 0; i < DRIVE_TABLE_SIZE; i++) {
        limited += drive_table_limited(DRIVE_MODE_AUTO, DRIVE_BIAS_Y, i);
        CHECK(drive_table_limited(DRIVE_MODE_AUTO, DRIVE_BIAS_X, i) == 0);
    }
    CHECK(limited >= 2 && limited <= 8);
    CHECK(drive_table_limited(DRIVE_MODE_AUTO, DRIVE_BIAS_Y, 10) == 0);
    /* a tighter soft limit limits snake too, and nothing leaves it */
    drive_cfg_t c = cfg_of(DRIVE_MODE_SNAKE, 1, STEERING_CONTINUOUS);
    c.lim_rad = 100.0f * PIVOT_DEG2RAD;
    drive_configure(&c);
    drive_out_t d;
    compute(&c, -1.0f, 1.0f, 0.0f, &d);
    CHECK(d.arc_limited);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        CHECK(fabsf(d.m[k].angle_rad) <= c.lim_rad);
    }
    CHECK(drive_theta_max_rad(DRIVE_MODE_SNAKE, DRIVE_BIAS_X) < (float)(PI / 2.0));
    CHECK(drive_theta_max_rad(7u, DRIVE_BIAS_X) < 0.0f);
    CHECK(drive_table(DRIVE_MODE_TANK, DRIVE_BIAS_X, 0) == NULL);
    CHECK(drive_table(DRIVE_MODE_SNAKE, DRIVE_BIAS_X, 21) == NULL);
}

/* ---- continuous steering ---------------------------------------------------------- */

static void test_continuous(void)
{
    drive_cfg_t c = cfg_of(DRIVE_MODE_SNAKE, 1, STEERING_TABLE);
    drive_configure(&c);
    for (uint8_t mode = DRIVE_MODE_SNAKE; mode <= DRIVE_MODE_AUTO; mode++) {
        for (uint8_t bias = 0; bias < 2u; bias++) {
            /* equal to the table at the representative x of every range */
            for (int i = 0; i < DRIVE_TABLE_SIZE; i++) {
                drive_turn_t t;
                drive_turn(mode, bias, (float)(i - 10) / 10.0f, &t);
                const drive_turn_t *e = drive_table(mode, bias, i);
                for (int j = 0; j < PIVOT_WHEELS; j++) {
                    CHECK_NEAR(e->psi_rad[j], t.psi_rad[j], 1e-6);
                    CHECK_NEAR(e->speed[j], t.speed[j], 1e-6);
                }
                drive_turn_t u;
                drive_turn_direct(mode, bias, (float)(i - 10) / 10.0f, &u);
                for (int j = 0; j < PIVOT_WHEELS; j++) {
                    CHECK_NEAR(t.psi_rad[j], u.psi_rad[j], 1e-5);
                    CHECK_NEAR(t.speed[j], u.speed[j], 1e-5);
                }
            }
            /* smooth: a 0.001 sweep step moves no setpoint more than 0.01 rad
             * (the table jumps up to 0.4 rad between ranges) */
            drive_turn_t prev;
            drive_turn(mode, bias, -1.0f, &prev);
            double worst = 0.0;
            for (int s = 1; s <= 2000; s++) {
                drive_turn_t t;
                drive_turn(mode, bias, -1.0f + 0.001f * (float)s, &t);
                for (int j = 0; j < PIVOT_WHEELS; j++) {
                    worst = dmax(worst, fabs((double)(t.psi_rad[j] - prev.psi_rad[j])));
                }
                prev = t;
            }
            CHECK(worst < 0.01);
        }
    }
    CHECK(drive_turn(DRIVE_MODE_TANK, 0, 0.5f, NULL) == -1);
}

static void test_bad_input(void)
{
    for (uint8_t m = 1; m <= 5u; m++) {
        CHECK(drive_mode_valid(m) == 1);
    }
    CHECK(drive_mode_valid(0) == 0);
    CHECK(drive_mode_valid(6) == 0);
    const float nan = nanf("");
    const float bad[] = {nan, INFINITY, -INFINITY, 7.0f, -3.0f, 1.0f, -1.0f};
    static const uint8_t modes[] = {DRIVE_MODE_CRAB, DRIVE_MODE_SNAKE, DRIVE_MODE_AUTO,
                                    DRIVE_MODE_TANK, DRIVE_MODE_SWERVE};
    for (size_t mi = 0; mi < sizeof modes; mi++) {
        for (uint8_t st = 0; st <= 1u; st++) {
            drive_cfg_t c = cfg_of(modes[mi], 2, st);
            drive_configure(&c);
            for (size_t a = 0; a < sizeof bad / sizeof bad[0]; a++) {
                for (size_t b = 0; b < sizeof bad / sizeof bad[0]; b++) {
                    drive_out_t d;
                    compute(&c, bad[a], bad[b], bad[(a + b) % 7u], &d);
                    for (int k = 0; k < PIVOT_WHEELS; k++) {
                        CHECK(isfinite(d.m[k].angle_rad) && isfinite(d.m[k].speed_frac));
                        CHECK(fabsf(d.m[k].angle_rad) <= c.lim_rad);
                        CHECK(fabsf(d.m[k].speed_frac) <= 1.0f);
                    }
                }
            }
        }
    }
}

/* Geometry and soft-limit params rebuild the tables through control_apply_params. */
static void test_reconfigure(void)
{
    params_t p;
    params_defaults(&p);
    control_t ctl;
    control_init(&ctl, &p);
    const float d14 = drive_table(DRIVE_MODE_SNAKE, DRIVE_BIAS_X, 0)->psi_rad[DRIVE_REL_RR];
    CHECK_NEAR(-atan(7.0 / 5.0), d14, 1e-6); /* |x| = 1: R = 0, b = 7, a = 5 */
    p.wheel_base_in = 20.0f;
    control_apply_params(&ctl, &p);
    CHECK_NEAR(-atan(10.0 / 5.0), drive_table(DRIVE_MODE_SNAKE, DRIVE_BIAS_X, 0)->psi_rad[DRIVE_REL_RR],
               1e-6);
    p.wheel_base_in = 14.0f;
    control_apply_params(&ctl, &p);
    const float t130 = drive_theta_max_rad(DRIVE_MODE_AUTO, DRIVE_BIAS_Y);
    p.arc_lim_deg = 120.0f;
    control_apply_params(&ctl, &p);
    CHECK(drive_theta_max_rad(DRIVE_MODE_AUTO, DRIVE_BIAS_Y) < t130 - 0.05f);
    p.arc_lim_deg = 130.0f;
    control_apply_params(&ctl, &p);
    CHECK_NEAR(t130, drive_theta_max_rad(DRIVE_MODE_AUTO, DRIVE_BIAS_Y), 0.0);
}

/* drive_table_index: the note's 21 ranges of the stick, 0.1 wide and centred on
 * the multiples of 0.1, and always an index of the table, whatever x is (a
 * non-finite x is the centre, as a non-finite axis is 0 for drive_compute). */
static void test_table_index(void)
{
    const int n = DRIVE_TABLE_N;
    CHECK(drive_table_index(-1.0f) == 0);
    CHECK(drive_table_index(-0.951f) == 0);
    CHECK(drive_table_index(-0.949f) == 1);
    CHECK(drive_table_index(-0.051f) == n / 2 - 1);
    CHECK(drive_table_index(-0.049f) == n / 2);
    CHECK(drive_table_index(0.0f) == n / 2);
    CHECK(drive_table_index(-0.0f) == n / 2);
    CHECK(drive_table_index(0.049f) == n / 2);
    CHECK(drive_table_index(0.051f) == n / 2 + 1);
    CHECK(drive_table_index(0.949f) == n - 1);
    CHECK(drive_table_index(0.951f) == n);
    CHECK(drive_table_index(1.0f) == n);
    for (int i = 0; i <= n; i++) { /* each range's centre */
        CHECK(drive_table_index(-1.0f + 0.1f * (float)i) == i);
    }
    const float beyond[] = {-1.5f, -1e30f, 1.5f, 1e30f};
    for (size_t j = 0; j < sizeof beyond / sizeof beyond[0]; j++) {
        CHECK(drive_table_index(beyond[j]) == (beyond[j] < 0.0f ? 0 : n));
    }
    const float nans[] = {nanf(""), -nanf(""), INFINITY, -INFINITY};
    for (size_t j = 0; j < sizeof nans / sizeof nans[0]; j++) {
        const int i = drive_table_index(nans[j]);
        CHECK(i == n / 2);
        CHECK(drive_table(DRIVE_MODE_SNAKE, DRIVE_BIAS_X, i) != NULL);
    }
}

int main(void)
{
    test_note_arrays();
    test_other_geometry();
    test_rigid_body();
    test_sign_rules();
    test_direction();
    test_auto_arc_limit();
    test_continuous();
    test_bad_input();
    test_reconfigure();
    test_table_index();
    return unit_report("test_drive");
}
