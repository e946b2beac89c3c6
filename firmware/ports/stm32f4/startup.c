/*
 * startup.c - vector table, reset, clock tree and SysTick for the STM32F405.
 *
 * Reset: FPU on, .data copied, .bss zeroed, boot configuration read, clocks
 * set up, main(). Waits on hardware ready bits are bounded: QEMU 7.2 models
 * no RCC (its registers read 0), so a wait for PLLRDY would never end there.
 * An all-zero RCC_CR (HSION is set on every real reset) identifies the
 * emulator; its netduinoplus2 core clock is a fixed 168 MHz.
 */
#include <stdint.h>

#include "boot.h"
#include "stm32f4.h"

#define READY_WAIT_LOOPS 200000u /* ~12 ms at 16 MHz: PLL lock takes ~0.1 ms */

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern int main(void);

boot_info_t g_boot;
__attribute__((section(".boot_cfg"), used)) volatile boot_cfg_t g_boot_cfg;

void Reset_Handler(void);
void Default_Handler(void);
void HardFault_Handler(void);
void SysTick_Handler(void);

/* Peripheral handlers the ports define; unused ones fall to Default_Handler. */
void USART1_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));
void USART2_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));
void CAN1_RX0_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));

#define IRQ_COUNT 82u

typedef void (*vector_t)(void);

__attribute__((section(".isr_vector"), used)) static const vector_t k_vectors[16u + IRQ_COUNT] = {
    [0] = (vector_t)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = Default_Handler,   /* NMI */
    [3] = HardFault_Handler,
    [4] = HardFault_Handler, /* MemManage */
    [5] = HardFault_Handler, /* BusFault */
    [6] = HardFault_Handler, /* UsageFault */
    [11] = Default_Handler,  /* SVCall */
    [12] = Default_Handler,  /* DebugMon */
    [14] = Default_Handler,  /* PendSV */
    [15] = SysTick_Handler,
    [16u + IRQ_CAN1_RX0] = CAN1_RX0_IRQHandler,
    [16u + IRQ_USART1] = USART1_IRQHandler,
    [16u + IRQ_USART2] = USART2_IRQHandler,
};

void Default_Handler(void)
{
    for (;;) {
        __asm__ volatile("wfi");
    }
}

/* A fault stops the firmware where it is (a debugger shows the stacked PC);
 * the rig reports a firmware that no longer answers its tick. */
void HardFault_Handler(void)
{
    for (;;) {
        __asm__ volatile("bkpt #0" ::: "memory");
    }
}

static bool wait_set(volatile uint32_t *reg, uint32_t mask, uint32_t want)
{
    for (uint32_t i = 0; i < READY_WAIT_LOOPS; i++) {
        if ((*reg & mask) == want) {
            return true;
        }
    }
    return false;
}

/* HSI 16 MHz -> PLL: /M=16, xN=336, /P=2 -> 168 MHz, /Q=7 -> 48 MHz.
 * AHB 168 MHz, APB1 42 MHz (/4), APB2 84 MHz (/2). */
static void clock_init(void)
{
    g_boot.emulated = (RCC_CR == 0u);
    FLASH_ACR = FLASH_ACR_LATENCY_5WS | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;
    RCC_PLLCFGR = 16u | (336u << 6) | (0u << 16) | (7u << 24); /* PLLSRC = HSI */
    RCC_CFGR = (5u << 10) | (4u << 13);                          /* PPRE1 /4, PPRE2 /2 */
    RCC_CR |= RCC_CR_HSION | RCC_CR_PLLON;
    g_boot.pll_locked = wait_set(&RCC_CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY);
    if (g_boot.pll_locked) {
        RCC_CFGR = (RCC_CFGR & ~3u) | RCC_CFGR_SW_PLL;
        g_boot.pll_locked = wait_set(&RCC_CFGR, RCC_CFGR_SWS_MASK, RCC_CFGR_SWS_PLL);
    }
    g_boot.sysclk_hz = (g_boot.pll_locked || g_boot.emulated) ? SYSCLK_PLL_HZ : SYSCLK_HSI_HZ;
}

static void boot_config(void)
{
    const uint32_t magic = g_boot_cfg.magic;
    const uint32_t rate = g_boot_cfg.rate_hz;
    g_boot.lockstep = (magic == BOOT_MAGIC_LOCKSTEP);
    g_boot.rate_hz = (g_boot.lockstep && rate >= 10u && rate <= 2000u) ? rate : BOOT_DEFAULT_RATE_HZ;
    g_boot_cfg.magic = 0u; /* a later warm reset boots as a board would */
}

void Reset_Handler(void)
{
    SCB_CPACR |= (0xFu << 20); /* CP10, CP11: full access to the FPU */
    __asm__ volatile("dsb\n isb" ::: "memory");
    uint32_t *dst = &_sdata;
    const uint32_t *src = &_sidata;
    while (dst < &_edata) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; dst++) {
        *dst = 0u;
    }
    boot_config();
    clock_init();
    (void)main();
    Default_Handler();
}

/* ---- SysTick: 1 kHz ------------------------------------------------------ */

static volatile uint32_t g_ms;

void SysTick_Handler(void)
{
    g_ms++;
}

void clock_start(void)
{
    SYST_CSR = 0u;
    SYST_RVR = g_boot.sysclk_hz / 1000u - 1u;
    SYST_CVR = 0u;
    g_ms = 0u;
    SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
}

/* With interrupts masked, a wrap not yet counted by the handler shows as a
 * pending SysTick: count it here and re-read the (wrapped) counter. */
uint64_t clock_cycles(void)
{
    const uint32_t reload = SYST_RVR + 1u;
    const uint32_t primask = irq_save();
    uint32_t ms = g_ms;
    uint32_t val = SYST_CVR;
    if ((SCB_ICSR & SCB_ICSR_PENDSTSET) != 0u) {
        ms++;
        val = SYST_CVR;
    }
    irq_restore(primask);
    return (uint64_t)ms * reload + (reload - 1u - val);
}

uint64_t clock_us(void)
{
    return clock_cycles() / (g_boot.sysclk_hz / 1000000u);
}
