#include "uart.h"

#include "stm32f4.h"

#define RX_MASK (UART_RX_CAP - 1u)
#define TX_MASK (UART_TX_CAP - 1u)
_Static_assert((UART_RX_CAP & RX_MASK) == 0u, "UART_RX_CAP must be a power of two");
_Static_assert((UART_TX_CAP & TX_MASK) == 0u, "UART_TX_CAP must be a power of two");

/* zero-initialised (.bss, not .data): uart_init() names the peripheral */
uart_t g_uart_mav;
uart_t g_uart_can;

static void pin_af7(uint32_t pin)
{
    /* GPIOA pin -> alternate function 7, high speed, pull-up (idle high) */
    GPIO_MODER(GPIOA_BASE) = (GPIO_MODER(GPIOA_BASE) & ~(3u << (2u * pin))) | (2u << (2u * pin));
    GPIO_OSPEEDR(GPIOA_BASE) |= 3u << (2u * pin);
    GPIO_PUPDR(GPIOA_BASE) = (GPIO_PUPDR(GPIOA_BASE) & ~(3u << (2u * pin))) | (1u << (2u * pin));
    if (pin < 8u) {
        GPIO_AFRL(GPIOA_BASE) = (GPIO_AFRL(GPIOA_BASE) & ~(0xFu << (4u * pin))) | (7u << (4u * pin));
    } else {
        const uint32_t p = pin - 8u;
        GPIO_AFRH(GPIOA_BASE) = (GPIO_AFRH(GPIOA_BASE) & ~(0xFu << (4u * p))) | (7u << (4u * p));
    }
}

void uart_init(uart_t *u, uint32_t pclk_hz, uint32_t baud)
{
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOA;
    const bool usart1 = (u == &g_uart_mav);
    u->base = usart1 ? USART1_BASE : USART2_BASE;
    u->irq = usart1 ? IRQ_USART1 : IRQ_USART2;
    if (usart1) {
        RCC_APB2ENR |= RCC_APB2ENR_USART1;
        pin_af7(9u);
        pin_af7(10u);
    } else {
        RCC_APB1ENR |= RCC_APB1ENR_USART2;
        pin_af7(2u);
        pin_af7(3u);
    }
    u->rx_head = u->rx_tail = 0u;
    u->tx_head = u->tx_tail = 0u;
    u->rx_overruns = 0u;
    u->rx_held = false;
    USART_CR1(u->base) = 0u;
    USART_BRR(u->base) = (pclk_hz + baud / 2u) / baud; /* oversampling 16 */
    USART_CR2(u->base) = 0u;
    USART_CR3(u->base) = 0u;
    USART_CR1(u->base) = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    irq_enable(u->irq);
}

void uart_isr(uart_t *u)
{
    /* bounded: one pass per byte the ring can take */
    for (uint32_t n = 0; n < UART_RX_CAP; n++) {
        const uint32_t sr = USART_SR(u->base);
        if ((sr & USART_SR_ORE) != 0u) {
            u->rx_overruns++;
        }
        if ((sr & (USART_SR_RXNE | USART_SR_ORE)) == 0u) {
            return;
        }
        const uint32_t head = u->rx_head;
        if (head - u->rx_tail >= UART_RX_CAP) {
            /* full: leave the byte in DR and stop listening until uart_pop() */
            USART_CR1(u->base) &= ~USART_CR1_RXNEIE;
            u->rx_held = true;
            return;
        }
        u->rx[head & RX_MASK] = (uint8_t)USART_DR(u->base);
        u->rx_head = head + 1u;
    }
}

bool uart_rx_empty(const uart_t *u)
{
    return u->rx_head == u->rx_tail;
}

bool uart_pop(uart_t *u, uint8_t *b)
{
    const uint32_t tail = u->rx_tail;
    if (u->rx_head == tail) {
        if (u->rx_held) {
            u->rx_held = false;
            USART_CR1(u->base) |= USART_CR1_RXNEIE; /* the waiting byte raises it again */
        }
        return false;
    }
    *b = u->rx[tail & RX_MASK];
    u->rx_tail = tail + 1u;
    if (u->rx_held) {
        u->rx_held = false;
        USART_CR1(u->base) |= USART_CR1_RXNEIE;
    }
    return true;
}

void uart_tx_poll(uart_t *u)
{
    while (u->tx_tail != u->tx_head && (USART_SR(u->base) & USART_SR_TXE) != 0u) {
        USART_DR(u->base) = u->tx[u->tx_tail & TX_MASK];
        u->tx_tail++;
    }
}

void uart_tx_flush(uart_t *u)
{
    while (u->tx_tail != u->tx_head) {
        while ((USART_SR(u->base) & USART_SR_TXE) == 0u) {
        }
        USART_DR(u->base) = u->tx[u->tx_tail & TX_MASK];
        u->tx_tail++;
    }
}

void uart_write(uart_t *u, const uint8_t *p, size_t len)
{
    for (size_t i = 0; i < len; i++) {
        if (u->tx_head - u->tx_tail >= UART_TX_CAP) {
            while ((USART_SR(u->base) & USART_SR_TXE) == 0u) {
            }
            USART_DR(u->base) = u->tx[u->tx_tail & TX_MASK];
            u->tx_tail++;
        }
        u->tx[u->tx_head & TX_MASK] = p[i];
        u->tx_head++;
    }
}

void USART1_IRQHandler(void);
void USART2_IRQHandler(void);

void USART1_IRQHandler(void)
{
    uart_isr(&g_uart_mav);
}

void USART2_IRQHandler(void)
{
    uart_isr(&g_uart_can);
}
