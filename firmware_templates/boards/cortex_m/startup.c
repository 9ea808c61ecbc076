/* Minimal Cortex-M startup for emulated verification: copy .data, zero .bss, enable the FPU
 * (CPACR: CP10/CP11 full access) when built for one, call main, then park in harness_done. */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void Reset_Handler(void);
void harness_done(void);

__attribute__((noinline, used)) void harness_done(void)
{
    for (;;) {
        __asm__ volatile("nop");
    }
}

void Reset_Handler(void)
{
    uint32_t *src = &_sidata;
    uint32_t *dst = &_sdata;
    while (dst < &_edata) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; dst++) {
        *dst = 0u;
    }
#if defined(__ARM_FP)
    *(volatile uint32_t *)0xE000ED88u |= (0xFu << 20);
    __asm__ volatile("dsb\n\tisb");
#endif
    (void)main();
    harness_done();
}

__attribute__((section(".isr_vector"), used)) const void *const vector_table[2] = {
    (const void *)&_estack,
    (const void *)Reset_Handler,
};
