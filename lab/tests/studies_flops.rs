//! Issue 5, FLOP counting: the counting type counts a known expression and the eq. 7-8
//! transform exactly, and running a controller on it gives the same command as the
//! f64 step (so what is counted is the code that runs).

use asmc_cbf::config::{AsmcConfig, BacksteppingConfig, PdConfig};
use asmc_cbf::{Pose, Reference};
use controller_proc::scalar::{body_error, Real};
use controller_proc::{Asmc, Backstepping, Pd, PdMemory};
use lab::studies::exec::Which;
use lab::studies::flops::{count, counting, Counted, Counts};

#[test]
fn a_known_expression_is_counted_exactly() {
    let (a, b) = (Counted(2.0), Counted(3.0));
    // 2 additions (one is a subtraction), 2 multiplications, 1 division, 1 function;
    // the negation and abs are not counted.
    let (y, n) = counting(|| (-(a * b) + a / b - b * b).abs().sin());
    assert_eq!(
        n,
        Counts {
            add: 2,
            mul: 2,
            div: 1,
            func: 1
        }
    );
    let x = (-(2.0f64 * 3.0) + 2.0 / 3.0 - 9.0).abs().sin();
    assert_eq!(y.0, x);
    assert_eq!(n.flops(), 5);
    assert_eq!(n.with_functions(), 6);
}

#[test]
fn the_error_transform_of_eq_7_8_counts_as_by_hand() {
    // dx, dy: 2 sub; ex, ey: 4 mul + 2 add; thd - th: 1 sub; wrap: +pi, rem_euclid,
    // -pi; sin_cos: 2 functions.
    let k = Counted::c;
    let (_, n) = counting(|| body_error(k(1.0), k(2.0), k(0.5), k(0.3), k(-0.2), k(0.1)));
    assert_eq!(
        n,
        Counts {
            add: 7,
            mul: 4,
            div: 0,
            func: 3
        }
    );
}

#[test]
fn the_asmc_step_counts_as_by_hand_and_matches_the_f64_step() {
    // Law: s2 (1 mul 1 add); c + ex (1 add); w: 4 mul 3 add 1 div; v: 4 mul 3 add;
    // adaptation: 2 x (3 mul 2 add); sin_cos: 2. Plus the transform (7 add 4 mul 3 fn).
    let c = count(Which::Asmc).unwrap();
    assert_eq!(
        c.total,
        Counts {
            add: 19,
            mul: 19,
            div: 1,
            func: 5
        }
    );
    assert_eq!(c.law().flops(), 28);
    let r = Reference::paper_ellipse().sample(4.2);
    let pose = Pose::new(r.x_m - 0.05, r.y_m + 0.03, r.theta_rad + 0.02);
    let a = Asmc::new(&AsmcConfig::paper(), 2.0);
    let mut rho = [0.3f64, 0.2];
    let f = a.step_generic::<f64>(&mut rho, &r, &pose, 0.02).unwrap();
    assert_eq!([f[0], f[1]], c.u);
}

#[test]
fn pd_and_backstepping_counts_match_their_f64_steps() {
    let r = Reference::paper_ellipse().sample(4.2);
    let pose = Pose::new(r.x_m - 0.05, r.y_m + 0.03, r.theta_rad + 0.02);
    let pd = count(Which::Pd).unwrap();
    let mut prev = Some(PdMemory {
        e: [-0.04f64, 0.02],
        d: [0.0, 0.0],
    });
    let f = Pd::new(&PdConfig::default())
        .step_generic::<f64>(&mut prev, &r, &pose, 0.02)
        .unwrap();
    assert_eq!(f, pd.u);
    // 2 derivative differences and divisions, v: 3 mul 2 add, w: 3 mul 3 add, cos.
    assert_eq!(
        pd.law(),
        Counts {
            add: 7,
            mul: 6,
            div: 2,
            func: 1
        }
    );
    let bs = count(Which::Backstepping).unwrap();
    let f = Backstepping::new(&BacksteppingConfig::default())
        .step_generic::<f64>(&r, &pose)
        .unwrap();
    assert_eq!(f, bs.u);
    // v: 2 mul 1 add, w: 3 mul 2 add, cos and sin.
    assert_eq!(
        bs.law(),
        Counts {
            add: 3,
            mul: 5,
            div: 0,
            func: 2
        }
    );
    assert!(count(Which::Mpc).is_none());
}
