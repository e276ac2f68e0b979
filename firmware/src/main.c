/*
 * circumsense firmware for the Arduino UNO (ATmega328P @ 16 MHz), bare-metal avr-libc.
 *
 * Samples CHANNELS analog inputs (A0..A{CHANNELS-1}, AVcc = 5 V reference) at RATE_HZ,
 * paced by Timer1 in CTC mode, and sends one binary frame per sample at 250000 baud
 * (see ../PROTOCOL.md): wire protocol v2 with PROBE=1 (the default), v1 with PROBE=0.
 *
 * Liveness probe (PROBE=1): after each channel's normal conversion (pull-up off, so the
 * reading is unaffected) the channel is converted a second time with the pin's internal
 * pull-up enabled (PORTC bit set, DDRC bit input), then the pull-up is disabled again.
 * The sensor output is a phototransistor (a current source) into a load resistor to
 * ground, so the pull-up adds a known divider and a live input always moves; a stale
 * conversion, a mux fault or an input shorted to a fixed voltage cannot.
 *
 * Data flow: the Timer1 compare ISR only counts ticks and time; the main loop
 * converts the channels and packs a frame into a TX ring buffer; the UDRE ISR
 * drains the ring. Sampling never waits for the UART: a frame that does not fit
 * in the ring is dropped whole, and its sequence number is skipped, so the host
 * sees the drop as a seq gap. A tick that arrives while the previous sample is
 * still being converted is also skipped (seq gap), never queued.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdint.h>

#include "crc16.h"

#ifndef F_CPU
#define F_CPU 16000000UL
#endif
#ifndef CHANNELS
#define CHANNELS 4
#endif
#ifndef RATE_HZ
#define RATE_HZ 100
#endif
#ifndef PROBE
#define PROBE 1
#endif
#define BAUD 250000UL

#if CHANNELS < 1 || CHANNELS > 6
#error "CHANNELS must be 1..6 (A0..A5 on an Arduino UNO)"
#endif
#if PROBE != 0 && PROBE != 1
#error "PROBE must be 0 (protocol v1, readings only) or 1 (protocol v2, readings and pull-up probes)"
#endif

/* Timer1 at F_CPU/8 = 2 MHz: one tick = 0.5 us; OCR1A is 16 bits. */
#define TIMER_HZ (F_CPU / 8UL)
#define PERIOD_TICKS ((TIMER_HZ + RATE_HZ / 2UL) / RATE_HZ)
#if PERIOD_TICKS > 65536UL || PERIOD_TICKS < 2UL
#error "RATE_HZ out of range: must be 31..2000 (Timer1, prescaler 8)"
#endif
#if RATE_HZ > 2000
#error "RATE_HZ must be <= 2000"
#endif
/* Sample period in whole microseconds plus a half-microsecond flag (ticks are 0.5 us). */
#define PERIOD_US (PERIOD_TICKS / 2UL)
#define PERIOD_HALF_US (PERIOD_TICKS % 2UL)

/* U2X double speed: UBRR = F_CPU / (8 BAUD) - 1, which must be exact. */
#define UBRR_VALUE (F_CPU / (8UL * BAUD) - 1UL)
#if (F_CPU % (8UL * BAUD)) != 0
#error "BAUD is not exact at this F_CPU with U2X"
#endif

#define SYNC0 0xA5
#define SYNC1 0x5A
#if PROBE
#define PROTOCOL_VERSION 2
#define FRAME_LEN (12 + 4 * CHANNELS) /* header, readings, probe readings, CRC */
#else
#define PROTOCOL_VERSION 1
#define FRAME_LEN (12 + 2 * CHANNELS) /* header, readings, CRC */
#endif
#define PROBE_OFFSET (10 + 2 * CHANNELS) /* first probe reading (v2) */
#define CHANNEL_MASK ((uint8_t)((1U << CHANNELS) - 1U))

/* TX ring: power of two so indices wrap with a mask; 8-bit indices. */
#define TX_SIZE 128U
#define TX_MASK (TX_SIZE - 1U)
#if FRAME_LEN >= TX_SIZE
#error "frame does not fit the TX ring"
#endif

static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head; /* written by main loop */
static volatile uint8_t tx_tail; /* written by UDRE ISR */

static volatile uint16_t tick_seq;   /* sequence number of the latest tick */
static volatile uint32_t tick_us;    /* device time of the latest tick, us (wraps) */
static volatile uint8_t tick_half;   /* pending half microsecond */
static volatile uint8_t tick_pending;

ISR(TIMER1_COMPA_vect)
{
    uint32_t t = tick_us + PERIOD_US;
#if PERIOD_HALF_US
    if (tick_half) {
        t += 1U;
        tick_half = 0U;
    } else {
        tick_half = 1U;
    }
#endif
    tick_us = t;
    tick_seq++;
    tick_pending = 1U;
}

ISR(USART_UDRE_vect)
{
    uint8_t tail = tx_tail;
    if (tail == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0); /* ring empty: stop until the next frame */
        return;
    }
    UDR0 = tx_buf[tail];
    tx_tail = (uint8_t)((tail + 1U) & TX_MASK);
}

static void uart_init(void)
{
    /* U2X before UBRR: the hardware does not care, but simavr computes the baud
     * rate when UBRR0L is written and reads U2X0 at that moment. */
    UCSR0A = _BV(U2X0);
    UBRR0H = (uint8_t)(UBRR_VALUE >> 8);
    UBRR0L = (uint8_t)UBRR_VALUE;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(TXEN0);
}

static void adc_init(void)
{
    DDRC &= (uint8_t)~CHANNEL_MASK;  /* inputs (the reset state, stated) */
    PORTC &= (uint8_t)~CHANNEL_MASK; /* pull-ups off: the normal readings never see them */
#if PROBE
    MCUCR &= (uint8_t)~_BV(PUD); /* pull-ups not disabled globally (the reset state, stated) */
#endif
    DIDR0 = CHANNEL_MASK; /* digital input buffers off on used pins (the pull-up still works) */
    ADMUX = _BV(REFS0);                       /* AVcc reference, right-adjusted */
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0); /* 125 kHz ADC clock */
}

static void timer_init(void)
{
    TCCR1A = 0U;
    TCCR1B = _BV(WGM12) | _BV(CS11); /* CTC on OCR1A, clk/8 */
    OCR1A = (uint16_t)(PERIOD_TICKS - 1UL);
    TCNT1 = 0U;
    TIMSK1 = _BV(OCIE1A);
}

static uint16_t adc_read(uint8_t channel)
{
    ADMUX = (uint8_t)(_BV(REFS0) | (channel & 0x07U));
    ADCSRA |= _BV(ADSC);
    while (ADCSRA & _BV(ADSC)) {
    }
    return ADC;
}

static uint8_t tx_free(void)
{
    return (uint8_t)((tx_tail - tx_head - 1U) & TX_MASK);
}

static void tx_put(uint8_t b)
{
    tx_buf[tx_head] = b;
    tx_head = (uint8_t)((tx_head + 1U) & TX_MASK);
}

int main(void)
{
    uint8_t frame[FRAME_LEN];

    uart_init();
    adc_init();
    timer_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();

    for (;;) {
        uint16_t seq;
        uint32_t t_us;
        uint8_t i;
        uint16_t crc;

        cli();
        if (!tick_pending) {
            sleep_enable();
            sei();
            sleep_cpu(); /* woken by the next Timer1 or UDRE interrupt */
            sleep_disable();
            continue;
        }
        tick_pending = 0U;
        seq = tick_seq;
        t_us = tick_us;
        sei();

        frame[0] = SYNC0;
        frame[1] = SYNC1;
        frame[2] = PROTOCOL_VERSION;
        frame[3] = CHANNELS;
        frame[4] = (uint8_t)seq;
        frame[5] = (uint8_t)(seq >> 8);
        frame[6] = (uint8_t)t_us;
        frame[7] = (uint8_t)(t_us >> 8);
        frame[8] = (uint8_t)(t_us >> 16);
        frame[9] = (uint8_t)(t_us >> 24);
        for (i = 0U; i < CHANNELS; i++) {
            uint16_t v = adc_read(i);
            frame[10U + 2U * i] = (uint8_t)v;
            frame[11U + 2U * i] = (uint8_t)(v >> 8);
#if PROBE
            {
                /* The pull-up is on for this pin's probe conversion only; nothing else
                 * writes PORTC, so the read-modify-write needs no interrupt lock. */
                uint8_t bit = (uint8_t)(1U << i);
                uint16_t p;
                PORTC |= bit;
                p = adc_read(i);
                PORTC &= (uint8_t)~bit;
                frame[PROBE_OFFSET + 2U * i] = (uint8_t)p;
                frame[PROBE_OFFSET + 1U + 2U * i] = (uint8_t)(p >> 8);
            }
#endif
        }
        crc = crc16_ccitt_false(&frame[2], FRAME_LEN - 4U);
        frame[FRAME_LEN - 2] = (uint8_t)crc;
        frame[FRAME_LEN - 1] = (uint8_t)(crc >> 8);

        if (tx_free() >= FRAME_LEN) { /* tx_free only grows while we look: safe */
            for (i = 0U; i < FRAME_LEN; i++) {
                tx_put(frame[i]);
            }
            UCSR0B |= _BV(UDRIE0);
        }
        /* else: dropped whole; the host sees the seq gap */
    }
}
