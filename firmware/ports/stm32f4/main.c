/*
 * main.c - pivot firmware on the STM32F405 (Cortex-M4F), the same core as
 * pivot-sitl behind the same HAL.
 *
 * Links: USART1 = MAVLink (one ground station, channel 0); the CAN link is
 * USART2 carrying PCF frames (default; what QEMU netduinoplus2 runs) or the
 * bxCAN controller (PIVOT_BXCAN=ON), see canlink.h.
 *
 * Lockstep (boot configuration from the rig, boot.h), exactly as
 * ports/posix/main.c: CAN frames are fed until a SIM_TICK is pending; then
 * only MAVLink is read until app_tick_ready(); app_step(app_tick_time_us());
 * MAVLink then CAN written out completely. Real time (a board): the step
 * runs every 1/rate_hz on SysTick time, CAN frames are fed as they come and
 * nothing ever blocks on a link.
 * Between events the core sleeps (WFI): the UART and SysTick interrupts
 * wake it, which also keeps QEMU from spinning a host core.
 */
#include <stdbool.h>
#include <stdint.h>

#include "app.h"
#include "boot.h"
#include "canlink.h"
#include "fmt.h"
#include "hal.h"
#include "pivot/mavlink.h"
#include "stm32f4.h"
#include "uart.h"

#define MAV_UART_BAUD 921600u
#define APB2_HZ 84000000u
#define MAV_CHAN 0u

#if APP_MAV_CHANNELS < 1
#error "the port needs at least one MAVLink channel"
#endif

static app_t g_app;

/* ---- HAL ---------------------------------------------------------------- */

int hal_mavlink_write(const uint8_t *buf, size_t len)
{
    uart_write(&g_uart_mav, buf, len);
    return HAL_OK;
}

int hal_can_send(uint16_t id, const uint8_t *data, uint8_t dlc)
{
    return canlink_send(id, data, dlc);
}

/* ---- the loop ------------------------------------------------------------ */

static void feed_mavlink(void)
{
    uint8_t b;
    for (uint32_t n = 0; n < UART_RX_CAP && uart_pop(&g_uart_mav, &b); n++) {
        app_on_mavlink_byte(&g_app, MAV_CHAN, b);
    }
}

/* Frames are handed to the app until a tick becomes pending (lockstep): the
 * frames behind it belong to the next tick. */
static void feed_can(bool lockstep)
{
    pcf_frame_t f;
    for (uint32_t n = 0; n < UART_RX_CAP; n++) {
        if (lockstep && app_tick_pending(&g_app)) {
            break;
        }
        if (!canlink_recv(&f)) {
            break;
        }
        app_on_can_frame(&g_app, f.id, f.data, f.dlc);
    }
    app_count_can_bad(&g_app, canlink_take_bad());
}

static void flush(bool block)
{
    if (block) {
        uart_tx_flush(&g_uart_mav);
    } else {
        uart_tx_poll(&g_uart_mav);
    }
    canlink_flush(block);
}

/* Sleep until an interrupt, unless there is work already (checked with
 * interrupts masked: a byte that arrives in between still ends the WFI). */
static void idle(bool lockstep)
{
    const uint32_t primask = irq_save();
    const bool can_waiting = !canlink_rx_empty() && !(lockstep && app_tick_pending(&g_app));
    if (uart_rx_empty(&g_uart_mav) && !can_waiting && !app_tick_ready(&g_app)) {
#ifndef PIVOT_NO_WFI
        __asm__ volatile("dsb\n wfi" ::: "memory");
#endif
    }
    irq_restore(primask);
}

static void banner(int can_rc)
{
    char t[51];
    fmt_t f;
    fmt_init(&f, t, sizeof t);
    fmt_str(&f, FIRMWARE_VERSION_STR " stm32f4 ");
    fmt_str(&f, g_boot.lockstep ? "lockstep " : "realtime ");
    fmt_int(&f, (int32_t)g_boot.rate_hz);
    fmt_str(&f, " Hz");
    if (!g_boot.emulated && !g_boot.pll_locked) {
        fmt_str(&f, " HSI");
    }
    app_statustext(&g_app, MAV_SEVERITY_INFO, t);
    if (can_rc != HAL_OK) {
        app_statustext(&g_app, MAV_SEVERITY_CRITICAL, "CAN controller did not start");
    }
}

int main(void)
{
    uart_init(&g_uart_mav, APB2_HZ, MAV_UART_BAUD);
    const int can_rc = canlink_init();
    clock_start();
    app_init(&g_app, g_boot.rate_hz);
    (void)app_load_params(&g_app); /* flash sectors 10/11; RAM under QEMU (storage.c) */
    const bool lockstep = g_boot.lockstep;
    /* The first bytes out: the rig waits for them before it sends anything,
     * so nothing it sends can reach a UART that is not enabled yet. */
    banner(can_rc);
    flush(true);

    for (;;) {
        feed_mavlink();
        if (lockstep) {
            feed_can(true);
            /* bounded: each pass consumes the pending tick */
            while (app_tick_ready(&g_app)) {
                app_step(&g_app, app_tick_time_us(&g_app));
                flush(true);
                feed_can(true);
            }
        } else {
            feed_can(false);
            const uint64_t now_us = clock_us();
            if (app_realtime_due(&g_app, now_us)) {
                app_step(&g_app, now_us);
            }
            flush(false);
        }
        idle(lockstep);
    }
}
