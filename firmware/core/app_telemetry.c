/* app_telemetry.c - every message the app sends, the periodic schedule and
 * the STATUSTEXT of failsafe events and flag changes. */
#include <string.h>

#include "app_internal.h"
#include "hal.h"

#define HEARTBEAT_US 1000000u
#define COUNTERS_US 1000000u

void app_send_msg(app_t *a, const mavlink_message_t *msg)
{
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    const uint16_t n = mavlink_msg_to_send_buffer(buf, msg);
    if (hal_mavlink_write(buf, n) != HAL_OK) {
        a->counters.mav_tx_dropped++;
    }
}

void app_statustext(app_t *a, uint8_t severity, const char *text)
{
    mavlink_message_t msg;
    char t[APP_TEXT_LEN];
    memset(t, 0, sizeof t);
    for (size_t i = 0; i < sizeof t && text[i] != '\0'; i++) {
        t[i] = text[i];
    }
    mavlink_msg_statustext_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg, severity, t, 0, 0);
    app_send_msg(a, &msg);
}

fmt_t *app_text_begin(app_text_t *t)
{
    fmt_init(&t->f, t->buf, sizeof t->buf);
    return &t->f;
}

fmt_t *app_text_wheel(app_text_t *t, const char *prefix, int k)
{
    fmt_t *f = app_text_begin(t);
    fmt_str(f, prefix);
    fmt_int(f, k + 1);
    return f;
}

void app_text_send(app_t *a, uint8_t severity, const app_text_t *t)
{
    app_statustext(a, severity, t->buf);
}

/* HEARTBEAT custom_mode: drive mode bits 0-7, orientation 8-15, bit 16
 * LFT = -1, bit 17 continuous steering. */
static uint32_t custom_mode(const app_t *a)
{
    const params_t *p = &a->params;
    uint32_t m = (uint32_t)p->drive_mode & 0xFFu;
    m |= ((uint32_t)p->orientation & 0xFFu) << 8;
    if (p->lft < 0.0f) {
        m |= 1u << 16;
    }
    if (p->steering > 0.5f) {
        m |= 1u << 17;
    }
    return m;
}

void app_send_heartbeat(app_t *a)
{
    mavlink_message_t msg;
    mavlink_msg_heartbeat_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg,
                                    MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_GENERIC,
                                    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode(a),
                                    MAV_STATE_ACTIVE);
    app_send_msg(a, &msg);
}

void app_send_status(app_t *a)
{
    mavlink_message_t msg;
    uint16_t rejects[PIVOT_WHEELS];
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        rejects[k] = a->ctl.filter[k].rejects;
    }
    mavlink_msg_pivot_status_pack_chan(
        APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg, a->now_us, a->out.setpoint_rad,
        a->out.estimate_rad, a->in.pot_counts, a->out.steer_cmd, a->out.drive_cmd,
        (uint8_t)a->params.drive_mode, (uint8_t)a->params.orientation, a->out.flags,
        (int8_t)a->params.lft, (uint8_t)a->params.steering, rejects, a->steps);
    app_send_msg(a, &msg);
}

void app_send_counters(app_t *a)
{
    const app_counters_t *c = &a->counters;
    mavlink_message_t msg;
    mavlink_msg_pivot_counters_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg, a->now_us,
                                         c->mav_bad_crc, c->mav_rejected, c->mav_unsigned,
                                         c->can_bad_frame, c->can_frames_rx, c->axis_clamped,
                                         c->mav_msgs_rx, c->mav_seq_gaps, c->can_tx_dropped,
                                         c->mav_tx_dropped);
    app_send_msg(a, &msg);
}

/* AUTOPILOT_VERSION: the version a bench profile checks before a board run. */
void app_send_version(app_t *a)
{
    mavlink_message_t msg;
    const uint32_t sw = (FIRMWARE_VERSION_MAJOR << 24) | (FIRMWARE_VERSION_MINOR << 16) |
                        (FIRMWARE_VERSION_PATCH << 8) | (uint32_t)FIRMWARE_VERSION_TYPE_OFFICIAL;
    const uint8_t custom[8] = {'p', 'i', 'v', 'o', 't', 'f', 'w', 0};
    const uint8_t zero[8] = {0};
    const uint8_t uid2[18] = {0};
    mavlink_msg_autopilot_version_pack_chan(
        APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg,
        MAV_PROTOCOL_CAPABILITY_MAVLINK2 | MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, sw, 0, 0, 0,
        custom, zero, zero, 0, 0, 0, uid2);
    app_send_msg(a, &msg);
}

void app_send_param(app_t *a, uint16_t i)
{
    const param_def_t *d = params_def(i);
    if (d == NULL) {
        return;
    }
    mavlink_message_t msg;
    char id[MAVLINK_MSG_PARAM_VALUE_FIELD_PARAM_ID_LEN];
    memset(id, 0, sizeof id);
    memcpy(id, d->name, strlen(d->name) < sizeof id ? strlen(d->name) : sizeof id);
    mavlink_msg_param_value_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg, id,
                                      params_get(&a->params, i), MAV_PARAM_TYPE_REAL32,
                                      PARAM_COUNT, i);
    app_send_msg(a, &msg);
}

void app_send_ack(app_t *a, uint16_t command, uint8_t result, uint8_t sys, uint8_t comp)
{
    mavlink_message_t msg;
    mavlink_msg_command_ack_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg, command, result,
                                      0, 0, sys, comp);
    app_send_msg(a, &msg);
}

void app_send_cal_result(app_t *a, int k, bool stored)
{
    const cal_wheel_t *w = &a->cal.wheel[k];
    mavlink_message_t msg;
    mavlink_msg_pivot_cal_result_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg,
                                           w->offset_counts, w->sigma_counts, w->noise_counts,
                                           (uint8_t)(k + 1), w->verdict, stored ? 1u : 0u);
    app_send_msg(a, &msg);
}

void app_report_failsafe_events(app_t *a, uint32_t events)
{
    if (events == 0u) {
        return; /* the common case, every step */
    }
    if ((events & FS_EV_BOOT_CLEAR) != 0u) {
        app_statustext(a, MAV_SEVERITY_NOTICE, "sticks seen at neutral: motors enabled");
    }
    if ((events & FS_EV_LINK_LOST) != 0u) {
        app_statustext(a, MAV_SEVERITY_CRITICAL, "failsafe: joystick link lost, drive stopped");
    }
    if ((events & FS_EV_LINK_BACK) != 0u) {
        app_statustext(a, MAV_SEVERITY_NOTICE, "failsafe cleared: joystick link back");
    }
    if ((events & FS_EV_GCS_LOST) != 0u) {
        app_statustext(a, MAV_SEVERITY_WARNING, "ground station heartbeat lost");
    }
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        if ((events & FS_EV_STALL(k)) != 0u) {
            app_text_t t;
            fmt_str(app_text_wheel(&t, "pivot stall: wheel ", k), " steering motor off, clear to retry");
            app_text_send(a, MAV_SEVERITY_CRITICAL, &t);
        }
    }
}

void app_report_flag_changes(app_t *a, uint32_t flags)
{
    const uint32_t rising = flags & ~a->telemetry.last_flags;
    a->telemetry.last_flags = flags;
    if (rising == 0u) {
        return; /* the common case, every step */
    }
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        if ((rising & FLAG_POT_FAULT(k)) != 0u) {
            app_text_t t;
            fmt_t *f = app_text_wheel(&t, "pot fault: wheel ", k);
            fmt_str(f, " reads ");
            fmt_int(f, a->in.pot_counts[k]);
            fmt_str(f, ", pivot and drive stopped");
            app_text_send(a, MAV_SEVERITY_CRITICAL, &t);
        }
    }
    if ((rising & FLAG_CAN_LOSS) != 0u && a->fs.pot_seen) {
        app_statustext(a, MAV_SEVERITY_CRITICAL, "failsafe: CAN lost, all motors off");
    }
}

/* The one periodic schedule: due at now_us, the next time moves to the next
 * multiple of the period (so a late step does not shift the phase). */
static bool due(uint64_t *next_us, uint64_t now_us, uint64_t period_us)
{
    if (now_us < *next_us) {
        return false;
    }
    *next_us = now_us - (now_us % period_us) + period_us;
    return true;
}

void app_send_periodic(app_t *a, uint64_t now_us)
{
    app_telemetry_t *t = &a->telemetry;
    if (due(&t->next_hb_us, now_us, HEARTBEAT_US)) {
        app_send_heartbeat(a);
    }
    if (t->status_interval_us > 0 && due(&t->next_status_us, now_us, (uint64_t)t->status_interval_us)) {
        app_send_status(a);
    }
    if (due(&t->next_counters_us, now_us, COUNTERS_US)) {
        app_send_counters(a);
    }
}
