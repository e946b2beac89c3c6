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
#include "mav.h"
#include "params.h"
#include "pid.h"

/* Status flag bits (PIVOT_STATUS.flags): the generated PIVOT_STATUS_FLAG of
 * protocol/pivot.xml, as unsigned values. */
#define FLAG_POT_FAULT(k) ((uint32_t)PIVOT_FLAG_POT_FAULT_1 << (k))
#define FLAG_POT_FAULT_ANY                                                            \
    ((uint32_t)(PIVOT_FLAG_POT_FAULT_1 | PIVOT_FLAG_POT_FAULT_2 | PIVOT_FLAG_POT_FAULT_3 | \
                PIVOT_FLAG_POT_FAULT_4))
#define FLAG_ARC_LIMIT ((uint32_t)PIVOT_FLAG_ARC_LIMIT)
#define FLAG_DRIVE_INTERLOCK ((uint32_t)PIVOT_FLAG_DRIVE_INTERLOCK)
#define FLAG_LINK_LOSS ((uint32_t)PIVOT_FLAG_LINK_LOSS)
#define FLAG_CAN_LOSS ((uint32_t)PIVOT_FLAG_CAN_LOSS)
#define FLAG_STALL(k) ((uint32_t)PIVOT_FLAG_STALL_1 << (k))
#define FLAG_STALL_ANY \
    ((uint32_t)(PIVOT_FLAG_STALL_1 | PIVOT_FLAG_STALL_2 | PIVOT_FLAG_STALL_3 | PIVOT_FLAG_STALL_4))
#define FLAG_PARAM_FAULT ((uint32_t)PIVOT_FLAG_PARAM_FAULT)
#define FLAG_GCS_LOST ((uint32_t)PIVOT_FLAG_GCS_LOST)
#define FLAG_THROTTLE_WAIT ((uint32_t)PIVOT_FLAG_THROTTLE_WAIT)
#define FLAG_CALIBRATING ((uint32_t)PIVOT_FLAG_CALIBRATING)
#define FLAG_STEER_TEST ((uint32_t)PIVOT_FLAG_STEER_TEST)
#define FLAG_BOOT_WAIT ((uint32_t)PIVOT_FLAG_BOOT_WAIT)

/* The per-wheel bits are consecutive (FLAG_POT_FAULT(k), FLAG_STALL(k)). */
_Static_assert(PIVOT_FLAG_POT_FAULT_2 == PIVOT_FLAG_POT_FAULT_1 << 1 &&
                   PIVOT_FLAG_POT_FAULT_3 == PIVOT_FLAG_POT_FAULT_1 << 2 &&
                   PIVOT_FLAG_POT_FAULT_4 == PIVOT_FLAG_POT_FAULT_1 << 3,
               "pot-fault flags of wheels 1..4 consecutive");
_Static_assert(PIVOT_FLAG_STALL_2 == PIVOT_FLAG_STALL_1 << 1 &&
                   PIVOT_FLAG_STALL_3 == PIVOT_FLAG_STALL_1 << 2 &&
                   PIVOT_FLAG_STALL_4 == PIVOT_FLAG_STALL_1 << 3,
               "stall flags of wheels 1..4 consecutive");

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
