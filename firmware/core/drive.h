/*
 * drive.h - drive modes: joystick -> one module state per wheel.
 *
 * Output is in physical wheel order, body frame: pivot setpoint (already
 * inside the soft limit) and signed *rolling* speed in [-1, 1] (positive
 * rolls the wheel along its heading). Motor wiring and LFT are applied by
 * the control step, not here: rolling * k_motor_wiring[k] * LFT gives the
 * note's side signs at the centre positions (x-bias right +, left -; y-bias,
 * motors outboard, right -, left +).
 *
 * Snake, automobile and tank work in the *drive frame* (forward = the front
 * the orientation picks, relative wheel order j = rear-right, rear-left,
 * front-left, front-right): each relative wheel gets a deviation psi_j from
 * its centre position CP and a speed factor s_j (steering law of
 * drive-logic.md). Physical wheel k = wheel_of_relative(j, o) then takes
 * alpha_k = CP_k + psi_j and rolling_k = sign_k * s_j * y, where CP_k is 0
 * (x-bias) or +pi/2 for wheels 1, 3 and -pi/2 for wheels 2, 4 (y-bias) and
 * sign_k = cos(CP_k - theta_o) is +1 when the wheel's CP heading is the
 * drive direction and -1 when it is opposite.
 */
#ifndef PIVOT_DRIVE_H
#define PIVOT_DRIVE_H

#include <stdbool.h>
#include <stdint.h>

#include "arc.h"
#include "geometry.h"
#include "mav.h"

/* Drive modes and steering laws: the generated PIVOT_DRIVE_MODE and
 * PIVOT_STEERING of protocol/pivot.xml, as unsigned values. */
#define DRIVE_MODE_CRAB ((uint8_t)PIVOT_DRIVE_MODE_CRAB)
#define DRIVE_MODE_SNAKE ((uint8_t)PIVOT_DRIVE_MODE_SNAKE)
#define DRIVE_MODE_AUTO ((uint8_t)PIVOT_DRIVE_MODE_AUTO)
#define DRIVE_MODE_TANK ((uint8_t)PIVOT_DRIVE_MODE_TANK)
#define DRIVE_MODE_SWERVE ((uint8_t)PIVOT_DRIVE_MODE_SWERVE)

#define STEERING_TABLE ((uint8_t)PIVOT_STEERING_TABLE)
#define STEERING_CONTINUOUS ((uint8_t)PIVOT_STEERING_CONTINUOUS)
/* Benchmark baseline only (not a STEER_TABLE value): snake and automobile
 * evaluated per wheel from the ICR with tanf/atan2f/sqrtf. */
#define STEERING_DIRECT 2u
_Static_assert(STEERING_DIRECT != PIVOT_STEERING_TABLE && STEERING_DIRECT != PIVOT_STEERING_CONTINUOUS,
               "the benchmark baseline is no steering law of the dialect");

#define DRIVE_BIAS_X 0u
#define DRIVE_BIAS_Y 1u

/* The note's discrete ranges: n + 1 = 21, range i has x_i = (i - n/2)/(n/2). */
#define DRIVE_TABLE_N 20
#define DRIVE_TABLE_SIZE (DRIVE_TABLE_N + 1)
#if (DRIVE_TABLE_N % 2) != 0
#error "DRIVE_TABLE_N must be even (a centre range)"
#endif

/* Relative wheel positions (0-based j). */
#define DRIVE_REL_RR 0
#define DRIVE_REL_RL 1
#define DRIVE_REL_FL 2
#define DRIVE_REL_FR 3

typedef struct {
    float x; /* steer/strafe, right + */
    float y; /* throttle, forward + */
    float r; /* rotate, CCW + */
} joystick_t;

typedef struct {
    uint8_t mode;
    uint8_t orientation; /* 1..4 */
    uint8_t steering;    /* STEERING_* */
    float lim_rad;       /* soft limit */
    float deadband;      /* stick centre */
    float wheel_base_in;
    float track_in;
} drive_cfg_t;

typedef struct {
    arc_choice_t choice[PIVOT_WHEELS];
    float hold_rad[PIVOT_WHEELS]; /* last setpoints, held at stick centre */
} drive_state_t;

typedef struct {
    module_state_t m[PIVOT_WHEELS];
    bool arc_limited; /* a setpoint or the turn was limited by the arc */
} drive_out_t;

/* One turn in the drive frame, relative order: deviation from CP (rad, CCW)
 * and speed factor (fraction of the fastest wheel, signed: the inside rear
 * wheel of a tight automobile turn reverses). */
typedef struct {
    float psi_rad[PIVOT_WHEELS];
    float speed[PIVOT_WHEELS];
} drive_turn_t;

/* 1 if mode is a drive mode this build implements, else 0. */
int drive_mode_valid(uint8_t mode);

/* Reset history (choices, held angles) to the given pivot angles. */
void drive_reset(drive_state_t *s, const float angle_rad[PIVOT_WHEELS]);

/* (Re)build tables from the geometry (wheel_base_in, track_in) and the soft
 * limit (lim_rad): snake and automobile, both biases, and the smallest
 * reachable turn of each. Call at boot and when a geometry param or the
 * soft limit changes, never in the control step (cost: a few thousand
 * libm calls). Cannot fail; non-finite or non-positive sizes fall back to
 * the note's 14 x 10 in. */
void drive_configure(const drive_cfg_t *cfg);

/* Bias of an orientation: DRIVE_BIAS_X for 1 and 3, DRIVE_BIAS_Y for 2, 4. */
uint8_t drive_bias(uint8_t orientation);

/* The generated table entry of range i (0..DRIVE_TABLE_N) for mode
 * DRIVE_MODE_SNAKE or DRIVE_MODE_AUTO and a bias, or NULL for anything else. */
const drive_turn_t *drive_table(uint8_t mode, uint8_t bias, int i);

/* Largest virtual-wheel steering angle theta (rad, <= pi/2) that keeps every
 * pivot of that mode and bias inside the soft limit, as last configured;
 * pi/2 when nothing limits. Negative for an unknown mode or bias. */
float drive_theta_max_rad(uint8_t mode, uint8_t bias);

/* The steering law, exact (continuous) evaluation: the turn for stick x in
 * [-1, 1] (x > 0 turns right), theta = sign(x)(pi/2)x^2 limited to the
 * reachable theta. Returns 1 when the limit applied, else 0; -1 (and *t
 * unchanged) for a mode other than snake or automobile or a bad bias.
 * Cost: one sinf/cosf pair, two atan2f, two sqrtf. */
int drive_turn(uint8_t mode, uint8_t bias, float x, drive_turn_t *t);

/* The same turn from the ICR, one tanf, four atan2f and four sqrtf: the
 * direct-trigonometry baseline of bench/step_cost (STEERING_DIRECT). */
int drive_turn_direct(uint8_t mode, uint8_t bias, float x, drive_turn_t *t);

/* 1 if table entry i of that mode and bias was limited by the arc, 0 if not,
 * -1 for a bad mode, bias or index. */
int drive_table_limited(uint8_t mode, uint8_t bias, int i);

/* Range of the note's table that stick x in [-1, 1] falls in:
 * [-1, -0.95) -> 0, ..., [-0.05, 0.05) -> n/2, ..., [0.95, 1] -> n. */
int drive_table_index(float x);

/* Compute module states. NaN or out-of-range stick axes are treated as 0 or
 * clamped into [-1, 1]. Cost: bounded, no allocation. */
void drive_compute(drive_state_t *s, const drive_cfg_t *cfg, const joystick_t *js,
                   const float estimate_rad[PIVOT_WHEELS], drive_out_t *out);

#endif
