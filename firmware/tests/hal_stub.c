/* hal_stub.c - the HAL for C unit tests: captures what the core sends. */
#include "hal_stub.h"
#include "mav.h"

#include <string.h>

uint8_t g_stub_mav[65536];
size_t g_stub_mav_len;
stub_can_frame_t g_stub_can[256];
size_t g_stub_can_count;
int g_stub_storage_fail;
static uint8_t g_store[HAL_STORAGE_SLOTS][HAL_STORAGE_SLOT_SIZE];

void stub_reset(void)
{
    g_stub_mav_len = 0;
    g_stub_can_count = 0;
    g_stub_storage_fail = 0;
}

int hal_mavlink_write(const uint8_t *buf, size_t len)
{
    if (g_stub_mav_len + len > sizeof g_stub_mav) {
        return HAL_EFULL;
    }
    memcpy(&g_stub_mav[g_stub_mav_len], buf, len);
    g_stub_mav_len += len;
    return HAL_OK;
}

int hal_can_send(uint16_t id, const uint8_t *data, uint8_t dlc)
{
    if (g_stub_can_count >= sizeof g_stub_can / sizeof g_stub_can[0]) {
        return HAL_EFULL;
    }
    stub_can_frame_t *f = &g_stub_can[g_stub_can_count++];
    f->id = id;
    f->dlc = dlc;
    memcpy(f->data, data, dlc);
    return HAL_OK;
}

int hal_storage_read(uint32_t slot, uint32_t offset, void *buf, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS || offset + len > HAL_STORAGE_SLOT_SIZE) {
        return HAL_ERANGE;
    }
    memcpy(buf, &g_store[slot][offset], len);
    return HAL_OK;
}

int hal_storage_erase(uint32_t slot)
{
    if (slot >= HAL_STORAGE_SLOTS) {
        return HAL_ERANGE;
    }
    if (g_stub_storage_fail) {
        return HAL_EIO;
    }
    memset(g_store[slot], 0xFF, HAL_STORAGE_SLOT_SIZE);
    return HAL_OK;
}

int hal_storage_write(uint32_t slot, uint32_t offset, const void *buf, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS || offset + len > HAL_STORAGE_SLOT_SIZE) {
        return HAL_ERANGE;
    }
    if (g_stub_storage_fail) {
        return HAL_EIO;
    }
    memcpy(&g_store[slot][offset], buf, len);
    return HAL_OK;
}

int stub_times_said(const char *text, bool whole)
{
    int n = 0;
    mavlink_status_t st, r;
    memset(&st, 0, sizeof st);
    mavlink_message_t rx, out;
    memset(&rx, 0, sizeof rx);
    for (size_t i = 0; i < g_stub_mav_len; i++) {
        if (mavlink_frame_char_buffer(&rx, &st, g_stub_mav[i], &out, &r) == MAVLINK_FRAMING_OK &&
            out.msgid == MAVLINK_MSG_ID_STATUSTEXT) {
            char got[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1];
            memset(got, 0, sizeof got);
            (void)mavlink_msg_statustext_get_text(&out, got);
            if (whole ? strcmp(got, text) == 0 : strncmp(got, text, strlen(text)) == 0) {
                n++;
            }
        }
    }
    return n;
}
