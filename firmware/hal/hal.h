/*
 * hal.h - the only seam between the portable core and the outside world.
 *
 * The core never reads a clock, opens a socket or touches a register: a port
 * (ports/posix = pivot-sitl, ports/stm32f4 = Cortex-M4) implements these
 * functions and feeds the core through app.h (bytes, frames, now_us).
 *
 * Every call that can fail returns 0 on success or a negative HAL_E* code.
 */
#ifndef PIVOT_HAL_H
#define PIVOT_HAL_H

#include <stdint.h>
#include <stddef.h>

#define HAL_OK 0
#define HAL_EIO (-1)      /* link or device failed */
#define HAL_EFULL (-2)    /* transmit buffer full: frame or bytes dropped */
#define HAL_ERANGE (-3)   /* offset or length outside the device */

/* MAVLink link: queue len bytes for every connected ground station.
 * HAL_EFULL when the port's buffer cannot take them (nothing is queued; the
 * app counts it in PIVOT_COUNTERS.mav_tx_dropped). */
int hal_mavlink_write(const uint8_t *buf, size_t len);

/* CAN: queue one classic frame, 11-bit id, dlc 0..8.
 * HAL_EFULL when the transmit queue is full (the frame is dropped; the app
 * counts it in PIVOT_COUNTERS.can_tx_dropped). */
int hal_can_send(uint16_t id, const uint8_t *data, uint8_t dlc);

/* Parameter storage: a region of HAL_STORAGE_SLOT_SIZE bytes per slot, two
 * slots. Erase sets a slot to 0xFF; write programs bytes of an erased slot
 * (flash semantics; a port on a file may allow more). */
#define HAL_STORAGE_SLOTS 2u
#define HAL_STORAGE_SLOT_SIZE 1024u
int hal_storage_read(uint32_t slot, uint32_t offset, void *buf, size_t len);
int hal_storage_erase(uint32_t slot);
int hal_storage_write(uint32_t slot, uint32_t offset, const void *buf, size_t len);

#endif
