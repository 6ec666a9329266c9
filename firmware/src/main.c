/*
 * main.c - the controller of the paper's HIL setup (section 7) on an Arduino UNO
 * (ATmega328P, 16 MHz): frames from the host over the UART, the ASMC of eq. 27-43 in
 * f32, the command back. Plain avr-libc, no Arduino core.
 *
 * - Params (at connect) -> stored, gains set to rho_init, Ack with FW_VERSION and the
 *   CRC of the board's own re-encoding of what it stored.
 * - State -> controller step timed on Timer1 (clk/1) -> Command with the step cycles.
 * - No valid frame for watchdog_ms: the output goes to zero and the next reply says so
 *   (FLAG_WATCHDOG_TRIPPED).
 * - Idle: sleep (SLEEP_MODE_IDLE); the UART receive and a 1 kHz Timer0 tick wake it.
 *
 * Timers: Timer0 CTC 1 kHz (ms clock for the watchdog); Timer1 free-running at clk/1
 * with an overflow count (32-bit cycle counter). UART: 8N1, U2X0 set before UBRR0
 * (simavr computes the baud when UBRR0 is written).
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <util/atomic.h>

#include "asmc.h"
#include "wire.h"

#ifndef BAUD
#define BAUD 1000000UL
#endif

/* U2X: baud = F_CPU / (8 (UBRR + 1)). Refuse at build time a rate the clock cannot
 * make within 2.5 % (the gateway's limit, hil-gateway/src/budget.rs): at 16 MHz
 * 1000000, 500000, 250000 are exact, 115200 is +2.1 %, 230400 is -3.5 %. */
#define UBRR_VALUE ((F_CPU / 8UL + BAUD / 2UL) / BAUD - 1UL)
#define BAUD_ACTUAL (F_CPU / 8UL / (UBRR_VALUE + 1UL))
#if (BAUD_ACTUAL * 1000UL > BAUD * 1025UL) || (BAUD_ACTUAL * 1000UL < BAUD * 975UL)
#error "BAUD: the 16 MHz clock cannot make this rate within 2.5 % (try 1000000, 500000, 250000 or 115200)"
#endif

/* ---- time -------------------------------------------------------------------- */

static volatile uint32_t ms_now;
static volatile uint16_t t1_overflows;

ISR(TIMER0_COMPA_vect) { ms_now++; }
ISR(TIMER1_OVF_vect) { t1_overflows++; }

static uint32_t millis(void)
{
    uint32_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = ms_now; }
    return t;
}

/* 32-bit cycle count from Timer1 (clk/1) and its overflow counter. */
static uint32_t cycles(void)
{
    uint16_t hi, lo;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        hi = t1_overflows;
        lo = TCNT1;
        if ((TIFR1 & _BV(TOV1)) && lo < 0x8000)
            hi++; /* overflowed after entering the block, not yet counted */
    }
    return ((uint32_t)hi << 16) | lo;
}

/* ---- UART -------------------------------------------------------------------- */

#define RX_SIZE 128 /* power of two */
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;
static volatile uint8_t rx_overruns;

ISR(USART_RX_vect)
{
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1) & (RX_SIZE - 1));
    if (next == rx_tail) {
        rx_overruns++;
        return;
    }
    rx_buf[rx_head] = b;
    rx_head = next;
}

static void uart_init(void)
{
    UCSR0A = _BV(U2X0); /* first: simavr takes the baud when UBRR0 is written */
    UBRR0 = (uint16_t)UBRR_VALUE;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

static void uart_write(const uint8_t *p, uint8_t n)
{
    for (uint8_t i = 0; i < n; i++) {
        while (!(UCSR0A & _BV(UDRE0)))
            ;
        UDR0 = p[i];
    }
}

/* ---- protocol state --------------------------------------------------------- */

static asmc_t ctl;
static uint8_t have_params;
static uint16_t rx_errors;         /* bad frames dropped since reset, saturating */
static uint8_t pending_flags;      /* RX_ERROR / WATCHDOG_TRIPPED, cleared by a reply */
static uint32_t last_valid_ms;
static uint8_t watchdog_tripped;
static float out_v, out_w;         /* the board's output (what it would drive) */

static uint8_t frame[WIRE_MAX_FRAME];
static uint8_t frame_len;
static uint8_t frame_overflow;

static void send(const message_t *m)
{
    uint8_t out[WIRE_MAX_FRAME];
    uint8_t n = wire_encode(m, out, sizeof out);
    if (n)
        uart_write(out, n);
}

static void bad_frame(void)
{
    /* Saturate rather than wrap: a count that went back to 0 would read as fewer
     * errors; 65535 reads as "at least that many". */
    if (rx_errors != UINT16_MAX)
        rx_errors++;
    pending_flags |= FLAG_RX_ERROR;
}

static void handle(message_t *m)
{
    last_valid_ms = millis();
    if (m->tag == MSG_PARAMS) {
        asmc_init(&ctl, &m->u.params.asmc);
        have_params = 1;
        watchdog_tripped = 0;
        uint32_t seq = m->u.params.seq;
        m->tag = MSG_ACK;
        m->u.ack.seq = seq;
        m->u.ack.firmware_version = FW_VERSION;
        m->u.ack.params_crc = wire_params_checksum(&ctl.p);
        m->u.ack.flags = pending_flags;
        pending_flags = 0;
        send(m);
    } else if (m->tag == MSG_STATE) {
        uint16_t seq = m->u.state.seq;
        uint8_t flags = pending_flags;
        asmc_out_t u = {0.0f, 0.0f, 0};
        uint32_t dt = 0;
        if (have_params) {
            uint32_t t0 = cycles();
            u = asmc_step(&ctl, &m->u.state);
            dt = cycles() - t0;
            watchdog_tripped = 0;
        } else {
            flags |= FLAG_NO_PARAMS;
        }
        out_v = u.v_mps;
        out_w = u.w_radps;
        m->tag = MSG_COMMAND;
        command_msg_t *c = &m->u.command;
        c->seq = seq;
        c->v_mps = out_v;
        c->w_radps = out_w;
        c->rho1 = ctl.rho[0];
        c->rho2 = ctl.rho[1];
        c->step_cycles = dt > UINT16_MAX ? UINT16_MAX : (uint16_t)dt;
        c->rx_errors = rx_errors;
        c->flags = (uint8_t)(flags | u.flags);
        pending_flags = 0;
        send(m);
    } else {
        bad_frame(); /* a board-to-host message sent to the board */
    }
}

static void on_byte(uint8_t b)
{
    if (b != 0) {
        if (frame_len < sizeof frame)
            frame[frame_len++] = b;
        else
            frame_overflow = 1;
        return;
    }
    if (frame_overflow) {
        bad_frame();
    } else if (frame_len > 0) {
        message_t m;
        if (wire_decode(frame, frame_len, &m) == WIRE_OK)
            handle(&m);
        else
            bad_frame();
    } /* an empty frame is a sync mark */
    frame_len = 0;
    frame_overflow = 0;
}

static void check_watchdog(void)
{
    if (!have_params || watchdog_tripped)
        return;
    if (millis() - last_valid_ms > ctl.p.watchdog_ms) {
        watchdog_tripped = 1;
        out_v = 0.0f;
        out_w = 0.0f;
        pending_flags |= FLAG_WATCHDOG_TRIPPED;
    }
}

int main(void)
{
    /* Timer0: CTC, clk/64, OCR0A = 249 -> 1 kHz */
    TCCR0A = _BV(WGM01);
    OCR0A = (uint8_t)(F_CPU / 64UL / 1000UL - 1UL);
    TIMSK0 = _BV(OCIE0A);
    TCCR0B = _BV(CS01) | _BV(CS00);
    /* Timer1: normal mode, clk/1, overflow interrupt */
    TCCR1A = 0;
    TCCR1B = _BV(CS10);
    TIMSK1 = _BV(TOIE1);
    uart_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();

    for (;;) {
        cli();
        if (rx_head == rx_tail) {
            sleep_enable();
            sei(); /* the instruction after SEI runs first: no lost wake-up */
            sleep_cpu();
            sleep_disable();
        }
        sei();
        while (rx_head != rx_tail) {
            uint8_t b = rx_buf[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1) & (RX_SIZE - 1));
            on_byte(b);
        }
        if (rx_overruns) {
            ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { rx_overruns = 0; }
            bad_frame();
        }
        check_watchdog();
    }
}
