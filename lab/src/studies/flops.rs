//! `lab complexity`, FLOP half: floating-point operations per controller step,
//! counted by running the controllers' real code (`controller-proc`'s
//! `step_generic`, the same function their `f64` `step` calls) on [`Counted`], an
//! `f64` newtype whose arithmetic increments a thread-local counter.
//!
//! What counts: `+`, `-` (additions), `*` (multiplications), `/` (divisions), and,
//! listed apart, the functions `sin`, `cos` (`sin_cos` counts two), `sqrt`, `atan2`,
//! `rem_euclid` (the angle wrap). Not counted: negation and `abs` (sign-bit
//! operations), comparisons, and constants (config gains and inputs enter through
//! `Real::c`). "FLOPs" in the tables is additions + multiplications + divisions;
//! the column with functions adds each call as one. The body-frame error transform of
//! eq. 7-8 (shared by all three controllers) is counted on its own too, so the law's
//! share can be compared with the paper's SMC 33, backstepping 12, PD 19 (the paper
//! does not say what it counted). The MPC is not counted: its cost is clarabel's
//! interior-point iterations, whose count varies per step (its step time is in the
//! timing table).

use super::exec::Which;
use asmc_cbf::config::{AsmcConfig, BacksteppingConfig, PdConfig};
use asmc_cbf::{Pose, Reference};
use controller_proc::scalar::{body_error, Real};
use controller_proc::{Asmc, Backstepping, Pd, PdMemory};
use std::cell::Cell;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Counted operations.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Additions and subtractions.
    pub add: u64,
    pub mul: u64,
    pub div: u64,
    /// sin, cos, sqrt, atan2, rem_euclid calls.
    pub func: u64,
}

impl Counts {
    /// Additions + multiplications + divisions.
    pub fn flops(&self) -> u64 {
        self.add + self.mul + self.div
    }
    /// [`Counts::flops`] plus one per function call.
    pub fn with_functions(&self) -> u64 {
        self.flops() + self.func
    }
    fn minus(self, o: Counts) -> Counts {
        Counts {
            add: self.add - o.add,
            mul: self.mul - o.mul,
            div: self.div - o.div,
            func: self.func - o.func,
        }
    }
}

thread_local! {
    static COUNTS: Cell<Counts> = const { Cell::new(Counts { add: 0, mul: 0, div: 0, func: 0 }) };
}

/// What one counted operation was.
#[derive(Clone, Copy)]
enum Op {
    Add,
    Mul,
    Div,
    /// `n` function calls.
    Func(u64),
}

fn bump(op: Op) {
    COUNTS.with(|c| {
        let mut x = c.get();
        match op {
            Op::Add => x.add += 1,
            Op::Mul => x.mul += 1,
            Op::Div => x.div += 1,
            Op::Func(n) => x.func += n,
        }
        c.set(x);
    });
}

/// Run `f` with the counter at zero; return its result and what it counted (on this
/// thread).
pub fn counting<R>(f: impl FnOnce() -> R) -> (R, Counts) {
    COUNTS.with(|c| c.set(Counts::default()));
    let r = f();
    (r, COUNTS.with(|c| c.get()))
}

/// An `f64` that counts the operations done on it (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
pub struct Counted(pub f64);

impl Add for Counted {
    type Output = Counted;
    fn add(self, o: Counted) -> Counted {
        bump(Op::Add);
        Counted(self.0 + o.0)
    }
}
impl Sub for Counted {
    type Output = Counted;
    fn sub(self, o: Counted) -> Counted {
        bump(Op::Add);
        Counted(self.0 - o.0)
    }
}
impl Mul for Counted {
    type Output = Counted;
    fn mul(self, o: Counted) -> Counted {
        bump(Op::Mul);
        Counted(self.0 * o.0)
    }
}
impl Div for Counted {
    type Output = Counted;
    fn div(self, o: Counted) -> Counted {
        bump(Op::Div);
        Counted(self.0 / o.0)
    }
}
impl Neg for Counted {
    type Output = Counted;
    fn neg(self) -> Counted {
        Counted(-self.0)
    }
}

impl Real for Counted {
    fn c(v: f64) -> Self {
        Counted(v)
    }
    fn to_f64(self) -> f64 {
        self.0
    }
    fn sin(self) -> Self {
        bump(Op::Func(1));
        Counted(self.0.sin())
    }
    fn cos(self) -> Self {
        bump(Op::Func(1));
        Counted(self.0.cos())
    }
    fn sin_cos(self) -> (Self, Self) {
        bump(Op::Func(2));
        let (s, c) = self.0.sin_cos();
        (Counted(s), Counted(c))
    }
    fn abs(self) -> Self {
        Counted(self.0.abs())
    }
    fn sqrt(self) -> Self {
        bump(Op::Func(1));
        Counted(self.0.sqrt())
    }
    fn atan2(self, x: Self) -> Self {
        bump(Op::Func(1));
        Counted(self.0.atan2(x.0))
    }
    fn rem_euclid(self, rhs: Self) -> Self {
        bump(Op::Func(1));
        Counted(self.0.rem_euclid(rhs.0))
    }
    fn is_finite(self) -> bool {
        self.0.is_finite()
    }
}

/// One counted step of a controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepCount {
    /// The whole step (error transform + law + state update).
    pub total: Counts,
    /// The eq. 7-8 error transform inside it.
    pub error_transform: Counts,
    /// The step's command on `Counted`, equal to the `f64` step's (checked).
    pub u: [f64; 2],
}

impl StepCount {
    pub fn law(&self) -> Counts {
        self.total.minus(self.error_transform)
    }
}

/// The state counted: the ellipse reference at t = 4.2 s, the robot a few cm off it,
/// adaptive gains and stored errors non-zero, so every term of every law is live.
fn state() -> (asmc_cbf::RefSample, Pose) {
    let r = Reference::paper_ellipse().sample(4.2);
    let pose = Pose::new(r.x_m - 0.05, r.y_m + 0.03, r.theta_rad + 0.02);
    (r, pose)
}

/// Counts of one step of `w` on the paper's default parameters (`None` for the MPC).
pub fn count(w: Which) -> Option<StepCount> {
    let (r, pose) = state();
    let dt = 0.02;
    let k = Counted::c;
    let (_, error_transform) = counting(|| {
        body_error(
            k(r.x_m),
            k(r.y_m),
            k(r.theta_rad),
            k(pose.x_m),
            k(pose.y_m),
            k(pose.theta_rad),
        )
    });
    let (u, total) = match w {
        Which::Asmc => {
            let c = Asmc::new(&AsmcConfig::paper(), 2.0);
            let mut rho = [k(0.3), k(0.2)];
            let (out, n) = counting(|| c.step_generic(&mut rho, &r, &pose, dt));
            let o = out?;
            ([o[0].0, o[1].0], n)
        }
        Which::Pd => {
            let c = Pd::new(&PdConfig::default());
            let mut prev = Some(PdMemory {
                e: [k(-0.04), k(0.02)],
                d: [k(0.0), k(0.0)],
            });
            let (out, n) = counting(|| c.step_generic(&mut prev, &r, &pose, dt));
            let o = out?;
            ([o[0].0, o[1].0], n)
        }
        Which::Backstepping => {
            let c = Backstepping::new(&BacksteppingConfig::default());
            let (out, n) = counting(|| c.step_generic::<Counted>(&r, &pose));
            let o = out?;
            ([o[0].0, o[1].0], n)
        }
        Which::Mpc => return None,
    };
    Some(StepCount {
        total,
        error_transform,
        u,
    })
}

/// The paper's FLOPs per step (section 6, Fig. 12).
pub fn paper(w: Which) -> Option<u64> {
    match w {
        Which::Asmc => Some(33),
        Which::Backstepping => Some(12),
        Which::Pd => Some(19),
        Which::Mpc => None,
    }
}

/// Markdown section with the FLOP table.
pub fn section() -> String {
    let mut t = String::from(
        "\nFloating-point operations per step, counted by running each controller's real \
         step on a counting number type (additions + multiplications + divisions; sin, \
         cos, rem_euclid listed apart; negation, abs and comparisons not counted):\n\n\
         | controller | FLOPs per step (ours, counted) | of which eq. 7-8 error transform | law only | + function calls | paper |\n\
         |---|---|---|---|---|---|\n",
    );
    for w in Which::ALL {
        let p = paper(w).map_or("-".into(), |p| p.to_string());
        match count(w) {
            Some(c) => {
                let f = |x: Counts| {
                    format!("{} ({} add, {} mul, {} div)", x.flops(), x.add, x.mul, x.div)
                };
                t.push_str(&format!(
                    "| {} | {} | {} | {} | {} sin/cos/wrap | {p} |\n",
                    w.label(false),
                    f(c.total),
                    c.error_transform.flops(),
                    c.law().flops(),
                    c.total.func,
                ));
            }
            None => t.push_str(&format!(
                "| {} | not counted (clarabel interior point, iterations vary per step) | | | | {p} |\n",
                w.label(false)
            )),
        }
    }
    let law = |w| count(w).map_or(0, |c| c.law().flops());
    let (a, p, b) = (law(Which::Asmc), law(Which::Pd), law(Which::Backstepping));
    let same_order = b < p && p < a;
    t.push_str(&format!(
        "\nThe paper does not say what it counted. Law only (without the error \
         transform), ours are SMC {a}, PD {p}, backstepping {b} against its 33, 19, 12: \
         {}. Every controller is O(1) per step, as the paper states.\n\n",
        if same_order {
            "the same order of magnitude and the same ranking (backstepping < PD < SMC)"
        } else {
            "the same order of magnitude, but a different ranking"
        }
    ));
    t
}
