/*
 * board.h: the registers of the MPS2 boards QEMU emulates (mps2-an385, mps2-an386) the firmware uses:
 * the CMSDK APB UART0 (the serial link: received by interrupt into a ring) and SysTick (the unit's clock,
 * and its wake-up every millisecond). No HAL: the registers only.
 */
#ifndef HC_BOARD_H
#define HC_BOARD_H

#include <stdbool.h>
#include <stdint.h>

#include "hc_core.h"

#define BOARD_CPU_HZ 25000000u /* MPS2 FPGA images: 25 MHz */

void board_init(void);
/* One byte received (from the ring the UART's interrupt fills), or -1 if none is waiting. */
int board_uart_getc(void);
/* Bytes lost so far: the ring was full, or the UART overran. */
uint32_t board_uart_lost(void);
/* Sleep (WFI) until an interrupt, unless a byte is waiting. */
void board_idle(void);
/* Sends the bytes, waiting while the transmitter is full. */
void board_uart_write(const char *s, uint32_t n);
/* Microseconds since board_init. */
hc_us_t board_now_us(void);

#endif
