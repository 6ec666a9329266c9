/*
 * asmc.c - eq. 27-43 in f32 (the board has no FPU: every float op is a soft-float
 * call of 100-500 cycles, so the step is written to need few of them; the board
 * reports the measured cycles in every reply).
 *
 *   ex  = dx cos th + dy sin th                             (eq. 7)
 *   ey  = -dx sin th + dy cos th                            (eq. 8)
 *   eth = wrap(thd - th) to [-pi, pi)
 *   s1  = ex,  s2 = ey + c eth                              (eq. 27-28)
 *   w   = (vd sin eth + c wd + l2 s2 + rho2 sw(s2)) / guard(c + ex)   (eq. 42)
 *   v   = vd cos eth + w' ey + l1 s1 + rho1 sw(s1)                   (eq. 43)
 *
 * with dx = Xd - X, dy = Yd - Y as the host sends them (f64 differences), and
 * vd cos eth = vxd cos th + vyd sin th and vd sin eth = vyd cos th - vxd sin th
 * (the frame carries the reference velocity vxd = vd cos thd, vyd = vd sin thd; the
 * same rotation as eq. 7-8, so one sin/cos per step, of th).
 *   rho_i += dt (g_i |s_i| - sigma rho_i), clamped to [0, rho_max]  (eq. 40-41)
 *           (skipped when the state frame asks to freeze adaptation)
 *
 * sw(s) = sign(s) with sign(0) = 0, or sat(s / phi) when phi = boundary_layer > 0.
 * guard(x) holds |x| at c_ex_min keeping its sign (+ at exactly 0).
 * rho_max = 0 means no cap. w' = w clipped to +-w_clip (the yaw rate the robot can
 * turn at, controller.asmc.clip_w_in_v); w_clip = 0 means w' = w (the paper).
 *
 * Cost (measured on the emulated ATmega328P, `hil-gateway bench`): one division (eq. 42);
 * sin and cos of th from one range reduction and two short polynomials (sincos_f),
 * instead of four avr-libc calls of ~1,700 cycles each (sin, cos of th and of eth);
 * dt g_i, 1 - dt sigma and 1/phi computed once at asmc_init; rho sw(s) as a sign choice
 * rather than a product; no product with a gain that is exactly 1; the finiteness,
 * sign and order tests of positive floats on their bits rather than by soft-float
 * comparisons.
 */
#include "asmc.h"

#include <math.h>
#include <string.h>

#define PI_F 3.14159265358979f
#define TWO_PI_F 6.28318530717959f

/* f32(pi/2) and f32(pi): |x| - these is exact for the |x| each is used with
 * (Sterbenz); the reduced argument is then off by pi/2 - f32(pi/2) = -4.4e-8 (or twice
 * that), below half an f32 ulp of the result. */
#define PIO2_F 1.5707963705062866f
#define PI_F32 3.1415927410125732f

/* sin r = r + r z (S1 + z (S2 + z S3)), z = r^2: Cephes' single-precision kernel on
 * [-pi/4, pi/4]. cos r = 1 + z (C1 + z (C2 + z C3)): minimax (Remez on the absolute
 * error) of degree 6, 3.2e-8 off before rounding, 9e-8 with f32 evaluation. */
#define S1 -1.6666654611e-1f
#define S2 8.3321608736e-3f
#define S3 -1.9515295891e-4f
#define C1 -0.49999894781372334f
#define C2 0.04165629457852355f
#define C3 -0.0013597823112069397f

static uint32_t bits(float x)
{
    uint32_t u;
    memcpy(&u, &x, 4);
    return u;
}

static uint8_t is_fin(float x)
{
    return (bits(x) & 0x7F800000UL) != 0x7F800000UL;
}

/* Bit patterns of non-negative floats order as the floats do. */
#define BITS_PIO4 0x3F490FDBUL   /* f32(pi/4) */
#define BITS_3PIO4 0x4016CBE4UL  /* f32(3 pi/4) */
#define BITS_5PIO4 0x407B53D1UL  /* f32(5 pi/4) */

/* sin x and cos x at once. |x| <= 5 pi/4 (every wrapped angle): |x| = q pi/2 + r with
 * |r| <= pi/4, then both kernels on r; beyond that avr-libc (never on the wrapped
 * angles the gateway sends). */
static void sincos_f(float x, float *sp, float *cp)
{
    float ax = fabsf(x), r;
    uint32_t b = bits(ax);
    uint8_t q;
    if (b <= BITS_PIO4) {
        r = ax;
        q = 0;
    } else if (b <= BITS_3PIO4) {
        r = ax - PIO2_F;
        q = 1;
    } else if (b <= BITS_5PIO4) {
        r = ax - PI_F32;
        q = 2;
    } else {
        *sp = sinf(x);
        *cp = cosf(x);
        return;
    }
    float z = r * r;
    float sr = r + r * z * (S1 + z * (S2 + z * S3));
    float cr = 1.0f + z * (C1 + z * (C2 + z * C3));
    float s, c;
    if (q == 0) {
        s = sr;
        c = cr;
    } else if (q == 1) { /* |x| = pi/2 + r */
        s = cr;
        c = -sr;
    } else { /* |x| = pi + r */
        s = -sr;
        c = -cr;
    }
    *sp = (bits(x) & 0x80000000UL) ? -s : s; /* sin is odd, cos even */
    *cp = c;
}

#define BITS_PI 0x40490FDBUL /* f32(pi) = PI_F */

/* In [-pi, pi) (as PI_F rounds): */
static uint8_t in_pi_range(float a)
{
    uint32_t b = bits(a);
    return (b & 0x80000000UL) ? (b & 0x7FFFFFFFUL) <= BITS_PI : b < BITS_PI;
}

/* To [-pi, pi): one add or subtract for |a| < 3 pi (a difference of two wrapped
 * angles), fmodf only beyond. */
static float wrap_angle(float a)
{
    if (in_pi_range(a))
        return a;
    a = (bits(a) & 0x80000000UL) ? a + TWO_PI_F : a - TWO_PI_F;
    if (in_pi_range(a))
        return a;
    float r = fmodf(a + PI_F, TWO_PI_F);
    if (r < 0.0f)
        r += TWO_PI_F;
    r -= PI_F;
    if (r >= PI_F)
        r -= TWO_PI_F;
    return r;
}

static float clamp_gain(const asmc_t *a, float g)
{
    uint32_t b = bits(g);
    if ((int32_t)b <= 0 || b > 0x7F800000UL) /* g <= 0 (either zero), or NaN */
        return 0.0f;
    if (a->has_cap && b > bits(a->p.rho_max))
        return a->p.rho_max;
    return g;
}

/* k x, skipping the soft-float call when k is exactly 1 (x * 1 == x in IEEE 754, NaN
 * included: the same result, ~150 cycles less; Table 1 has c = lambda2 = 1). */
static float scale(uint8_t k_is_one, float k, float x)
{
    return k_is_one ? x : k * x;
}

/* rho sw(s): sign(s) rho, or sat(s / phi) rho. */
static float sw_gain(const asmc_t *a, float rho, float s)
{
    uint32_t sb = bits(s), mag = sb & 0x7FFFFFFFUL;
    if (a->has_bl && mag < a->phi_bits) /* |s| < phi: rho s / phi */
        return rho * (s * a->inv_phi);
    if (mag == 0)
        return 0.0f;
    return (sb & 0x80000000UL) ? -rho : rho;
}

void asmc_init(asmc_t *a, const asmc_params_t *p)
{
    a->p = *p;
    a->has_cap = p->rho_max > 0.0f;
    a->clip_bits = p->w_clip > 0.0f ? bits(p->w_clip) : 0;
    a->has_bl = p->boundary_layer > 0.0f;
    a->has_leak = p->leakage != 0.0f && p->dt_s > 0.0f;
    a->phi_bits = a->has_bl ? bits(p->boundary_layer) : 0;
    a->c_is_one = p->c == 1.0f;
    a->l1_is_one = p->lambda1 == 1.0f;
    a->l2_is_one = p->lambda2 == 1.0f;
    a->c_ex_min_bits = p->c_ex_min > 0.0f ? bits(p->c_ex_min) : 0;
    a->rho[0] = clamp_gain(a, p->rho_init[0]);
    a->rho[1] = clamp_gain(a, p->rho_init[1]);
    float dt = p->dt_s > 0.0f ? p->dt_s : 0.0f;
    a->dt_gamma[0] = dt * p->gamma1;
    a->dt_gamma[1] = dt * p->gamma2;
    a->keep = 1.0f - dt * p->leakage;
    a->inv_phi = a->has_bl ? 1.0f / p->boundary_layer : 0.0f;
}

/* rho + dt (g |s| - sigma rho) = (1 - dt sigma) rho + dt g |s| */
static float adapt(const asmc_t *a, float rho, float dt_gamma, float s)
{
    float kept = a->has_leak ? a->keep * rho : rho;
    return clamp_gain(a, kept + dt_gamma * fabsf(s));
}

asmc_out_t asmc_step(asmc_t *a, const state_msg_t *s)
{
    asmc_out_t out = {0.0f, 0.0f, 0};
    const asmc_params_t *p = &a->p;
    if (!(is_fin(s->dx_m) && is_fin(s->dy_m) && is_fin(s->thd_rad) && is_fin(s->vxd_mps) &&
          is_fin(s->vyd_mps) && is_fin(s->wd_radps) && is_fin(s->theta_rad))) {
        out.flags = FLAG_NON_FINITE;
        return out;
    }
    float sth, cth;
    sincos_f(s->theta_rad, &sth, &cth);
    float dx = s->dx_m, dy = s->dy_m;
    float ex = dx * cth + dy * sth; /* eq. 7 */
    float ey = dy * cth - dx * sth; /* eq. 8 */
    float eth = wrap_angle(s->thd_rad - s->theta_rad);
    float vd_ceth = s->vxd_mps * cth + s->vyd_mps * sth; /* vd cos eth */
    float vd_seth = s->vyd_mps * cth - s->vxd_mps * sth; /* vd sin eth */

    float s1 = ex;              /* eq. 27 */
    float s2 = ey + scale(a->c_is_one, p->c, eth); /* eq. 28 */
    float den = p->c + ex;
    if ((bits(den) & 0x7FFFFFFFUL) < a->c_ex_min_bits) { /* |den| < c_ex_min */
        den = den < 0.0f ? -p->c_ex_min : p->c_ex_min; /* + at exactly 0 */
        out.flags |= FLAG_GUARD_ACTIVE;
    }
    float w = (vd_seth + scale(a->c_is_one, p->c, s->wd_radps) + scale(a->l2_is_one, p->lambda2, s2) +
               sw_gain(a, a->rho[1], s2)) /
              den;                                                                        /* eq. 42 */
    float wv = w; /* eq. 43 with the yaw rate the robot can turn at */
    if (a->clip_bits && (bits(w) & 0x7FFFFFFFUL) > a->clip_bits) /* |w| > w_clip (NaN too) */
        wv = (bits(w) & 0x80000000UL) ? -p->w_clip : p->w_clip;
    float v = vd_ceth + wv * ey + scale(a->l1_is_one, p->lambda1, s1) + sw_gain(a, a->rho[0], s1); /* eq. 43 */
    if (!(is_fin(v) && is_fin(w))) {
        out.flags |= FLAG_NON_FINITE;
        return out;
    }
    if (!(s->flags & STATE_FREEZE_ADAPTATION)) {
        /* eq. 40-41, explicit Euler after u_k */
        a->rho[0] = adapt(a, a->rho[0], a->dt_gamma[0], s1);
        a->rho[1] = adapt(a, a->rho[1], a->dt_gamma[1], s2);
    }
    out.v_mps = v;
    out.w_radps = w;
    return out;
}
