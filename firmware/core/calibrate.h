/*
 * calibrate.h - pivot pot-offset calibration, run inside the control step.
 *
 * With the four wheels straight (alpha = 0; on a bench the operator aligns
 * them, in SITL the plant holds them), the calibration
 *
 *   1. settles: steering limp for CAL_SETTLE_US, drive held;
 *   2. samples each pot for CAL_TIME_MS (every fresh pot frame):
 *      offset = mean - 512 counts, uncertainty sigma/sqrt(n) from the sample
 *      standard deviation sigma (exact integer sums: no rounding drift);
 *   3. checks polarity: steering at +CAL_MOVE_CMD for CAL_MOVE_US (a positive
 *      command turns the pivot counter-clockwise, so counts must fall), a
 *      pause, a CAL_MOVE_SAMPLE_US mean, then the same move back;
 *   4. judges each wheel, first failure wins: pot fault (a reading outside
 *      POT_MIN..POT_MAX), too noisy (sigma > CAL_NOISE_MAX), offset beyond
 *      POT_OFS_MAX (a mis-mounted pot), reversed pot (counts rose by more
 *      than CAL_MOVE_MIN_COUNTS), did not move (|change| below it).
 *
 * The caller (app.c) holds drive at zero, sends the steering command this
 * module asks for, and stores the offsets when every wheel is ok.
 * Pure: no I/O, time passed in. Cost per step: a few integer adds per wheel.
 */
#ifndef PIVOT_CALIBRATE_H
#define PIVOT_CALIBRATE_H

#include <stdbool.h>
#include <stdint.h>

#include "geometry.h"
#include "params.h"

#define CAL_SETTLE_US 500000u      /* limp before sampling */
#define CAL_MOVE_CMD 0.15f         /* polarity move: steering command */
#define CAL_MOVE_US 120000u        /* ...held this long, each way */
#define CAL_MOVE_PAUSE_US 100000u  /* rest before measuring the moved position */
#define CAL_MOVE_SAMPLE_US 100000u /* mean of the moved position over this */
#define CAL_MOVE_MIN_COUNTS 10.0f  /* |change| a working pot must show (~2.6 deg) */
#define CAL_RETURN_US 200000u      /* rest after the move back */
#define CAL_MIN_SAMPLES 10u        /* fewer pot frames than this: pot fault */

/* PIVOT_CAL_RESULT.verdict */
#define CAL_OK 0u
#define CAL_NOISY 1u
#define CAL_OFFSET_RANGE 2u
#define CAL_REVERSED 3u
#define CAL_POT_FAULT 4u
#define CAL_NO_MOVE 5u

#define CAL_IDLE 0u
#define CAL_SETTLE 1u
#define CAL_SAMPLE 2u
#define CAL_MOVE_OUT 3u
#define CAL_MOVE_PAUSE 4u
#define CAL_MOVE_MEASURE 5u
#define CAL_MOVE_BACK 6u
#define CAL_RETURN 7u
#define CAL_DONE 8u

typedef struct {
    float offset_counts; /* mean - 512 */
    float sigma_counts;  /* standard uncertainty of the offset: noise / sqrt(n) */
    float noise_counts;  /* sample standard deviation */
    float move_counts;   /* count change on the polarity move (negative = correct) */
    uint32_t samples;
    uint8_t verdict;
} cal_wheel_t;

typedef struct {
    uint8_t phase;
    uint64_t phase_start_us;
    uint32_t sample_us; /* CAL_TIME_MS of this run */
    uint32_t n[PIVOT_WHEELS];
    uint32_t sum[PIVOT_WHEELS];
    uint64_t sumsq[PIVOT_WHEELS];
    uint32_t mn[PIVOT_WHEELS];
    uint32_t msum[PIVOT_WHEELS];
    bool fault[PIVOT_WHEELS];
    cal_wheel_t wheel[PIVOT_WHEELS];
} cal_t;

/* Start a calibration at now_us with CAL_TIME_MS and the bounds of *p. */
void cal_start(cal_t *c, const params_t *p, uint64_t now_us);

/* Stop a running calibration (no verdicts). */
void cal_abort(cal_t *c);

bool cal_running(const cal_t *c);

/* One control step: consume the pot counts (fresh = a new frame since the
 * last step), advance the phases, write the steering commands to apply.
 * Returns true on the step the calibration finishes (verdicts are then in
 * c->wheel[]), false otherwise. Not running: commands 0, returns false. */
bool cal_step(cal_t *c, const params_t *p, const uint16_t pot_counts[PIVOT_WHEELS], bool fresh,
              uint64_t now_us, float steer_cmd[PIVOT_WHEELS]);

/* Every wheel's verdict is CAL_OK (after cal_step returned true). */
bool cal_all_ok(const cal_t *c);

/* Text of a verdict: "ok", "too noisy", ... */
const char *cal_verdict_text(uint8_t verdict);

#endif
