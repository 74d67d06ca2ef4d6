/* board.c: see board.h. */
#include "board.h"

#define REG(addr) (*(volatile uint32_t *)(addr))

/* CMSDK APB UART0: its RX interrupt is IRQ 0 on the MPS2 AN385/AN386 images */
#define UART0         0x40004000u
#define UART_DATA     REG(UART0 + 0x00u)
#define UART_STATE    REG(UART0 + 0x04u) /* bit 0: TX full, bit 1: RX full, bit 3: RX overrun (write 1: clear) */
#define UART_CTRL     REG(UART0 + 0x08u) /* bit 0: TX enable, bit 1: RX enable, bit 3: RX interrupt enable */
#define UART_INTCLEAR REG(UART0 + 0x0Cu) /* bit 1: RX interrupt */
#define UART_BAUDDIV  REG(UART0 + 0x10u)
#define UART_TX_FULL  0x1u
#define UART_RX_FULL  0x2u
#define UART_RX_OVR   0x8u
#define NVIC_ISER0    REG(0xE000E100u)
#define IRQ_UART0_RX  0u

/* The receive ring, filled by the UART's interrupt, emptied by the main loop: a power of two, for a
 * burst of the bench's window (16 samples of 22-character lines) and its commands many times over. */
#define RING_SIZE 2048u
static volatile uint8_t g_ring[RING_SIZE];
static volatile uint32_t g_head, g_tail; /* written by the interrupt / the main loop only */
static volatile uint32_t g_lost;         /* bytes that found the ring full, or the UART overrun */

/* SysTick */
#define SYST_CSR       REG(0xE000E010u)
#define SYST_RVR       REG(0xE000E014u)
#define SYST_CVR       REG(0xE000E018u)
#define TICK_HZ        1000u
#define TICKS_PER_TICK (BOARD_CPU_HZ / TICK_HZ)

static volatile uint32_t g_ms;

void SysTick_Handler(void);
void SysTick_Handler(void)
{
    g_ms++;
}

void UART0RX_Handler(void);
void UART0RX_Handler(void)
{
    /* clear first, then drain: a byte that comes after the last look raises the interrupt again (cleared
     * after the drain, it would sit in the UART with no interrupt to fetch it, and the link would stall) */
    UART_INTCLEAR = 0x2u;
    while ((UART_STATE & UART_RX_FULL) != 0u) {
        const uint8_t c = (uint8_t)(UART_DATA & 0xFFu);
        const uint32_t head = g_head;
        if (head - g_tail < RING_SIZE) {
            g_ring[head & (RING_SIZE - 1u)] = c;
            g_head = head + 1u;
        } else {
            g_lost = g_lost + 1u;
        }
    }
    if ((UART_STATE & UART_RX_OVR) != 0u) {
        UART_STATE = UART_RX_OVR;
        g_lost = g_lost + 1u;
    }
}

void board_init(void)
{
    UART_BAUDDIV = 16u; /* the smallest the CMSDK UART takes; QEMU does not pace it */
    UART_CTRL = 0xBu;   /* TX, RX, RX interrupt */
    NVIC_ISER0 = 1u << IRQ_UART0_RX;
    SYST_RVR = TICKS_PER_TICK - 1u;
    SYST_CVR = 0u;
    SYST_CSR = 0x7u; /* processor clock, interrupt, enable */
}

int board_uart_getc(void)
{
    const uint32_t tail = g_tail;
    if (tail == g_head) {
        return -1;
    }
    const int c = g_ring[tail & (RING_SIZE - 1u)];
    g_tail = tail + 1u;
    return c;
}

uint32_t board_uart_lost(void)
{
    return g_lost;
}

void board_idle(void)
{
    /* sleep until an interrupt (the UART's, SysTick's each millisecond); with interrupts masked around
     * the check, one that comes between it and WFI still wakes it (WFI wakes on a pending interrupt) */
    __asm volatile("cpsid i" ::: "memory");
    if (g_tail == g_head) {
        __asm volatile("wfi" ::: "memory");
    }
    __asm volatile("cpsie i" ::: "memory");
}

void board_uart_write(const char *s, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++) {
        while ((UART_STATE & UART_TX_FULL) != 0u) {
        }
        UART_DATA = (uint8_t)s[i];
    }
}

hc_us_t board_now_us(void)
{
    uint32_t ms, left;
    do { /* a tick between the two reads: read again */
        ms = g_ms;
        left = SYST_CVR;
    } while (ms != g_ms);
    const uint32_t into_tick_us = (TICKS_PER_TICK - 1u - left) / (BOARD_CPU_HZ / 1000000u);
    return (hc_us_t)ms * 1000 + (hc_us_t)into_tick_us;
}
