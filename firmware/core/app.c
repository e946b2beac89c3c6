#include "app.h"

#include <math.h>
#include <string.h>

#include "hal.h"
#include "fmt.h"
#include "pivot_can.h"
#include "pivot/mavlink.h"

#define NEAR_ZERO_AXIS 0.05f
#define HEARTBEAT_US 1000000u
#define COUNTERS_US 1000000u

/* ---- sending ------------------------------------------------------------ */

static void send_msg(const mavlink_message_t *msg)
{
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    const uint16_t n = mavlink_msg_to_send_buffer(buf, msg);
    (void)hal_mavlink_write(buf, n);
}

void app_statustext(app_t *a, uint8_t severity, const char *text)
{
    (void)a;
    mavlink_message_t msg;
    char t[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN];
    memset(t, 0, sizeof t);
    for (size_t i = 0; i < sizeof t && text[i] != '\0'; i++) {
        t[i] = text[i];
    }
    mavlink_msg_statustext_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg, severity, t, 0, 0);
    send_msg(&msg);
}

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

static void send_heartbeat(app_t *a)
{
    mavlink_message_t msg;
    mavlink_msg_heartbeat_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg,
                                    MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_GENERIC,
                                    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode(a),
                                    MAV_STATE_ACTIVE);
    send_msg(&msg);
}

static void send_status(app_t *a)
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
    send_msg(&msg);
}

static void send_counters(app_t *a)
{
    const app_counters_t *c = &a->counters;
    mavlink_message_t msg;
    mavlink_msg_pivot_counters_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg, a->now_us,
                                         c->mav_bad_crc, c->mav_rejected, c->mav_unsigned,
                                         c->can_bad_frame, c->can_frames_rx, c->axis_clamped,
                                         c->mav_msgs_rx, c->mav_seq_gaps);
    send_msg(&msg);
}

/* AUTOPILOT_VERSION: the version a bench profile checks before a board run. */
static void send_version(void)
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
    send_msg(&msg);
}

static void send_param(app_t *a, uint16_t i)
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
    send_msg(&msg);
}

static void send_ack(uint16_t command, uint8_t result, uint8_t sys, uint8_t comp)
{
    mavlink_message_t msg;
    mavlink_msg_command_ack_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg, command, result,
                                      0, 0, sys, comp);
    send_msg(&msg);
}

/* ---- init and params ---------------------------------------------------- */

void app_init(app_t *a, uint32_t rate_hz)
{
    memset(a, 0, sizeof *a);
    params_defaults(&a->params);
    control_init(&a->ctl, &a->params);
    a->rate_hz = rate_hz > 0u ? rate_hz : 200u;
    a->status_interval_us = APP_STATUS_DEFAULT_US;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        a->in.pot_counts[k] = (uint16_t)POT_CENTER_COUNTS;
    }
}

void app_set_time(app_t *a, uint64_t now_us)
{
    a->now_us = now_us;
}

static const char *param_error_text(int rc)
{
    switch (rc) {
    case PARAMS_ENAN:
        return "not a finite number";
    case PARAMS_ERANGE:
        return "out of range";
    case PARAMS_EINT:
        return "must be a whole number";
    default:
        return "unknown";
    }
}

/* STATUSTEXT holds 50 characters: the verdict first, the range in a second line. */
static void reject_param(app_t *a, const char *name, size_t name_len, const char *why, int index)
{
    char t[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1];
    fmt_t f;
    fmt_init(&f, t, sizeof t);
    fmt_strn(&f, name, name_len);
    fmt_str(&f, index >= 0 ? " rejected: " : ": ");
    fmt_str(&f, why);
    a->counters.mav_rejected++;
    app_statustext(a, MAV_SEVERITY_WARNING, t);
    if (index >= 0) {
        const param_def_t *d = params_def((uint16_t)index);
        const int dec = d->kind == PARAM_INT ? 0 : 3;
        fmt_init(&f, t, sizeof t);
        fmt_strn(&f, name, name_len);
        fmt_str(&f, " range ");
        fmt_float(&f, d->min, dec);
        fmt_str(&f, "..");
        fmt_float(&f, d->max, dec);
        app_statustext(a, MAV_SEVERITY_INFO, t);
    }
}

/* Set a param after the checks bounds alone cannot make. Returns params_set's
 * code, or PARAMS_ERANGE for a drive mode this build lacks. */
static int app_param_check(uint16_t i, float v)
{
    const param_def_t *d = params_def(i);
    if (d != NULL && strcmp(d->name, "DRV_MODE") == 0 && isfinite(v) &&
        !drive_mode_valid((uint8_t)v)) {
        return PARAMS_ERANGE;
    }
    if (d != NULL && strcmp(d->name, "DRV_LFT") == 0 && isfinite(v) && v > -0.5f && v < 0.5f) {
        return PARAMS_ERANGE;
    }
    return 0;
}

static int set_param(app_t *a, uint16_t i, float v)
{
    if (app_param_check(i, v) != 0) {
        return PARAMS_ERANGE;
    }
    const int rc = params_set(&a->params, i, v);
    if (rc == 0) {
        control_apply_params(&a->ctl, &a->params);
    }
    return rc;
}

/* ---- signing and faults -------------------------------------------------- */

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
    a->signing = true;
}

void app_clear_faults(app_t *a)
{
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        a->stalled[k] = false;
        a->stall_watch[k] = false;
    }
    app_statustext(a, MAV_SEVERITY_NOTICE, "faults cleared");
}

/* ---- parameter storage -------------------------------------------------- */

/* Storage behaviour (ArduPilot-like): a PARAM_SET that changes a value is
 * saved at once, before its PARAM_VALUE answer goes out, so an answered set
 * survives a power cut. MAV_CMD_PREFLIGHT_STORAGE param1 = 0 reloads the
 * stored set (RAM unchanged if storage holds no valid set), 1 saves. */

static void tell_param_fault(app_t *a)
{
    char t[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1];
    fmt_t f;
    fmt_init(&f, t, sizeof t);
    switch (a->param_fault_rc) {
    case STORAGE_EEMPTY:
        fmt_str(&f, "params: storage empty or corrupt, using defaults");
        break;
    case STORAGE_ETABLE:
        fmt_str(&f, "params: stored set of another table, defaults");
        break;
    case STORAGE_EVALUE: {
        const param_def_t *d = params_def((uint16_t)a->param_fault_index);
        fmt_str(&f, "params: stored ");
        fmt_str(&f, d != NULL ? d->name : "?");
        fmt_str(&f, " out of range, default");
        break;
    }
    default:
        fmt_str(&f, "params: storage failed (");
        fmt_str(&f, storage_error_text(a->param_fault_rc));
        fmt_str(&f, "), defaults");
        break;
    }
    app_statustext(a, MAV_SEVERITY_CRITICAL, t);
    a->param_fault_told = a->gcs_seen;
}

/* Bounds and app-level checks on a loaded set: a bad value -> its default. */
static int check_loaded(params_t *p, int rc, int *bad)
{
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        if (app_param_check(i, params_get(p, i)) != 0) {
            (void)params_set(p, i, params_def(i)->def);
            if (rc == STORAGE_OK) {
                *bad = (int)i;
                rc = STORAGE_EVALUE;
            }
        }
    }
    return rc;
}

int app_load_params(app_t *a)
{
    int bad = -1;
    int rc = storage_load(&storage_hal_io, &a->params, &a->storage, &bad);
    rc = check_loaded(&a->params, rc, &bad);
    a->param_fault = rc != STORAGE_OK;
    a->param_fault_rc = (int8_t)rc;
    a->param_fault_index = (int16_t)bad;
    control_init(&a->ctl, &a->params);
    if (a->param_fault) {
        tell_param_fault(a);
    }
    return rc;
}

static int save_params(app_t *a)
{
    const int rc = storage_save(&storage_hal_io, &a->params, &a->storage);
    if (rc != STORAGE_OK) {
        char t[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1];
        fmt_t f;
        fmt_init(&f, t, sizeof t);
        fmt_str(&f, "params: save failed: ");
        fmt_str(&f, storage_error_text(rc));
        app_statustext(a, MAV_SEVERITY_CRITICAL, t);
        a->param_fault = true;
        a->param_fault_rc = (int8_t)rc;
        a->param_fault_told = true;
    } else {
        a->param_fault = false; /* storage now holds what runs */
    }
    return rc;
}

static uint8_t storage_command(app_t *a, float action)
{
    if (cal_running(&a->cal)) {
        app_statustext(a, MAV_SEVERITY_WARNING, "PREFLIGHT_STORAGE rejected: calibrating");
        return MAV_RESULT_TEMPORARILY_REJECTED;
    }
    if (isfinite(action) && fabsf(action) < 0.5f) {
        params_t p;
        storage_state_t st;
        int bad = -1;
        int rc = storage_load(&storage_hal_io, &p, &st, &bad);
        if (rc == STORAGE_OK || rc == STORAGE_EVALUE) {
            rc = check_loaded(&p, rc, &bad);
            a->params = p;
            a->storage = st;
            control_apply_params(&a->ctl, &a->params);
            a->param_fault = rc != STORAGE_OK;
            a->param_fault_rc = (int8_t)rc;
            a->param_fault_index = (int16_t)bad;
            if (a->param_fault) {
                tell_param_fault(a);
                return MAV_RESULT_FAILED;
            }
            return MAV_RESULT_ACCEPTED;
        }
        char t[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1];
        fmt_t f;
        fmt_init(&f, t, sizeof t);
        fmt_str(&f, "params: reload failed: ");
        fmt_str(&f, storage_error_text(rc));
        app_statustext(a, MAV_SEVERITY_WARNING, t);
        return MAV_RESULT_FAILED;
    }
    if (isfinite(action) && fabsf(action - 1.0f) < 0.5f) {
        return save_params(a) == STORAGE_OK ? MAV_RESULT_ACCEPTED : MAV_RESULT_FAILED;
    }
    a->counters.mav_rejected++;
    app_statustext(a, MAV_SEVERITY_WARNING, "PREFLIGHT_STORAGE: param1 0 reloads, 1 saves");
    return MAV_RESULT_DENIED;
}

/* ---- pot-offset calibration --------------------------------------------- */

/* MAV_CMD_PREFLIGHT_CALIBRATION with param5 = 4 (the "simple" calibration
 * slot; all other params 0) runs it; all params 0 cancels a running one. */
#define CAL_CMD_PARAM5 4.0f

static void send_cal_result(app_t *a, int k, bool stored)
{
    const cal_wheel_t *w = &a->cal.wheel[k];
    mavlink_message_t msg;
    mavlink_msg_pivot_cal_result_pack_chan(APP_SYSID, APP_COMPID, MAVLINK_COMM_0, &msg,
                                           w->offset_counts, w->sigma_counts, w->noise_counts,
                                           (uint8_t)(k + 1), w->verdict, stored ? 1u : 0u);
    send_msg(&msg);
}

static void tell_cal_wheel(app_t *a, int k)
{
    const cal_wheel_t *w = &a->cal.wheel[k];
    char t[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1];
    fmt_t f;
    fmt_init(&f, t, sizeof t);
    fmt_str(&f, "cal wheel ");
    fmt_int(&f, k + 1);
    switch (w->verdict) {
    case CAL_OK:
        fmt_str(&f, " ok: ofs ");
        fmt_float(&f, w->offset_counts, 2);
        fmt_str(&f, "+-");
        fmt_float(&f, w->sigma_counts, 2);
        fmt_str(&f, ", noise ");
        fmt_float(&f, w->noise_counts, 2);
        break;
    case CAL_NOISY:
        fmt_str(&f, " too noisy: ");
        fmt_float(&f, w->noise_counts, 2);
        fmt_str(&f, " > CAL_NOISE_MAX ");
        fmt_float(&f, a->params.cal_noise_max, 1);
        break;
    case CAL_OFFSET_RANGE:
        fmt_str(&f, " ofs ");
        fmt_float(&f, w->offset_counts, 1);
        fmt_str(&f, " beyond POT_OFS_MAX ");
        fmt_float(&f, a->params.pot_ofs_max, 1);
        break;
    case CAL_REVERSED:
        fmt_str(&f, " reversed pot: counts rose ");
        fmt_float(&f, w->move_counts, 1);
        break;
    case CAL_NO_MOVE:
        fmt_str(&f, " did not move: change ");
        fmt_float(&f, w->move_counts, 1);
        break;
    default:
        fmt_str(&f, " pot fault: reads outside POT_MIN..MAX");
        break;
    }
    app_statustext(a, w->verdict == CAL_OK ? MAV_SEVERITY_INFO : MAV_SEVERITY_ERROR, t);
}

static void finish_calibration(app_t *a)
{
    const bool ok = cal_all_ok(&a->cal);
    bool stored = false;
    int rc = STORAGE_OK;
    if (ok) {
        static const char *const names[PIVOT_WHEELS] = {"POT1_OFS", "POT2_OFS", "POT3_OFS",
                                                        "POT4_OFS"};
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            const int i = params_find(names[k], 16u);
            if (i >= 0) {
                (void)params_set(&a->params, (uint16_t)i, a->cal.wheel[k].offset_counts);
            }
        }
        rc = save_params(a);
        stored = rc == STORAGE_OK;
    }
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        send_cal_result(a, k, stored);
        tell_cal_wheel(a, k);
    }
    if (ok) {
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            static const char *const names[PIVOT_WHEELS] = {"POT1_OFS", "POT2_OFS", "POT3_OFS",
                                                            "POT4_OFS"};
            const int i = params_find(names[k], 16u);
            if (i >= 0) {
                send_param(a, (uint16_t)i); /* ground stations see the new values */
            }
        }
    }
    app_statustext(a, stored ? MAV_SEVERITY_NOTICE : MAV_SEVERITY_ERROR,
                   stored ? "calibration done: offsets stored"
                          : (ok ? "calibration done: offsets NOT stored (save failed)"
                                : "calibration failed: nothing stored"));
    /* Restart the control from the new offsets. The wheels were straight and
     * the move went out and back: hold setpoint 0 (control_init zeroes it). */
    control_init(&a->ctl, &a->params);
    if (ok) {
        a->ctl.started = true;
        a->ctl.last_us = a->now_us;
    }
}

static uint8_t calibration_command(app_t *a, const mavlink_command_long_t *c)
{
    const float others[6] = {c->param1, c->param2, c->param3, c->param4, c->param6, c->param7};
    bool others_zero = true;
    for (int i = 0; i < 6; i++) {
        if (!isfinite(others[i]) || fabsf(others[i]) >= 0.5f) {
            others_zero = false;
        }
    }
    const bool p5_zero = isfinite(c->param5) && fabsf(c->param5) < 0.5f;
    const bool p5_pots = isfinite(c->param5) && fabsf(c->param5 - CAL_CMD_PARAM5) < 0.5f;
    if (others_zero && p5_zero) {
        if (cal_running(&a->cal)) {
            cal_abort(&a->cal);
            control_init(&a->ctl, &a->params);
            app_statustext(a, MAV_SEVERITY_WARNING, "calibration cancelled: nothing stored");
        }
        return MAV_RESULT_ACCEPTED;
    }
    if (!(others_zero && p5_pots)) {
        a->counters.mav_rejected++;
        app_statustext(a, MAV_SEVERITY_WARNING, "calibration: only param5=4 (pot offsets)");
        return MAV_RESULT_UNSUPPORTED;
    }
    if (cal_running(&a->cal)) {
        return MAV_RESULT_TEMPORARILY_REJECTED;
    }
    cal_start(&a->cal, &a->params, a->now_us);
    a->cal_phase_told = CAL_SETTLE;
    app_statustext(a, MAV_SEVERITY_NOTICE, "calibration: pot offsets, wheels straight");
    return MAV_RESULT_ACCEPTED;
}

/* One calibration step after control_step: override steering, hold drive. */
static void step_calibration(app_t *a, uint64_t now_us)
{
    if ((a->in.inhibit & FLAG_CAN_LOSS) != 0u) {
        cal_abort(&a->cal);
        control_init(&a->ctl, &a->params);
        app_statustext(a, MAV_SEVERITY_ERROR, "calibration aborted: CAN lost, nothing stored");
        return;
    }
    float steer[PIVOT_WHEELS];
    const bool done = cal_step(&a->cal, &a->params, a->in.pot_counts, a->in.pots_fresh, now_us,
                               steer);
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        const bool faulted = (a->out.flags & FLAG_POT_FAULT(k)) != 0u;
        a->out.steer_cmd[k] = faulted ? 0.0f : steer[k];
        a->out.drive_cmd[k] = 0.0f;
    }
    a->out.flags |= FLAG_CALIBRATING;
    if (a->cal.phase != a->cal_phase_told) {
        a->cal_phase_told = a->cal.phase;
        if (a->cal.phase == CAL_SAMPLE) {
            char t[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1];
            fmt_t f;
            fmt_init(&f, t, sizeof t);
            fmt_str(&f, "calibration: sampling pots for ");
            fmt_int(&f, (int32_t)(a->cal.sample_us / 1000u));
            fmt_str(&f, " ms");
            app_statustext(a, MAV_SEVERITY_INFO, t);
        } else if (a->cal.phase == CAL_MOVE_OUT) {
            app_statustext(a, MAV_SEVERITY_INFO, "calibration: polarity check (small move)");
        }
    }
    if (done) {
        finish_calibration(a);
    }
}

/* ---- MAVLink input ------------------------------------------------------ */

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
    if (mc.target != 0u && mc.target != APP_SYSID) {
        return;
    }
    /* MAVLink x = forward, y = right: the note's x = y, y = x. */
    a->in.js.x = axis_of(a, mc.y);
    a->in.js.y = axis_of(a, mc.x);
    a->in.js.r = axis_of(a, mc.r);
    a->manual_fresh = true;
}

static void on_command_long(app_t *a, const mavlink_message_t *msg)
{
    mavlink_command_long_t c;
    mavlink_msg_command_long_decode(msg, &c);
    if (c.target_system != 0u && c.target_system != APP_SYSID) {
        return;
    }
    uint8_t result = MAV_RESULT_UNSUPPORTED;
    switch (c.command) {
    case MAV_CMD_DO_SET_MODE: {
        const float mode = c.param2;
        const float orient = c.param3;
        const bool mode_ok = isfinite(mode) && mode >= 1.0f && mode <= 5.0f &&
                             (float)(int)mode >= mode && (float)(int)mode <= mode &&
                             drive_mode_valid((uint8_t)mode);
        const bool orient_keep = isfinite(orient) && fabsf(orient) < 0.5f;
        const bool orient_ok = orient_keep || (isfinite(orient) && orient >= 1.0f && orient <= 4.0f &&
                                               (float)(int)orient >= orient &&
                                               (float)(int)orient <= orient);
        if (mode_ok && orient_ok) {
            a->params.drive_mode = mode;
            if (!orient_keep) {
                a->params.orientation = orient;
            }
            control_apply_params(&a->ctl, &a->params);
            result = MAV_RESULT_ACCEPTED;
        } else {
            a->counters.mav_rejected++;
            app_statustext(a, MAV_SEVERITY_WARNING,
                           mode_ok ? "DO_SET_MODE rejected: orientation must be 1..4"
                                   : "DO_SET_MODE rejected: unknown drive mode");
            result = MAV_RESULT_DENIED;
        }
        break;
    }
    case MAV_CMD_SET_MESSAGE_INTERVAL: {
        const float id = c.param1;
        const float iv = c.param2;
        if (isfinite(id) && isfinite(iv) && (id > 54999.5f && id < 55000.5f)) {
            if (iv < -0.5f) {
                a->status_interval_us = -1;
            } else if (iv < 0.5f) {
                a->status_interval_us = APP_STATUS_DEFAULT_US;
            } else {
                a->status_interval_us = (int64_t)iv;
            }
            a->next_status_us = a->now_us;
            result = MAV_RESULT_ACCEPTED;
        } else {
            a->counters.mav_rejected++;
            result = MAV_RESULT_DENIED;
        }
        break;
    }
    case MAV_CMD_PIVOT_CLEAR_FAULTS:
        app_clear_faults(a);
        result = MAV_RESULT_ACCEPTED;
        break;
    case MAV_CMD_PREFLIGHT_STORAGE:
        result = storage_command(a, c.param1);
        break;
    case MAV_CMD_PREFLIGHT_CALIBRATION:
        result = calibration_command(a, &c);
        break;
    case MAV_CMD_REQUEST_MESSAGE:
        if (c.param1 > 54999.5f && c.param1 < 55000.5f) {
            send_status(a);
            result = MAV_RESULT_ACCEPTED;
        } else if (c.param1 > 55000.5f && c.param1 < 55001.5f) {
            send_counters(a);
            result = MAV_RESULT_ACCEPTED;
        } else if (c.param1 > -0.5f && c.param1 < 0.5f) {
            send_heartbeat(a);
            result = MAV_RESULT_ACCEPTED;
        } else if (c.param1 > 147.5f && c.param1 < 148.5f) {
            send_version();
            result = MAV_RESULT_ACCEPTED;
        }
        break;
    default:
        break;
    }
    send_ack(c.command, result, msg->sysid, msg->compid);
}

static void on_param_request_read(app_t *a, const mavlink_message_t *msg)
{
    mavlink_param_request_read_t r;
    mavlink_msg_param_request_read_decode(msg, &r);
    if (r.target_system != 0u && r.target_system != APP_SYSID) {
        return;
    }
    int i = r.param_index;
    if (i < 0) {
        i = params_find(r.param_id, sizeof r.param_id);
    }
    if (i < 0 || i >= (int)PARAM_COUNT) {
        reject_param(a, r.param_id, sizeof r.param_id, "unknown parameter", -1);
        return;
    }
    send_param(a, (uint16_t)i);
}

static void on_param_set(app_t *a, const mavlink_message_t *msg)
{
    mavlink_param_set_t s;
    mavlink_msg_param_set_decode(msg, &s);
    if (s.target_system != 0u && s.target_system != APP_SYSID) {
        return;
    }
    const int i = params_find(s.param_id, sizeof s.param_id);
    if (i < 0) {
        reject_param(a, s.param_id, sizeof s.param_id, "unknown parameter", -1);
        return;
    }
    const float before = params_get(&a->params, (uint16_t)i);
    const int rc = set_param(a, (uint16_t)i, s.param_value);
    if (rc != 0) {
        reject_param(a, s.param_id, sizeof s.param_id, param_error_text(rc), i);
    } else {
        const float after = params_get(&a->params, (uint16_t)i);
        if (memcmp(&before, &after, sizeof before) != 0 || a->param_fault || !a->storage.valid) {
            (void)save_params(a); /* saved before the answer: an answered set persists */
        }
    }
    send_param(a, (uint16_t)i);
}

static void handle_message(app_t *a, uint8_t chan, const mavlink_message_t *msg)
{
    a->counters.mav_msgs_rx++;
    if (a->seq_seen[chan] && (uint8_t)(a->last_seq[chan] + 1u) != msg->seq) {
        a->counters.mav_seq_gaps++;
    }
    a->last_seq[chan] = msg->seq;
    a->seq_seen[chan] = true;
    switch (msg->msgid) {
    case MAVLINK_MSG_ID_HEARTBEAT:
        if (msg->sysid != APP_SYSID) {
            a->gcs_fresh = true;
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
            send_param(a, i);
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

void app_on_mavlink_byte(app_t *a, uint8_t chan, uint8_t byte)
{
    if (chan >= APP_MAV_CHANNELS) {
        return;
    }
    mavlink_message_t msg;
    mavlink_status_t status;
    /* mavlink_frame_char, not mavlink_parse_char: the latter hides bad CRCs and
     * signatures (returns 0) and we count them. The reset below is parse_char's. */
    const uint8_t r = mavlink_frame_char(chan, byte, &msg, &status);
    if (r == MAVLINK_FRAMING_BAD_CRC || r == MAVLINK_FRAMING_BAD_SIGNATURE) {
        mavlink_message_t *rx = mavlink_get_channel_buffer(chan);
        mavlink_status_t *st = mavlink_get_channel_status(chan);
        _mav_parse_error(st);
        st->msg_received = MAVLINK_FRAMING_INCOMPLETE;
        st->parse_state = MAVLINK_PARSE_STATE_IDLE;
        if (byte == MAVLINK_STX) {
            st->parse_state = MAVLINK_PARSE_STATE_GOT_STX;
            rx->len = 0;
            mavlink_start_checksum(rx);
        }
    }
    if (r == MAVLINK_FRAMING_OK) {
        handle_message(a, chan, &msg);
    } else if (r == MAVLINK_FRAMING_BAD_CRC) {
        a->counters.mav_bad_crc++;
    } else if (r == MAVLINK_FRAMING_BAD_SIGNATURE) {
        /* ignored, counted; its sequence still counts for the lockstep sync */
        a->counters.mav_unsigned++;
        a->last_seq[chan] = msg.seq;
        a->seq_seen[chan] = true;
    }
}

/* ---- CAN input ---------------------------------------------------------- */

void app_on_can_frame(app_t *a, uint16_t id, const uint8_t *data, uint8_t dlc)
{
    switch (id) {
    case PIVOT_CAN_POT_FEEDBACK_FRAME_ID: {
        struct pivot_can_pot_feedback_t pf;
        if (dlc != PIVOT_CAN_POT_FEEDBACK_LENGTH || pivot_can_pot_feedback_unpack(&pf, data, dlc) != 0) {
            a->counters.can_bad_frame++;
            return;
        }
        const uint16_t c[PIVOT_WHEELS] = {pf.pot_1, pf.pot_2, pf.pot_3, pf.pot_4};
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            a->in.pot_counts[k] = c[k] > 1023u ? 1023u : c[k];
        }
        a->in.pots_fresh = true;
        break;
    }
    case PIVOT_CAN_SIM_TICK_FRAME_ID: {
        struct pivot_can_sim_tick_t t;
        if (dlc != PIVOT_CAN_SIM_TICK_LENGTH || pivot_can_sim_tick_unpack(&t, data, dlc) != 0) {
            a->counters.can_bad_frame++;
            return;
        }
        if (a->time_seen && t.sim_time_us < a->last_time32) {
            a->time_hi += 1ull << 32;
        }
        a->last_time32 = t.sim_time_us;
        a->time_seen = true;
        a->tick = t.tick;
        a->tick_mav_seq = t.mav_seq;
        a->tick_time_us = a->time_hi + t.sim_time_us;
        a->tick_pending = true;
        break;
    }
    default:
        a->counters.can_bad_frame++;
        return;
    }
    a->counters.can_frames_rx++;
}

bool app_tick_pending(const app_t *a)
{
    return a->tick_pending;
}

bool app_tick_ready(const app_t *a)
{
    return a->tick_pending && a->seq_seen[APP_MASTER_CHANNEL] &&
           a->last_seq[APP_MASTER_CHANNEL] == a->tick_mav_seq;
}

uint64_t app_tick_time_us(const app_t *a)
{
    return a->tick_time_us;
}

/* ---- the step ----------------------------------------------------------- */

static bool sticks_near_zero(const joystick_t *js)
{
    return fabsf(js->x) <= NEAR_ZERO_AXIS && fabsf(js->y) <= NEAR_ZERO_AXIS &&
           fabsf(js->r) <= NEAR_ZERO_AXIS;
}

static int16_t to_raw(float v)
{
    if (!isfinite(v)) {
        return 0;
    }
    const float s = v * 32767.0f;
    return (int16_t)(s > 32767.0f ? 32767.0f : (s < -32767.0f ? -32767.0f : roundf(s)));
}

static void send_commands(const control_out_t *o)
{
    uint8_t buf[8];
    struct pivot_can_steer_cmd_t s = {to_raw(o->steer_cmd[0]), to_raw(o->steer_cmd[1]),
                                      to_raw(o->steer_cmd[2]), to_raw(o->steer_cmd[3])};
    if (pivot_can_steer_cmd_pack(buf, &s, sizeof buf) == (int)PIVOT_CAN_STEER_CMD_LENGTH) {
        (void)hal_can_send(PIVOT_CAN_STEER_CMD_FRAME_ID, buf, PIVOT_CAN_STEER_CMD_LENGTH);
    }
    struct pivot_can_drive_cmd_t d = {to_raw(o->drive_cmd[0]), to_raw(o->drive_cmd[1]),
                                      to_raw(o->drive_cmd[2]), to_raw(o->drive_cmd[3])};
    if (pivot_can_drive_cmd_pack(buf, &d, sizeof buf) == (int)PIVOT_CAN_DRIVE_CMD_LENGTH) {
        (void)hal_can_send(PIVOT_CAN_DRIVE_CMD_FRAME_ID, buf, PIVOT_CAN_DRIVE_CMD_LENGTH);
    }
}

/* A pivot commanded hard for STALL_MS without moving 2 degrees has stalled:
 * its steering motor goes off until the fault is cleared. */
#define STALL_MOVE_RAD (2.0f * PIVOT_DEG2RAD)

static void watch_stalls(app_t *a)
{
    const params_t *p = &a->params;
    const uint64_t stall_us = (uint64_t)(uint32_t)p->stall_ms * 1000u; /* via u32: no soft-float f2ulz on the M4 */
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        /* the raw pot, not the estimate: did the pivot physically move? */
        const float est = control_pot_to_rad(p, k, a->in.pot_counts[k]);
        const bool pushing = fabsf(a->out.steer_cmd[k]) >= p->stall_cmd;
        if (a->stalled[k] || !pushing) {
            a->stall_watch[k] = false;
            continue;
        }
        if (!a->stall_watch[k] || fabsf(est - a->stall_ref_rad[k]) > STALL_MOVE_RAD) {
            a->stall_watch[k] = true; /* (re)start the window where the pivot is now */
            a->stall_since_us[k] = a->now_us;
            a->stall_ref_rad[k] = est;
            continue;
        }
        if (a->now_us - a->stall_since_us[k] >= stall_us) {
            a->stalled[k] = true;
            char t[51];
            fmt_t f;
            fmt_init(&f, t, sizeof t);
            fmt_str(&f, "pivot stall: wheel ");
            fmt_int(&f, k + 1);
            fmt_str(&f, " steering motor off, clear to retry");
            app_statustext(a, MAV_SEVERITY_CRITICAL, t);
        }
    }
}

static uint32_t failsafes(app_t *a)
{
    const params_t *p = &a->params;
    uint32_t inhibit = 0;
    if (a->manual_fresh) {
        a->manual_fresh = false;
        a->manual_seen = true;
        a->last_manual_us = a->now_us;
    }
    if (a->in.pots_fresh) {
        a->pot_seen = true;
        a->last_pot_us = a->now_us;
    }
    if (a->gcs_fresh) {
        a->gcs_fresh = false;
        a->gcs_seen = true;
        a->last_gcs_hb_us = a->now_us;
    }
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        if (a->stalled[k]) {
            inhibit |= FLAG_STALL(k);
        }
    }
    const uint64_t link_ms = (uint64_t)(uint32_t)p->fs_link_ms * 1000u;
    const bool stale = !a->manual_seen || (a->now_us - a->last_manual_us) > link_ms;
    if (stale) {
        if (a->manual_seen && !a->link_lost) {
            app_statustext(a, MAV_SEVERITY_CRITICAL, "failsafe: joystick link lost, drive stopped");
        }
        a->link_lost = a->manual_seen;
        inhibit |= FLAG_LINK_LOSS;
    } else if (a->link_lost) {
        a->link_lost = false;
        a->throttle_wait = true;
    }
    if (a->throttle_wait) {
        if (sticks_near_zero(&a->in.js)) {
            a->throttle_wait = false;
            app_statustext(a, MAV_SEVERITY_NOTICE, "failsafe cleared: joystick link back");
        } else {
            inhibit |= FLAG_THROTTLE_WAIT;
        }
    }
    const uint64_t can_ms = (uint64_t)(uint32_t)p->fs_can_ms * 1000u;
    if (!a->pot_seen || (a->now_us - a->last_pot_us) > can_ms) {
        inhibit |= FLAG_CAN_LOSS;
    }
    const uint64_t gcs_ms = (uint64_t)(uint32_t)p->fs_gcs_ms * 1000u;
    if (!a->gcs_seen || (a->now_us - a->last_gcs_hb_us) > gcs_ms) {
        inhibit |= FLAG_GCS_LOST;
        if (a->gcs_seen && !a->gcs_lost) {
            app_statustext(a, MAV_SEVERITY_WARNING, "ground station heartbeat lost");
        }
        a->gcs_lost = a->gcs_seen;
    } else {
        a->gcs_lost = false;
    }
    return inhibit;
}

static void report_flag_changes(app_t *a, uint32_t flags)
{
    const uint32_t rising = flags & ~a->last_flags;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        if ((rising & FLAG_POT_FAULT(k)) != 0u) {
            char t[51];
            fmt_t f;
            fmt_init(&f, t, sizeof t);
            fmt_str(&f, "pot fault: wheel ");
            fmt_int(&f, k + 1);
            fmt_str(&f, " reads ");
            fmt_int(&f, a->in.pot_counts[k]);
            fmt_str(&f, ", pivot and drive stopped");
            app_statustext(a, MAV_SEVERITY_CRITICAL, t);
        }
    }
    if ((rising & FLAG_CAN_LOSS) != 0u && a->pot_seen) {
        app_statustext(a, MAV_SEVERITY_CRITICAL, "failsafe: CAN lost, all motors off");
    }
    a->last_flags = flags;
}

void app_step(app_t *a, uint64_t now_us)
{
    a->now_us = now_us;
    a->tick_pending = false;
    if (a->steps == 0u) {
        app_statustext(a, MAV_SEVERITY_INFO, FIRMWARE_VERSION_STR " started");
    }
    a->in.inhibit = failsafes(a) | (a->param_fault ? FLAG_PARAM_FAULT : 0u);
    control_step(&a->ctl, &a->params, &a->in, now_us, &a->out);
    if (cal_running(&a->cal)) {
        step_calibration(a, now_us);
    }
    a->in.pots_fresh = false;
    if (a->param_fault && !a->param_fault_told && a->gcs_seen) {
        tell_param_fault(a); /* the boot-time text went out before anyone listened */
    }
    watch_stalls(a);
    a->steps++;
    send_commands(&a->out);
    report_flag_changes(a, a->out.flags);

    if (now_us >= a->next_hb_us) {
        send_heartbeat(a);
        a->next_hb_us = now_us - (now_us % HEARTBEAT_US) + HEARTBEAT_US;
    }
    if (a->status_interval_us > 0 && now_us >= a->next_status_us) {
        send_status(a);
        const uint64_t iv = (uint64_t)a->status_interval_us;
        a->next_status_us = now_us - (now_us % iv) + iv;
    }
    if (now_us >= a->next_counters_us) {
        send_counters(a);
        a->next_counters_us = now_us - (now_us % COUNTERS_US) + COUNTERS_US;
    }
}
