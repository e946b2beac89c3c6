/* fuzz_common.h - invariants every fuzz target checks after each input. */
#ifndef PIVOT_FUZZ_COMMON_H
#define PIVOT_FUZZ_COMMON_H

#include <math.h>

#include "app.h"
#include "hal_stub.h"

/* After a step: every command finite and in [-1, 1], every setpoint inside the
 * soft limit (ARC_LIM_DEG <= 135). A violation aborts: libFuzzer reports it. */
static inline void fuzz_check_outputs(const app_t *a)
{
    const float lim = 135.0f * PIVOT_DEG2RAD + 1e-4f;
    for (int k = 0; k < PIVOT_WHEELS; k++) {
        const control_out_t *o = &a->out;
        if (!isfinite(o->steer_cmd[k]) || fabsf(o->steer_cmd[k]) > 1.0f ||
            !isfinite(o->drive_cmd[k]) || fabsf(o->drive_cmd[k]) > 1.0f ||
            !isfinite(o->setpoint_rad[k]) || fabsf(o->setpoint_rad[k]) > lim) {
            __builtin_trap();
        }
    }
}

#endif
