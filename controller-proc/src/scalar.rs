//! The small float trait the controllers' math is written over, so the very same code
//! runs on `f64` (the stages, the lab, the live runtime) and on a counting number type
//! (`lab complexity`: floating-point operations per step, counted by running the real
//! code rather than estimated by hand).
//!
//! [`Real::c`] lifts a constant or an input into the type; it is not an operation.
//! Everything else a controller does to a number goes through the operators and methods
//! below, so a counting implementation sees every one of them. The `f64` impl is a set
//! of `#[inline(always)]` forwards to the standard methods: same results bit for bit,
//! same speed.
//!
//! [`body_error`] and [`wrap_angle`] are the generic forms of
//! `asmc_cbf::BodyError::between` and `asmc_cbf::geometry::wrap_angle` (eq. 7-8), with the
//! same operation order, so on `f64` they give identical results (tested).

use std::ops::{Add, Div, Mul, Neg, Sub};

/// A real number type for the controller math (see the module docs).
pub trait Real:
    Copy
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// A constant or input value (not counted as an operation).
    fn c(v: f64) -> Self;
    /// The value as `f64` (not counted).
    fn to_f64(self) -> f64;
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    /// `(sin, cos)`, as `f64::sin_cos`.
    fn sin_cos(self) -> (Self, Self);
    fn abs(self) -> Self;
    fn sqrt(self) -> Self;
    /// `self.atan2(x)` = atan2(self, x).
    fn atan2(self, x: Self) -> Self;
    /// Euclidean remainder, as `f64::rem_euclid`.
    fn rem_euclid(self, rhs: Self) -> Self;
    fn is_finite(self) -> bool;
}

impl Real for f64 {
    #[inline(always)]
    fn c(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        f64::atan2(self, x)
    }
    #[inline(always)]
    fn rem_euclid(self, rhs: Self) -> Self {
        f64::rem_euclid(self, rhs)
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
}

/// Wrap an angle to `[-pi, pi)` (as `asmc_cbf::geometry::wrap_angle`).
#[inline]
pub fn wrap_angle<T: Real>(a: T) -> T {
    let pi = T::c(std::f64::consts::PI);
    let two_pi = T::c(2.0 * std::f64::consts::PI);
    let mut r = (a + pi).rem_euclid(two_pi) - pi;
    if r >= pi {
        r = r - two_pi;
    }
    r
}

/// Body-frame errors `[ex, ey, eth]` of the pose `(x, y, th)` against the desired pose
/// `(xd, yd, thd)`, eq. 7-8 (as `asmc_cbf::BodyError::between`).
#[inline]
pub fn body_error<T: Real>(xd: T, yd: T, thd: T, x: T, y: T, th: T) -> [T; 3] {
    let (s, c) = th.sin_cos();
    let dx = xd - x;
    let dy = yd - y;
    [
        dx * c + dy * s,  // eq. 7
        -dx * s + dy * c, // eq. 8
        wrap_angle(thd - th),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use asmc_cbf::{BodyError, Pose};

    #[test]
    fn generic_body_error_equals_the_runtime_one_bit_for_bit() {
        for i in 0..200 {
            let f = i as f64;
            let pose = Pose::new(0.37 * f - 20.0, 5.0 - 0.11 * f, 0.29 * f - 30.0);
            let (xd, yd, thd) = (3.0 - 0.05 * f, 0.07 * f, 1.7 - 0.13 * f);
            let a = BodyError::between(xd, yd, thd, &pose);
            let b = body_error(xd, yd, thd, pose.x_m, pose.y_m, pose.theta_rad);
            assert_eq!([a.ex_m, a.ey_m, a.eth_rad], b);
        }
    }
}
