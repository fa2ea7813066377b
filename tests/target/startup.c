/* The smallest Cortex-M start-up for QEMU's MPS2 boards (mps2-an386: Cortex-M4F,
 * mps2-an500: Cortex-M7), for running an export's self-test under emulation: a vector
 * table, the FPU enabled, then newlib's semihosting start-up (rdimon), which calls main
 * and passes its return value to QEMU as the exit status. Test equipment, not part of
 * an export: a drive has its own start-up. */
extern unsigned long __StackTop;
extern void _start(void);
void reset_handler(void);
void default_handler(void);
void default_handler(void) { for (;;) {} }
void reset_handler(void)
{
    /* enable the FPU (CP10, CP11 full access) before any floating-point instruction */
    *(volatile unsigned long *)0xE000ED88UL |= (0xFUL << 20);
    __asm__ volatile ("dsb\n isb");
    _start();
}
__attribute__((section(".isr_vector"), used))
void (*const vectors[16])(void) = {
    (void (*)(void))(&__StackTop), reset_handler, default_handler, default_handler,
    default_handler, default_handler, default_handler, 0, 0, 0, 0, default_handler,
    default_handler, 0, default_handler, default_handler,
};
