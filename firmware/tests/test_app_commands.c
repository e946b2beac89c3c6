/* test_app_commands.c - ground-station commands end to end through the app:
 * MAVLink bytes in, COMMAND_ACK and telemetry out.
 * - MAV_CMD_PIVOT_STEER_TEST: the check drive after a calibration runs while a
 *   ground station streams MANUAL_CONTROL at neutral (QGroundControl and the
 *   rig's own driver both do), and is refused while the sticks are held. Each
 *   param is checked at its documented bounds (pivot.xml: wheel 1..4, 0 ends;
 *   param2 0 angle within ARC_LIM_DEG or 1 command within [-1, 1]; hold time
 *   1..10000 ms); a refused one is DENIED, counted, and starts nothing. A test
 *   ends when its hold time runs out, on param1 = 0 and when the sticks move,
 *   with one STATUSTEXT naming one reason; with the joystick link lost, its
 *   last sticks do not end it. It is refused under a pot fault.
 * - PREFLIGHT_STORAGE save that the storage refuses: FAILED, and the param
 *   fault raised until a save goes through. Each refusal says why in a
 *   STATUSTEXT: a save refused, a reload of empty storage, a param1 other than
 *   0 or 1 (DENIED, counted), any storage command while calibrating. The
 *   param fault's STATUSTEXT names what storage found (empty, another table,
 *   a value out of range), one text each.
 * - SET_MESSAGE_INTERVAL for PIVOT_STATUS: 0 is the default rate, -1 stops it;
 *   any other message or a non-finite interval is DENIED and counted.
 * - REQUEST_MESSAGE answers PIVOT_STATUS, PIVOT_COUNTERS, HEARTBEAT and
 *   AUTOPILOT_VERSION (the version a bench profile checks: MAVLink 2, float params,
 *   flight_sw_version major.minor.patch.type a byte each, custom "pivotfw");
 *   anything else, or an id half-way between two, is UNSUPPORTED.
 * - MAV_CMD_PREFLIGHT_CALIBRATION: param5 = 4 starts one, within an open +-0.5,
 *   every other param 0 within an open +-0.5 (all 0 cancels); anything else is
 *   UNSUPPORTED, counted, and starts nothing. After a stored calibration the
 *   control holds every pivot at setpoint 0: one the polarity move left off
 *   straight is steered back; after one that stores nothing it holds them where
 *   they are.
 * - Bytes on a channel the app does not have are ignored. */
#include <math.h>
#include <string.h>

#include "app.h"
#include "app_internal.h" /* app_tell_param_fault */
#include "hal_stub.h"
#include "mav.h"
#include "pivot_can.h"
#include "unit.h"

#define MS 1000u
#define GCS_SYSID 255u
#define GCS_COMPID 190u

static app_t g_app;
static uint64_t g_now_us;

static void send(const mavlink_message_t *msg)
{
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    const uint16_t n = mavlink_msg_to_send_buffer(buf, msg);
    for (uint16_t i = 0; i < n; i++) {
        app_on_mavlink_byte(&g_app, 0, buf[i]);
    }
}

static void sticks(int16_t forward, int16_t right)
{
    mavlink_manual_control_t mc;
    memset(&mc, 0, sizeof mc);
    mc.target = APP_SYSID;
    mc.x = forward;
    mc.y = right;
    mavlink_message_t msg;
    mavlink_msg_manual_control_encode(GCS_SYSID, GCS_COMPID, &msg, &mc);
    send(&msg);
}

/* A pot frame with these counts, one step of the app at 200 Hz. */
static void step_with_pots(const uint16_t counts[4])
{
    struct pivot_can_pot_feedback_t pf = {counts[0], counts[1], counts[2], counts[3]};
    uint8_t data[PIVOT_CAN_POT_FEEDBACK_LENGTH];
    (void)pivot_can_pot_feedback_pack(data, &pf, sizeof data);
    app_on_can_frame(&g_app, PIVOT_CAN_POT_FEEDBACK_FRAME_ID, data, sizeof data);
    g_now_us += 5u * MS;
    app_step(&g_app, g_now_us);
}

/* Pots at centre, one step of the app at 200 Hz. */
static void step(void)
{
    const uint16_t centre[4] = {512u, 512u, 512u, 512u};
    step_with_pots(centre);
}

/* The result of the COMMAND_ACK for command among the app's output since
 * g_stub_mav_len was last cleared, or -1 when none; n_status counts the
 * PIVOT_STATUS messages in it. */
static int scan_output(uint16_t command, int *n_status)
{
    mavlink_status_t st, r;
    memset(&st, 0, sizeof st);
    mavlink_message_t rx, out;
    memset(&rx, 0, sizeof rx);
    int result = -1;
    for (size_t i = 0; i < g_stub_mav_len; i++) {
        if (mavlink_frame_char_buffer(&rx, &st, g_stub_mav[i], &out, &r) != MAVLINK_FRAMING_OK) {
            continue;
        }
        if (out.msgid == MAVLINK_MSG_ID_COMMAND_ACK &&
            mavlink_msg_command_ack_get_command(&out) == command) {
            result = mavlink_msg_command_ack_get_result(&out);
        } else if (out.msgid == MAVLINK_MSG_ID_PIVOT_STATUS && n_status != NULL) {
            (*n_status)++;
        }
    }
    return result;
}

/* Send COMMAND_LONG with params 1..7; the result of its ACK, or -1 when none came back. */
static int command7(uint16_t cmd, const float p[7])
{
    mavlink_command_long_t c;
    memset(&c, 0, sizeof c);
    c.target_system = APP_SYSID;
    c.target_component = APP_COMPID;
    c.command = cmd;
    c.param1 = p[0];
    c.param2 = p[1];
    c.param3 = p[2];
    c.param4 = p[3];
    c.param5 = p[4];
    c.param6 = p[5];
    c.param7 = p[6];
    mavlink_message_t msg;
    mavlink_msg_command_long_encode(GCS_SYSID, GCS_COMPID, &msg, &c);
    g_stub_mav_len = 0;
    send(&msg);
    return scan_output(cmd, NULL);
}

/* Send COMMAND_LONG with params 1..4 (5..7 zero); the result of its ACK, or -1. */
static int command(uint16_t cmd, float p1, float p2, float p3, float p4)
{
    const float p[7] = {p1, p2, p3, p4, 0.0f, 0.0f, 0.0f};
    return command7(cmd, p);
}

/* MAV_CMD_PREFLIGHT_CALIBRATION, param5 = 4 (pot offsets): starts one. */
static int calibrate_pots(void)
{
    const float p[7] = {0.0f, 0.0f, 0.0f, 0.0f, 4.0f, 0.0f, 0.0f};
    return command7(MAV_CMD_PREFLIGHT_CALIBRATION, p);
}

/* The steer test: wheel 2 to 20 deg for 500 ms. */
static int steer_test(void)
{
    return command(MAV_CMD_PIVOT_STEER_TEST, 2.0f, 0.0f, 20.0f, 500.0f);
}

static void boot_with_sticks(int16_t forward)
{
    stub_reset();
    app_init(&g_app, 200);
    g_now_us = 0;
    for (int i = 0; i < 100; i++) { /* 0.5 s of neutral sticks at 200 Hz */
        sticks(0, 0);
        step();
    }
    for (int i = 0; i < 20; i++) {
        sticks(forward, 0);
        step();
    }
}

static void test_accepted_while_a_gcs_streams_neutral_sticks(void)
{
    boot_with_sticks(0);
    CHECK(steer_test() == MAV_RESULT_ACCEPTED);
    step();
    CHECK((g_app.out.flags & FLAG_STEER_TEST) != 0u);
}

static void test_refused_while_the_sticks_are_held(void)
{
    boot_with_sticks(500); /* half forward */
    CHECK(steer_test() == MAV_RESULT_TEMPORARILY_REJECTED);
    step();
    CHECK((g_app.out.flags & FLAG_STEER_TEST) == 0u);
    /* back at neutral: accepted */
    sticks(0, 0);
    step();
    CHECK(steer_test() == MAV_RESULT_ACCEPTED);
}

static bool steer_testing(void)
{
    return (g_app.out.flags & FLAG_STEER_TEST) != 0u;
}

/* One steer test command against a freshly booted app: its result, and whether a
 * test then runs; a DENIED one is counted in mav_rejected. */
static int steer_try(float wheel, float kind, float value, float hold_ms)
{
    boot_with_sticks(0);
    const uint32_t rejected = g_app.counters.mav_rejected;
    const int rc = command(MAV_CMD_PIVOT_STEER_TEST, wheel, kind, value, hold_ms);
    step();
    /* an accepted one runs at the next step (unless it ends the test or is over by then) */
    const bool runs = rc == MAV_RESULT_ACCEPTED && wheel > 0.5f && hold_ms >= 5.0f;
    CHECK(steer_testing() == runs);
    CHECK(g_app.counters.mav_rejected == rejected + (rc == MAV_RESULT_DENIED ? 1u : 0u));
    return rc;
}

static void test_steer_test_params_at_their_bounds(void)
{
    const float nan = NAN;
    CHECK(steer_try(2.0f, 0.0f, nan, 500.0f) == MAV_RESULT_DENIED);
    CHECK(steer_try(nan, 0.0f, 20.0f, 500.0f) == MAV_RESULT_DENIED);
    CHECK(steer_try(1.0f, 0.0f, 20.0f, 500.0f) == MAV_RESULT_ACCEPTED);
    CHECK(steer_try(4.0f, 0.0f, 20.0f, 500.0f) == MAV_RESULT_ACCEPTED);
    CHECK(steer_try(5.0f, 0.0f, 20.0f, 500.0f) == MAV_RESULT_DENIED);
    CHECK(steer_try(-1.0f, 0.0f, 20.0f, 500.0f) == MAV_RESULT_DENIED);
    CHECK(steer_try(2.0f, 2.0f, 0.5f, 500.0f) == MAV_RESULT_DENIED); /* kind 0 or 1 */
    CHECK(steer_try(2.0f, -1.0f, 0.5f, 500.0f) == MAV_RESULT_DENIED);
    /* angle within ARC_LIM_DEG (130), both signs */
    CHECK(steer_try(2.0f, 0.0f, 130.0f, 500.0f) == MAV_RESULT_ACCEPTED);
    CHECK(steer_try(2.0f, 0.0f, -130.0f, 500.0f) == MAV_RESULT_ACCEPTED);
    CHECK(steer_try(2.0f, 0.0f, 130.5f, 500.0f) == MAV_RESULT_DENIED);
    CHECK(steer_try(2.0f, 0.0f, -130.5f, 500.0f) == MAV_RESULT_DENIED);
    /* an open-loop command within [-1, 1], both signs */
    CHECK(steer_try(2.0f, 1.0f, 1.0f, 500.0f) == MAV_RESULT_ACCEPTED);
    CHECK(steer_try(2.0f, 1.0f, -1.0f, 500.0f) == MAV_RESULT_ACCEPTED);
    CHECK(steer_try(2.0f, 1.0f, 1.01f, 500.0f) == MAV_RESULT_DENIED);
    CHECK(steer_try(2.0f, 1.0f, -1.01f, 500.0f) == MAV_RESULT_DENIED);
    CHECK(steer_try(2.0f, 1.0f, 20.0f, 500.0f) == MAV_RESULT_DENIED); /* an angle as a command */
    /* hold time 1..10000 ms */
    CHECK(steer_try(2.0f, 0.0f, 20.0f, 1.0f) == MAV_RESULT_ACCEPTED);
    CHECK(steer_try(2.0f, 0.0f, 20.0f, 10000.0f) == MAV_RESULT_ACCEPTED);
    CHECK(steer_try(2.0f, 0.0f, 20.0f, 0.5f) == MAV_RESULT_DENIED);
    CHECK(steer_try(2.0f, 0.0f, 20.0f, 10001.0f) == MAV_RESULT_DENIED);
    /* param1 0 with no test running: accepted, nothing starts */
    CHECK(steer_try(0.0f, 0.0f, 20.0f, 500.0f) == MAV_RESULT_ACCEPTED);
}

static void test_steer_test_runs_its_hold_time_and_ends_on_0_or_the_sticks(void)
{
    /* 500 ms: still running after 495 ms, over at 500 ms */
    boot_with_sticks(0);
    CHECK(steer_test() == MAV_RESULT_ACCEPTED);
    for (int i = 0; i < 99; i++) {
        sticks(0, 0);
        step();
    }
    CHECK(steer_testing());
    sticks(0, 0);
    step();
    CHECK(!steer_testing());

    /* the wheel is driven: wheel 2's setpoint goes to 20 deg, the others' stay */
    boot_with_sticks(0);
    CHECK(steer_test() == MAV_RESULT_ACCEPTED);
    step();
    CHECK(g_app.out.setpoint_rad[1] > 0.34f && g_app.out.setpoint_rad[1] < 0.36f);
    CHECK(fabsf(g_app.out.drive_cmd[0]) < 1e-9f && fabsf(g_app.out.drive_cmd[3]) < 1e-9f);

    /* param1 = 0 ends it */
    CHECK(command(MAV_CMD_PIVOT_STEER_TEST, 0.0f, 0.0f, 0.0f, 0.0f) == MAV_RESULT_ACCEPTED);
    step();
    CHECK(!steer_testing());

    /* the sticks moved: over */
    boot_with_sticks(0);
    CHECK(steer_test() == MAV_RESULT_ACCEPTED);
    step();
    CHECK(steer_testing());
    sticks(500, 0);
    step();
    CHECK(!steer_testing());
}

/* A steer test is a bench job that runs without a joystick link: sticks last
 * seen half forward before the link was lost are not sticks that move, and the
 * test runs its hold time. */
static void test_steer_test_runs_on_a_lost_link_whatever_its_last_sticks(void)
{
    boot_with_sticks(500);
    for (int i = 0; i < 100; i++) { /* 0.5 s of no MANUAL_CONTROL: FS_LINK_MS is 250 */
        step();
    }
    CHECK((g_app.out.flags & FLAG_LINK_LOSS) != 0u);
    CHECK(steer_test() == MAV_RESULT_ACCEPTED); /* 500 ms */
    int running = 0;
    for (int i = 0; i < 99; i++) {
        step();
        running += steer_testing() ? 1 : 0;
    }
    CHECK(running == 99);
    step();
    CHECK(!steer_testing());
}

static void test_steer_test_refused_under_a_pot_fault(void)
{
    boot_with_sticks(0);
    struct pivot_can_pot_feedback_t pf = {512u, 0u, 512u, 512u}; /* wheel 2 below POT_MIN */
    uint8_t data[PIVOT_CAN_POT_FEEDBACK_LENGTH];
    (void)pivot_can_pot_feedback_pack(data, &pf, sizeof data);
    app_on_can_frame(&g_app, PIVOT_CAN_POT_FEEDBACK_FRAME_ID, data, sizeof data);
    g_now_us += 5u * MS;
    app_step(&g_app, g_now_us);
    CHECK(steer_test() == MAV_RESULT_TEMPORARILY_REJECTED);
    step(); /* pots valid again: accepted */
    CHECK(steer_test() == MAV_RESULT_ACCEPTED);
}

static void test_a_refused_save_is_failed_and_raises_the_param_fault(void)
{
    boot_with_sticks(0);
    CHECK((g_app.out.flags & FLAG_PARAM_FAULT) == 0u);
    g_stub_storage_fail = 1;
    CHECK(command(MAV_CMD_PREFLIGHT_STORAGE, 1.0f, 0.0f, 0.0f, 0.0f) == MAV_RESULT_FAILED);
    step();
    CHECK((g_app.out.flags & FLAG_PARAM_FAULT) != 0u); /* what runs is not what is stored */
    g_stub_storage_fail = 0;
    CHECK(command(MAV_CMD_PREFLIGHT_STORAGE, 1.0f, 0.0f, 0.0f, 0.0f) == MAV_RESULT_ACCEPTED);
    step();
    CHECK((g_app.out.flags & FLAG_PARAM_FAULT) == 0u);
}

/* PIVOT_STATUS messages over one second of steps. */
static int status_per_second(void)
{
    g_stub_mav_len = 0;
    for (int i = 0; i < 200; i++) {
        step();
    }
    int n = 0;
    (void)scan_output(0xFFFFu, &n);
    return n;
}

static void test_message_interval_zero_is_the_default_rate_and_minus_one_stops(void)
{
    boot_with_sticks(0);
    const int per_s = (int)(1000000 / APP_STATUS_DEFAULT_US);
    CHECK(command(MAV_CMD_SET_MESSAGE_INTERVAL, (float)MAVLINK_MSG_ID_PIVOT_STATUS, 100000.0f,
                  0.0f, 0.0f) == MAV_RESULT_ACCEPTED);
    const int at_10hz = status_per_second();
    CHECK(at_10hz >= 9 && at_10hz <= 11);
    CHECK(command(MAV_CMD_SET_MESSAGE_INTERVAL, (float)MAVLINK_MSG_ID_PIVOT_STATUS, 0.0f, 0.0f,
                  0.0f) == MAV_RESULT_ACCEPTED);
    const int by_default = status_per_second();
    CHECK(by_default >= per_s - 1 && by_default <= per_s + 1);
    CHECK(command(MAV_CMD_SET_MESSAGE_INTERVAL, (float)MAVLINK_MSG_ID_PIVOT_STATUS, -1.0f, 0.0f,
                  0.0f) == MAV_RESULT_ACCEPTED);
    CHECK(status_per_second() == 0);
}

/* The first message with msgid among the app's output since g_stub_mav_len was
 * cleared, into out; false when none. */
static bool find_output(uint32_t msgid, mavlink_message_t *out)
{
    mavlink_status_t st, r;
    memset(&st, 0, sizeof st);
    mavlink_message_t rx;
    memset(&rx, 0, sizeof rx);
    for (size_t i = 0; i < g_stub_mav_len; i++) {
        if (mavlink_frame_char_buffer(&rx, &st, g_stub_mav[i], out, &r) == MAVLINK_FRAMING_OK &&
            out->msgid == msgid) {
            return true;
        }
    }
    return false;
}

static void test_request_message_answers_four_and_refuses_the_rest(void)
{
    boot_with_sticks(0);
    mavlink_message_t m;
    const uint32_t ids[4] = {MAVLINK_MSG_ID_PIVOT_STATUS, MAVLINK_MSG_ID_PIVOT_COUNTERS,
                             MAVLINK_MSG_ID_HEARTBEAT, MAVLINK_MSG_ID_AUTOPILOT_VERSION};
    for (int i = 0; i < 4; i++) {
        CHECK(command(MAV_CMD_REQUEST_MESSAGE, (float)ids[i], 0.0f, 0.0f, 0.0f) ==
              MAV_RESULT_ACCEPTED);
        CHECK(find_output(ids[i], &m));
    }
    mavlink_autopilot_version_t v;
    mavlink_msg_autopilot_version_decode(&m, &v);
    CHECK(v.capabilities ==
          (MAV_PROTOCOL_CAPABILITY_MAVLINK2 | MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT));
    CHECK(v.flight_sw_version ==
          ((FIRMWARE_VERSION_MAJOR << 24) | (FIRMWARE_VERSION_MINOR << 16) |
           (FIRMWARE_VERSION_PATCH << 8) | (uint32_t)FIRMWARE_VERSION_TYPE_OFFICIAL));
    CHECK(memcmp(v.flight_custom_version, "pivotfw", 8) == 0);
    CHECK(command(MAV_CMD_REQUEST_MESSAGE, 12345.0f, 0.0f, 0.0f, 0.0f) ==
          MAV_RESULT_UNSUPPORTED);
    /* half-way between PIVOT_STATUS and PIVOT_COUNTERS: neither */
    CHECK(command(MAV_CMD_REQUEST_MESSAGE, 0.5f + (float)MAVLINK_MSG_ID_PIVOT_STATUS, 0.0f, 0.0f,
                  0.0f) == MAV_RESULT_UNSUPPORTED);
    CHECK(!find_output(MAVLINK_MSG_ID_PIVOT_COUNTERS, &m));
    CHECK(command(MAV_CMD_REQUEST_MESSAGE, NAN, 0.0f, 0.0f, 0.0f) == MAV_RESULT_UNSUPPORTED);
}

static void test_message_interval_of_another_message_is_denied(void)
{
    boot_with_sticks(0);
    const uint32_t before = g_app.counters.mav_rejected;
    CHECK(command(MAV_CMD_SET_MESSAGE_INTERVAL, (float)MAVLINK_MSG_ID_HEARTBEAT, 100000.0f, 0.0f,
                  0.0f) == MAV_RESULT_DENIED);
    CHECK(command(MAV_CMD_SET_MESSAGE_INTERVAL, (float)MAVLINK_MSG_ID_PIVOT_STATUS, NAN, 0.0f,
                  0.0f) == MAV_RESULT_DENIED);
    CHECK(g_app.counters.mav_rejected == before + 2u);
    CHECK(status_per_second() == 50); /* the default rate is left as it was */
}

static bool said_as(const char *text, bool whole)
{
    return stub_times_said(text, whole) > 0;
}

static bool said(const char *text)
{
    return said_as(text, true);
}

/* A steer test ends once, with one reason: when its hold time runs out at the
 * step the sticks move, the ground station is told that the hold time is over,
 * and nothing more. */
static void test_steer_test_ends_with_one_reason(void)
{
    boot_with_sticks(0);
    CHECK(steer_test() == MAV_RESULT_ACCEPTED); /* 500 ms */
    for (int i = 0; i < 99; i++) {
        sticks(0, 0);
        step();
    }
    CHECK(steer_testing());
    g_stub_mav_len = 0;
    sticks(500, 0);
    step();
    CHECK(!steer_testing());
    CHECK(stub_times_said("steer test ended", false) == 1);
    CHECK(said("steer test ended: hold time over"));
}

static void test_storage_commands_say_why_they_fail(void)
{
    for (uint32_t slot = 0; slot < HAL_STORAGE_SLOTS; slot++) {
        CHECK(hal_storage_erase(slot) == HAL_OK); /* as a new board's flash */
    }
    boot_with_sticks(0);
    CHECK(command(MAV_CMD_PREFLIGHT_STORAGE, 0.0f, 0.0f, 0.0f, 0.0f) == MAV_RESULT_FAILED);
    step();
    CHECK(said("params: reload failed: no valid set (empty or corr")); /* 50 characters */
    g_stub_storage_fail = 1;
    CHECK(command(MAV_CMD_PREFLIGHT_STORAGE, 1.0f, 0.0f, 0.0f, 0.0f) == MAV_RESULT_FAILED);
    step();
    CHECK(said("params: save failed: storage device error"));
    g_stub_storage_fail = 0;
    CHECK(command(MAV_CMD_PREFLIGHT_STORAGE, 1.0f, 0.0f, 0.0f, 0.0f) == MAV_RESULT_ACCEPTED);
    step();
    CHECK(!said_as("params:", false));
    CHECK(command(MAV_CMD_PREFLIGHT_STORAGE, 0.0f, 0.0f, 0.0f, 0.0f) == MAV_RESULT_ACCEPTED);
    const uint32_t before = g_app.counters.mav_rejected;
    CHECK(command(MAV_CMD_PREFLIGHT_STORAGE, 2.0f, 0.0f, 0.0f, 0.0f) == MAV_RESULT_DENIED);
    step();
    CHECK(said("PREFLIGHT_STORAGE: param1 0 reloads, 1 saves"));
    CHECK(command(MAV_CMD_PREFLIGHT_STORAGE, NAN, 0.0f, 0.0f, 0.0f) == MAV_RESULT_DENIED);
    CHECK(g_app.counters.mav_rejected == before + 2u);
    /* while calibrating: neither */
    CHECK(calibrate_pots() == MAV_RESULT_ACCEPTED);
    step();
    for (int k = 0; k < 2; k++) {
        CHECK(command(MAV_CMD_PREFLIGHT_STORAGE, (float)k, 0.0f, 0.0f, 0.0f) ==
              MAV_RESULT_TEMPORARILY_REJECTED);
        step();
        CHECK(said("PREFLIGHT_STORAGE rejected: calibrating"));
    }
}

/* The param fault's STATUSTEXT names what storage found: each code its own text. */
static void test_param_fault_text_names_each_storage_fault(void)
{
    static const struct {
        int8_t rc;
        const char *text;
    } k_cases[] = {
        {STORAGE_EEMPTY, "params: storage empty or corrupt, using defaults"},
        {STORAGE_ETABLE, "params: stored set of another table, defaults"},
        {STORAGE_EVALUE, "params: stored POT1_OFS out of range, default"},
    };
    for (size_t i = 0; i < sizeof k_cases / sizeof k_cases[0]; i++) {
        boot_with_sticks(0);
        g_app.store.fault_rc = k_cases[i].rc;
        g_app.store.fault_index = 0; /* POT1_OFS */
        g_stub_mav_len = 0;
        app_tell_param_fault(&g_app);
        CHECK(stub_times_said("params:", false) == 1);
        if (!said(k_cases[i].text)) {
            fprintf(stderr, "storage fault %d: no STATUSTEXT \"%s\"\n", k_cases[i].rc,
                    k_cases[i].text);
        }
        CHECK(said(k_cases[i].text));
    }
}

static void test_bytes_on_a_channel_beyond_the_last_are_ignored(void)
{
    boot_with_sticks(0);
    mavlink_message_t msg;
    mavlink_msg_heartbeat_pack(GCS_SYSID, GCS_COMPID, &msg, MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID,
                               0, 0, MAV_STATE_ACTIVE);
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    const uint16_t n = mavlink_msg_to_send_buffer(buf, &msg);
    const uint32_t before = g_app.counters.mav_msgs_rx;
    for (uint8_t chan = APP_MAV_CHANNELS; chan < APP_MAV_CHANNELS + 2u; chan++) {
        for (uint16_t i = 0; i < n; i++) {
            app_on_mavlink_byte(&g_app, chan, buf[i]);
        }
    }
    CHECK(g_app.counters.mav_msgs_rx == before);
    for (uint16_t i = 0; i < n; i++) { /* the last real channel takes it */
        app_on_mavlink_byte(&g_app, APP_MAV_CHANNELS - 1u, buf[i]);
    }
    CHECK(g_app.counters.mav_msgs_rx == before + 1u);
}

static bool calibrating(void)
{
    return (g_app.out.flags & FLAG_CALIBRATING) != 0u;
}

/* MAV_CMD_PREFLIGHT_CALIBRATION with these params against a freshly booted app:
 * its result, and whether a calibration then runs; an UNSUPPORTED one is counted
 * in mav_rejected. */
static int calibration_try(const float p[7])
{
    boot_with_sticks(0);
    const uint32_t rejected = g_app.counters.mav_rejected;
    const int rc = command7(MAV_CMD_PREFLIGHT_CALIBRATION, p);
    step();
    const bool starts = rc == MAV_RESULT_ACCEPTED && fabsf(p[4]) > 0.5f;
    CHECK(calibrating() == starts);
    CHECK(g_app.counters.mav_rejected == rejected + (rc == MAV_RESULT_UNSUPPORTED ? 1u : 0u));
    return rc;
}

/* param5 = 4 starts one (calibration slot 4, pot offsets), within an open window of
 * +-0.5; every other param is 0 within an open +-0.5, all of them 0 cancels. */
static void test_calibration_params_at_their_bounds(void)
{
    const float p5s[6] = {4.0f, 4.4f, 3.6f, 4.5f, 3.5f, NAN};
    for (int i = 0; i < 6; i++) {
        const float p[7] = {0.0f, 0.0f, 0.0f, 0.0f, p5s[i], 0.0f, 0.0f};
        const int want = i < 3 ? MAV_RESULT_ACCEPTED : MAV_RESULT_UNSUPPORTED;
        const int rc = calibration_try(p);
        if (rc != want) {
            fprintf(stderr, "param5 %g: result %d, want %d\n", (double)p5s[i], rc, want);
        }
        CHECK(rc == want);
    }
    const int others[6] = {0, 1, 2, 3, 5, 6}; /* params 1..4, 6, 7 */
    const float values[4] = {0.4f, -0.4f, 0.5f, -0.5f};
    for (int i = 0; i < 6; i++) {
        for (int j = 0; j < 4; j++) {
            float p[7] = {0.0f, 0.0f, 0.0f, 0.0f, 4.0f, 0.0f, 0.0f};
            p[others[i]] = values[j];
            const int want = j < 2 ? MAV_RESULT_ACCEPTED : MAV_RESULT_UNSUPPORTED;
            const int rc = calibration_try(p);
            if (rc != want) {
                fprintf(stderr, "param%d %g: result %d, want %d\n", others[i] + 1,
                        (double)values[j], rc, want);
            }
            CHECK(rc == want);
        }
    }
    /* the cancel: param5 0 within the same open window */
    const float cancel[7] = {0.0f, 0.0f, 0.0f, 0.0f, 0.4f, 0.0f, 0.0f};
    CHECK(calibration_try(cancel) == MAV_RESULT_ACCEPTED);
    const float not_cancel[7] = {0.0f, 0.0f, 0.0f, 0.0f, 0.5f, 0.0f, 0.0f};
    CHECK(calibration_try(not_cancel) == MAV_RESULT_UNSUPPORTED);
}

/* A pivot and its pot for the calibration test below: the pivot turns at KF_U_RATE
 * (12 rad/s) times the steering command, counter-clockwise for a positive one, which
 * lowers the counts of a correct pot; sticky wheels turn back (clockwise) at half that. */
typedef struct {
    float angle_rad[4];
    float ofs_counts[4];
    bool sticky[4];
} pivots_t;

/* Neutral sticks, the pivots' pot frame, one step of the app, the pivots turned. */
static void step_pivots(pivots_t *pv)
{
    uint16_t counts[4];
    for (int k = 0; k < 4; k++) {
        counts[k] = (uint16_t)lroundf(POT_CENTER_COUNTS + pv->ofs_counts[k] -
                                      POT_COUNTS_PER_RAD * pv->angle_rad[k]);
    }
    sticks(0, 0);
    step_with_pots(counts);
    for (int k = 0; k < 4; k++) {
        const float u = g_app.out.steer_cmd[k];
        const float rate = (pv->sticky[k] && u < 0.0f) ? 6.0f : 12.0f;
        pv->angle_rad[k] += u * rate * 0.005f;
    }
}

/* Boot the app on these pivots (held where they are for 0.5 s), then run a pot
 * calibration to its end with the STATUSTEXTs of the run kept in g_stub_mav.
 * Returns wheel 2's angle at the first step after the calibration. */
static float calibrate_from_boot(pivots_t *pv)
{
    stub_reset();
    app_init(&g_app, 200);
    g_now_us = 0;
    for (int i = 0; i < 100; i++) {
        step_pivots(pv);
    }
    CHECK(calibrate_pots() == MAV_RESULT_ACCEPTED);
    int n = 0;
    float off_rad = 0.0f;
    g_stub_mav_len = 0;
    do {
        off_rad = pv->angle_rad[1];
        step_pivots(pv);
    } while (calibrating() && ++n < 1000);
    CHECK(!calibrating());
    return off_rad;
}

/* After a calibration whose offsets are stored, the control restarts from them
 * holding every pivot at setpoint 0 (the wheels were aligned straight for it):
 * a pivot that did not come all the way back from the polarity move (a sticky
 * gearbox on wheel 2) is steered back to straight, not held where it ended. */
static void test_a_stored_calibration_steers_the_pivots_back_to_straight(void)
{
    pivots_t pv = {{0.0f, 0.0f, 0.0f, 0.0f}, {12.0f, -8.0f, 20.0f, -15.0f},
                   {false, true, false, false}};
    const float off_rad = calibrate_from_boot(&pv);
    CHECK(said("calibration done: offsets stored"));
    CHECK_NEAR(-8.0, g_app.params.pot2_ofs, 0.5);
    CHECK_NEAR(0.108, off_rad, 0.005); /* out 24 steps at 0.15 * 12 rad/s, back at half */
    for (int k = 0; k < 4; k++) { /* that first step's setpoints and commands */
        CHECK_NEAR(0.0, g_app.out.setpoint_rad[k], 1e-6);
        if (k != 1) {
            CHECK_NEAR(0.0, pv.angle_rad[k], 1e-6); /* the others came back exactly */
        }
    }
    CHECK(g_app.out.steer_cmd[1] < -0.05f); /* clockwise, back towards 0 */
    for (int i = 0; i < 200; i++) {
        step_pivots(&pv);
    }
    for (int k = 0; k < 4; k++) {
        CHECK_NEAR(0.0, g_app.out.setpoint_rad[k], 1e-6);
        CHECK_NEAR(0.0, pv.angle_rad[k], 0.5f * PIVOT_DEG2RAD);
    }
}

/* A calibration that stores nothing (here wheel 3's pot is 80 counts off, beyond
 * POT_OFS_MAX) leaves the old offsets, so "straight" is not known: the control
 * restarts holding every pivot where its estimate is, the one the polarity move
 * left off straight too, and steers none of them. */
static void test_a_failed_calibration_holds_the_pivots_where_they_are(void)
{
    pivots_t pv = {{0.0f, 0.0f, 0.0f, 0.0f}, {12.0f, -8.0f, 80.0f, -15.0f},
                   {false, true, false, false}};
    (void)calibrate_from_boot(&pv);
    CHECK(said("calibration failed: nothing stored"));
    CHECK_NEAR(params_def(PARAM_I_pot2_ofs)->def, g_app.params.pot2_ofs, 0.0);
    CHECK(pv.angle_rad[1] > 0.09f); /* wheel 2 still off straight */
    for (int i = 0; i < 200; i++) {
        step_pivots(&pv);
        for (int k = 0; k < 4; k++) {
            CHECK_NEAR(g_app.out.estimate_rad[k], g_app.out.setpoint_rad[k], 1e-3);
        }
    }
    CHECK(g_app.out.setpoint_rad[1] > 0.09f); /* held there, not steered to 0 */
    CHECK(pv.angle_rad[1] > 0.09f);
}

int main(void)
{
    test_accepted_while_a_gcs_streams_neutral_sticks();
    test_refused_while_the_sticks_are_held();
    test_steer_test_params_at_their_bounds();
    test_steer_test_runs_its_hold_time_and_ends_on_0_or_the_sticks();
    test_steer_test_ends_with_one_reason();
    test_steer_test_runs_on_a_lost_link_whatever_its_last_sticks();
    test_steer_test_refused_under_a_pot_fault();
    test_a_refused_save_is_failed_and_raises_the_param_fault();
    test_message_interval_zero_is_the_default_rate_and_minus_one_stops();
    test_bytes_on_a_channel_beyond_the_last_are_ignored();
    test_request_message_answers_four_and_refuses_the_rest();
    test_message_interval_of_another_message_is_denied();
    test_storage_commands_say_why_they_fail();
    test_param_fault_text_names_each_storage_fault();
    test_calibration_params_at_their_bounds();
    test_a_stored_calibration_steers_the_pivots_back_to_straight();
    test_a_failed_calibration_holds_the_pivots_where_they_are();
    return unit_report("test_app_commands");
}
