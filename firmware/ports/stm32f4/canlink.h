/*
 * canlink.h - the port's CAN link, one of two builds:
 *   canlink_uart.c  (default) classic frames in PCF framing (core/pcf.h) on
 *                   USART2: what QEMU runs, the same bytes as pivot-sitl's
 *                   CAN TCP link;
 *   canlink_bxcan.c (PIVOT_BXCAN=ON) the STM32's bxCAN controller CAN1 on
 *                   PB8 (RX) / PB9 (TX), 1 Mbit/s, for a board on a real bus.
 * hal_can_send() (main.c) queues through canlink_send().
 */
#ifndef PIVOT_CANLINK_H
#define PIVOT_CANLINK_H

#include <stdbool.h>
#include <stdint.h>

#include "pcf.h"

/* Bring the link up. Returns 0, or HAL_EIO when the controller did not
 * answer (bxCAN only; the link then stays down and every send fails). */
int canlink_init(void);

/* Queue one frame. 0, HAL_EFULL (no room: dropped) or HAL_ERANGE. */
int canlink_send(uint16_t id, const uint8_t *data, uint8_t dlc);

/* Next received frame into *f: true, or false when none is complete. */
bool canlink_recv(pcf_frame_t *f);
bool canlink_rx_empty(void);

/* Frames that failed their framing/CRC, or were lost to a full queue, since
 * the last call. */
uint32_t canlink_take_bad(void);

/* Push queued frames out: block == true waits until all are gone. */
void canlink_flush(bool block);

#endif
