/* test_app_commands.c - ground-station commands end to end through the app:
 * MAVLink bytes in, COMMAND_ACK and telemetry out.
 * - MAV_CMD_PIVOT_STEER_TEST: the check drive after a calibration runs while a
 *   ground station streams MANUAL_CONTROL at neutral (QGroundControl and the
 *   rig's own driver both do), and is refused while the sticks are held.
 * - PREFLIGHT_STORAGE save that the storage refuses: FAILED, and the param
 *   fault raised until a save goes through.
 * - SET_MESSAGE_INTERVAL for PIVOT_STATUS: 0 is the default rate, -1 stops it.
 * - Bytes on a channel the app does not have are ignored. */
#include <string.h>

#include "app.h"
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

/* Pots at centre, one step of the app at 200 Hz. */
static void step(void)
{
    struct pivot_can_pot_feedback_t pf = {512u, 512u, 512u, 512u};
    uint8_t data[PIVOT_CAN_POT_FEEDBACK_LENGTH];
    (void)pivot_can_pot_feedback_pack(data, &pf, sizeof data);
    app_on_can_frame(&g_app, PIVOT_CAN_POT_FEEDBACK_FRAME_ID, data, sizeof data);
    g_now_us += 5u * MS;
    app_step(&g_app, g_now_us);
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

/* Send COMMAND_LONG; the result of its ACK, or -1 when none came back. */
static int command(uint16_t cmd, float p1, float p2, float p3, float p4)
{
    mavlink_command_long_t c;
    memset(&c, 0, sizeof c);
    c.target_system = APP_SYSID;
    c.target_component = APP_COMPID;
    c.command = cmd;
    c.param1 = p1;
    c.param2 = p2;
    c.param3 = p3;
    c.param4 = p4;
    mavlink_message_t msg;
    mavlink_msg_command_long_encode(GCS_SYSID, GCS_COMPID, &msg, &c);
    g_stub_mav_len = 0;
    send(&msg);
    return scan_output(cmd, NULL);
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

int main(void)
{
    test_accepted_while_a_gcs_streams_neutral_sticks();
    test_refused_while_the_sticks_are_held();
    test_a_refused_save_is_failed_and_raises_the_param_fault();
    test_message_interval_zero_is_the_default_rate_and_minus_one_stops();
    test_bytes_on_a_channel_beyond_the_last_are_ignored();
    return unit_report("test_app_commands");
}
