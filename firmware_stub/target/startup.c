/*
 * startup.c: the vector table and reset of the target builds (Cortex-M0+/M3/M4 on the MPS2 boards).
 *
 * Reset copies .data from its load address, zeroes .bss, turns the FPU on where there is one, and
 * calls the program: the firmware's main (main.c), or with HC_TARGET_SEMIHOSTED newlib's _start
 * (rdimon: argv and files through the host, for the vector replay).
 */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _stack_top;
extern int main(void);
void Reset_Handler(void);
void Default_Handler(void);
void SysTick_Handler(void) __attribute__((weak, alias("Default_Handler")));
void UART0RX_Handler(void) __attribute__((weak, alias("Default_Handler")));

#ifdef HC_TARGET_SEMIHOSTED
extern void _start(void);
#endif

void Reset_Handler(void)
{
    const uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
#if defined(__ARM_FP)
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20; /* CPACR: CP10, CP11 full access */
    __asm volatile("dsb\n isb");
#endif
#ifdef HC_TARGET_SEMIHOSTED
    _start();
#else
    (void)main();
#endif
    for (;;) {
    }
}

void Default_Handler(void)
{
    for (;;) {
    }
}

typedef void (*vector_t)(void);
#define EXTERNAL_IRQS 32
__attribute__((section(".vectors"), used)) static const vector_t k_vectors[16 + EXTERNAL_IRQS] = {
    (vector_t)(uintptr_t)&_stack_top, /* initial stack pointer */
    Reset_Handler,
    Default_Handler, /* NMI */
    Default_Handler, /* HardFault */
    Default_Handler,
    Default_Handler,
    Default_Handler,
    0,
    0,
    0,
    0,
    Default_Handler, /* SVCall */
    Default_Handler,
    0,
    Default_Handler, /* PendSV */
    SysTick_Handler,
    UART0RX_Handler, /* IRQ 0: UART0 RX (MPS2 AN385/AN386) */
#define D4 Default_Handler, Default_Handler, Default_Handler, Default_Handler
    D4,
    D4,
    D4,
    D4,
    D4,
    D4,
    D4, /* IRQ 1 - 28 */
    Default_Handler,
    Default_Handler,
    Default_Handler, /* IRQ 29 - 31 */
#undef D4
};
