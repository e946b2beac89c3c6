/* test_app_mavlink.c - MAV_CMD_INJECT_FAILURE through the app's MAVLink input,
 * as the ports see it: bytes in, COMMAND_ACK, STATUSTEXT and CAN frames out.
 * A board build (no app_enable_sim_faults) answers MAV_RESULT_UNSUPPORTED and
 * sends nothing on CAN; the SITL build maps unit and type to a catalogue kind
 * and sends one SIM_FAULT_REQ; a malformed command is refused with a reason. */
#include <string.h>

#include "app.h"
#include "hal_stub.h"
#include "mav.h"
#include "pivot_can.h"
#include "unit.h"

static app_t g_app;

typedef struct {
    bool acked;
    uint8_t result;
    char text[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1]; /* the last STATUSTEXT */
} reply_t;

/* One COMMAND_LONG INJECT_FAILURE into the app; what came back. */
static reply_t inject(float unit, float type, float instance)
{
    stub_reset();
    mavlink_message_t msg;
    mavlink_msg_command_long_pack(255, 190, &msg, 0, 0, MAV_CMD_INJECT_FAILURE, 0, unit, type,
                                  instance, 0.0f, 0.0f, 0.0f, 0.0f);
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    const uint16_t n = mavlink_msg_to_send_buffer(buf, &msg);
    for (uint16_t i = 0; i < n; i++) {
        app_on_mavlink_byte(&g_app, 0, buf[i]);
    }
    reply_t r;
    memset(&r, 0, sizeof r);
    mavlink_status_t st;
    memset(&st, 0, sizeof st);
    mavlink_message_t rx;
    memset(&rx, 0, sizeof rx);
    for (size_t i = 0; i < g_stub_mav_len; i++) {
        mavlink_status_t rs;
        mavlink_message_t m;
        if (mavlink_frame_char_buffer(&rx, &st, g_stub_mav[i], &m, &rs) != MAVLINK_FRAMING_OK) {
            continue;
        }
        if (m.msgid == MAVLINK_MSG_ID_COMMAND_ACK &&
            mavlink_msg_command_ack_get_command(&m) == MAV_CMD_INJECT_FAILURE) {
            r.acked = true;
            r.result = mavlink_msg_command_ack_get_result(&m);
        } else if (m.msgid == MAVLINK_MSG_ID_STATUSTEXT) {
            (void)mavlink_msg_statustext_get_text(&m, r.text);
        }
    }
    return r;
}

static bool text_has(const reply_t *r, const char *s)
{
    return strstr(r->text, s) != NULL;
}

/* The board: no simulated plant, so UNSUPPORTED, a reason, no CAN frame. */
static void test_board_answers_unsupported(void)
{
    app_init(&g_app, 200);
    const reply_t r = inject((float)FAILURE_UNIT_SENSOR_MAG, (float)FAILURE_TYPE_STUCK, 1.0f);
    CHECK(r.acked);
    CHECK(r.result == MAV_RESULT_UNSUPPORTED);
    CHECK(text_has(&r, "INJECT_FAILURE refused: no simulated plant"));
    CHECK(g_stub_can_count == 0u);
    CHECK(g_app.counters.mav_rejected == 1u);
}

/* SITL: pot STUCK on wheel 2 -> SIM_FAULT_REQ {POT_STUCK, 2, unit 2, type 2}. */
static void test_sitl_forwards_to_the_plant(void)
{
    app_init(&g_app, 200);
    app_enable_sim_faults(&g_app);
    reply_t r = inject((float)FAILURE_UNIT_SENSOR_MAG, (float)FAILURE_TYPE_STUCK, 2.0f);
    CHECK(r.acked);
    CHECK(r.result == MAV_RESULT_ACCEPTED);
    CHECK(text_has(&r, "INJECT_FAILURE: pot_stuck, wheel 2"));
    CHECK(g_stub_can_count == 1u);
    CHECK(g_stub_can[0].id == PIVOT_CAN_SIM_FAULT_REQ_FRAME_ID);
    struct pivot_can_sim_fault_req_t req;
    CHECK(pivot_can_sim_fault_req_unpack(&req, g_stub_can[0].data, g_stub_can[0].dlc) == 0);
    CHECK(req.fault == PIVOT_SIM_FAULT_POT_STUCK);
    CHECK(req.wheel == 2u);
    CHECK(req.unit == FAILURE_UNIT_SENSOR_MAG);
    CHECK(req.type == FAILURE_TYPE_STUCK);
    /* the drive motor off on every wheel (instance 0), then OK clears */
    r = inject((float)FAILURE_UNIT_SYSTEM_MOTOR, (float)FAILURE_TYPE_OFF, 0.0f);
    CHECK(r.result == MAV_RESULT_ACCEPTED);
    CHECK(text_has(&r, "drive_fail, every wheel"));
    CHECK(pivot_can_sim_fault_req_unpack(&req, g_stub_can[0].data, g_stub_can[0].dlc) == 0);
    CHECK(req.fault == PIVOT_SIM_FAULT_DRIVE_FAIL && req.wheel == 0u);
    r = inject((float)FAILURE_UNIT_SYSTEM_MOTOR, (float)FAILURE_TYPE_OK, 0.0f);
    CHECK(r.result == MAV_RESULT_ACCEPTED);
    CHECK(pivot_can_sim_fault_req_unpack(&req, g_stub_can[0].data, g_stub_can[0].dlc) == 0);
    CHECK(req.fault == PIVOT_SIM_FAULT_CLEAR && req.unit == FAILURE_UNIT_SYSTEM_MOTOR);
}

/* Malformed: each refused with its reason, nothing sent to the plant. */
static void test_malformed_is_refused_with_a_reason(void)
{
    app_init(&g_app, 200);
    app_enable_sim_faults(&g_app);
    reply_t r = inject(9.0f, (float)FAILURE_TYPE_OFF, 1.0f); /* airspeed: no such part */
    CHECK(r.result == MAV_RESULT_UNSUPPORTED);
    CHECK(text_has(&r, "unknown unit 9"));
    CHECK(g_stub_can_count == 0u);
    r = inject((float)FAILURE_UNIT_SYSTEM_MOTOR, (float)FAILURE_TYPE_GARBAGE, 1.0f);
    CHECK(r.result == MAV_RESULT_UNSUPPORTED);
    CHECK(text_has(&r, "that unit has no type 3"));
    CHECK(g_stub_can_count == 0u);
    r = inject((float)FAILURE_UNIT_SENSOR_MAG, (float)FAILURE_TYPE_OFF, 7.0f);
    CHECK(r.result == MAV_RESULT_DENIED);
    CHECK(text_has(&r, "instance not 0 (all) .. 4"));
    r = inject((float)FAILURE_UNIT_SENSOR_MAG, 1.5f, 1.0f);
    CHECK(r.result == MAV_RESULT_DENIED);
    CHECK(text_has(&r, "type not a whole number"));
    r = inject(-1.0f, 1.0f, 1.0f);
    CHECK(r.result == MAV_RESULT_DENIED);
    CHECK(text_has(&r, "unit not a whole number"));
    CHECK(g_stub_can_count == 0u);
    CHECK(g_app.counters.mav_rejected == 5u);
}

int main(void)
{
    test_board_answers_unsupported();
    test_sitl_forwards_to_the_plant();
    test_malformed_is_refused_with_a_reason();
    return unit_report("test_app_mavlink");
}
