/* app.c - the application: init, time, CAN in, commands out, and the step.
 * The other jobs live beside it (app_internal.h has the map). */
#include <math.h>
#include <string.h>

#include "app_internal.h"
#include "hal.h"
#include "pivot_can.h"

/* ---- init and time ------------------------------------------------------- */

void app_init(app_t *a, uint32_t rate_hz)
{
    memset(a, 0, sizeof *a);
    params_defaults(&a->params);
    control_init(&a->ctl, &a->params);
    failsafe_init(&a->fs);
    a->rate_hz = rate_hz > 0u ? rate_hz : 200u;
    a->telemetry.status_interval_us = APP_STATUS_DEFAULT_US;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        a->in.pot_counts[k] = (uint16_t)POT_CENTER_COUNTS;
    }
}

void app_set_time(app_t *a, uint64_t now_us)
{
    a->now_us = now_us;
}

bool app_realtime_due(app_t *a, uint64_t now_us)
{
    app_realtime_t *rt = &a->realtime;
    a->lockstep.pending = false; /* no plant clock in real time */
    a->now_us = now_us;
    if (now_us < rt->next_step_us) {
        return false;
    }
    const uint64_t period_us = 1000000u / a->rate_hz;
    rt->next_step_us += period_us;
    if (rt->next_step_us + 10u * period_us < now_us) {
        rt->next_step_us = now_us + period_us; /* fell far behind: skip, don't burst */
    }
    return true;
}

uint64_t app_realtime_wait_us(const app_t *a, uint64_t now_us)
{
    return a->realtime.next_step_us > now_us ? a->realtime.next_step_us - now_us : 0u;
}

void app_clear_faults(app_t *a)
{
    failsafe_clear_stalls(&a->fs);
    app_statustext(a, MAV_SEVERITY_NOTICE, "faults cleared");
}

void app_count_can_bad(app_t *a, uint32_t n)
{
    a->counters.can_bad_frame += n;
}

void app_count_can_tx_dropped(app_t *a, uint32_t n)
{
    a->counters.can_tx_dropped += n;
}

/* ---- CAN in -------------------------------------------------------------- */

#define POT_SIGNAL_MAX 1023u /* pivot.dbc: POT_1..4 [0|1023] */

static bool on_pot_feedback(app_t *a, const uint8_t *data, uint8_t dlc)
{
    struct pivot_can_pot_feedback_t pf;
    if (dlc != PIVOT_CAN_POT_FEEDBACK_LENGTH || pivot_can_pot_feedback_unpack(&pf, data, dlc) != 0) {
        return false;
    }
    const uint16_t c[PIVOT_WHEELS] = {pf.pot_1, pf.pot_2, pf.pot_3, pf.pot_4};
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        if (c[k] > POT_SIGNAL_MAX) {
            return false; /* a signal outside its DBC range: a corrupt frame, none of it used */
        }
    }
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        a->in.pot_counts[k] = c[k];
    }
    a->in.pots_fresh = true;
    return true;
}

static bool on_sim_tick(app_t *a, const uint8_t *data, uint8_t dlc)
{
    struct pivot_can_sim_tick_t t;
    if (dlc != PIVOT_CAN_SIM_TICK_LENGTH || pivot_can_sim_tick_unpack(&t, data, dlc) != 0) {
        return false;
    }
    app_lockstep_t *l = &a->lockstep;
    if (l->time_seen && t.sim_time_us < l->last_time32) {
        l->time_hi += 1ull << 32;
    }
    l->last_time32 = t.sim_time_us;
    l->time_seen = true;
    l->tick = t.tick;
    l->mav_seq = t.mav_seq;
    l->time_us = l->time_hi + t.sim_time_us;
    l->pending = true;
    return true;
}

void app_on_can_frame(app_t *a, uint16_t id, const uint8_t *data, uint8_t dlc)
{
    bool ok = false;
    if (id == PIVOT_CAN_POT_FEEDBACK_FRAME_ID) {
        ok = on_pot_feedback(a, data, dlc);
    } else if (id == PIVOT_CAN_SIM_TICK_FRAME_ID) {
        ok = on_sim_tick(a, data, dlc);
    }
    if (ok) {
        a->counters.can_frames_rx++;
    } else {
        a->counters.can_bad_frame++;
    }
}

bool app_tick_pending(const app_t *a)
{
    return a->lockstep.pending;
}

bool app_tick_ready(const app_t *a)
{
    return a->lockstep.pending && a->links.seq_seen[APP_MASTER_CHANNEL] &&
           a->links.last_seq[APP_MASTER_CHANNEL] == a->lockstep.mav_seq;
}

uint64_t app_tick_time_us(const app_t *a)
{
    return a->lockstep.time_us;
}

/* ---- commands out ---------------------------------------------------------- */

static int16_t to_raw(float v)
{
    if (!isfinite(v)) {
        return 0;
    }
    const float s = v * 32767.0f;
    return (int16_t)(s > 32767.0f ? 32767.0f : (s < -32767.0f ? -32767.0f : roundf(s)));
}

/* A frame the HAL refuses (HAL_EFULL: no mailbox, no room) is counted. */
void app_can_send(app_t *a, uint16_t id, const uint8_t *buf, uint8_t dlc)
{
    if (hal_can_send(id, buf, dlc) != HAL_OK) {
        a->counters.can_tx_dropped++;
    }
}

static void send_commands(app_t *a)
{
    const control_out_t *o = &a->out;
    uint8_t buf[8];
    struct pivot_can_steer_cmd_t s = {to_raw(o->steer_cmd[0]), to_raw(o->steer_cmd[1]),
                                      to_raw(o->steer_cmd[2]), to_raw(o->steer_cmd[3])};
    if (pivot_can_steer_cmd_pack(buf, &s, sizeof buf) == (int)PIVOT_CAN_STEER_CMD_LENGTH) {
        app_can_send(a, PIVOT_CAN_STEER_CMD_FRAME_ID, buf, PIVOT_CAN_STEER_CMD_LENGTH);
    }
    struct pivot_can_drive_cmd_t d = {to_raw(o->drive_cmd[0]), to_raw(o->drive_cmd[1]),
                                      to_raw(o->drive_cmd[2]), to_raw(o->drive_cmd[3])};
    if (pivot_can_drive_cmd_pack(buf, &d, sizeof buf) == (int)PIVOT_CAN_DRIVE_CMD_LENGTH) {
        app_can_send(a, PIVOT_CAN_DRIVE_CMD_FRAME_ID, buf, PIVOT_CAN_DRIVE_CMD_LENGTH);
    }
}

/* ---- the step ---------------------------------------------------------------- */

/* The failsafes on what arrived since the last step: the inhibit flags. */
static uint32_t failsafes(app_t *a)
{
    const failsafe_in_t fin = {a->links.manual_fresh, a->links.manual_neutral,
                               a->in.pots_fresh, a->links.gcs_fresh, &a->in.js};
    a->links.manual_fresh = false;
    a->links.manual_neutral = false;
    a->links.gcs_fresh = false;
    uint32_t events = 0u;
    const uint32_t inhibit = failsafe_update(&a->fs, &a->params, &fin, a->now_us, &events);
    app_report_failsafe_events(a, events);
    return inhibit | (a->store.fault ? FLAG_PARAM_FAULT : 0u);
}

static void watch_stalls(app_t *a)
{
    uint32_t events = 0u;
    failsafe_watch_stalls(&a->fs, &a->params, a->in.pot_counts, a->out.steer_cmd, a->now_us,
                          &events);
    app_report_failsafe_events(a, events);
}

void app_step(app_t *a, uint64_t now_us)
{
    a->now_us = now_us;
    a->lockstep.pending = false;
    if (a->steps == 0u) {
        app_statustext(a, MAV_SEVERITY_INFO, FIRMWARE_VERSION_STR " started");
    }
    a->in.inhibit = failsafes(a);
    app_steer_test_update(a, now_us);
    control_step(&a->ctl, &a->params, &a->in, now_us, &a->out);
    if (cal_running(&a->cal)) {
        app_step_calibration(a, now_us);
    }
    a->in.pots_fresh = false;
    if (a->store.fault && !a->store.fault_told && a->fs.gcs_seen) {
        app_tell_param_fault(a); /* the boot-time text went out before anyone listened */
    }
    watch_stalls(a);
    a->steps++;
    send_commands(a);
    app_report_flag_changes(a, a->out.flags);
    app_send_periodic(a, now_us);
}
