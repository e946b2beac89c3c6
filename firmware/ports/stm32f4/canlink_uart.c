/* canlink_uart.c - CAN frames in PCF framing on USART2 (see canlink.h). */
#include "canlink.h"

#include "hal.h"
#include "uart.h"

#define CAN_UART_BAUD 921600u
#define APB1_HZ 42000000u

static pcf_decoder_t g_pcf;
static uint32_t g_overruns_seen;

int canlink_init(void)
{
    pcf_decoder_init(&g_pcf);
    uart_init(&g_uart_can, APB1_HZ, CAN_UART_BAUD);
    return HAL_OK;
}

int canlink_send(uint16_t id, const uint8_t *data, uint8_t dlc)
{
    uint8_t buf[PCF_MAX_FRAME];
    const size_t n = pcf_encode(id, data, dlc, buf);
    if (n == 0u) {
        return HAL_ERANGE;
    }
    uart_write(&g_uart_can, buf, n);
    return HAL_OK;
}

bool canlink_recv(pcf_frame_t *f)
{
    uint8_t b;
    /* bounded by the receive ring */
    while (uart_pop(&g_uart_can, &b)) {
        if (pcf_feed(&g_pcf, b, f) == 1) {
            return true;
        }
    }
    return false;
}

bool canlink_rx_empty(void)
{
    return uart_rx_empty(&g_uart_can);
}

uint32_t canlink_take_bad(void)
{
    const uint32_t overruns = g_uart_can.rx_overruns;
    const uint32_t n = g_pcf.bad_frames + (overruns - g_overruns_seen);
    g_pcf.bad_frames = 0u;
    g_overruns_seen = overruns;
    return n;
}

void canlink_flush(bool block)
{
    if (block) {
        uart_tx_flush(&g_uart_can);
    } else {
        uart_tx_poll(&g_uart_can);
    }
}
