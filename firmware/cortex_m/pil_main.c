/* Processor in the loop (docs/console_link.md, "Processor in the loop"): the exported
 * firmware and its console link, built with -DRF_LINK_SIMULATION=1, on QEMU's mps2-an386
 * (Cortex-M4F), its link on the CMSDK APB UART0 that QEMU puts on a pty.  The host's
 * co-simulation drives it step by step: SIM_RESET, then one SIM_STEP a communication step
 * with the pike's u, v, answered by the joint commands after the step's ticks.  The program
 * has no timer: it ticks only on SIM_STEP, so the firmware runs lock-stepped with the
 * simulation whatever QEMU's speed.
 *
 * The UART is polled; between frames the core sleeps in WFI with PRIMASK set, woken by the
 * UART's RX interrupt pending in the NVIC (never taken: no handler runs, so the program has
 * no interrupt context and no state outside main's frame).  Test harness only: a robot's
 * STM32F4 has its own UART (USART) driver, clock tree and servo timer. */
#include <stddef.h>
#include <stdint.h>

#include "rf_link.h"

/* ARM's CMSDK APB UART (QEMU hw/char/cmsdk-apb-uart.c), UART0 of mps2-an386 */
typedef struct {
    volatile uint32_t data;        /* 0x00: a byte in or out */
    volatile uint32_t state;       /* 0x04: bit 0 TX full, bit 1 RX full */
    volatile uint32_t ctrl;        /* 0x08: bit 0 TX enable, 1 RX enable, 3 RX interrupt enable */
    volatile uint32_t intstatus;   /* 0x0C: bit 1 RX interrupt, write 1 to clear */
    volatile uint32_t bauddiv;     /* 0x10: the clock's divisor, at least 16 */
} CmsdkUart;

#define UART0 ((CmsdkUart *)0x40004000u)
#define UART_TX_FULL 0x1u
#define UART_RX_FULL 0x2u
#define UART_CTRL_TX_EN 0x1u
#define UART_CTRL_RX_EN 0x2u
#define UART_CTRL_RX_INTEN 0x8u
#define UART_INT_RX 0x2u
#define UART0_RX_IRQ 0u                                   /* mps2-an386: UART0 RX is IRQ 0 */
#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)
#define NVIC_ICPR0 (*(volatile uint32_t *)0xE000E280u)
#define SYSCLK_HZ 25000000u                               /* the AN386's peripheral clock */
#define BAUD 115200u

static void uart_init(CmsdkUart *u) {
    u->bauddiv = SYSCLK_HZ / BAUD;   /* QEMU needs >= 16 and otherwise does not time the line */
    u->ctrl = UART_CTRL_TX_EN | UART_CTRL_RX_EN | UART_CTRL_RX_INTEN;
}

static void uart_send(CmsdkUart *u, const uint8_t *p, size_t n) {
    for (size_t i = 0; i < n; i++) {
        while (u->state & UART_TX_FULL) {
        }
        u->data = p[i];
    }
}

int main(void) {
    RfController c;   /* 41 kB of main's frame with the link: QEMU's SSRAM has room */
    RfLink link;
    uint8_t out[RF_LINK_MAX_WIRE];
    if (rf_init_at_rest(&c, NULL, NULL) != RF_OK) return 1;
    rf_link_init(&link);
    CmsdkUart *u = UART0;
    uart_init(u);
    __asm__ volatile("cpsid i" ::: "memory");   /* WFI wakes on a pending interrupt; none is taken */
    NVIC_ISER0 = 1u << UART0_RX_IRQ;
    for (;;) {
        while (u->state & UART_RX_FULL) {
            uint8_t byte = (uint8_t)(u->data & 0xffu);
            size_t n = rf_link_receive(&link, &c, byte, out, sizeof out);
            if (n) uart_send(u, out, n);
        }
        u->intstatus = UART_INT_RX;
        NVIC_ICPR0 = 1u << UART0_RX_IRQ;
        if (u->state & UART_RX_FULL) continue;   /* a byte came meanwhile */
        __asm__ volatile("wfi" ::: "memory");
    }
}
