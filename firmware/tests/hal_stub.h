#ifndef PIVOT_HAL_STUB_H
#define PIVOT_HAL_STUB_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hal.h"

typedef struct {
    uint16_t id;
    uint8_t dlc;
    uint8_t data[8];
} stub_can_frame_t;

extern uint8_t g_stub_mav[65536];
extern size_t g_stub_mav_len;
extern stub_can_frame_t g_stub_can[256];
extern size_t g_stub_can_count;
extern int g_stub_storage_fail; /* nonzero: every storage erase and write fails (HAL_EIO) */

void stub_reset(void);

/* How many STATUSTEXTs among the MAVLink output since g_stub_mav_len was cleared
 * are text (whole: true) or start with it. */
int stub_times_said(const char *text, bool whole);

#endif
