/*
 * boot.h - start-up pieces shared by the firmware image and the bench image.
 *
 * Boot configuration: 8 bytes at the very start of SRAM (0x20000000, section
 * .boot_cfg) that start-up code never initialises. The rig's QEMU command
 * line writes them before reset with QEMU's generic loader
 *   -device loader,addr=0x20000000,data=0x<rate_hz:08x>4B434F4C,data-len=8
 * (little endian: magic "LOCK", then the control rate). A board that powers
 * up holds no magic there and runs in real time at BOOT_DEFAULT_RATE_HZ.
 */
#ifndef PIVOT_BOOT_H
#define PIVOT_BOOT_H

#include <stdbool.h>
#include <stdint.h>

#define BOOT_MAGIC_LOCKSTEP 0x4B434F4Cu /* "LOCK" */
#define BOOT_DEFAULT_RATE_HZ 200u
#define BOOT_CFG_ADDR 0x20000000u

/* SYSCLK when the PLL runs (HSI 16 MHz / 16 * 336 / 2) and QEMU's fixed
 * netduinoplus2 clock; HSI alone when the PLL does not lock on a board. */
#define SYSCLK_PLL_HZ 168000000u
#define SYSCLK_HSI_HZ 16000000u

typedef struct {
    uint32_t magic;
    uint32_t rate_hz;
} boot_cfg_t;

typedef struct {
    bool lockstep;
    uint32_t rate_hz;
    uint32_t sysclk_hz;
    bool emulated; /* RCC reads all-zero: QEMU, whose clock tree is not modelled */
    bool pll_locked;
} boot_info_t;

/* Filled by Reset_Handler before main(). */
extern boot_info_t g_boot;

/* SysTick at 1 kHz from the processor clock; clock_us() is microseconds since
 * clock_start() (wraps after 584 000 years). Interrupt-safe. */
void clock_start(void);
uint64_t clock_us(void);
/* SysTick counts (processor clock) since clock_start(). Under
 * `qemu-system-arm -icount shift=0` one instruction is 1 ns of virtual time,
 * so instructions = counts * 1e9 / sysclk_hz (bench/step_cost_m4). */
uint64_t clock_cycles(void);

#endif
