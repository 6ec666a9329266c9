/*
 * wire.c - encode and decode the frames of wire.h, byte for byte as the host's
 * postcard + COBS + CRC-16 (hil-gateway/src/wire.rs). firmware/test/vectors.h pins the
 * bytes; test/codec_test.c checks them on the emulated board.
 */
#include "wire.h"

#include <string.h>
#ifdef __AVR__
#include <util/crc16.h>
#endif

uint16_t wire_crc16(const uint8_t *p, uint8_t n)
{
    uint16_t crc = 0xFFFF;
    for (uint8_t i = 0; i < n; i++) {
#ifdef __AVR__
        /* avr-libc's branch-free form of the loop below (~20 cycles a byte instead of
         * ~100): the board checks one frame and makes another every period. */
        crc = _crc_xmodem_update(crc, p[i]);
#else
        crc ^= (uint16_t)p[i] << 8;
        for (uint8_t b = 0; b < 8; b++)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
#endif
    }
    return crc;
}

/* ---- postcard writer ---------------------------------------------------------- */

typedef struct {
    uint8_t *p;
    uint8_t n, cap, err;
} wbuf_t;

static void put_u8(wbuf_t *w, uint8_t b)
{
    if (w->n < w->cap)
        w->p[w->n++] = b;
    else
        w->err = 1;
}

static void put_varint(wbuf_t *w, uint32_t v)
{
    while (v >= 0x80) {
        put_u8(w, (uint8_t)(v | 0x80));
        v >>= 7;
    }
    put_u8(w, (uint8_t)v);
}

static void put_f32(wbuf_t *w, float f)
{
    uint8_t b[4];
    memcpy(b, &f, 4); /* both targets are little-endian, as postcard's f32 */
    for (uint8_t i = 0; i < 4; i++)
        put_u8(w, b[i]);
}

static void put_params(wbuf_t *w, const asmc_params_t *a)
{
    put_f32(w, a->lambda1);
    put_f32(w, a->lambda2);
    put_f32(w, a->c);
    put_f32(w, a->gamma1);
    put_f32(w, a->gamma2);
    put_f32(w, a->c_ex_min);
    put_f32(w, a->boundary_layer);
    put_f32(w, a->leakage);
    put_f32(w, a->rho_max);
    put_f32(w, a->dt_s);
    put_f32(w, a->rho_init[0]);
    put_f32(w, a->rho_init[1]);
    put_varint(w, a->watchdog_ms);
}

static void put_body(wbuf_t *w, const message_t *m)
{
    put_varint(w, m->tag);
    switch (m->tag) {
    case MSG_PARAMS:
        put_varint(w, m->u.params.seq);
        put_params(w, &m->u.params.asmc);
        break;
    case MSG_ACK:
        put_varint(w, m->u.ack.seq);
        put_varint(w, m->u.ack.firmware_version);
        put_varint(w, m->u.ack.params_crc);
        put_u8(w, m->u.ack.flags);
        break;
    case MSG_STATE: {
        const state_msg_t *s = &m->u.state;
        put_varint(w, s->seq);
        put_f32(w, s->dx_m);
        put_f32(w, s->dy_m);
        put_f32(w, s->thd_rad);
        put_f32(w, s->vxd_mps);
        put_f32(w, s->vyd_mps);
        put_f32(w, s->wd_radps);
        put_f32(w, s->theta_rad);
        put_u8(w, s->flags);
        break;
    }
    case MSG_COMMAND: {
        const command_msg_t *c = &m->u.command;
        put_varint(w, c->seq);
        put_f32(w, c->v_mps);
        put_f32(w, c->w_radps);
        put_f32(w, c->rho1);
        put_f32(w, c->rho2);
        put_varint(w, c->step_cycles);
        put_varint(w, c->rx_errors);
        put_u8(w, c->flags);
        break;
    }
    default:
        w->err = 1;
    }
}

uint16_t wire_params_checksum(const asmc_params_t *p)
{
    uint8_t buf[WIRE_MAX_FRAME];
    wbuf_t w = {buf, 0, sizeof buf, 0};
    put_params(&w, p);
    return w.err ? 0 : wire_crc16(buf, w.n);
}

uint8_t wire_encode(const message_t *m, uint8_t *out, uint8_t cap)
{
    /* raw = len | body | crc (body < 128 bytes, so len is a one-byte varint) */
    uint8_t raw[WIRE_MAX_FRAME];
    wbuf_t w = {raw + 1, 0, sizeof raw - 3, 0};
    put_body(&w, m);
    if (w.err || w.n >= 128)
        return 0;
    uint8_t len = w.n;
    raw[0] = len;
    uint16_t crc = wire_crc16(raw + 1, len);
    raw[1 + len] = (uint8_t)crc;
    raw[2 + len] = (uint8_t)(crc >> 8);
    uint8_t nraw = (uint8_t)(len + 3);

    /* COBS: each code byte is the distance to the next zero (or block end). */
    if ((uint16_t)nraw + 2 > cap)
        return 0;
    uint8_t code_at = 0, o = 1, code = 1;
    for (uint8_t i = 0; i < nraw; i++) {
        if (raw[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            out[o++] = raw[i];
            code++;
            /* blocks of 254 cannot occur: frames are shorter */
        }
    }
    out[code_at] = code;
    out[o++] = 0;
    return o;
}

/* ---- postcard reader ---------------------------------------------------------- */

typedef struct {
    const uint8_t *p;
    uint8_t n, pos, err;
} rbuf_t;

static uint8_t get_u8(rbuf_t *r)
{
    if (r->pos < r->n)
        return r->p[r->pos++];
    r->err = 1;
    return 0;
}

/* LEB128 of at most max_bytes; the last byte may hold at most last_max (postcard's
 * rule, so both sides accept the same bytes). */
static uint32_t get_varint(rbuf_t *r, uint8_t max_bytes, uint8_t last_max)
{
    uint32_t out = 0;
    for (uint8_t i = 0; i < max_bytes; i++) {
        uint8_t b = get_u8(r);
        if (r->err)
            return 0;
        out |= (uint32_t)(b & 0x7F) << (7 * i);
        if (!(b & 0x80)) {
            if (i == max_bytes - 1 && b > last_max)
                r->err = 1;
            return out;
        }
    }
    r->err = 1;
    return 0;
}

#define get_u32(r) get_varint((r), 5, 0x0F)
#define get_u16(r) ((uint16_t)get_varint((r), 3, 0x03))

static float get_f32(rbuf_t *r)
{
    uint8_t b[4];
    for (uint8_t i = 0; i < 4; i++)
        b[i] = get_u8(r);
    float f;
    memcpy(&f, b, 4);
    return f;
}

static void get_params(rbuf_t *r, asmc_params_t *a)
{
    a->lambda1 = get_f32(r);
    a->lambda2 = get_f32(r);
    a->c = get_f32(r);
    a->gamma1 = get_f32(r);
    a->gamma2 = get_f32(r);
    a->c_ex_min = get_f32(r);
    a->boundary_layer = get_f32(r);
    a->leakage = get_f32(r);
    a->rho_max = get_f32(r);
    a->dt_s = get_f32(r);
    a->rho_init[0] = get_f32(r);
    a->rho_init[1] = get_f32(r);
    a->watchdog_ms = get_u16(r);
}

uint8_t wire_decode(uint8_t *frame, uint8_t n, message_t *m)
{
    /* Undo COBS in place: the output never overtakes the input. */
    uint8_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = frame[i++];
        if (code == 0 || (uint16_t)i + code - 1 > n)
            return WIRE_ERR_MALFORMED;
        for (uint8_t k = 1; k < code; k++)
            frame[o++] = frame[i++];
        if (code < 0xFF && i < n)
            frame[o++] = 0;
    }
    /* raw = len | body | crc */
    if (o < 3 || frame[0] >= 0x80 || (uint16_t)frame[0] + 3 != o)
        return WIRE_ERR_MALFORMED;
    uint8_t len = frame[0];
    const uint8_t *body = frame + 1;
    uint16_t crc = (uint16_t)body[len] | ((uint16_t)body[len + 1] << 8);
    if (wire_crc16(body, len) != crc)
        return WIRE_ERR_CRC;

    rbuf_t r = {body, len, 0, 0};
    uint32_t tag = get_u32(&r);
    m->tag = (uint8_t)tag;
    switch (tag) {
    case MSG_PARAMS:
        m->u.params.seq = get_u32(&r);
        get_params(&r, &m->u.params.asmc);
        break;
    case MSG_ACK:
        m->u.ack.seq = get_u32(&r);
        m->u.ack.firmware_version = get_u16(&r);
        m->u.ack.params_crc = get_u16(&r);
        m->u.ack.flags = get_u8(&r);
        break;
    case MSG_STATE: {
        state_msg_t *s = &m->u.state;
        s->seq = get_u16(&r);
        s->dx_m = get_f32(&r);
        s->dy_m = get_f32(&r);
        s->thd_rad = get_f32(&r);
        s->vxd_mps = get_f32(&r);
        s->vyd_mps = get_f32(&r);
        s->wd_radps = get_f32(&r);
        s->theta_rad = get_f32(&r);
        s->flags = get_u8(&r);
        break;
    }
    case MSG_COMMAND: {
        command_msg_t *c = &m->u.command;
        c->seq = get_u16(&r);
        c->v_mps = get_f32(&r);
        c->w_radps = get_f32(&r);
        c->rho1 = get_f32(&r);
        c->rho2 = get_f32(&r);
        c->step_cycles = get_u16(&r);
        c->rx_errors = get_u16(&r);
        c->flags = get_u8(&r);
        break;
    }
    default:
        return WIRE_ERR_MALFORMED;
    }
    if (r.err || r.pos != r.n)
        return WIRE_ERR_MALFORMED;
    return WIRE_OK;
}
