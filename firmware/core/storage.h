/*
 * storage.h - parameters that survive power loss: two slots written
 * alternately, each a complete, self-checking copy of the parameter table.
 *
 * Slot layout (little-endian, HAL_STORAGE_SLOT_SIZE bytes each):
 *
 *   offset  size  field
 *   0       4     magic   STORAGE_MAGIC, the commit word: programmed last
 *   4       2     version STORAGE_VERSION (layout of this header)
 *   6       2     count   number of values (PARAM_COUNT of the writer)
 *   8       4     seq     sequence number, +1 per save (serial arithmetic)
 *   12      4     table   CRC-32 of the parameter names in table order
 *   16      4     crc     CRC-32 of bytes 4..15 and of the values
 *   20      4*n   values  float32, in PARAM_LIST order
 *
 * A save goes to the slot that does not hold the newest valid set: erase it,
 * program the values, then bytes 4..19, then the magic. Power lost anywhere
 * in that sequence leaves the target slot without a valid magic or with a
 * CRC that does not match, so a load still finds the previous set in the
 * other slot. A load takes the valid slot with the highest sequence number.
 *
 * CRC-32 is the IEEE 802.3 one (reflected, poly 0xEDB88320, init and xorout
 * 0xFFFFFFFF; "123456789" -> 0xCBF43926), as zlib.crc32 computes it.
 *
 * The I/O goes through a storage_io_t: storage_hal_io is the HAL's; a test
 * may pass its own (power cut at a chosen byte).
 */
#ifndef PIVOT_STORAGE_H
#define PIVOT_STORAGE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hal.h"
#include "params.h"

#define STORAGE_MAGIC 0x4D505650u /* "PVPM" as bytes */
#define STORAGE_VERSION 1u
#define STORAGE_HEADER_SIZE 20u

#if STORAGE_HEADER_SIZE + 4u * 64u > HAL_STORAGE_SLOT_SIZE
#error "a storage slot cannot hold the header and 64 params"
#endif
#if HAL_STORAGE_SLOTS != 2u
#error "storage.c alternates between exactly two slots"
#endif

typedef struct {
    int (*read)(uint32_t slot, uint32_t offset, void *buf, size_t len);
    int (*erase)(uint32_t slot);
    int (*write)(uint32_t slot, uint32_t offset, const void *buf, size_t len);
} storage_io_t;

extern const storage_io_t storage_hal_io;

/* What storage holds: kept by the caller between load and save. */
typedef struct {
    bool valid;     /* a valid set was found (or saved) */
    uint8_t slot;   /* the slot of the newest valid set */
    uint32_t seq;   /* its sequence number */
    uint8_t slots_valid; /* bit k: slot k held a valid set at the last load */
} storage_state_t;

/* Result of a load: which values came from storage. */
#define STORAGE_OK 0
#define STORAGE_EEMPTY (-1)   /* no slot holds a valid set (erased or corrupt) */
#define STORAGE_ETABLE (-2)   /* a valid set, but of another parameter table */
#define STORAGE_EIO (-3)      /* the device failed */
#define STORAGE_EVERIFY (-4)  /* save: the read-back does not match */
#define STORAGE_EVALUE (-5)   /* load: set found, but a value is out of bounds */

/* CRC-32 (IEEE) of n bytes, continuing from crc (start with 0). */
uint32_t storage_crc32(uint32_t crc, const void *data, size_t n);

/* CRC-32 of the parameter names in table order (the "table" field). */
uint32_t storage_table_id(void);

/* Load the newest valid set into *p.
 * Returns STORAGE_OK; STORAGE_EEMPTY, STORAGE_ETABLE or STORAGE_EIO with *p
 * set to defaults; STORAGE_EVALUE with *p loaded except the values outside
 * their bounds, which are set to their default (*bad_index = the first such
 * param, else -1). *st describes the slots either way. */
int storage_load(const storage_io_t *io, params_t *p, storage_state_t *st, int *bad_index);

/* Save *p into the older slot and read it back. On success *st points at the
 * new slot. Returns STORAGE_OK, STORAGE_EIO or STORAGE_EVERIFY; on an error
 * *st is unchanged (the previous set is still the newest valid one).
 * Cost: one slot erase and ~PARAM_COUNT*4+20 bytes programmed and read. */
int storage_save(const storage_io_t *io, const params_t *p, storage_state_t *st);

/* Short text for a STORAGE_E* code (for STATUSTEXT). */
const char *storage_error_text(int rc);

#endif
