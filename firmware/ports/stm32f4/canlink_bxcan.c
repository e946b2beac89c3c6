/*
 * canlink_bxcan.c - CAN1 (bxCAN) on PB8 RX / PB9 TX (AF9), 1 Mbit/s, for a
 * board on a real bus (PIVOT_BXCAN=ON). QEMU 7.2 models no CAN controller:
 * this build is for hardware only.
 *
 * Transmit: the three mailboxes, in request order (TXFP), so STEER_CMD
 * always leaves before DRIVE_CMD. Receive: FIFO 0, every standard id,
 * moved by its interrupt into a ring of frames.
 */
#include "canlink.h"

#include "hal.h"
#include "stm32f4.h"

#define CAN_RX_FRAMES 16u /* power of two */
#define CAN_RX_MASK (CAN_RX_FRAMES - 1u)
_Static_assert((CAN_RX_FRAMES & CAN_RX_MASK) == 0u, "CAN_RX_FRAMES must be a power of two");
#define INIT_WAIT_LOOPS 1000000u /* leaving init needs 11 recessive bits on the bus */

/* APB1 42 MHz / BRP 3 = 14 MHz: 14 tq per bit = 1 + BS1 11 + BS2 2 (85.7 %). */
#define CAN_BTR_1MBIT ((0u << 24) | ((2u - 1u) << 20) | ((11u - 1u) << 16) | (3u - 1u))

static volatile pcf_frame_t g_rx[CAN_RX_FRAMES];
static volatile uint32_t g_rx_head;
static volatile uint32_t g_rx_tail;
static volatile uint32_t g_lost;
static bool g_up;

static bool wait_msr(uint32_t mask, uint32_t want)
{
    for (uint32_t i = 0; i < INIT_WAIT_LOOPS; i++) {
        if ((CAN_MSR & mask) == want) {
            return true;
        }
    }
    return false;
}

static void pin_af9(uint32_t pin)
{
    const uint32_t p = pin - 8u;
    GPIO_MODER(GPIOB_BASE) = (GPIO_MODER(GPIOB_BASE) & ~(3u << (2u * pin))) | (2u << (2u * pin));
    GPIO_OSPEEDR(GPIOB_BASE) |= 3u << (2u * pin);
    GPIO_AFRH(GPIOB_BASE) = (GPIO_AFRH(GPIOB_BASE) & ~(0xFu << (4u * p))) | (9u << (4u * p));
}

int canlink_init(void)
{
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOB;
    RCC_APB1ENR |= RCC_APB1ENR_CAN1;
    pin_af9(8u);
    pin_af9(9u);
    g_rx_head = g_rx_tail = 0u;
    g_up = false;
    CAN_MCR = (CAN_MCR & ~CAN_MCR_SLEEP) | CAN_MCR_INRQ;
    if (!wait_msr(CAN_MSR_INAK | CAN_MSR_SLAK, CAN_MSR_INAK)) {
        return HAL_EIO;
    }
    CAN_MCR = CAN_MCR_INRQ | CAN_MCR_ABOM | CAN_MCR_TXFP;
    CAN_BTR = CAN_BTR_1MBIT;
    /* filter bank 0: 32-bit mask mode, mask 0 (accept all), FIFO 0 */
    CAN_FMR |= CAN_FMR_FINIT;
    CAN_FA1R &= ~1u;
    CAN_FS1R |= 1u;
    CAN_FM1R &= ~1u;
    CAN_FFA1R &= ~1u;
    CAN_FR1(0u) = 0u;
    CAN_FR2(0u) = 0u;
    CAN_FA1R |= 1u;
    CAN_FMR &= ~CAN_FMR_FINIT;
    CAN_IER = CAN_IER_FMPIE0;
    CAN_MCR &= ~CAN_MCR_INRQ;
    if (!wait_msr(CAN_MSR_INAK, 0u)) {
        return HAL_EIO;
    }
    irq_enable(IRQ_CAN1_RX0);
    g_up = true;
    return HAL_OK;
}

int canlink_send(uint16_t id, const uint8_t *data, uint8_t dlc)
{
    if (id > 0x7FFu || dlc > 8u) {
        return HAL_ERANGE;
    }
    if (!g_up) {
        return HAL_EIO;
    }
    const uint32_t tme = (CAN_TSR >> CAN_TSR_TME_SHIFT) & 7u;
    if (tme == 0u) {
        return HAL_EFULL;
    }
    const uint32_t m = (tme & 1u) != 0u ? 0u : ((tme & 2u) != 0u ? 1u : 2u);
    uint8_t b[8] = {0};
    for (uint8_t i = 0; i < dlc; i++) {
        b[i] = data[i];
    }
    CAN_TDTR(m) = dlc;
    CAN_TDLR(m) = (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) |
                  ((uint32_t)b[3] << 24);
    CAN_TDHR(m) = (uint32_t)b[4] | ((uint32_t)b[5] << 8) | ((uint32_t)b[6] << 16) |
                  ((uint32_t)b[7] << 24);
    CAN_TIR(m) = ((uint32_t)id << 21) | CAN_TIR_TXRQ;
    return HAL_OK;
}

void CAN1_RX0_IRQHandler(void);
void CAN1_RX0_IRQHandler(void)
{
    /* bounded: the FIFO holds at most 3 frames */
    for (int n = 0; n < 3 && (CAN_RF0R & CAN_RF0R_FMP0_MASK) != 0u; n++) {
        const uint32_t rir = CAN_RI0R;
        const uint32_t head = g_rx_head;
        const bool extended = (rir & (1u << 2)) != 0u;
        if (!extended && head - g_rx_tail < CAN_RX_FRAMES) {
            volatile pcf_frame_t *f = &g_rx[head & CAN_RX_MASK];
            const uint32_t lo = CAN_RDL0R;
            const uint32_t hi = CAN_RDH0R;
            f->id = (uint16_t)(rir >> 21);
            f->dlc = (uint8_t)(CAN_RDT0R & 0xFu);
            for (unsigned i = 0; i < 4u; i++) {
                f->data[i] = (uint8_t)(lo >> (8u * i));
                f->data[4u + i] = (uint8_t)(hi >> (8u * i));
            }
            g_rx_head = head + 1u;
        } else {
            g_lost++;
        }
        CAN_RF0R = CAN_RF0R_RFOM0; /* release the mailbox */
    }
    if ((CAN_RF0R & CAN_RF0R_FOVR0) != 0u) {
        g_lost++;
        CAN_RF0R = CAN_RF0R_FOVR0;
    }
}

bool canlink_recv(pcf_frame_t *f)
{
    const uint32_t tail = g_rx_tail;
    if (g_rx_head == tail) {
        return false;
    }
    const volatile pcf_frame_t *s = &g_rx[tail & CAN_RX_MASK];
    f->id = s->id;
    f->dlc = s->dlc > 8u ? 8u : s->dlc;
    for (unsigned i = 0; i < 8u; i++) {
        f->data[i] = s->data[i];
    }
    g_rx_tail = tail + 1u;
    return true;
}

bool canlink_rx_empty(void)
{
    return g_rx_head == g_rx_tail;
}

uint32_t canlink_take_bad(void)
{
    const uint32_t primask = irq_save();
    const uint32_t n = g_lost;
    g_lost = 0u;
    irq_restore(primask);
    return n;
}

void canlink_flush(bool block)
{
    /* bounded: a mailbox empties within a frame time unless the bus is off,
     * and automatic bus-off recovery (ABOM) frees it then */
    for (uint32_t i = 0; block && g_up && i < INIT_WAIT_LOOPS; i++) {
        if (((CAN_TSR >> CAN_TSR_TME_SHIFT) & 7u) == 7u) {
            break;
        }
    }
}
