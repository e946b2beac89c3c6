/* app_steertest.c - the steer test glue (MAV_CMD_PIVOT_STEER_TEST): the check
 * drive after a calibration, wheels off the ground. One pivot follows an angle
 * (closed loop) or an open-loop command, the others are limp, the drive is
 * held at 0 (control.h, steer_test_t). Each command replaces the last; a test
 * ends when its hold time runs out, on wheel 0, when the sticks move, or when
 * a calibration starts. */
#include <math.h>

#include "app_internal.h"

#define STEER_TEST_MAX_MS 10000.0f

static bool joystick_active(const app_t *a)
{
    return (a->in.inhibit & FLAG_LINK_LOSS) == 0u && a->fs.manual_seen;
}

static bool sticks_away(const app_t *a)
{
    return !failsafe_sticks_near_zero(&a->in.js);
}

static void end_test(app_t *a, const char *why)
{
    a->in.test.kind = STEER_TEST_OFF;
    if (why != NULL) {
        app_statustext(a, MAV_SEVERITY_INFO, why);
    }
}

static uint8_t reject(app_t *a, const char *why)
{
    a->counters.mav_rejected++;
    app_statustext(a, MAV_SEVERITY_WARNING, why);
    return MAV_RESULT_DENIED;
}

uint8_t app_steer_test_command(app_t *a, const mavlink_command_long_t *c)
{
    if (!(isfinite(c->param1) && isfinite(c->param2) && isfinite(c->param3) &&
          isfinite(c->param4))) {
        return reject(a, "steer test: params must be finite");
    }
    if (c->param1 > -0.5f && c->param1 < 0.5f) {
        if (a->in.test.kind != STEER_TEST_OFF) {
            end_test(a, "steer test ended");
        }
        return MAV_RESULT_ACCEPTED;
    }
    if (c->param1 < 0.5f || c->param1 > 4.5f) {
        return reject(a, "steer test: wheel must be 1..4 (0 ends)");
    }
    const bool open = c->param2 > 0.5f && c->param2 < 1.5f;
    if (!open && !(c->param2 > -0.5f && c->param2 < 0.5f)) {
        return reject(a, "steer test: param2 0 (angle) or 1 (command)");
    }
    if (open ? fabsf(c->param3) > 1.0f : fabsf(c->param3) > a->params.arc_lim_deg) {
        return reject(a, open ? "steer test: command beyond [-1, 1]"
                              : "steer test: angle beyond ARC_LIM_DEG");
    }
    if (c->param4 < 1.0f || c->param4 > STEER_TEST_MAX_MS) {
        return reject(a, "steer test: hold time 1..10000 ms");
    }
    if (cal_running(&a->cal)) {
        app_statustext(a, MAV_SEVERITY_WARNING, "steer test rejected: calibrating");
        return MAV_RESULT_TEMPORARILY_REJECTED;
    }
    if ((a->out.flags & (FLAG_POT_FAULT_ANY | FLAG_CAN_LOSS)) != 0u) {
        app_statustext(a, MAV_SEVERITY_WARNING, "steer test rejected: pot fault or CAN lost");
        return MAV_RESULT_TEMPORARILY_REJECTED;
    }
    if (joystick_active(a) && sticks_away(a)) {
        app_statustext(a, MAV_SEVERITY_WARNING, "steer test rejected: sticks not centred");
        return MAV_RESULT_TEMPORARILY_REJECTED;
    }
    steer_test_t *t = &a->in.test;
    t->kind = open ? STEER_TEST_OPEN : STEER_TEST_ANGLE;
    t->wheel = (uint8_t)(c->param1 - 0.5f); /* 1..4 -> 0..3 */
    t->angle_rad = open ? 0.0f : c->param3 * PIVOT_DEG2RAD;
    t->cmd = open ? c->param3 : 0.0f;
    a->steer_test_until_us = a->now_us + (uint64_t)(uint32_t)c->param4 * 1000u;
    return MAV_RESULT_ACCEPTED;
}

void app_steer_test_update(app_t *a, uint64_t now_us)
{
    if (a->in.test.kind == STEER_TEST_OFF) {
        return;
    }
    if (cal_running(&a->cal)) {
        end_test(a, "steer test ended: calibrating");
    } else if (now_us >= a->steer_test_until_us) {
        end_test(a, "steer test ended: hold time over");
    } else if (joystick_active(a) && sticks_away(a)) {
        end_test(a, "steer test ended: sticks moved");
    }
}
