/*
 * app_internal.h - what the app's files (app*.c) share. Private to the core:
 * no port and no test includes it; they use app.h.
 *
 *   app.c            init, time, CAN in, commands out, app_step
 *   app_telemetry.c  every message the app sends, the periodic schedule,
 *                    flag-change reports
 *   app_mavlink.c    MAVLink input, signing, one function per command
 *   app_params.c     param checks, set_param, storage glue
 *   app_calibrate.c  pot-offset calibration glue
 *   app_steertest.c  the steer test (check drive) glue
 *   failsafe.c       the failsafes (pure; failsafe.h)
 */
#ifndef PIVOT_APP_INTERNAL_H
#define PIVOT_APP_INTERNAL_H

#include <stdbool.h>
#include <stdint.h>

#include "app.h"
#include "fmt.h"
#include "mav.h"

#define APP_TEXT_LEN MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN

/* ---- app.c ---- */
/* A CAN frame out; one the HAL refuses is counted (can_tx_dropped). */
void app_can_send(app_t *a, uint16_t id, const uint8_t *buf, uint8_t dlc);

/* ---- app_telemetry.c ---- */
/* Every message goes out here; a failed hal_mavlink_write is counted. */
void app_send_msg(app_t *a, const mavlink_message_t *msg);

/* A STATUSTEXT built with fmt (50 characters, longer is cut):
 *     app_text_t t;
 *     fmt_t *f = app_text_begin(&t);
 *     fmt_str(f, "..."); ...
 *     app_text_send(a, MAV_SEVERITY_*, &t);
 * Fixed texts go straight to app_statustext(). */
typedef struct {
    fmt_t f;
    char buf[APP_TEXT_LEN + 1];
} app_text_t;
fmt_t *app_text_begin(app_text_t *t);
/* A text about wheel k (0-based): "<prefix>K" with K = k + 1. */
fmt_t *app_text_wheel(app_text_t *t, const char *prefix, int k);
void app_text_send(app_t *a, uint8_t severity, const app_text_t *t);

void app_send_heartbeat(app_t *a);
void app_send_status(app_t *a);
void app_send_counters(app_t *a);
void app_send_version(app_t *a);
void app_send_param(app_t *a, uint16_t i);
void app_send_ack(app_t *a, uint16_t command, uint8_t result, uint8_t sys, uint8_t comp);
void app_send_cal_result(app_t *a, int k, bool stored);
/* STATUSTEXT for the failsafe events of one update (FS_EV_*). */
void app_report_failsafe_events(app_t *a, uint32_t events);
/* STATUSTEXT for flags that rose since the last step (pot fault, CAN loss). */
void app_report_flag_changes(app_t *a, uint32_t flags);
/* HEARTBEAT, PIVOT_STATUS and PIVOT_COUNTERS when due at now_us. */
void app_send_periodic(app_t *a, uint64_t now_us);

/* ---- app_params.c ---- */
/* params_set after the checks bounds alone cannot make; applies to control. */
int app_set_param(app_t *a, uint16_t i, float v);
/* Save the running set; a failure is told and raises the param fault. */
int app_save_params(app_t *a);
/* MAV_CMD_PREFLIGHT_STORAGE: param1 0 reloads, 1 saves. */
uint8_t app_storage_command(app_t *a, float action);
/* STATUSTEXT of the param fault (and whether a ground station heard it). */
void app_tell_param_fault(app_t *a);
/* "NAME rejected: why" and, for a known param (index >= 0), its range. */
void app_reject_param(app_t *a, const char *name, size_t name_len, const char *why, int index);
const char *app_param_error_text(int rc);

/* ---- app_calibrate.c ---- */
uint8_t app_calibration_command(app_t *a, const mavlink_command_long_t *c);
/* One calibration step after control_step: override steering, hold drive.
 * Kept out of app_step (noinline): a rare path that would crowd the step's
 * registers when LTO inlines it (M4). */
__attribute__((noinline)) void app_step_calibration(app_t *a, uint64_t now_us);

/* ---- app_steertest.c ---- */
/* MAV_CMD_PIVOT_STEER_TEST (protocol/pivot.xml): start, replace or end a test. */
uint8_t app_steer_test_command(app_t *a, const mavlink_command_long_t *c);
/* Before control_step: end the test when its time is up, the sticks moved or a
 * calibration runs (a->in.test is what control_step applies). */
void app_steer_test_update(app_t *a, uint64_t now_us);

#endif
