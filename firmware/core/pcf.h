/*
 * pcf.h - compact CAN framing over a byte stream (SITL TCP, QEMU UART).
 *
 * Frame: 0xA5, u16 LE header (bits 0-10 id, 11-14 dlc, 15 zero), dlc data
 * bytes, CRC-8 (poly 0x07, init 0) over header and data. See docs/internals.md.
 */
#ifndef PIVOT_PCF_H
#define PIVOT_PCF_H

#include <stddef.h>
#include <stdint.h>

#define PCF_SYNC 0xA5u
#define PCF_MAX_FRAME 12u

typedef struct {
    uint8_t buf[PCF_MAX_FRAME];
    uint8_t len;
    uint32_t bad_frames; /* resyncs: bad header or CRC */
} pcf_decoder_t;

typedef struct {
    uint16_t id;
    uint8_t dlc;
    uint8_t data[8];
} pcf_frame_t;

uint8_t pcf_crc8(const uint8_t *p, size_t n);

/* Encode one frame into out (>= PCF_MAX_FRAME bytes). Returns its length,
 * or 0 when id > 0x7FF or dlc > 8 (nothing written). */
size_t pcf_encode(uint16_t id, const uint8_t *data, uint8_t dlc, uint8_t *out);

void pcf_decoder_init(pcf_decoder_t *d);

/* Feed one byte. Returns 1 and fills *f when a frame completed, else 0.
 * Bad frames are counted in d->bad_frames and resynchronised on. */
int pcf_feed(pcf_decoder_t *d, uint8_t byte, pcf_frame_t *f);

#endif
