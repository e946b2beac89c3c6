/* app_params.c - the app's parameter checks, set_param and the storage glue.
 *
 * Storage behaviour (ArduPilot-like): a PARAM_SET that changes a value is
 * saved at once, before its PARAM_VALUE answer goes out, so an answered set
 * survives a power cut. MAV_CMD_PREFLIGHT_STORAGE param1 = 0 reloads the
 * stored set (RAM unchanged if storage holds no valid set), 1 saves. */
#include <math.h>

#include "app_internal.h"

const char *app_param_error_text(int rc)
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
void app_reject_param(app_t *a, const char *name, size_t name_len, const char *why, int index)
{
    app_text_t t;
    fmt_t *f = app_text_begin(&t);
    fmt_strn(f, name, name_len);
    fmt_str(f, index >= 0 ? " rejected: " : ": ");
    fmt_str(f, why);
    a->counters.mav_rejected++;
    app_text_send(a, MAV_SEVERITY_WARNING, &t);
    if (index >= 0) {
        const param_def_t *d = params_def((uint16_t)index);
        const int dec = d->kind == PARAM_INT ? 0 : 3;
        f = app_text_begin(&t);
        fmt_strn(f, name, name_len);
        fmt_str(f, " range ");
        fmt_float(f, d->min, dec);
        fmt_str(f, "..");
        fmt_float(f, d->max, dec);
        app_text_send(a, MAV_SEVERITY_INFO, &t);
    }
}

/* The checks bounds alone cannot make: 0, or PARAMS_ERANGE for a drive mode
 * this build lacks or an LFT that is neither -1 nor 1. */
static int param_check(uint16_t i, float v)
{
    if (!isfinite(v)) {
        return 0; /* params_set's own check */
    }
    if (i == PARAM_I_drive_mode && !drive_mode_valid((uint8_t)v)) {
        return PARAMS_ERANGE;
    }
    if (i == PARAM_I_lft && v > -0.5f && v < 0.5f) {
        return PARAMS_ERANGE;
    }
    return 0;
}

int app_set_param(app_t *a, uint16_t i, float v)
{
    if (param_check(i, v) != 0) {
        return PARAMS_ERANGE;
    }
    const int rc = params_set(&a->params, i, v);
    if (rc == 0) {
        control_apply_params(&a->ctl, &a->params);
    }
    return rc;
}

void app_tell_param_fault(app_t *a)
{
    app_text_t t;
    fmt_t *f = app_text_begin(&t);
    switch (a->store.fault_rc) {
    case STORAGE_EEMPTY:
        fmt_str(f, "params: storage empty or corrupt, using defaults");
        break;
    case STORAGE_ETABLE:
        fmt_str(f, "params: stored set of another table, defaults");
        break;
    case STORAGE_EVALUE: {
        const param_def_t *d = params_def((uint16_t)a->store.fault_index);
        fmt_str(f, "params: stored ");
        fmt_str(f, d != NULL ? d->name : "?");
        fmt_str(f, " out of range, default");
        break;
    }
    default:
        fmt_str(f, "params: storage failed (");
        fmt_str(f, storage_error_text(a->store.fault_rc));
        fmt_str(f, "), defaults");
        break;
    }
    app_text_send(a, MAV_SEVERITY_CRITICAL, &t);
    a->store.fault_told = a->fs.gcs_seen;
}

/* A loaded set (storage_load's rc and bad index) becomes the running one:
 * app-level checks (a bad value -> its default), the fault state, and the
 * fault told when there is one. Returns the final STORAGE_* code. */
static int apply_loaded(app_t *a, params_t *p, const storage_state_t *st, int rc, int bad)
{
    for (uint16_t i = 0; i < PARAM_COUNT; i++) {
        if (param_check(i, params_get(p, i)) != 0) {
            (void)params_set(p, i, params_def(i)->def);
            if (rc == STORAGE_OK) {
                bad = (int)i;
                rc = STORAGE_EVALUE;
            }
        }
    }
    a->params = *p;
    a->store.storage = *st;
    a->store.fault = rc != STORAGE_OK;
    a->store.fault_rc = (int8_t)rc;
    a->store.fault_index = (int16_t)bad;
    if (a->store.fault) {
        app_tell_param_fault(a);
    }
    return rc;
}

int app_load_params(app_t *a)
{
    params_t p;
    storage_state_t st;
    int bad = -1;
    int rc = storage_load(&storage_hal_io, &p, &st, &bad);
    rc = apply_loaded(a, &p, &st, rc, bad);
    control_init(&a->ctl, &a->params);
    return rc;
}

int app_save_params(app_t *a)
{
    const int rc = storage_save(&storage_hal_io, &a->params, &a->store.storage);
    if (rc != STORAGE_OK) {
        app_text_t t;
        fmt_t *f = app_text_begin(&t);
        fmt_str(f, "params: save failed: ");
        fmt_str(f, storage_error_text(rc));
        app_text_send(a, MAV_SEVERITY_CRITICAL, &t);
        a->store.fault = true;
        a->store.fault_rc = (int8_t)rc;
        a->store.fault_told = true;
    } else {
        a->store.fault = false; /* storage now holds what runs */
    }
    return rc;
}

static uint8_t reload_params(app_t *a)
{
    params_t p;
    storage_state_t st;
    int bad = -1;
    const int rc = storage_load(&storage_hal_io, &p, &st, &bad);
    if (rc != STORAGE_OK && rc != STORAGE_EVALUE) {
        app_text_t t;
        fmt_t *f = app_text_begin(&t);
        fmt_str(f, "params: reload failed: ");
        fmt_str(f, storage_error_text(rc));
        app_text_send(a, MAV_SEVERITY_WARNING, &t);
        return MAV_RESULT_FAILED;
    }
    const int final_rc = apply_loaded(a, &p, &st, rc, bad);
    control_apply_params(&a->ctl, &a->params);
    return final_rc == STORAGE_OK ? MAV_RESULT_ACCEPTED : MAV_RESULT_FAILED;
}

uint8_t app_storage_command(app_t *a, float action)
{
    if (cal_running(&a->cal)) {
        app_statustext(a, MAV_SEVERITY_WARNING, "PREFLIGHT_STORAGE rejected: calibrating");
        return MAV_RESULT_TEMPORARILY_REJECTED;
    }
    if (isfinite(action) && fabsf(action) < 0.5f) {
        return reload_params(a);
    }
    if (isfinite(action) && fabsf(action - 1.0f) < 0.5f) {
        return app_save_params(a) == STORAGE_OK ? MAV_RESULT_ACCEPTED : MAV_RESULT_FAILED;
    }
    a->counters.mav_rejected++;
    app_statustext(a, MAV_SEVERITY_WARNING, "PREFLIGHT_STORAGE: param1 0 reloads, 1 saves");
    return MAV_RESULT_DENIED;
}
