#include "pcf.h"

#include <string.h>

uint8_t pcf_crc8(const uint8_t *p, size_t n)
{
    uint8_t crc = 0;
    for (size_t i = 0; i < n; i++) {
        crc ^= p[i];
        for (int b = 0; b < 8; b++) {
            const unsigned shifted = (unsigned)crc << 1;
            crc = (uint8_t)(((crc & 0x80u) != 0u) ? (shifted ^ 0x07u) : shifted);
        }
    }
    return crc;
}

size_t pcf_encode(uint16_t id, const uint8_t *data, uint8_t dlc, uint8_t *out)
{
    if (id > 0x7FFu || dlc > 8u) {
        return 0;
    }
    const uint16_t hdr = (uint16_t)(id | ((uint16_t)dlc << 11));
    out[0] = PCF_SYNC;
    out[1] = (uint8_t)(hdr & 0xFFu);
    out[2] = (uint8_t)(hdr >> 8);
    if (dlc > 0u) {
        memcpy(&out[3], data, dlc);
    }
    out[3u + dlc] = pcf_crc8(&out[1], 2u + (size_t)dlc);
    return 4u + (size_t)dlc;
}

void pcf_decoder_init(pcf_decoder_t *d)
{
    d->len = 0;
    d->bad_frames = 0;
}

/* Drop the first byte of the buffer and rescan for a sync byte. Bounded by
 * the buffer length. */
static void resync(pcf_decoder_t *d)
{
    d->bad_frames++;
    uint8_t i = 1;
    while (i < d->len && d->buf[i] != PCF_SYNC) {
        i++;
    }
    const uint8_t keep = (uint8_t)(d->len - i);
    memmove(d->buf, &d->buf[i], keep);
    d->len = keep;
}

/* Try to complete a frame from the buffer: 1 frame, 0 need more, -1 bad. */
static int try_frame(pcf_decoder_t *d, pcf_frame_t *f)
{
    if (d->len < 3u) {
        return 0;
    }
    const uint16_t hdr = (uint16_t)(d->buf[1] | ((uint16_t)d->buf[2] << 8));
    const uint8_t dlc = (uint8_t)((hdr >> 11) & 0x0Fu);
    if ((hdr & 0x8000u) != 0u || dlc > 8u) {
        return -1;
    }
    if (d->len < (uint8_t)(4u + dlc)) {
        return 0;
    }
    if (pcf_crc8(&d->buf[1], 2u + (size_t)dlc) != d->buf[3u + dlc]) {
        return -1;
    }
    f->id = (uint16_t)(hdr & 0x7FFu);
    f->dlc = dlc;
    memcpy(f->data, &d->buf[3], dlc);
    d->len = 0;
    return 1;
}

int pcf_feed(pcf_decoder_t *d, uint8_t byte, pcf_frame_t *f)
{
    if (d->len == 0u && byte != PCF_SYNC) {
        d->bad_frames++;
        return 0;
    }
    d->buf[d->len++] = byte;
    /* bounded: each pass removes at least one byte */
    for (int guard = 0; guard < (int)PCF_MAX_FRAME; guard++) {
        const int r = try_frame(d, f);
        if (r >= 0) {
            return r;
        }
        resync(d);
        if (d->len == 0u) {
            return 0;
        }
    }
    return 0;
}
