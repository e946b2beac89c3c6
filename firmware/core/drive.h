/*
 * drive.h - drive modes: joystick -> one module state per wheel.
 *
 * Output is in physical wheel order, body frame: pivot setpoint (already
 * inside the soft limit) and signed *rolling* speed in [-1, 1] (positive
 * rolls the wheel along its heading). Motor wiring and LFT are applied by
 * the control step, not here.
 */
#ifndef PIVOT_DRIVE_H
#define PIVOT_DRIVE_H

#include <stdbool.h>
#include <stdint.h>

#include "arc.h"
#include "geometry.h"

#define DRIVE_MODE_CRAB 1u
#define DRIVE_MODE_SNAKE 2u
#define DRIVE_MODE_AUTO 3u
#define DRIVE_MODE_TANK 4u
#define DRIVE_MODE_SWERVE 5u

#define STEERING_TABLE 0u
#define STEERING_CONTINUOUS 1u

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

/* 1 if mode is a drive mode this build implements, else 0. */
int drive_mode_valid(uint8_t mode);

/* Reset history (choices, held angles) to the given pivot angles. */
void drive_reset(drive_state_t *s, const float angle_rad[PIVOT_WHEELS]);

/* (Re)build tables from the geometry. Call at boot and when a geometry param
 * changes, never in the control step. */
void drive_configure(const drive_cfg_t *cfg);

/* Compute module states. NaN or out-of-range stick axes are treated as 0 or
 * clamped into [-1, 1]. Cost: bounded, no allocation. */
void drive_compute(drive_state_t *s, const drive_cfg_t *cfg, const joystick_t *js,
                   const float estimate_rad[PIVOT_WHEELS], drive_out_t *out);

#endif
