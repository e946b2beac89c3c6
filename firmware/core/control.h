/*
 * control.h - the control step: pots -> estimates -> drive mode -> arc rules
 * -> pivot PID -> motor commands. Pure: no I/O, time passed in.
 */
#ifndef PIVOT_CONTROL_H
#define PIVOT_CONTROL_H

#include <stdbool.h>
#include <stdint.h>

#include "drive.h"
#include "filter.h"
#include "params.h"
#include "pid.h"

/* Status flag bits (PIVOT_STATUS.flags, see protocol/pivot.xml). */
#define FLAG_POT_FAULT(k) (1u << (k))
#define FLAG_POT_FAULT_ANY 0x0Fu
#define FLAG_ARC_LIMIT (1u << 4)
#define FLAG_DRIVE_INTERLOCK (1u << 5)
#define FLAG_LINK_LOSS (1u << 6)
#define FLAG_CAN_LOSS (1u << 7)
#define FLAG_STALL(k) (1u << (8 + (k)))
#define FLAG_STALL_ANY 0xF00u
#define FLAG_PARAM_FAULT (1u << 12)
#define FLAG_GCS_LOST (1u << 13)
#define FLAG_THROTTLE_WAIT (1u << 14)
#define FLAG_CALIBRATING (1u << 15)
#define FLAG_STEER_TEST (1u << 16)

/* A steer test (MAV_CMD_PIVOT_STEER_TEST): wheel (0-based) follows angle_rad
 * (closed loop, arc-clamped) or, open loop, the command cmd; the other
 * steering motors are off and every drive command is 0. It runs under the
 * joystick link-loss failsafe (a bench has no joystick), not under a pot
 * fault or CAN loss; the app starts, times and ends it. */
#define STEER_TEST_OFF 0u
#define STEER_TEST_ANGLE 1u
#define STEER_TEST_OPEN 2u
typedef struct {
    uint8_t kind; /* STEER_TEST_OFF / _ANGLE / _OPEN */
    uint8_t wheel;
    float angle_rad;
    float cmd;
} steer_test_t;

typedef struct {
    joystick_t js;
    uint16_t pot_counts[PIVOT_WHEELS];
    bool pots_fresh;      /* a new pot frame since the last step */
    uint32_t inhibit;     /* failsafe flags from the app: LINK_LOSS, CAN_LOSS, STALL(k)... */
    steer_test_t test;    /* kind STEER_TEST_OFF: normal driving */
} control_in_t;

typedef struct {
    float setpoint_rad[PIVOT_WHEELS];
    float estimate_rad[PIVOT_WHEELS];
    float steer_cmd[PIVOT_WHEELS];
    float drive_cmd[PIVOT_WHEELS];
    uint32_t flags;
} control_out_t;

typedef struct {
    drive_cfg_t drive_cfg;
    drive_state_t drive;
    pivot_filter_t filter[PIVOT_WHEELS];
    pid_state_t pid[PIVOT_WHEELS];
    float setpoint_rad[PIVOT_WHEELS];
    uint64_t last_us;
    uint64_t dt_us; /* the last step's interval (0: none yet), and dt_s of it */
    float dt_s;
    float decay_dt; /* the filters' motor-model decay, cached for this dt and tau */
    float decay_tau;
    float decay;
    bool started;
    int8_t lft;
} control_t;

/* Initialise from params (tables built here). Cannot fail. */
void control_init(control_t *c, const params_t *p);

/* Apply changed params (mode, orientation, geometry...). A change of mode or
 * orientation resets the arc choices. Rebuilds tables when geometry changed. */
void control_apply_params(control_t *c, const params_t *p);

/* One step at now_us. Cost: bounded (no loops beyond the 4 wheels). */
void control_step(control_t *c, const params_t *p, const control_in_t *in, uint64_t now_us,
                  control_out_t *out);

/* Pot counts -> angle for wheel k (0-based) with that wheel's offset. */
float control_pot_to_rad(const params_t *p, int k, uint16_t counts);

#endif
