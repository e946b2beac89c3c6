/*
 * app.h - the firmware application: links (MAVLink, CAN), failsafes,
 * telemetry and the control step. A port owns the I/O and the clock and
 * calls these; the app answers through hal.h.
 *
 * Lockstep: a SIM_TICK frame makes a tick pending; the port then feeds
 * MAVLink until app_tick_ready() (the rig's message with the tick's mav_seq
 * has been handled) and calls app_step() with app_tick_time_us().
 * Real time: the port calls app_set_time() as its clock runs and app_step()
 * every control period.
 */
#ifndef PIVOT_APP_H
#define PIVOT_APP_H

#include <stdbool.h>
#include <stdint.h>

#include "calibrate.h"
#include "control.h"
#include "failsafe.h"
#include "params.h"
#include "pcf.h"
#include "storage.h"

#define APP_SYSID 1u
#define APP_COMPID 1u /* MAV_COMP_ID_AUTOPILOT1 */
#define APP_MAV_CHANNELS 4u
#define APP_MASTER_CHANNEL 0u /* the rig in lockstep: the first connection */

#define APP_STATUS_DEFAULT_US 20000 /* PIVOT_STATUS at 50 Hz */

#define FIRMWARE_VERSION_MAJOR 0u
#define FIRMWARE_VERSION_MINOR 1u
#define FIRMWARE_VERSION_PATCH 0u
#define FIRMWARE_VERSION_STR "pivot-fw 0.1.0"

typedef struct {
    uint32_t mav_bad_crc;
    uint32_t mav_rejected;
    uint32_t mav_unsigned;
    uint32_t can_bad_frame;
    uint32_t can_frames_rx;
    uint32_t axis_clamped;
    uint32_t mav_msgs_rx;
    uint32_t mav_seq_gaps;
    uint32_t can_tx_dropped; /* CAN frames the HAL or the port could not send */
    uint32_t mav_tx_dropped; /* MAVLink messages hal_mavlink_write could not take */
} app_counters_t;

/* links: what came in since the last step, and the MAVLink channels */
typedef struct {
    bool manual_fresh; /* a MANUAL_CONTROL since the last step */
    bool manual_neutral; /* one of them with every axis near zero */
    bool gcs_fresh;    /* a ground-station HEARTBEAT since the last step */
    /* MAVLink 2 signing (a key set: MANUAL_CONTROL, COMMAND_LONG, PARAM_SET must be signed) */
    bool signing;
    uint8_t last_seq[APP_MAV_CHANNELS];
    bool seq_seen[APP_MAV_CHANNELS];
} app_links_t;

/* lockstep: the pending SIM_TICK and the plant's 32-bit clock unwrapped */
typedef struct {
    uint64_t time_us;
    uint64_t time_hi;
    uint32_t tick;
    uint32_t last_time32;
    uint8_t mav_seq;
    bool pending;
    bool time_seen;
} app_lockstep_t;

/* real time: the next step on the port's clock (app_realtime_due) */
typedef struct {
    uint64_t next_step_us;
} app_realtime_t;

/* telemetry: when each periodic message is due, the last flags reported */
typedef struct {
    int64_t status_interval_us; /* < 0: off */
    uint64_t next_status_us;
    uint64_t next_hb_us;
    uint64_t next_counters_us;
    uint32_t last_flags;
} app_telemetry_t;

/* parameter storage */
typedef struct {
    storage_state_t storage;
    bool fault;          /* running on defaults: storage empty, corrupt or failing */
    bool fault_told;     /* the fault's STATUSTEXT reached a ground station */
    int8_t fault_rc;     /* STORAGE_E* of the fault */
    int16_t fault_index; /* STORAGE_EVALUE: the first param reset to default */
} app_param_store_t;

/* The app's state. Private to the core: a port calls the functions below and
 * never writes a field (it may read out, params and counters). */
typedef struct {
    params_t params;
    control_t ctl;
    control_in_t in;
    control_out_t out;
    app_counters_t counters;

    uint64_t now_us;
    uint32_t steps;
    uint32_t rate_hz;

    app_links_t links;
    failsafe_state_t fs;
    app_lockstep_t lockstep;
    app_realtime_t realtime;
    app_telemetry_t telemetry;
    app_param_store_t store;

    /* calibration */
    cal_t cal;
    uint8_t cal_phase_told;
    uint64_t steer_test_until_us; /* the steer test (in.test) ends then */

    /* MAV_CMD_INJECT_FAILURE is forwarded to a simulated plant (SIM_FAULT_REQ);
     * off on a board, which answers MAV_RESULT_UNSUPPORTED */
    bool sim_faults;
} app_t;

/* Initialise with defaults, then load stored params when the port has storage.
 * rate_hz: control rate (for real-time stepping and telemetry maths). */
void app_init(app_t *a, uint32_t rate_hz);

/* Load the stored params (after app_init; a port without storage skips it).
 * Empty or corrupt storage: defaults, FLAG_PARAM_FAULT and a STATUSTEXT
 * (repeated to the first ground station that sends a heartbeat).
 * Returns 0 or the STORAGE_E* code. */
int app_load_params(app_t *a);

/* The port's clock (real time). In lockstep the tick time sets it. */
void app_set_time(app_t *a, uint64_t now_us);

/* One received MAVLink byte on channel chan (< APP_MAV_CHANNELS). */
void app_on_mavlink_byte(app_t *a, uint8_t chan, uint8_t byte);

/* One received CAN frame. Wrong id or length: counted, ignored. */
void app_on_can_frame(app_t *a, uint16_t id, const uint8_t *data, uint8_t dlc);

bool app_tick_pending(const app_t *a);
/* The pending tick may run: the rig's MAVLink up to its mav_seq is handled. */
bool app_tick_ready(const app_t *a);
uint64_t app_tick_time_us(const app_t *a);

/* The plant is simulated (SITL): MAV_CMD_INJECT_FAILURE is accepted and sent
 * to it as a CAN SIM_FAULT_REQ. Never on a board. */
void app_enable_sim_faults(app_t *a);

/* Run one control step at now_us: failsafes, control, CAN commands out,
 * telemetry due. Clears a pending tick. */
void app_step(app_t *a, uint64_t now_us);

/* Require MAVLink 2 signatures with this 32-byte key on MANUAL_CONTROL,
 * COMMAND_LONG and PARAM_SET, on every channel; others pass unsigned.
 * Rejected messages are counted in counters.mav_unsigned. */
void app_set_signing_key(app_t *a, const uint8_t key[32]);

/* Clear latched faults (pivot stalls). Also MAV_CMD_PIVOT_CLEAR_FAULTS. */
void app_clear_faults(app_t *a);

/* Send a STATUSTEXT (severity MAV_SEVERITY_*). */
void app_statustext(app_t *a, uint8_t severity, const char *text);

/* ---- for the ports ------------------------------------------------------- */

/* n CAN frames the port's link dropped as malformed (framing, CRC, overrun). */
void app_count_can_bad(app_t *a, uint32_t n);

/* n CAN frames the port queued (hal_can_send returned HAL_OK) and then could
 * not deliver, e.g. a socket that would block. Failed hal_can_send calls are
 * counted by the app itself. Both end up in PIVOT_COUNTERS.can_tx_dropped. */
void app_count_can_tx_dropped(app_t *a, uint32_t n);

/* A new connection on MAVLink channel chan: forget its sequence numbers. */
void app_mavlink_channel_reset(app_t *a, uint8_t chan);

/* Real time: call as the port's clock runs (it also sets the app's time).
 * True when a control step is due at now_us; the caller then runs
 * app_step(a, now_us). Owns the next-step time: steps every 1/rate_hz, and
 * when more than 10 periods behind skips ahead instead of bursting. A SIM_TICK
 * seen in real time is discarded (no tick stays pending). */
bool app_realtime_due(app_t *a, uint64_t now_us);

/* Real time: microseconds from now_us until the next step is due (0: due). */
uint64_t app_realtime_wait_us(const app_t *a, uint64_t now_us);

#endif
