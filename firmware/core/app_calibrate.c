/* app_calibrate.c - pot-offset calibration glue: the command, one step per
 * control step, the verdicts told and the offsets stored (calibrate.h). */
#include <math.h>

#include "app_internal.h"

/* MAV_CMD_PREFLIGHT_CALIBRATION with param5 = 4 (the "simple" calibration
 * slot; all other params 0) runs it; all params 0 cancels a running one. */
#define CAL_CMD_PARAM5 4.0f

/* The offset param of each wheel, in wheel order. */
static const uint16_t k_offset_param[PIVOT_WHEELS] = {PARAM_I_pot1_ofs, PARAM_I_pot2_ofs,
                                                      PARAM_I_pot3_ofs, PARAM_I_pot4_ofs};

/* "cal wheel K <verdict>: <detail>" */
static void tell_cal_wheel(app_t *a, int k)
{
    const cal_wheel_t *w = &a->cal.wheel[k];
    app_text_t t;
    fmt_t *f = app_text_wheel(&t, "cal wheel ", k);
    fmt_str(f, " ");
    fmt_str(f, cal_verdict_text(w->verdict));
    switch (w->verdict) {
    case CAL_OK:
        fmt_str(f, ": ofs ");
        fmt_float(f, w->offset_counts, 2);
        fmt_str(f, "+-");
        fmt_float(f, w->sigma_counts, 2);
        fmt_str(f, ", noise ");
        fmt_float(f, w->noise_counts, 2);
        break;
    case CAL_NOISY:
        fmt_str(f, ": ");
        fmt_float(f, w->noise_counts, 2);
        fmt_str(f, " > CAL_NOISE_MAX ");
        fmt_float(f, a->params.cal_noise_max, 1);
        break;
    case CAL_OFFSET_RANGE:
        fmt_str(f, ": ");
        fmt_float(f, w->offset_counts, 1);
        break;
    case CAL_REVERSED:
        fmt_str(f, ": counts rose ");
        fmt_float(f, w->move_counts, 1);
        break;
    case CAL_NO_MOVE:
        fmt_str(f, ": change ");
        fmt_float(f, w->move_counts, 1);
        break;
    default:
        fmt_str(f, ": reads outside POT_MIN..MAX");
        break;
    }
    app_text_send(a, w->verdict == CAL_OK ? MAV_SEVERITY_INFO : MAV_SEVERITY_ERROR, &t);
}

static void finish_calibration(app_t *a)
{
    const bool ok = cal_all_ok(&a->cal);
    bool stored = false;
    if (ok) {
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            (void)params_set(&a->params, k_offset_param[k], a->cal.wheel[k].offset_counts);
        }
        stored = app_save_params(a) == STORAGE_OK;
    }
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        app_send_cal_result(a, k, stored);
        tell_cal_wheel(a, k);
    }
    if (ok) {
        for (int k = 0; k < PIVOT_WHEELS; k++) {
            app_send_param(a, k_offset_param[k]); /* ground stations see the new values */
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

static bool near_zero(float v)
{
    return isfinite(v) && fabsf(v) < 0.5f;
}

uint8_t app_calibration_command(app_t *a, const mavlink_command_long_t *c)
{
    const bool others_zero = near_zero(c->param1) && near_zero(c->param2) &&
                             near_zero(c->param3) && near_zero(c->param4) &&
                             near_zero(c->param6) && near_zero(c->param7);
    const bool p5_pots = isfinite(c->param5) && fabsf(c->param5 - CAL_CMD_PARAM5) < 0.5f;
    if (others_zero && near_zero(c->param5)) {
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

static void tell_cal_phase(app_t *a)
{
    if (a->cal.phase == a->cal_phase_told) {
        return;
    }
    a->cal_phase_told = a->cal.phase;
    if (a->cal.phase == CAL_SAMPLE) {
        app_text_t t;
        fmt_t *f = app_text_begin(&t);
        fmt_str(f, "calibration: sampling pots for ");
        fmt_int(f, (int32_t)(a->cal.sample_us / 1000u));
        fmt_str(f, " ms");
        app_text_send(a, MAV_SEVERITY_INFO, &t);
    } else if (a->cal.phase == CAL_MOVE_OUT) {
        app_statustext(a, MAV_SEVERITY_INFO, "calibration: polarity check (small move)");
    }
}

void app_step_calibration(app_t *a, uint64_t now_us)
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
    tell_cal_phase(a);
    if (done) {
        finish_calibration(a);
    }
}
