/*
 * The firmware's CRC on the simulated ATmega328P: the test vector, agreement with the portable C
 * version printed in firmware/PROTOCOL.md, and how many CPU cycles each takes.
 *
 * Built by tests/firmware/simavr_harness.py (build_crc_check) with the firmware's compiler flags,
 * against firmware/src/crc16.h (crc16_ccitt_false, the avr-libc _crc_xmodem_update loop) and
 * protocol_crc.c, the C block of PROTOCOL.md's "Portable C" section copied verbatim into the
 * build directory. Run it with the harness; it prints, at 250000 baud:
 *
 *     vector <firmware crc("123456789")> <portable crc("123456789")>
 *     case <len> <firmware crc> <portable crc> <firmware cycles> <portable cycles>   (len = 0..64)
 *     end
 *
 * in decimal. The data of case len is data[0..len) with data[k] = (k * 73 + 41) mod 256 xor
 * (k >> 3); the cycles are Timer1 counts at clk/1 (62.5 ns) around one call, interrupts off,
 * less the count of an empty call.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <stdint.h>
#include <stdlib.h>

#include "crc16.h"

/* the portable version is called crc16_ccitt_false as well: rename it on the way in */
#define crc16_ccitt_false crc16_ccitt_false_portable
#include "protocol_crc.c"
#undef crc16_ccitt_false

#define BAUD 250000UL
#define UBRR_VALUE (F_CPU / (8UL * BAUD) - 1UL)
#define MAX_LEN 64U

static volatile uint16_t sink;

static void uart_put(char c)
{
    while (!(UCSR0A & _BV(UDRE0))) {
    }
    UDR0 = (uint8_t)c;
}

static void uart_str(const char *s)
{
    while (*s) {
        uart_put(*s++);
    }
}

static void uart_num(uint16_t v)
{
    char buf[8];
    uart_put(' ');
    uart_str(utoa(v, buf, 10));
}

/* noinline, and a volatile store inside: the call stays between the two reads of TCNT1 */
__attribute__((noinline, noclone)) static void call_firmware(const uint8_t *d, uint8_t n)
{
    sink = crc16_ccitt_false(d, n);
}

__attribute__((noinline, noclone)) static void call_portable(const uint8_t *d, uint8_t n)
{
    sink = crc16_ccitt_false_portable(d, n);
}

__attribute__((noinline, noclone)) static void call_empty(const uint8_t *d, uint8_t n)
{
    (void)d;
    sink = n;
}

static uint16_t cycles(void (*fn)(const uint8_t *, uint8_t), const uint8_t *d, uint8_t n)
{
    uint16_t t0, t1;
    TCNT1 = 0U;
    t0 = TCNT1;
    fn(d, n);
    t1 = TCNT1;
    return (uint16_t)(t1 - t0);
}

int main(void)
{
    static const uint8_t vector[9] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
    uint8_t data[MAX_LEN];
    uint16_t empty;
    uint8_t k;

    cli();
    UCSR0A = _BV(U2X0); /* before UBRR: simavr reads U2X when UBRR0L is written */
    UBRR0H = (uint8_t)(UBRR_VALUE >> 8);
    UBRR0L = (uint8_t)UBRR_VALUE;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(TXEN0);
    TCCR1A = 0U;
    TCCR1B = _BV(CS10); /* clk/1, normal mode: 4.1 ms before it wraps */

    for (k = 0U; k < MAX_LEN; k++) {
        data[k] = (uint8_t)((uint8_t)(k * 73U + 41U) ^ (uint8_t)(k >> 3));
    }
    uart_str("vector");
    uart_num(crc16_ccitt_false(vector, sizeof vector));
    uart_num(crc16_ccitt_false_portable(vector, sizeof vector));
    uart_put('\n');

    empty = cycles(call_empty, data, 0U);
    for (k = 0U; k <= MAX_LEN; k++) {
        uart_str("case");
        uart_num(k);
        uart_num(crc16_ccitt_false(data, k));
        uart_num(crc16_ccitt_false_portable(data, k));
        uart_num((uint16_t)(cycles(call_firmware, data, k) - empty));
        uart_num((uint16_t)(cycles(call_portable, data, k) - empty));
        uart_put('\n');
    }
    uart_str("end\n");
    for (;;) {
    }
}
