/*
 * failsafe.h - the failsafes and the stall watch: a pure function of the
 * inputs and the time. No I/O: the app turns the events into STATUSTEXT.
 *
 *   boot wait    from boot until a MANUAL_CONTROL with every stick axis
 *                within FAILSAFE_NEAR_ZERO_AXIS has arrived: FLAG_BOOT_WAIT
 *                (every motor command zero: no lurch at boot, after a
 *                restart or a brown-out, whatever the stick holds).
 *   link loss    no MANUAL_CONTROL for FS_LINK_MS: FLAG_LINK_LOSS (drive
 *                stopped). When it comes back, FLAG_THROTTLE_WAIT until every
 *                stick axis is within FAILSAFE_NEAR_ZERO_AXIS.
 *   CAN loss     no pot frame for FS_CAN_MS (or none yet): FLAG_CAN_LOSS.
 *   GCS loss     no ground-station HEARTBEAT for FS_GCS_MS (or none yet):
 *                FLAG_GCS_LOST (reported; it stops nothing).
 *   stall        a pivot commanded with |steer| >= STALL_CMD for STALL_MS
 *                without moving FAILSAFE_STALL_MOVE_RAD: FLAG_STALL(k),
 *                latched until failsafe_clear_stalls(). Also (the travel
 *                rule) as soon as the commanded travel since the pot last
 *                moved FAILSAFE_STALL_MOVE_RAD (steer x KF_U_RATE rad/s for
 *                |steer| >= STALL_CMD, summed over time, with the command
 *                going out; a dip below STALL_CMD pauses it) would
 *                put the pivot more than FAILSAFE_STALL_OVERRUN_RAD past
 *                ARC_LIM_DEG while the command pushes further out: a pot that
 *                sticks under a steering command (the pivot turns, the pot
 *                does not say so) stops the motor before the pivot passes
 *                135 deg. With a first-order motor lag the pivot coasts to
 *                about where the model put it. KF_U_RATE = 0 turns it off.
 * Pot faults are the control step's (FLAG_POT_FAULT, control.c).
 */
#ifndef PIVOT_FAILSAFE_H
#define PIVOT_FAILSAFE_H

#include <stdbool.h>
#include <stdint.h>

#include "control.h"
#include "geometry.h"
#include "params.h"

#define FAILSAFE_NEAR_ZERO_AXIS 0.05f
#define FAILSAFE_STALL_MOVE_RAD (2.0f * PIVOT_DEG2RAD)
#define FAILSAFE_STALL_OVERRUN_RAD (3.0f * PIVOT_DEG2RAD) /* travel rule: past ARC_LIM_DEG */

/* Events of one update (a mask): each is reported once, when it happens. */
#define FS_EV_LINK_LOST (1u << 0)  /* the joystick link was lost */
#define FS_EV_LINK_BACK (1u << 1)  /* link back and sticks near zero: drive again */
#define FS_EV_GCS_LOST (1u << 2)   /* the ground station's heartbeat stopped */
#define FS_EV_BOOT_CLEAR (1u << 3) /* sticks seen near zero since boot: motors enabled */
#define FS_EV_STALL(k) (1u << (4 + (k))) /* pivot k (0-based) stalled */

typedef struct {
    uint64_t last_manual_us;
    uint64_t last_pot_us;
    uint64_t last_gcs_hb_us;
    uint64_t stall_since_us[PIVOT_WHEELS]; /* stall watch, per pivot */
    float stall_ref_rad[PIVOT_WHEELS];
    uint64_t travel_last_us[PIVOT_WHEELS]; /* travel rule, per pivot */
    float travel_ref_rad[PIVOT_WHEELS];    /* the pot where it last moved */
    float travel_rad[PIVOT_WHEELS];        /* commanded travel since */
    bool travel_valid[PIVOT_WHEELS];
    bool stall_watch[PIVOT_WHEELS];
    bool stalled[PIVOT_WHEELS];
    bool manual_seen;
    bool boot_wait; /* no MANUAL_CONTROL near zero since boot */
    bool link_lost;
    bool throttle_wait;
    bool pot_seen;
    bool gcs_seen;
    bool gcs_lost;
} failsafe_state_t;

/* What arrived since the last step. */
typedef struct {
    bool manual_fresh; /* a MANUAL_CONTROL */
    bool neutral_fresh; /* a MANUAL_CONTROL with every axis near zero (any of them) */
    bool pots_fresh;   /* a pot frame */
    bool gcs_fresh;    /* a ground-station HEARTBEAT */
    const joystick_t *js; /* the sticks now */
} failsafe_in_t;

/* Nothing seen yet: LINK_LOSS, CAN_LOSS, GCS_LOST until it is, BOOT_WAIT until
 * the sticks have been seen near zero. */
void failsafe_init(failsafe_state_t *s);

/* Before the control step: returns the inhibit flags (FLAG_BOOT_WAIT,
 * FLAG_LINK_LOSS, FLAG_THROTTLE_WAIT, FLAG_CAN_LOSS, FLAG_GCS_LOST,
 * FLAG_STALL(k)); *events gets FS_EV_BOOT_CLEAR, FS_EV_LINK_LOST,
 * FS_EV_LINK_BACK, FS_EV_GCS_LOST. Cannot fail. */
uint32_t failsafe_update(failsafe_state_t *s, const params_t *p, const failsafe_in_t *in,
                         uint64_t now_us, uint32_t *events);

/* After the control step, on its steering commands and the raw pots: *events
 * gets FS_EV_STALL(k) for a pivot that stalled now (inhibited from the next
 * update on). Cannot fail. */
void failsafe_watch_stalls(failsafe_state_t *s, const params_t *p,
                           const uint16_t pot_counts[PIVOT_WHEELS],
                           const float steer_cmd[PIVOT_WHEELS], uint64_t now_us, uint32_t *events);

/* Every stick axis within FAILSAFE_NEAR_ZERO_AXIS. */
bool failsafe_sticks_near_zero(const joystick_t *js);

/* Clear the latched stalls (MAV_CMD_PIVOT_CLEAR_FAULTS). */
void failsafe_clear_stalls(failsafe_state_t *s);

#endif
