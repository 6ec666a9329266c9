/*
 * codec_test.c - checks the firmware's wire codec (src/wire.c) against the exact
 * bytes the Rust side wrote into vectors.h: every good frame decodes to its values and
 * re-encodes to the same bytes, every bad frame is refused with the expected error,
 * and the params checksum matches. Runs on the emulated ATmega328P (the Rust test
 * reads the verdict from the pty) or on the host (`make host-test`).
 *
 * Output: one line, "CODEC PASS good=N bad=M" or "CODEC FAIL <vector> <what>".
 */
#include <string.h>

#include "vectors.h"
#include "wire.h"

#ifdef __AVR__
#include <avr/io.h>
#include <avr/sleep.h>
#ifndef BAUD
#define BAUD 115200UL
#endif
static void out_init(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)((F_CPU / 8UL + BAUD / 2UL) / BAUD - 1UL);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(TXEN0);
}
static void out_char(char c)
{
    while (!(UCSR0A & _BV(UDRE0)))
        ;
    UDR0 = (uint8_t)c;
}
#else
#include <stdio.h>
static void out_init(void) {}
static void out_char(char c) { putchar(c); }
#endif

static void out_str(const char *s)
{
    while (*s)
        out_char(*s++);
}

static void out_uint(unsigned v)
{
    char b[6];
    int n = 0;
    do {
        b[n++] = (char)('0' + v % 10);
        v /= 10;
    } while (v && n < 6);
    while (n)
        out_char(b[--n]);
}

static int fail(const char *name, const char *what)
{
    out_str("CODEC FAIL ");
    out_str(name);
    out_char(' ');
    out_str(what);
    out_char('\n');
    return 1;
}

/* Field-wise equality (a union compared with memcmp would also compare padding). */
static int same(const message_t *a, const message_t *b)
{
    uint8_t ea[WIRE_MAX_FRAME], eb[WIRE_MAX_FRAME];
    uint8_t na = wire_encode(a, ea, sizeof ea), nb = wire_encode(b, eb, sizeof eb);
    return a->tag == b->tag && na && na == nb && memcmp(ea, eb, na) == 0;
}

static int run(void)
{
    uint8_t buf[WIRE_MAX_FRAME];
    for (unsigned i = 0; i < N_GOOD_VECTORS; i++) {
        const good_vector_t *v = &GOOD_VECTORS[i];
        uint8_t n = wire_encode(&v->msg, buf, sizeof buf);
        if (n != v->len || memcmp(buf, v->frame, n) != 0)
            return fail(v->name, "encode differs from the Rust bytes");
        memcpy(buf, v->frame, v->len);
        message_t m;
        memset(&m, 0, sizeof m);
        if (wire_decode(buf, (uint8_t)(v->len - 1), &m) != WIRE_OK)
            return fail(v->name, "decode refused the Rust bytes");
        if (!same(&m, &v->msg))
            return fail(v->name, "decoded values differ");
    }
    for (unsigned i = 0; i < N_BAD_VECTORS; i++) {
        const bad_vector_t *v = &BAD_VECTORS[i];
        memcpy(buf, v->frame, v->len);
        message_t m;
        if (wire_decode(buf, v->len, &m) != v->expect)
            return fail(v->name, "bad frame not refused as expected");
    }
    if (wire_params_checksum(&GOOD_VECTORS[0].msg.u.params.asmc) != PARAMS_TABLE1_CRC)
        return fail("params_table1", "params checksum differs");
    out_str("CODEC PASS good=");
    out_uint(N_GOOD_VECTORS);
    out_str(" bad=");
    out_uint(N_BAD_VECTORS);
    out_char('\n');
    return 0;
}

int main(void)
{
    out_init();
    int r = run();
#ifdef __AVR__
    (void)r;
    for (;;) {
        /* repeat the verdict so a host that connects late still reads it */
        for (volatile uint32_t d = 0; d < 200000UL; d++)
            ;
        run();
    }
#else
    return r;
#endif
}
