/*
 * wire.h - the serial frame format shared with the host (hil-gateway/src/wire.rs).
 *
 * frame = COBS( len | body | crc_lo crc_hi ) 0x00
 * body  = postcard(Message): varint tag, then the fields in order; u32/u16 as LEB128
 *         varints, u8 as one byte, f32 as four little-endian bytes.
 * crc   = CRC-16/IBM-3740 (poly 0x1021, init 0xFFFF) over body.
 *
 * Portable C99 (no AVR headers): it builds for the board and for the host.
 */
#ifndef WIRE_H
#define WIRE_H

#include <stdint.h>

/* Protocol version reported in the Ack; FIRMWARE_VERSION in wire.rs. */
#define FW_VERSION 3

/* Longest frame either side accepts, delimiter included. */
#define WIRE_MAX_FRAME 64

enum { MSG_PARAMS = 0, MSG_ACK = 1, MSG_STATE = 2, MSG_COMMAND = 3 };

/* CommandFrame / Ack flag bits. */
#define FLAG_WATCHDOG_TRIPPED (1u << 0)
#define FLAG_NO_PARAMS (1u << 1)
#define FLAG_RX_ERROR (1u << 2)
#define FLAG_GUARD_ACTIVE (1u << 3)
#define FLAG_NON_FINITE (1u << 4)

/* StateFrame flag bits (host -> board). */
#define STATE_FREEZE_ADAPTATION (1u << 0) /* skip the eq. 40-41 update this period */

/* wire_decode results */
#define WIRE_OK 0
#define WIRE_ERR_CRC 1
#define WIRE_ERR_MALFORMED 2

typedef struct {
    float lambda1, lambda2, c, gamma1, gamma2, c_ex_min, boundary_layer, leakage, rho_max;
    float w_clip; /* eq. 43's w ey uses w clipped to +-w_clip, rad/s; 0 = unclipped */
    float dt_s; /* period of the adaptive-law Euler step, s */
    float rho_init[2];
    uint16_t watchdog_ms;
} asmc_params_t;

typedef struct {
    uint32_t seq;
    asmc_params_t asmc;
} params_msg_t;

typedef struct {
    uint32_t seq;
    uint16_t firmware_version;
    uint16_t params_crc;
    uint8_t flags;
} ack_msg_t;

typedef struct {
    uint16_t seq; /* low 16 bits of the plant's tick */
    float dx_m, dy_m; /* position error, world frame: Xd - X, Yd - Y (host, in f64) */
    float thd_rad;
    float vxd_mps, vyd_mps; /* reference velocity, world frame: vd cos thd, vd sin thd */
    float wd_radps, theta_rad;
    uint8_t flags; /* STATE_FREEZE_ADAPTATION */
} state_msg_t;

typedef struct {
    uint16_t seq;
    float v_mps, w_radps, rho1, rho2;
    uint16_t step_cycles; /* saturates at 65535 */
    uint16_t rx_errors;
    uint8_t flags;
} command_msg_t;

typedef struct {
    uint8_t tag;
    union {
        params_msg_t params;
        ack_msg_t ack;
        state_msg_t state;
        command_msg_t command;
    } u;
} message_t;

/* CRC-16/IBM-3740 of n bytes. */
uint16_t wire_crc16(const uint8_t *p, uint8_t n);

/* Encode one complete frame (delimiter included) into out; returns its length, or 0
 * when it does not fit in cap. */
uint8_t wire_encode(const message_t *m, uint8_t *out, uint8_t cap);

/* Decode one frame given without its 0x00 delimiter; frame is overwritten (COBS is
 * undone in place). Returns WIRE_OK, WIRE_ERR_CRC or WIRE_ERR_MALFORMED. */
uint8_t wire_decode(uint8_t *frame, uint8_t n, message_t *m);

/* CRC-16 of the postcard encoding of the parameters (the Ack's params_crc). */
uint16_t wire_params_checksum(const asmc_params_t *p);

#endif
