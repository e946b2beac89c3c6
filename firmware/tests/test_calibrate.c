/* test_calibrate.c - the pot-offset calibration against a small pivot model:
 * offset estimates and their uncertainty, and every verdict. */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "calibrate.h"
#include "unit.h"

#define STEP_US 5000u /* 200 Hz */

typedef struct {
    float offset[PIVOT_WHEELS]; /* true offsets, counts */
    float noise;                /* sigma, counts */
    float sign[PIVOT_WHEELS];   /* +1 normal pot, -1 reversed */
    float rate_rads;            /* pivot rate at full command; 0 = pivot stuck */
    int rail[PIVOT_WHEELS];     /* >= 0: the pot reads this rail */
    float angle[PIVOT_WHEELS];
    uint64_t rng;
} model_t;

static double uniform(model_t *m)
{
    m->rng = m->rng * 6364136223846793005ull + 1442695040888963407ull;
    return ((double)(m->rng >> 11) + 0.5) / 9007199254740992.0;
}

static double gauss(model_t *m)
{
    const double u1 = uniform(m), u2 = uniform(m);
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

static void model_init(model_t *m, float noise, uint64_t seed)
{
    memset(m, 0, sizeof *m);
    m->noise = noise;
    m->rate_rads = 12.0f;
    m->rng = seed;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        m->sign[k] = 1.0f;
        m->rail[k] = -1;
    }
}

static void model_counts(model_t *m, uint16_t c[PIVOT_WHEELS])
{
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        double v = 512.0 + (double)m->offset[k] -
                   (double)(m->sign[k] * POT_COUNTS_PER_RAD * m->angle[k]) +
                   (double)m->noise * gauss(m);
        v = v < 0.0 ? 0.0 : (v > 1023.0 ? 1023.0 : v);
        c[k] = m->rail[k] >= 0 ? (uint16_t)m->rail[k] : (uint16_t)lround(v);
    }
}

/* Run a calibration to the end with a pot frame every step, except that only the
 * first sample_frames of the sampling window (CAL_SETTLE_US after the start, for
 * CAL_TIME_MS) arrive: a pot node that drops out while the pots are sampled and
 * comes back for the polarity move. Returns the number of steps. */
static int run_with_sample_frames(model_t *m, cal_t *c, const params_t *p, uint32_t sample_frames)
{
    const uint64_t t0 = 1000000u;
    const uint64_t window_from = t0 + CAL_SETTLE_US;
    const uint64_t window_to = window_from + (uint64_t)p->cal_time_ms * 1000u;
    uint64_t t = t0;
    uint32_t sent = 0u;
    cal_start(c, p, t);
    int steps = 0;
    float u[PIVOT_WHEELS] = {0};
    for (; steps < 100000; steps++) {
        uint16_t counts[PIVOT_WHEELS];
        model_counts(m, counts);
        const bool sampling = t >= window_from && t < window_to;
        const bool fresh = !sampling || sent < sample_frames;
        sent += sampling && fresh ? 1u : 0u;
        const bool done = cal_step(c, p, counts, fresh, t, u);
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            m->angle[k] += u[k] * m->rate_rads * (float)STEP_US * 1e-6f;
        }
        t += STEP_US;
        if (done) {
            break;
        }
    }
    return steps;
}

/* Run a calibration to the end with a pot frame every step; returns the number of steps. */
static int run(model_t *m, cal_t *c, const params_t *p)
{
    return run_with_sample_frames(m, c, p, UINT32_MAX);
}

static void test_offsets_and_uncertainty(void)
{
    params_t p;
    params_defaults(&p);
    p.cal_time_ms = 1000.0f;
    const float truth[PIVOT_WHEELS] = {37.3f, -12.6f, 0.4f, -39.9f};
    model_t m;
    model_init(&m, 3.0f, 42u);
    memcpy(m.offset, truth, sizeof truth);
    cal_t c;
    const int steps = run(&m, &c, &p);
    CHECK(!cal_running(&c));
    CHECK(cal_all_ok(&c));
    /* settle 0.5 s + 1 s of samples + move out/pause/measure/back/rest 0.64 s */
    CHECK(steps > 400 && steps < 450);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        const cal_wheel_t *w = &c.wheel[k];
        CHECK(w->verdict == CAL_OK);
        CHECK(w->samples == 200u);
        CHECK_NEAR(truth[k], w->offset_counts, 4.0f * w->sigma_counts);
        CHECK_NEAR(3.0, w->noise_counts, 0.5);
        CHECK_NEAR((double)w->noise_counts / sqrt(200.0), w->sigma_counts, 1e-4);
        CHECK(w->move_counts < -CAL_MOVE_MIN_COUNTS);
        /* the move went out and back: the pivot is straight again */
        CHECK_NEAR(0.0, m.angle[k], 1e-4);
    }
}

static void test_noise_free_is_exact(void)
{
    params_t p;
    params_defaults(&p);
    p.cal_time_ms = 200.0f;
    model_t m;
    model_init(&m, 0.0f, 1u);
    const float truth[PIVOT_WHEELS] = {5.0f, -7.0f, 0.0f, 60.0f};
    memcpy(m.offset, truth, sizeof truth);
    cal_t c;
    (void)run(&m, &c, &p);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        CHECK_NEAR(truth[k], c.wheel[k].offset_counts, 1e-6);
        CHECK_NEAR(0.0, c.wheel[k].noise_counts, 1e-6);
        CHECK(c.wheel[k].verdict == CAL_OK); /* 60 == POT_OFS_MAX is still ok */
    }
}

static void test_verdicts(void)
{
    params_t p;
    params_defaults(&p);
    p.cal_time_ms = 500.0f;
    model_t m;
    model_init(&m, 2.0f, 7u);
    m.offset[1] = 75.0f;     /* beyond POT_OFS_MAX 60 */
    m.sign[2] = -1.0f;       /* reversed */
    m.rail[3] = 1023;        /* shorted wiper */
    cal_t c;
    (void)run(&m, &c, &p);
    CHECK(c.wheel[0].verdict == CAL_OK);
    CHECK(c.wheel[1].verdict == CAL_OFFSET_RANGE);
    CHECK(c.wheel[2].verdict == CAL_REVERSED);
    CHECK(c.wheel[2].move_counts > CAL_MOVE_MIN_COUNTS);
    CHECK(c.wheel[3].verdict == CAL_POT_FAULT);
    CHECK(!cal_all_ok(&c));

    model_init(&m, 12.0f, 9u); /* above CAL_NOISE_MAX 10 */
    (void)run(&m, &c, &p);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        CHECK(c.wheel[k].verdict == CAL_NOISY);
    }

    model_init(&m, 1.0f, 11u);
    m.rate_rads = 0.0f; /* steering dead: nothing moves */
    (void)run(&m, &c, &p);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        CHECK(c.wheel[k].verdict == CAL_NO_MOVE);
    }
    CHECK(strcmp(cal_verdict_text(CAL_REVERSED), "reversed pot") == 0);
}

/* CAL_MIN_SAMPLES is the least a mean is worth: a wheel with exactly that many pot
 * frames sampled is judged on its readings (ok here), one frame fewer is a pot
 * fault, whatever the readings. */
static void test_min_samples_is_the_edge_of_a_pot_fault(void)
{
    params_t p;
    params_defaults(&p);
    p.cal_time_ms = 200.0f; /* 40 steps of sampling: room for the frames below */
    const uint32_t frames[3] = {CAL_MIN_SAMPLES + 1u, CAL_MIN_SAMPLES, CAL_MIN_SAMPLES - 1u};
    for (int i = 0; i < 3; i++) {
        model_t m;
        model_init(&m, 0.0f, 5u);
        m.offset[1] = 9.0f;
        cal_t c;
        (void)run_with_sample_frames(&m, &c, &p, frames[i]);
        const uint8_t want = frames[i] >= CAL_MIN_SAMPLES ? CAL_OK : CAL_POT_FAULT;
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            CHECK(c.wheel[k].samples == frames[i]);
            if (c.wheel[k].verdict != want) {
                fprintf(stderr, "%u samples, wheel %d: verdict %u, want %u\n",
                        (unsigned)frames[i], k + 1, (unsigned)c.wheel[k].verdict,
                        (unsigned)want);
            }
            CHECK(c.wheel[k].verdict == want);
        }
        CHECK_NEAR(9.0, c.wheel[1].offset_counts, 1e-6); /* the mean is there either way */
        CHECK(cal_all_ok(&c) == (want == CAL_OK));
    }
}

static void test_idle_and_abort(void)
{
    params_t p;
    params_defaults(&p);
    cal_t c;
    memset(&c, 0, sizeof c);
    uint16_t counts[PIVOT_WHEELS] = {512, 512, 512, 512};
    float u[PIVOT_WHEELS] = {1, 1, 1, 1};
    CHECK(!cal_step(&c, &p, counts, true, 0, u));
    CHECK_NEAR(0.0, u[0], 0.0);
    cal_start(&c, &p, 0);
    CHECK(cal_running(&c));
    cal_abort(&c);
    CHECK(!cal_running(&c));
}

/* The timeline calibrate.h states, to the step: limp CAL_SETTLE_US, sample CAL_TIME_MS,
 * out at +CAL_MOVE_CMD for CAL_MOVE_US, rest CAL_MOVE_PAUSE_US + CAL_MOVE_SAMPLE_US, back
 * at -CAL_MOVE_CMD for CAL_MOVE_US, rest CAL_RETURN_US, then done (the ground station's
 * progress and the rig's timeouts are built on it). */
static void test_phase_timeline(void)
{
    params_t p;
    params_defaults(&p);
    p.cal_time_ms = 1000.0f;
    model_t m;
    model_init(&m, 0.0f, 7u);
    cal_t c;
    const uint64_t t0 = 1000000u;
    cal_start(&c, &p, t0);
    const int out_at = (int)((CAL_SETTLE_US + 1000000u) / STEP_US);
    const int move = (int)(CAL_MOVE_US / STEP_US);
    const int back_at = out_at + move + (int)((CAL_MOVE_PAUSE_US + CAL_MOVE_SAMPLE_US) / STEP_US);
    const int done_at = back_at + move + (int)(CAL_RETURN_US / STEP_US);
    int bad_u = 0, done_step = -1;
    for (int n = 0; n <= done_at + 10 && done_step < 0; n++) {
        uint16_t counts[PIVOT_WHEELS];
        model_counts(&m, counts);
        float u[PIVOT_WHEELS] = {0};
        const bool done = cal_step(&c, &p, counts, true, t0 + (uint64_t)n * STEP_US, u);
        const float want = (n >= out_at && n < out_at + move)     ? CAL_MOVE_CMD
                           : (n >= back_at && n < back_at + move) ? -CAL_MOVE_CMD
                                                                  : 0.0f;
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            bad_u += fabsf(u[k] - want) > 1e-9f;
            m.angle[k] += u[k] * m.rate_rads * (float)STEP_US * 1e-6f;
        }
        if (done) {
            done_step = n;
        }
    }
    CHECK(bad_u == 0);
    CHECK(done_step == done_at);
    CHECK(cal_all_ok(&c));
}

int main(void)
{
    test_offsets_and_uncertainty();
    test_noise_free_is_exact();
    test_verdicts();
    test_min_samples_is_the_edge_of_a_pot_fault();
    test_idle_and_abort();
    test_phase_timeline();
    return unit_report("test_calibrate");
}
