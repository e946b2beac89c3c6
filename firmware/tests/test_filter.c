/* test_filter.c - the pivot Kalman filter through its public API (filter.h).
 * The numbers against filterpy are in tests/test_kalman.py; here: the contract
 * (first reading, gating, re-initialisation, bad input, command model). */
#include "filter.h"
#include "unit.h"

static const filter_cfg_t k_cfg = {1e-6f, 0.02f, 1.9e-4f, 5.0f, 12.0f, 0.03f, 0.02f, 0.0f, 0.0f};

/* A (re)start on a reading: angle variance r, rate variance FILTER_RATE_VAR0,
 * uncorrelated, and the covariance symmetric as filter.h keeps it. */
static void check_started_covariance(const pivot_filter_t *f)
{
    CHECK_NEAR(k_cfg.r, f->p[0][0], 1e-9);
    CHECK_NEAR(0.0, f->p[0][1], 0.0);
    CHECK_NEAR(0.0, f->p[1][0], 0.0);
    CHECK_NEAR(FILTER_RATE_VAR0, f->p[1][1], 0.0);
}

static void test_first_reading_primes(void)
{
    pivot_filter_t f;
    filter_reset(&f);
    CHECK(!f.primed);
    CHECK(filter_update(&f, &k_cfg, 0.25f, 0.005f) == FILTER_USED);
    CHECK(f.primed);
    CHECK_NEAR(0.25, f.angle_rad, 1e-7);
    CHECK_NEAR(0.0, f.rate_rads, 0.0);
    check_started_covariance(&f);
}

static void test_converges_and_shrinks_variance(void)
{
    pivot_filter_t f;
    filter_reset(&f);
    for (int i = 0; i < 400; i++) {
        const float noise = (i % 2 == 0) ? 0.01f : -0.01f;
        CHECK(filter_update(&f, &k_cfg, 0.5f + noise, 0.005f) == FILTER_USED);
    }
    CHECK_NEAR(0.5, f.angle_rad, 0.002);
    CHECK(f.p[0][0] < 0.2f * k_cfg.r);
    CHECK_NEAR(f.p[0][1], f.p[1][0], 0.0);
}

static void test_spike_rejected_and_counted(void)
{
    pivot_filter_t f;
    filter_reset(&f);
    for (int i = 0; i < 100; i++) {
        (void)filter_update(&f, &k_cfg, 0.1f, 0.005f);
    }
    const float before = f.angle_rad;
    CHECK(filter_update(&f, &k_cfg, 0.1f + 0.46f, 0.005f) == FILTER_REJECTED); /* 100 counts */
    CHECK(f.rejects == 1u);
    CHECK(f.consecutive_rejects == 1u);
    CHECK_NEAR(before, f.angle_rad, 1e-6);
    CHECK(filter_update(&f, &k_cfg, 0.1f, 0.005f) == FILTER_USED);
    CHECK(f.consecutive_rejects == 0u);
    CHECK(f.rejects == 1u);
}

static void test_real_jump_reinitialises(void)
{
    pivot_filter_t f;
    filter_reset(&f);
    for (int i = 0; i < 100; i++) {
        (void)filter_update(&f, &k_cfg, 0.1f, 0.005f);
    }
    for (unsigned i = 0; i < FILTER_REJECT_RUN; i++) {
        CHECK(filter_update(&f, &k_cfg, 0.6f, 0.005f) == FILTER_REJECTED);
    }
    CHECK(filter_update(&f, &k_cfg, 0.6f, 0.005f) == FILTER_REINIT);
    CHECK_NEAR(0.6, f.angle_rad, 1e-7);
    CHECK_NEAR(0.0, f.rate_rads, 0.0);
    check_started_covariance(&f);
    CHECK(f.rejects == FILTER_REJECT_RUN);
    CHECK(filter_update(&f, &k_cfg, 0.6f, 0.005f) == FILTER_USED);
}

static void test_gate_off_takes_everything(void)
{
    filter_cfg_t cfg = k_cfg;
    cfg.gate = 0.0f;
    pivot_filter_t f;
    filter_reset(&f);
    (void)filter_update(&f, &cfg, 0.0f, 0.005f);
    CHECK(filter_update(&f, &cfg, 1.0f, 0.005f) == FILTER_USED);
    CHECK(f.angle_rad > 0.1f);
}

static void test_bad_input(void)
{
    pivot_filter_t f;
    filter_reset(&f);
    (void)filter_update(&f, &k_cfg, 0.2f, 0.005f);
    CHECK(filter_update(&f, &k_cfg, NAN, 0.005f) == FILTER_EINVAL);
    CHECK(filter_update(&f, &k_cfg, INFINITY, 0.005f) == FILTER_EINVAL);
    CHECK_NEAR(0.2, f.angle_rad, 1e-7);
    filter_cfg_t bad = k_cfg;
    bad.r = 0.0f;
    CHECK(filter_update(&f, &bad, 0.2f, 0.005f) == FILTER_EINVAL);
    /* dt <= 0 or NaN: no prediction, still a valid update */
    CHECK(filter_update(&f, &k_cfg, 0.2f, -1.0f) == FILTER_USED);
    CHECK(filter_update(&f, &k_cfg, 0.2f, NAN) == FILTER_USED);
    CHECK(isfinite(f.angle_rad) && isfinite(f.p[0][0]));
}

static void test_command_model(void)
{
    pivot_filter_t f;
    filter_reset(&f);
    /* full command from rest: the mean rate over 5 ms of a 30 ms lag toward 12 rad/s */
    filter_command(&f, &k_cfg, 1.0f, 0.005f);
    const double a = exp(-0.005 / 0.03);
    CHECK_NEAR(12.0 * (1.0 - 0.03 * (1.0 - a) / 0.005), f.u_rads, 1e-4);
    CHECK_NEAR(12.0 * (1.0 - a), f.cmd_rate_rads, 1e-4);
    /* inside the deadband the motor is modelled as decaying toward 0 */
    filter_command(&f, &k_cfg, 0.01f, 0.005f);
    CHECK(f.cmd_rate_rads < 12.0f * (float)(1.0 - a));
    /* no model, bad input: no control input */
    filter_cfg_t off = k_cfg;
    off.u_rate = 0.0f;
    filter_command(&f, &off, 1.0f, 0.005f);
    CHECK_NEAR(0.0, f.u_rads, 0.0);
    filter_command(&f, &k_cfg, NAN, 0.005f);
    CHECK_NEAR(0.0, f.u_rads, 0.0);
    /* the predict uses it: a commanded slew is tracked without rejects */
    filter_reset(&f);
    float truth = 0.0f;
    float measured = 0.0f;
    float w = 0.0f;
    for (int i = 0; i < 200; i++) {
        measured = truth;
        (void)filter_update(&f, &k_cfg, measured, 0.005f);
        filter_command(&f, &k_cfg, 0.5f, 0.005f);
        const float target = 6.0f;
        const float ad = (float)exp(-0.005 / 0.03);
        truth += 0.005f * (target + (w - target) * 0.03f * (1.0f - ad) / 0.005f);
        w = target + (w - target) * ad;
    }
    CHECK(f.rejects == 0u);
    CHECK(truth > 5.0f); /* 6 rad/s for 1 s, from rest */
    CHECK_NEAR(measured, f.angle_rad, 1e-3);
}

/* A command applied for no time (dt_s 0 or -0) is bad input, as a negative or
 * NaN dt_s is: no control input for the next predict (not NaN), and the motor
 * model restarts from rest, so the next real step is the from-rest one. */
static void test_command_over_no_time(void)
{
    const float bad_dt[] = {0.0f, -0.0f, -0.005f, NAN};
    const double a = exp(-0.005 / 0.03);
    for (unsigned i = 0; i < sizeof bad_dt / sizeof bad_dt[0]; i++) {
        pivot_filter_t f;
        filter_reset(&f);
        filter_command(&f, &k_cfg, 1.0f, 0.005f); /* the motor is running */
        CHECK(f.cmd_rate_rads > 1.0f);
        filter_command(&f, &k_cfg, 1.0f, bad_dt[i]);
        CHECK_NEAR(0.0, f.u_rads, 0.0);
        CHECK_NEAR(0.0, f.cmd_rate_rads, 0.0);
        filter_command(&f, &k_cfg, 1.0f, 0.005f);
        CHECK_NEAR(12.0 * (1.0 - 0.03 * (1.0 - a) / 0.005), f.u_rads, 1e-4);
    }
}

static void test_bypass(void)
{
    pivot_filter_t f;
    filter_reset(&f);
    (void)filter_update(&f, &k_cfg, 0.2f, 0.005f);
    filter_bypass(&f, 0.7f);
    CHECK_NEAR(0.7, f.angle_rad, 1e-7);
    CHECK(!f.primed);
    CHECK(filter_update(&f, &k_cfg, 0.3f, 0.005f) == FILTER_USED);
    CHECK_NEAR(0.3, f.angle_rad, 1e-7); /* re-initialised, not gated against 0.7 */
}

/* A time constant of 0 or below is no lag (not a growing exponential): the
 * modelled rate is the commanded one at once, as with no lag at all. */
static void test_command_without_lag(void)
{
    const float taus[] = {0.0f, -0.0f, -0.03f, -0.5f};
    for (unsigned i = 0; i < sizeof taus / sizeof taus[0]; i++) {
        filter_cfg_t c = k_cfg;
        c.u_tau = taus[i];
        pivot_filter_t f;
        filter_reset(&f);
        for (int n = 0; n < 3; n++) {
            filter_command(&f, &c, 0.5f, 0.005f);
            CHECK_NEAR(6.0, f.u_rads, 0.0);
            CHECK_NEAR(6.0, f.cmd_rate_rads, 0.0);
        }
        filter_command(&f, &c, -1.0f, 0.005f);
        CHECK_NEAR(-12.0, f.u_rads, 0.0);
        CHECK_NEAR(-12.0, f.cmd_rate_rads, 0.0);
    }
}

/* filter_reset forgets everything, the last command too: a used filter, reset,
 * gives exactly what a new one gives for the same readings. */
static void test_reset_is_a_new_filter(void)
{
    pivot_filter_t used;
    filter_reset(&used);
    for (int i = 0; i < 20; i++) {
        (void)filter_update(&used, &k_cfg, 0.01f * (float)i, 0.005f);
        filter_command(&used, &k_cfg, 0.8f, 0.005f);
    }
    for (int i = 0; i < 6; i++) {
        (void)filter_update(&used, &k_cfg, 5.0f, 0.005f); /* rejects */
    }
    CHECK(used.u_rads > 1.0f && used.rejects > 0u);
    filter_reset(&used);
    pivot_filter_t fresh;
    filter_reset(&fresh);
    const float readings[] = {0.30f, 0.31f, 0.33f, 0.32f};
    for (unsigned i = 0; i < sizeof readings / sizeof readings[0]; i++) {
        CHECK(filter_update(&used, &k_cfg, readings[i], 0.005f) ==
              filter_update(&fresh, &k_cfg, readings[i], 0.005f));
        CHECK_NEAR(fresh.angle_rad, used.angle_rad, 0.0);
        CHECK_NEAR(fresh.rate_rads, used.rate_rads, 0.0);
        for (int r = 0; r < 2; r++) {
            for (int q = 0; q < 2; q++) {
                CHECK_NEAR(fresh.p[r][q], used.p[r][q], 0.0);
            }
        }
        CHECK(used.rejects == fresh.rejects && used.primed == fresh.primed);
    }
}

int main(void)
{
    test_first_reading_primes();
    test_converges_and_shrinks_variance();
    test_spike_rejected_and_counted();
    test_real_jump_reinitialises();
    test_gate_off_takes_everything();
    test_bad_input();
    test_command_model();
    test_command_over_no_time();
    test_bypass();
    test_command_without_lag();
    test_reset_is_a_new_filter();
    return unit_report("test_filter");
}
