/* test_steer_command.c - MAV_CMD_PIVOT_STEER_TEST end to end through the app:
 * MAVLink bytes in, COMMAND_ACK out. The check drive after a calibration runs
 * while a ground station streams MANUAL_CONTROL at neutral (QGroundControl and
 * the rig's own driver both do), and is refused while the sticks are held off
 * centre. */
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

/* Send the steer test (wheel 2 to 20 deg for 500 ms); the result of its ACK, or
 * -1 when none came back. */
static int steer_test(void)
{
    mavlink_command_long_t c;
    memset(&c, 0, sizeof c);
    c.target_system = APP_SYSID;
    c.target_component = APP_COMPID;
    c.command = MAV_CMD_PIVOT_STEER_TEST;
    c.param1 = 2.0f;
    c.param2 = 0.0f;
    c.param3 = 20.0f;
    c.param4 = 500.0f;
    mavlink_message_t msg;
    mavlink_msg_command_long_encode(GCS_SYSID, GCS_COMPID, &msg, &c);
    g_stub_mav_len = 0;
    send(&msg);
    mavlink_status_t st, r;
    memset(&st, 0, sizeof st);
    mavlink_message_t rx, out;
    memset(&rx, 0, sizeof rx);
    int result = -1;
    for (size_t i = 0; i < g_stub_mav_len; i++) {
        if (mavlink_frame_char_buffer(&rx, &st, g_stub_mav[i], &out, &r) == MAVLINK_FRAMING_OK &&
            out.msgid == MAVLINK_MSG_ID_COMMAND_ACK &&
            mavlink_msg_command_ack_get_command(&out) == MAV_CMD_PIVOT_STEER_TEST) {
            result = mavlink_msg_command_ack_get_result(&out);
        }
    }
    return result;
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

int main(void)
{
    test_accepted_while_a_gcs_streams_neutral_sticks();
    test_refused_while_the_sticks_are_held();
    return unit_report("test_steer_command");
}
