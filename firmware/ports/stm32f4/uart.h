/*
 * uart.h - interrupt-driven receive, polled transmit, for USART1 and USART2.
 *
 * Receive: the RXNE interrupt moves bytes into a ring. When the ring is full
 * the interrupt is masked and the byte stays in DR: under QEMU that holds the
 * rest in the host socket (no loss); on a board it shows as an overrun,
 * counted. uart_pop() unmasks it again.
 * Transmit: a ring drained by uart_tx_poll() (real time, never blocks) or
 * uart_tx_flush() (lockstep, blocks until all bytes are in the shift
 * register). A write that does not fit drains synchronously first: bytes
 * are never dropped, the caller waits at most len byte times.
 */
#ifndef PIVOT_UART_H
#define PIVOT_UART_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define UART_RX_CAP 256u /* power of two */
#define UART_TX_CAP 512u /* power of two */

typedef struct {
    uint32_t base;
    uint32_t irq;
    volatile uint8_t rx[UART_RX_CAP];
    volatile uint32_t rx_head; /* written by the interrupt */
    volatile uint32_t rx_tail; /* written by the main loop */
    volatile uint32_t rx_overruns;
    volatile bool rx_held;
    uint8_t tx[UART_TX_CAP];
    uint32_t tx_head;
    uint32_t tx_tail;
} uart_t;

extern uart_t g_uart_mav; /* USART1: MAVLink */
extern uart_t g_uart_can; /* USART2: CAN frames in PCF framing */

/* u is &g_uart_mav (USART1, PA9/PA10) or &g_uart_can (USART2, PA2/PA3):
 * clocks, pins (AF7), baud, receive interrupt. pclk_hz is the peripheral's
 * bus clock. Cannot fail. */
void uart_init(uart_t *u, uint32_t pclk_hz, uint32_t baud);

/* Next received byte into *b: true, or false when none is waiting. */
bool uart_pop(uart_t *u, uint8_t *b);
bool uart_rx_empty(const uart_t *u);

/* Queue len bytes (see above: never drops). */
void uart_write(uart_t *u, const uint8_t *p, size_t len);
void uart_tx_poll(uart_t *u);
void uart_tx_flush(uart_t *u);

/* The interrupt body (USARTn_IRQHandler calls it). */
void uart_isr(uart_t *u);

#endif
