/* board.c: see board.h. */
#include "board.h"

#define REG(addr) (*(volatile uint32_t *)(addr))

/* CMSDK APB UART0 */
#define UART0        0x40004000u
#define UART_DATA    REG(UART0 + 0x00u)
#define UART_STATE   REG(UART0 + 0x04u) /* bit 0: TX full, bit 1: RX full */
#define UART_CTRL    REG(UART0 + 0x08u) /* bit 0: TX enable, bit 1: RX enable */
#define UART_BAUDDIV REG(UART0 + 0x10u)
#define UART_TX_FULL 0x1u
#define UART_RX_FULL 0x2u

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

void board_init(void)
{
    UART_BAUDDIV = 16u; /* the smallest the CMSDK UART takes; QEMU does not pace it */
    UART_CTRL = 0x3u;
    SYST_RVR = TICKS_PER_TICK - 1u;
    SYST_CVR = 0u;
    SYST_CSR = 0x7u; /* processor clock, interrupt, enable */
}

int board_uart_getc(void)
{
    if ((UART_STATE & UART_RX_FULL) == 0u) {
        return -1;
    }
    return (int)(UART_DATA & 0xFFu);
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
