/*
 * asmc.h - adaptive sliding mode controller, paper eq. 27-43, in f32.
 * The same law, guard and options as controller-proc/src/asmc.rs (the reference).
 */
#ifndef ASMC_H
#define ASMC_H

#include "wire.h"

typedef struct {
    asmc_params_t p;
    float rho[2]; /* adaptive gains: the ones the next step uses */
} asmc_t;

typedef struct {
    float v_mps, w_radps;
    uint8_t flags; /* FLAG_GUARD_ACTIVE, FLAG_NON_FINITE */
} asmc_out_t;

/* Take parameters; gains start at rho_init (clamped to [0, rho_max]). */
void asmc_init(asmc_t *a, const asmc_params_t *p);

/* One step: u_k with rho_k (eq. 42-43), then rho_{k+1} = rho_k + dt (g |s| - sigma rho)
 * clamped to [0, rho_max] (eq. 40-41). Non-finite input or result: zero command,
 * gains unchanged. */
asmc_out_t asmc_step(asmc_t *a, const state_msg_t *s);

#endif
