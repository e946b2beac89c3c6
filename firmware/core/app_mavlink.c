/* app_mavlink.c - MAVLink input: framing, signing, sequence counts, and one
 * handler per message and per command. */
#include <math.h>
#include <string.h>

#include "app_internal.h"
#include "pivot_can.h"

/* The one parser state and transmit sequence per channel (see mav.h). */
mavlink_status_t *mavlink_get_channel_status(uint8_t chan)
{
    static mavlink_status_t s_status[MAVLINK_COMM_NUM_BUFFERS];
    return &s_status[chan];
}

mavlink_message_t *mavlink_get_channel_buffer(uint8_t chan)
{
    static mavlink_message_t s_buffer[MAVLINK_COMM_NUM_BUFFERS];
    return &s_buffer[chan];
}

_Static_assert(APP_MAV_CHANNELS <= MAVLINK_COMM_NUM_BUFFERS, "a MAVLink buffer per channel");

/* ---- signing -------------------------------------------------------------- */

static mavlink_signing_t g_signing;
static mavlink_signing_streams_t g_signing_streams;

static bool accept_unsigned(const mavlink_status_t *status, uint32_t msgid)
{
    (void)status;
    return msgid != MAVLINK_MSG_ID_MANUAL_CONTROL && msgid != MAVLINK_MSG_ID_COMMAND_LONG &&
           msgid != MAVLINK_MSG_ID_PARAM_SET;
}

void app_set_signing_key(app_t *a, const uint8_t key[32])
{
    memset(&g_signing, 0, sizeof g_signing);
    memset(&g_signing_streams, 0, sizeof g_signing_streams);
    memcpy(g_signing.secret_key, key, sizeof g_signing.secret_key);
    g_signing.accept_unsigned_callback = accept_unsigned;
    for (uint8_t c = 0; c < APP_MAV_CHANNELS; c++) {
        mavlink_status_t *st = mavlink_get_channel_status(c);
        st->signing = &g_signing;
        st->signing_streams = &g_signing_streams;
    }
    a->links.signing = true;
}

void app_mavlink_channel_reset(app_t *a, uint8_t chan)
{
    if (chan < APP_MAV_CHANNELS) {
        a->links.seq_seen[chan] = false;
    }
}

/* ---- numbers carried in float params ---------------------------------------- */

/* v within 0.5 of a whole number (the half-way points excluded): *n. */
static bool near_whole(float v, int32_t *n)
{
    if (!isfinite(v) || v <= -1.0e6f || v >= 1.0e6f) {
        return false;
    }
    const float r = roundf(v);
    if (fabsf(v - r) >= 0.5f) {
        return false;
    }
    *n = (int32_t)r;
    return true;
}

/* v exactly a whole number in lo..hi. */
static bool exact_whole(float v, int32_t lo, int32_t hi)
{
    return isfinite(v) && v >= (float)lo && v <= (float)hi && (float)(int32_t)v >= v &&
           (float)(int32_t)v <= v;
}

/* ---- commands ----------------------------------------------------------------- */

static uint8_t cmd_set_mode(app_t *a, const mavlink_command_long_t *c)
{
    const float mode = c->param2;
    const float orient = c->param3;
    const bool mode_ok = exact_whole(mode, PIVOT_DRIVE_MODE_CRAB, PIVOT_DRIVE_MODE_SWERVE) &&
                         drive_mode_valid((uint8_t)mode);
    const bool orient_keep = isfinite(orient) && fabsf(orient) < 0.5f;
    const bool orient_ok = orient_keep || exact_whole(orient, 1, 4);
    if (!(mode_ok && orient_ok)) {
        a->counters.mav_rejected++;
        app_statustext(a, MAV_SEVERITY_WARNING,
                       mode_ok ? "DO_SET_MODE rejected: orientation must be 1..4"
                               : "DO_SET_MODE rejected: unknown drive mode");
        return MAV_RESULT_DENIED;
    }
    a->params.drive_mode = mode;
    if (!orient_keep) {
        a->params.orientation = orient;
    }
    control_apply_params(&a->ctl, &a->params);
    return MAV_RESULT_ACCEPTED;
}

/* param1 PIVOT_STATUS; param2 interval us: -1 off, 0 default, else the interval. */
static uint8_t cmd_set_message_interval(app_t *a, const mavlink_command_long_t *c)
{
    int32_t id = 0;
    const float iv = c->param2;
    if (!near_whole(c->param1, &id) || id != MAVLINK_MSG_ID_PIVOT_STATUS || !isfinite(iv)) {
        a->counters.mav_rejected++;
        return MAV_RESULT_DENIED;
    }
    if (iv < -0.5f) {
        a->telemetry.status_interval_us = -1;
    } else if (iv < 0.5f) {
        a->telemetry.status_interval_us = APP_STATUS_DEFAULT_US;
    } else {
        a->telemetry.status_interval_us = (int64_t)iv;
    }
    a->telemetry.next_status_us = a->now_us;
    return MAV_RESULT_ACCEPTED;
}

static uint8_t cmd_request_message(app_t *a, const mavlink_command_long_t *c)
{
    int32_t id = 0;
    if (!near_whole(c->param1, &id)) {
        return MAV_RESULT_UNSUPPORTED;
    }
    switch (id) {
    case MAVLINK_MSG_ID_PIVOT_STATUS:
        app_send_status(a);
        return MAV_RESULT_ACCEPTED;
    case MAVLINK_MSG_ID_PIVOT_COUNTERS:
        app_send_counters(a);
        return MAV_RESULT_ACCEPTED;
    case MAVLINK_MSG_ID_HEARTBEAT:
        app_send_heartbeat(a);
        return MAV_RESULT_ACCEPTED;
    case MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        app_send_version(a);
        return MAV_RESULT_ACCEPTED;
    default:
        return MAV_RESULT_UNSUPPORTED;
    }
}

static uint8_t cmd_clear_faults(app_t *a)
{
    app_clear_faults(a);
    return MAV_RESULT_ACCEPTED;
}

/* ---- MAV_CMD_INJECT_FAILURE ---------------------------------------------------
 * param1 failure unit, param2 failure type, param3 instance (0: all four wheels,
 * else the wheel 1..4). The unit and type map to a catalogue kind (the table
 * below, docs/internals.md); SITL forwards it to the plant as SIM_FAULT_REQ. */

typedef struct {
    uint8_t unit; /* FAILURE_UNIT_* */
    uint8_t type; /* FAILURE_TYPE_* */
    uint8_t fault; /* PIVOT_SIM_FAULT_* */
    const char *name;
} inject_row_t;

static const inject_row_t k_inject[] = {
    /* the pot: the pivot's angle sensor */
    {FAILURE_UNIT_SENSOR_MAG, FAILURE_TYPE_OK, PIVOT_SIM_FAULT_CLEAR, "pot faults cleared"},
    {FAILURE_UNIT_SENSOR_MAG, FAILURE_TYPE_OFF, PIVOT_SIM_FAULT_POT_OPEN, "pot_open"},
    {FAILURE_UNIT_SENSOR_MAG, FAILURE_TYPE_STUCK, PIVOT_SIM_FAULT_POT_STUCK, "pot_stuck"},
    {FAILURE_UNIT_SENSOR_MAG, FAILURE_TYPE_GARBAGE, PIVOT_SIM_FAULT_POT_NOISE, "pot_noise"},
    {FAILURE_UNIT_SENSOR_MAG, FAILURE_TYPE_WRONG, PIVOT_SIM_FAULT_POT_GAIN, "pot_gain"},
    {FAILURE_UNIT_SENSOR_MAG, FAILURE_TYPE_SLOW, PIVOT_SIM_FAULT_POT_DRIFT, "pot_drift"},
    {FAILURE_UNIT_SENSOR_MAG, FAILURE_TYPE_DELAYED, PIVOT_SIM_FAULT_POT_DELAY, "pot_delay"},
    {FAILURE_UNIT_SENSOR_MAG, FAILURE_TYPE_INTERMITTENT, PIVOT_SIM_FAULT_POT_INTERMITTENT,
     "pot_intermittent"},
    /* the steering motor and its pivot */
    {FAILURE_UNIT_SYSTEM_SERVO, FAILURE_TYPE_OK, PIVOT_SIM_FAULT_CLEAR, "steering faults cleared"},
    {FAILURE_UNIT_SYSTEM_SERVO, FAILURE_TYPE_OFF, PIVOT_SIM_FAULT_PIVOT_STALL, "pivot_stall"},
    {FAILURE_UNIT_SYSTEM_SERVO, FAILURE_TYPE_STUCK, PIVOT_SIM_FAULT_PIVOT_STALL, "pivot_stall"},
    {FAILURE_UNIT_SYSTEM_SERVO, FAILURE_TYPE_SLOW, PIVOT_SIM_FAULT_STEER_WEAK, "steer_weak"},
    {FAILURE_UNIT_SYSTEM_SERVO, FAILURE_TYPE_WRONG, PIVOT_SIM_FAULT_BACKLASH, "backlash"},
    /* the drive motor */
    {FAILURE_UNIT_SYSTEM_MOTOR, FAILURE_TYPE_OK, PIVOT_SIM_FAULT_CLEAR, "drive faults cleared"},
    {FAILURE_UNIT_SYSTEM_MOTOR, FAILURE_TYPE_OFF, PIVOT_SIM_FAULT_DRIVE_FAIL, "drive_fail"},
};
#define INJECT_ROWS (sizeof k_inject / sizeof k_inject[0])

/* "INJECT_FAILURE refused: <what><n>" (n < 0: none) as a STATUSTEXT; counted. */
static uint8_t inject_refused(app_t *a, uint8_t result, const char *what, int32_t n)
{
    a->counters.mav_rejected++;
    app_text_t t;
    fmt_t *f = app_text_begin(&t);
    fmt_str(f, "INJECT_FAILURE refused: ");
    fmt_str(f, what);
    if (n >= 0) {
        fmt_int(f, n);
    }
    app_text_send(a, MAV_SEVERITY_WARNING, &t);
    return result;
}

static uint8_t cmd_inject_failure(app_t *a, const mavlink_command_long_t *c)
{
    if (!a->sim_faults) {
        return inject_refused(a, MAV_RESULT_UNSUPPORTED, "no simulated plant", -1);
    }
    int32_t unit = -1;
    int32_t type = -1;
    int32_t inst = -1;
    if (!near_whole(c->param1, &unit) || unit < 0) {
        return inject_refused(a, MAV_RESULT_DENIED, "unit not a whole number", -1);
    }
    if (!near_whole(c->param2, &type) || type < 0) {
        return inject_refused(a, MAV_RESULT_DENIED, "type not a whole number", -1);
    }
    if (!near_whole(c->param3, &inst) || inst < 0 || inst > PIVOT_WHEELS) {
        return inject_refused(a, MAV_RESULT_DENIED, "instance not 0 (all) .. 4", -1);
    }
    const inject_row_t *row = NULL;
    bool unit_known = false;
    for (size_t i = 0; i < INJECT_ROWS; i++) {
        unit_known = unit_known || k_inject[i].unit == unit;
        if (k_inject[i].unit == unit && k_inject[i].type == type) {
            row = &k_inject[i];
        }
    }
    if (row == NULL) {
        return unit_known
                   ? inject_refused(a, MAV_RESULT_UNSUPPORTED, "that unit has no type ", type)
                   : inject_refused(a, MAV_RESULT_UNSUPPORTED, "unknown unit ", unit);
    }
    struct pivot_can_sim_fault_req_t req = {row->fault, (uint8_t)inst, (uint8_t)unit,
                                            (uint8_t)type};
    uint8_t buf[PIVOT_CAN_SIM_FAULT_REQ_LENGTH];
    if (pivot_can_sim_fault_req_pack(buf, &req, sizeof buf) != (int)sizeof buf) {
        return MAV_RESULT_FAILED;
    }
    app_can_send(a, PIVOT_CAN_SIM_FAULT_REQ_FRAME_ID, buf, PIVOT_CAN_SIM_FAULT_REQ_LENGTH);
    app_text_t t;
    fmt_t *f = app_text_begin(&t);
    fmt_str(f, "INJECT_FAILURE: ");
    fmt_str(f, row->name);
    fmt_str(f, inst == 0 ? ", every wheel" : ", wheel ");
    if (inst != 0) {
        fmt_int(f, inst);
    }
    app_text_send(a, MAV_SEVERITY_NOTICE, &t);
    return MAV_RESULT_ACCEPTED;
}

void app_enable_sim_faults(app_t *a)
{
    a->sim_faults = true;
}

static uint8_t run_command(app_t *a, const mavlink_command_long_t *c)
{
    switch (c->command) {
    case MAV_CMD_DO_SET_MODE:
        return cmd_set_mode(a, c);
    case MAV_CMD_SET_MESSAGE_INTERVAL:
        return cmd_set_message_interval(a, c);
    case MAV_CMD_PIVOT_CLEAR_FAULTS:
        return cmd_clear_faults(a);
    case MAV_CMD_PREFLIGHT_STORAGE:
        return app_storage_command(a, c->param1);
    case MAV_CMD_PREFLIGHT_CALIBRATION:
        return app_calibration_command(a, c);
    case MAV_CMD_PIVOT_STEER_TEST:
        return app_steer_test_command(a, c);
    case MAV_CMD_REQUEST_MESSAGE:
        return cmd_request_message(a, c);
    case MAV_CMD_INJECT_FAILURE:
        return cmd_inject_failure(a, c);
    default:
        return MAV_RESULT_UNSUPPORTED;
    }
}

static bool for_us(uint8_t target_system)
{
    return target_system == 0u || target_system == APP_SYSID;
}

static void on_command_long(app_t *a, const mavlink_message_t *msg)
{
    mavlink_command_long_t c;
    mavlink_msg_command_long_decode(msg, &c);
    if (!for_us(c.target_system)) {
        return;
    }
    const uint8_t result = run_command(a, &c);
    app_send_ack(a, c.command, result, msg->sysid, msg->compid);
}

/* ---- messages ------------------------------------------------------------------ */

static float axis_of(app_t *a, int16_t raw)
{
    if (raw == INT16_MAX) {
        return 0.0f; /* axis not present */
    }
    int32_t v = raw;
    if (v > 1000 || v < -1000) {
        a->counters.axis_clamped++;
        v = v > 1000 ? 1000 : -1000;
    }
    return (float)v / 1000.0f;
}

static void on_manual_control(app_t *a, const mavlink_message_t *msg)
{
    mavlink_manual_control_t mc;
    mavlink_msg_manual_control_decode(msg, &mc);
    if (!for_us(mc.target)) {
        return;
    }
    /* MAVLink x = forward, y = right: the note's x = y, y = x. */
    a->in.js.x = axis_of(a, mc.y);
    a->in.js.y = axis_of(a, mc.x);
    a->in.js.r = axis_of(a, mc.r);
    a->links.manual_fresh = true;
    a->links.manual_neutral = a->links.manual_neutral || failsafe_sticks_near_zero(&a->in.js);
}

static void on_param_request_read(app_t *a, const mavlink_message_t *msg)
{
    mavlink_param_request_read_t r;
    mavlink_msg_param_request_read_decode(msg, &r);
    if (!for_us(r.target_system)) {
        return;
    }
    int i = r.param_index;
    if (i < 0) {
        i = params_find(r.param_id, sizeof r.param_id);
    }
    if (i < 0 || i >= (int)PARAM_COUNT) {
        app_reject_param(a, r.param_id, sizeof r.param_id, "unknown parameter", -1);
        return;
    }
    app_send_param(a, (uint16_t)i);
}

static void on_param_set(app_t *a, const mavlink_message_t *msg)
{
    mavlink_param_set_t s;
    mavlink_msg_param_set_decode(msg, &s);
    if (!for_us(s.target_system)) {
        return;
    }
    const int i = params_find(s.param_id, sizeof s.param_id);
    if (i < 0) {
        app_reject_param(a, s.param_id, sizeof s.param_id, "unknown parameter", -1);
        return;
    }
    const float before = params_get(&a->params, (uint16_t)i);
    const int rc = app_set_param(a, (uint16_t)i, s.param_value);
    if (rc != 0) {
        app_reject_param(a, s.param_id, sizeof s.param_id, app_param_error_text(rc), i);
    } else {
        const float after = params_get(&a->params, (uint16_t)i);
        if (memcmp(&before, &after, sizeof before) != 0 || a->store.fault || !a->store.storage.valid) {
            (void)app_save_params(a); /* saved before the answer: an answered set persists */
        }
    }
    app_send_param(a, (uint16_t)i);
}

static void count_seq(app_t *a, uint8_t chan, uint8_t seq)
{
    app_links_t *l = &a->links;
    if (l->seq_seen[chan] && (uint8_t)(l->last_seq[chan] + 1u) != seq) {
        a->counters.mav_seq_gaps++;
    }
    l->last_seq[chan] = seq;
    l->seq_seen[chan] = true;
}

static void handle_message(app_t *a, uint8_t chan, const mavlink_message_t *msg)
{
    a->counters.mav_msgs_rx++;
    count_seq(a, chan, msg->seq);
    switch (msg->msgid) {
    case MAVLINK_MSG_ID_HEARTBEAT:
        if (msg->sysid != APP_SYSID) {
            a->links.gcs_fresh = true;
        }
        break;
    case MAVLINK_MSG_ID_MANUAL_CONTROL:
        on_manual_control(a, msg);
        break;
    case MAVLINK_MSG_ID_COMMAND_LONG:
        on_command_long(a, msg);
        break;
    case MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
        for (uint16_t i = 0; i < PARAM_COUNT; i++) {
            app_send_param(a, i);
        }
        break;
    case MAVLINK_MSG_ID_PARAM_REQUEST_READ:
        on_param_request_read(a, msg);
        break;
    case MAVLINK_MSG_ID_PARAM_SET:
        on_param_set(a, msg);
        break;
    default:
        break;
    }
}

/* After a bad CRC or signature: counted as a parse error, the parser idle. The
 * byte that ended the refused frame (its CRC's or signature's last) belongs to
 * it, so it is not taken as the start of the next one, as mavlink_parse_char
 * does (pymavlink #881, c_library_v2 #9): when it is 0xFD that restart reads
 * the next frame's STX as a length and loses that frame. */
static void reset_parser(uint8_t chan)
{
    mavlink_status_t *st = mavlink_get_channel_status(chan);
    _mav_parse_error(st);
    st->msg_received = MAVLINK_FRAMING_INCOMPLETE;
    st->parse_state = MAVLINK_PARSE_STATE_IDLE;
}

void app_on_mavlink_byte(app_t *a, uint8_t chan, uint8_t byte)
{
    if (chan >= APP_MAV_CHANNELS) {
        return;
    }
    mavlink_message_t msg;
    mavlink_status_t status;
    /* mavlink_frame_char, not mavlink_parse_char: the latter hides bad CRCs and
     * signatures (returns 0) and we count them. */
    const uint8_t r = mavlink_frame_char(chan, byte, &msg, &status);
    if (r == MAVLINK_FRAMING_OK) {
        handle_message(a, chan, &msg);
    } else if (r == MAVLINK_FRAMING_BAD_CRC) {
        reset_parser(chan);
        a->counters.mav_bad_crc++;
    } else if (r == MAVLINK_FRAMING_BAD_SIGNATURE) {
        reset_parser(chan);
        /* ignored, counted; its sequence still counts for the lockstep sync */
        a->counters.mav_unsigned++;
        a->links.last_seq[chan] = msg.seq;
        a->links.seq_seen[chan] = true;
    }
}
