/* test_app_mavlink.c - MAV_CMD_INJECT_FAILURE through the app's MAVLink input,
 * as the ports see it: bytes in, COMMAND_ACK, STATUSTEXT and CAN frames out.
 * A board build (no app_enable_sim_faults) answers MAV_RESULT_UNSUPPORTED and
 * sends nothing on CAN; the SITL build maps unit and type to a catalogue kind
 * and sends one SIM_FAULT_REQ; a malformed command is refused with a reason.
 * Each command gets one COMMAND_ACK, addressed to its sender, with progress and
 * result_param2 0.
 * Signing (internals.md): with a key set, MANUAL_CONTROL, COMMAND_LONG and
 * PARAM_SET must be signed; every other message is taken unsigned. */
#include <string.h>

#include "app.h"
#include "control.h"
#include "hal_stub.h"
#include "mav.h"
#include "pivot_can.h"
#include "unit.h"

static app_t g_app;

typedef struct {
    uint8_t sys, comp;         /* the sender of the command */
    int acks;                  /* COMMAND_ACKs that came back */
    uint8_t ack_sys, ack_comp; /* the last one's header */
    mavlink_command_ack_t ack; /* and its fields */
    char text[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1]; /* the last STATUSTEXT */
} reply_t;

/* Bytes into the app's channel 0. */
static void feed(const uint8_t *buf, uint16_t n)
{
    for (uint16_t i = 0; i < n; i++) {
        app_on_mavlink_byte(&g_app, 0, buf[i]);
    }
}

/* msg, as packed, into the app's channel 0. */
static void send(const mavlink_message_t *msg)
{
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    feed(buf, mavlink_msg_to_send_buffer(buf, msg));
}

/* One COMMAND_LONG INJECT_FAILURE from sys/comp into the app; what came back. */
static reply_t inject_from(uint8_t sys, uint8_t comp, float unit, float type, float instance)
{
    stub_reset();
    mavlink_message_t msg;
    mavlink_msg_command_long_pack(sys, comp, &msg, 0, 0, MAV_CMD_INJECT_FAILURE, 0, unit, type,
                                  instance, 0.0f, 0.0f, 0.0f, 0.0f);
    send(&msg);
    reply_t r;
    memset(&r, 0, sizeof r);
    r.sys = sys;
    r.comp = comp;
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
        if (m.msgid == MAVLINK_MSG_ID_COMMAND_ACK) {
            r.acks++;
            r.ack_sys = m.sysid;
            r.ack_comp = m.compid;
            mavlink_msg_command_ack_decode(&m, &r.ack);
        } else if (m.msgid == MAVLINK_MSG_ID_STATUSTEXT) {
            (void)mavlink_msg_statustext_get_text(&m, r.text);
        }
    }
    return r;
}

static reply_t inject(float unit, float type, float instance)
{
    return inject_from(255, 190, unit, type, instance);
}

/* The whole answer: one COMMAND_ACK, from the firmware (APP_SYSID/APP_COMPID)
 * to the command's sender, for INJECT_FAILURE, with result, progress 0 and
 * result_param2 0 (neither is used for a command that ends at once). */
static bool ack_is(const reply_t *r, uint8_t result)
{
    const mavlink_command_ack_t *k = &r->ack;
    if (r->acks != 1 || r->ack_sys != APP_SYSID || r->ack_comp != APP_COMPID ||
        k->command != MAV_CMD_INJECT_FAILURE || k->result != result || k->progress != 0u ||
        k->result_param2 != 0 || k->target_system != r->sys || k->target_component != r->comp) {
        fprintf(stderr,
                "%d acks, last from %u/%u: command %u result %u progress %u result_param2 %ld "
                "to %u/%u; expected 1 from %u/%u: command %u result %u progress 0 "
                "result_param2 0 to %u/%u\n",
                r->acks, (unsigned)r->ack_sys, (unsigned)r->ack_comp, (unsigned)k->command,
                (unsigned)k->result, (unsigned)k->progress, (long)k->result_param2,
                (unsigned)k->target_system, (unsigned)k->target_component, APP_SYSID, APP_COMPID,
                (unsigned)MAV_CMD_INJECT_FAILURE, (unsigned)result, (unsigned)r->sys,
                (unsigned)r->comp);
        return false;
    }
    return true;
}

/* The last STATUSTEXT is exactly s: the reason and nothing after it (a refusal
 * without a number has none appended). */
static bool text_is(const reply_t *r, const char *s)
{
    if (strcmp(r->text, s) != 0) {
        fprintf(stderr, "STATUSTEXT \"%s\", expected \"%s\"\n", r->text, s);
        return false;
    }
    return true;
}

/* The board: no simulated plant, so UNSUPPORTED, a reason, no CAN frame. */
static void test_board_answers_unsupported(void)
{
    app_init(&g_app, 200);
    const reply_t r = inject((float)FAILURE_UNIT_SENSOR_MAG, (float)FAILURE_TYPE_STUCK, 1.0f);
    CHECK(ack_is(&r, MAV_RESULT_UNSUPPORTED));
    CHECK(text_is(&r, "INJECT_FAILURE refused: no simulated plant"));
    CHECK(g_stub_can_count == 0u);
    CHECK(g_app.counters.mav_rejected == 1u);
}

/* SITL: pot STUCK on wheel 2 -> SIM_FAULT_REQ {POT_STUCK, 2, unit 2, type 2}. */
static void test_sitl_forwards_to_the_plant(void)
{
    app_init(&g_app, 200);
    app_enable_sim_faults(&g_app);
    reply_t r = inject((float)FAILURE_UNIT_SENSOR_MAG, (float)FAILURE_TYPE_STUCK, 2.0f);
    CHECK(ack_is(&r, MAV_RESULT_ACCEPTED));
    CHECK(text_is(&r, "INJECT_FAILURE: pot_stuck, wheel 2"));
    CHECK(g_stub_can_count == 1u);
    CHECK(g_stub_can[0].id == PIVOT_CAN_SIM_FAULT_REQ_FRAME_ID);
    struct pivot_can_sim_fault_req_t req;
    CHECK(pivot_can_sim_fault_req_unpack(&req, g_stub_can[0].data, g_stub_can[0].dlc) == 0);
    CHECK(req.fault == PIVOT_SIM_FAULT_POT_STUCK);
    r = inject((float)FAILURE_UNIT_SYSTEM_SERVO, (float)FAILURE_TYPE_SLOW, 4.0f); /* last wheel */
    CHECK(ack_is(&r, MAV_RESULT_ACCEPTED));
    CHECK(text_is(&r, "INJECT_FAILURE: steer_weak, wheel 4"));
    CHECK(req.wheel == 2u);
    CHECK(req.unit == FAILURE_UNIT_SENSOR_MAG);
    CHECK(req.type == FAILURE_TYPE_STUCK);
    /* the drive motor off on every wheel (instance 0), then OK clears */
    r = inject((float)FAILURE_UNIT_SYSTEM_MOTOR, (float)FAILURE_TYPE_OFF, 0.0f);
    CHECK(ack_is(&r, MAV_RESULT_ACCEPTED));
    CHECK(text_is(&r, "INJECT_FAILURE: drive_fail, every wheel"));
    CHECK(pivot_can_sim_fault_req_unpack(&req, g_stub_can[0].data, g_stub_can[0].dlc) == 0);
    CHECK(req.fault == PIVOT_SIM_FAULT_DRIVE_FAIL && req.wheel == 0u);
    r = inject((float)FAILURE_UNIT_SYSTEM_MOTOR, (float)FAILURE_TYPE_OK, 0.0f);
    CHECK(ack_is(&r, MAV_RESULT_ACCEPTED));
    CHECK(pivot_can_sim_fault_req_unpack(&req, g_stub_can[0].data, g_stub_can[0].dlc) == 0);
    CHECK(req.fault == PIVOT_SIM_FAULT_CLEAR && req.unit == FAILURE_UNIT_SYSTEM_MOTOR);
}

/* Malformed: each refused with its reason, nothing sent to the plant. */
static void test_malformed_is_refused_with_a_reason(void)
{
    app_init(&g_app, 200);
    app_enable_sim_faults(&g_app);
    reply_t r = inject(9.0f, (float)FAILURE_TYPE_OFF, 1.0f); /* airspeed: no such part */
    CHECK(ack_is(&r, MAV_RESULT_UNSUPPORTED));
    CHECK(text_is(&r, "INJECT_FAILURE refused: unknown unit 9"));
    CHECK(g_stub_can_count == 0u);
    r = inject((float)FAILURE_UNIT_SYSTEM_MOTOR, (float)FAILURE_TYPE_GARBAGE, 1.0f);
    CHECK(ack_is(&r, MAV_RESULT_UNSUPPORTED));
    CHECK(text_is(&r, "INJECT_FAILURE refused: that unit has no type 3"));
    CHECK(g_stub_can_count == 0u);
    r = inject((float)FAILURE_UNIT_SENSOR_MAG, (float)FAILURE_TYPE_OFF, 7.0f);
    CHECK(ack_is(&r, MAV_RESULT_DENIED));
    CHECK(text_is(&r, "INJECT_FAILURE refused: instance not 0 (all) .. 4"));
    r = inject((float)FAILURE_UNIT_SENSOR_MAG, 1.5f, 1.0f);
    CHECK(ack_is(&r, MAV_RESULT_DENIED));
    CHECK(text_is(&r, "INJECT_FAILURE refused: type not a whole number"));
    r = inject(-1.0f, 1.0f, 1.0f);
    CHECK(ack_is(&r, MAV_RESULT_DENIED));
    CHECK(text_is(&r, "INJECT_FAILURE refused: unit not a whole number"));
    CHECK(g_stub_can_count == 0u);
    CHECK(g_app.counters.mav_rejected == 5u);
}

/* Each ground station gets its own answer: the ack goes to the sender of the
 * command, whichever system and component it is, refused or accepted. */
static void test_ack_goes_to_the_sender(void)
{
    app_init(&g_app, 200);
    reply_t r = inject_from(42, 7, (float)FAILURE_UNIT_SENSOR_MAG, (float)FAILURE_TYPE_STUCK, 1.0f);
    CHECK(ack_is(&r, MAV_RESULT_UNSUPPORTED));
    app_enable_sim_faults(&g_app);
    r = inject_from(200, 250, (float)FAILURE_UNIT_SENSOR_MAG, (float)FAILURE_TYPE_STUCK, 1.0f);
    CHECK(ack_is(&r, MAV_RESULT_ACCEPTED));
}

static void manual_control(float fwd)
{
    mavlink_message_t msg;
    mavlink_msg_manual_control_pack(255, 190, &msg, 0, (int16_t)(fwd * 1000.0f), 0, 0, 0, 0, 0, 0,
                                    0, 0, 0, 0, 0, 0, 0, 0);
    send(&msg);
}

/* The boot wait counts a MANUAL_CONTROL at neutral when it arrives: one the next
 * (held at 0.7) replaced before the step still ends it; only held ones do not. */
static void test_boot_wait_counts_a_neutral_arrival(void)
{
    app_init(&g_app, 200);
    manual_control(0.7f);
    app_step(&g_app, 0u);
    CHECK((g_app.out.flags & FLAG_BOOT_WAIT) != 0u);
    manual_control(0.0f);
    manual_control(0.7f);
    app_step(&g_app, 5000u);
    CHECK((g_app.out.flags & FLAG_BOOT_WAIT) == 0u);
}

/* With signing on, an unsigned MANUAL_CONTROL is ignored and counted as unsigned;
 * an unsigned message of any other kind, below or above the three that must be
 * signed (HEARTBEAT 0, SYSTEM_TIME 2, COMMAND_ACK 77, TIMESYNC 111, as a ground
 * station sends them), is taken: counted as received, not as unsigned. Last but
 * one in main: the key stays set on the channels. */
static void test_signing_takes_other_messages_unsigned(void)
{
    app_init(&g_app, 200);
    const uint8_t key[32] = {1, 2, 3};
    app_set_signing_key(&g_app, key);
    uint32_t rx = g_app.counters.mav_msgs_rx;
    uint32_t unsigned_n = g_app.counters.mav_unsigned;
    manual_control(0.5f);
    CHECK(g_app.counters.mav_unsigned == unsigned_n + 1u);
    CHECK(g_app.counters.mav_msgs_rx == rx);

    mavlink_message_t m[4];
    mavlink_heartbeat_t hb;
    memset(&hb, 0, sizeof hb);
    hb.type = MAV_TYPE_GCS;
    (void)mavlink_msg_heartbeat_encode(255, 190, &m[0], &hb);
    mavlink_system_time_t st;
    memset(&st, 0, sizeof st);
    (void)mavlink_msg_system_time_encode(255, 190, &m[1], &st);
    mavlink_command_ack_t ack;
    memset(&ack, 0, sizeof ack);
    (void)mavlink_msg_command_ack_encode(255, 190, &m[2], &ack);
    mavlink_timesync_t ts;
    memset(&ts, 0, sizeof ts);
    (void)mavlink_msg_timesync_encode(255, 190, &m[3], &ts);
    for (int i = 0; i < 4; i++) {
        rx = g_app.counters.mav_msgs_rx;
        unsigned_n = g_app.counters.mav_unsigned;
        send(&m[i]);
        if (g_app.counters.mav_msgs_rx != rx + 1u || g_app.counters.mav_unsigned != unsigned_n) {
            fprintf(stderr, "unsigned message %u: received %u, unsigned %u (want 1, 0)\n",
                    (unsigned)m[i].msgid, (unsigned)(g_app.counters.mav_msgs_rx - rx),
                    (unsigned)(g_app.counters.mav_unsigned - unsigned_n));
        }
        CHECK(g_app.counters.mav_msgs_rx == rx + 1u);
        CHECK(g_app.counters.mav_unsigned == unsigned_n);
    }
}

/* A HEARTBEAT with sequence number seq, unsigned (taken unsigned with signing on):
 * whether the app took it whole, as the frame after a refused one. */
static bool next_frame_taken(uint8_t seq)
{
    mavlink_status_t st; /* a sender of its own: unsigned, this sequence number */
    memset(&st, 0, sizeof st);
    st.current_tx_seq = seq;
    mavlink_message_t msg;
    (void)mavlink_msg_heartbeat_pack_status(255, 190, &st, &msg, MAV_TYPE_GCS, 0, 0, 0, 0);
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    const uint16_t n = mavlink_msg_to_send_buffer(buf, &msg);
    const uint32_t rx = g_app.counters.mav_msgs_rx;
    feed(buf, n);
    return g_app.counters.mav_msgs_rx == rx + 1u && g_app.links.last_seq[0] == seq;
}

/* A frame the parser refuses ends at its last byte, even when that byte is 0xFD,
 * MAVLink 2's start of frame: the next frame is parsed whole and taken (its
 * sequence number is what a lockstep tick waits for). Upstream's mavlink_parse_char
 * restarts on that byte (pymavlink #881, c_library_v2 #9), which loses the next
 * frame and stalls a lockstep run: 1 in 256 of the replayed signed messages of
 * tests/test_hostile.py. Both refusals: a CRC that does not check, and a signature
 * that does not (signing on, from the test before). */
static void test_a_refused_frame_ending_in_stx_does_not_eat_the_next(void)
{
    CHECK(next_frame_taken(5)); /* as a frame after a good one */
    mavlink_status_t plain; /* an unsigned sender */
    memset(&plain, 0, sizeof plain);
    mavlink_message_t msg;
    (void)mavlink_msg_manual_control_pack_status(255, 190, &plain, &msg, 0, 500, 0, 0, 0, 0, 0, 0,
                                                 0, 0, 0, 0, 0, 0, 0, 0);
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    uint16_t n = mavlink_msg_to_send_buffer(buf, &msg);
    CHECK(n == MAVLINK_NUM_NON_PAYLOAD_BYTES + msg.len);
    buf[n - 1] = MAVLINK_STX; /* the CRC's high byte */
    if ((uint8_t)(msg.checksum >> 8) == MAVLINK_STX) { /* it was already: spoil the low one */
        buf[n - 2]++;
    }
    const uint32_t bad_crc = g_app.counters.mav_bad_crc;
    feed(buf, n);
    CHECK(g_app.counters.mav_bad_crc == bad_crc + 1u);
    CHECK(next_frame_taken(17));

    /* signed with another key: the CRC checks, the signature does not */
    mavlink_signing_t other;
    memset(&other, 0, sizeof other);
    other.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
    other.timestamp = 1000u;
    other.secret_key[0] = 0x55;
    mavlink_status_t st;
    memset(&st, 0, sizeof st);
    st.signing = &other;
    (void)mavlink_msg_manual_control_pack_status(255, 190, &st, &msg, 0, 500, 0, 0, 0, 0, 0, 0, 0,
                                                 0, 0, 0, 0, 0, 0, 0);
    n = mavlink_msg_to_send_buffer(buf, &msg);
    CHECK(n == MAVLINK_NUM_NON_PAYLOAD_BYTES + msg.len + MAVLINK_SIGNATURE_BLOCK_LEN);
    buf[n - 1] = MAVLINK_STX; /* the signature's last byte: it did not check anyway */
    const uint32_t unsigned_n = g_app.counters.mav_unsigned;
    feed(buf, n);
    CHECK(g_app.counters.mav_unsigned == unsigned_n + 1u);
    CHECK(next_frame_taken(42));
}

int main(void)
{
    test_boot_wait_counts_a_neutral_arrival();
    test_board_answers_unsupported();
    test_sitl_forwards_to_the_plant();
    test_malformed_is_refused_with_a_reason();
    test_ack_goes_to_the_sender();
    test_signing_takes_other_messages_unsigned();
    test_a_refused_frame_ending_in_stx_does_not_eat_the_next();
    return unit_report("test_app_mavlink");
}
