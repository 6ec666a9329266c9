/*
 * asmc.h - adaptive sliding mode controller, paper eq. 27-43, in f32.
 * The same law, guard and options as controller-proc/src/asmc.rs (the reference).
 */
#ifndef ASMC_H
#define ASMC_H

#include "wire.h"

typedef struct {
    asmc_params_t p; /* as received (the Ack's checksum re-encodes these) */
    float rho[2];    /* adaptive gains: the ones the next step uses */
    /* derived once in asmc_init: dt g_i, 1 - dt sigma, 1/phi, the bits of phi and of
     * c_ex_min (0 when it is not positive: no guard), and which options are on */
    float dt_gamma[2], keep, inv_phi;
    uint32_t phi_bits, c_ex_min_bits, clip_bits; /* clip_bits: of w_clip, 0 = no clip */
    uint8_t has_cap, has_bl, has_leak, c_is_one, l1_is_one, l2_is_one;
} asmc_t;

typedef struct {
    float v_mps, w_radps;
    uint8_t flags; /* FLAG_GUARD_ACTIVE, FLAG_NON_FINITE */
} asmc_out_t;

/* Take parameters; gains start at rho_init (clamped to [0, rho_max]). */
void asmc_init(asmc_t *a, const asmc_params_t *p);

/* One step: u_k with rho_k (eq. 42-43), then rho_{k+1} = rho_k + dt (g |s| - sigma rho)
 * clamped to [0, rho_max] (eq. 40-41), dt = p.dt_s; no update when s->flags has
 * STATE_FREEZE_ADAPTATION. Non-finite input or result: zero command, gains unchanged. */
asmc_out_t asmc_step(asmc_t *a, const state_msg_t *s);

#endif
