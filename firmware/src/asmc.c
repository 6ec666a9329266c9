/*
 * asmc.c - eq. 27-43 in f32 (the board has no FPU: ~35 soft-float ops + sinf/cosf,
 * about 0.5 ms at 16 MHz; the board reports the measured cycles).
 *
 *   ex  = (xd - x) cos th + (yd - y) sin th                 (eq. 7)
 *   ey  = -(xd - x) sin th + (yd - y) cos th                (eq. 8)
 *   eth = wrap(thd - th) to [-pi, pi)
 *   s1  = ex,  s2 = ey + c eth                              (eq. 27-28)
 *   w   = (vd sin eth + c wd + l2 s2 + rho2 sw(s2)) / guard(c + ex)   (eq. 42)
 *   v   = vd cos eth + w ey + l1 s1 + rho1 sw(s1)                    (eq. 43)
 *   rho_i += dt (g_i |s_i| - sigma rho_i), clamped to [0, rho_max]  (eq. 40-41)
 *
 * sw(s) = sign(s) with sign(0) = 0, or sat(s / phi) when phi = boundary_layer > 0.
 * guard(x) holds |x| at c_ex_min keeping its sign (+ at exactly 0).
 * rho_max = 0 means no cap.
 */
#include "asmc.h"

#include <math.h>

#define PI_F 3.14159265358979f
#define TWO_PI_F 6.28318530717959f

static uint8_t is_fin(float x)
{
    return isfinite(x) ? 1 : 0;
}

static float wrap_angle(float a)
{
    if (a >= -PI_F && a < PI_F)
        return a; /* the usual case: skips ~1,000 cycles of fmodf */
    float r = fmodf(a + PI_F, TWO_PI_F);
    if (r < 0.0f)
        r += TWO_PI_F;
    r -= PI_F;
    if (r >= PI_F)
        r -= TWO_PI_F;
    return r;
}

static float clamp_gain(const asmc_params_t *p, float g)
{
    if (!(g > 0.0f))
        return 0.0f;
    if (p->rho_max > 0.0f && g > p->rho_max)
        return p->rho_max;
    return g;
}

static float sw(const asmc_params_t *p, float s)
{
    if (p->boundary_layer > 0.0f) {
        float q = s / p->boundary_layer;
        return q > 1.0f ? 1.0f : (q < -1.0f ? -1.0f : q);
    }
    return s > 0.0f ? 1.0f : (s < 0.0f ? -1.0f : 0.0f);
}

void asmc_init(asmc_t *a, const asmc_params_t *p)
{
    a->p = *p;
    a->rho[0] = clamp_gain(p, p->rho_init[0]);
    a->rho[1] = clamp_gain(p, p->rho_init[1]);
}

asmc_out_t asmc_step(asmc_t *a, const state_msg_t *s)
{
    asmc_out_t out = {0.0f, 0.0f, 0};
    const asmc_params_t *p = &a->p;
    if (!(is_fin(s->xd_m) && is_fin(s->yd_m) && is_fin(s->thd_rad) && is_fin(s->vd_mps) &&
          is_fin(s->wd_radps) && is_fin(s->x_m) && is_fin(s->y_m) && is_fin(s->theta_rad) &&
          is_fin(s->dt_s))) {
        out.flags = FLAG_NON_FINITE;
        return out;
    }
    float sth = sinf(s->theta_rad), cth = cosf(s->theta_rad);
    float dx = s->xd_m - s->x_m, dy = s->yd_m - s->y_m;
    float ex = dx * cth + dy * sth;  /* eq. 7 */
    float ey = -dx * sth + dy * cth; /* eq. 8 */
    float eth = wrap_angle(s->thd_rad - s->theta_rad);

    float s1 = ex;              /* eq. 27 */
    float s2 = ey + p->c * eth; /* eq. 28 */
    float den = p->c + ex;
    if (!(fabsf(den) >= p->c_ex_min)) {
        den = den < 0.0f ? -p->c_ex_min : p->c_ex_min;
        out.flags |= FLAG_GUARD_ACTIVE;
    }
    float w = (s->vd_mps * sinf(eth) + p->c * s->wd_radps + p->lambda2 * s2 +
               a->rho[1] * sw(p, s2)) / den;                                         /* eq. 42 */
    float v = s->vd_mps * cosf(eth) + w * ey + p->lambda1 * s1 + a->rho[0] * sw(p, s1); /* eq. 43 */
    if (!(is_fin(v) && is_fin(w))) {
        out.flags |= FLAG_NON_FINITE;
        return out;
    }
    if (s->dt_s > 0.0f) {
        /* eq. 40-41, explicit Euler after u_k */
        a->rho[0] = clamp_gain(p, a->rho[0] + s->dt_s * (p->gamma1 * fabsf(s1) - p->leakage * a->rho[0]));
        a->rho[1] = clamp_gain(p, a->rho[1] + s->dt_s * (p->gamma2 * fabsf(s2) - p->leakage * a->rho[1]));
    }
    out.v_mps = v;
    out.w_radps = w;
    return out;
}
