//! The safety filter's pose observer (`asmc_cbf::estimate`) against the plant's own
//! disturbed kinematics (`disturbed_rates`) and its sensor noise source, with the
//! disturbance at the corners of the `[cbf.robust]` box rather than eq. 83's gentle
//! signal: the margin the observer reports must cover its error as often as the raw
//! margin covers the raw measurement's, whatever the disturbance does inside the box.
//! In the paper's error frame too, with the robot far behind its reference, where the
//! yaw disturbance swings it at `dth |e|`.

use asmc_cbf::config::{
    DisturbanceConfig, DisturbanceFrame, NoiseConfig, PlantConfig, RobustConfig,
};
use asmc_cbf::estimate::PoseObserver;
use asmc_cbf::{BodyError, Command, Pose};
use plant_proc::{disturbed_rates, SensorNoise, SENSOR_NOISE_STREAM};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DT: f64 = 0.02;
const L: f64 = 0.03;

/// RK4 over one period of the plant under a constant `u` and `d`; with `reference`
/// (the error frame) the disturbance couples to the error against that point.
fn advance(x: &mut [f64; 3], u: Command, d: [f64; 3], reference: Option<[f64; 2]>) {
    let f = |s: &[f64; 3]| {
        let e = reference.map_or(BodyError::default(), |[xr, yr]| {
            BodyError::between(xr, yr, 0.0, &Pose::new(s[0], s[1], s[2]))
        });
        let [p, q, w] = disturbed_rates(u, d, &e);
        let (sn, c) = s[2].sin_cos();
        [p * c - q * sn, p * sn + q * c, w]
    };
    let n = 10;
    let h = DT / n as f64;
    for _ in 0..n {
        let k1 = f(x);
        let a = |k: &[f64; 3], t: f64| [x[0] + t * k[0], x[1] + t * k[1], x[2] + t * k[2]];
        let k2 = f(&a(&k1, h / 2.0));
        let k3 = f(&a(&k2, h / 2.0));
        let k4 = f(&a(&k3, h));
        for i in 0..3 {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

fn point(p: &Pose) -> [f64; 2] {
    [p.x_m + L * p.theta_rad.cos(), p.y_m + L * p.theta_rad.sin()]
}

/// Periods beyond the observer's margin, beyond the raw margin, all periods, the
/// observer's restarts, its settled margin and the raw one, over 40 runs of 1000
/// periods. `per_period`: the observer is given the reference, so in the error frame
/// it bounds the swing with each period's tracking error (else at `error_bound_m`).
fn coverage(frame: DisturbanceFrame, per_period: bool) -> (usize, usize, usize, u64, f64, f64) {
    let plant = PlantConfig {
        noise: NoiseConfig {
            enabled: true,
            ..NoiseConfig::default()
        },
        disturbance: DisturbanceConfig {
            frame,
            ..DisturbanceConfig::default()
        },
        ..PlantConfig::default()
    };
    let error_frame = frame == DisturbanceFrame::Error;
    let robust = RobustConfig::default();
    let design = robust
        .observer(&plant, L, DT)
        .expect("noise on: an observer");
    let raw = robust.sensor_margin_m(&plant, L);
    let bound = robust.bound(&plant);
    let (vmax, wmax) = (plant.v_max_mps, plant.w_max_radps);
    let (mut total, mut out_est, mut out_raw, mut restarts) = (0usize, 0usize, 0usize, 0u64);
    for seed in 0..40u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut noise = SensorNoise::new(&plant.noise, seed, SENSOR_NOISE_STREAM);
        let mut obs = PoseObserver::new(design);
        let mut x = [0.0, 0.0, rng.random_range(-3.0..3.0)];
        // Error frame: a reference held 1 to 8 m away, so the swing is up to 0.56 m/s.
        let reference = error_frame.then(|| {
            let (r, a) = (rng.random_range(1.0..8.0), rng.random_range(-3.0..3.0));
            [r * f64::cos(a), r * f64::sin(a)]
        });
        let (mut u, mut d) = (Command::ZERO, [0.0; 3]);
        let mut applied = Command::ZERO;
        for k in 0..1000u64 {
            let z = noise.corrupt(Pose::new(x[0], x[1], x[2]));
            let e = obs.update(k, &z, applied, reference.filter(|_| per_period));
            let truth = point(&Pose::new(x[0], x[1], x[2]));
            let off = |q: [f64; 2]| (q[0] - truth[0]).hypot(q[1] - truth[1]);
            out_est += usize::from(off(point(&e.pose)) > e.margin_m);
            out_raw += usize::from(off(point(&z)) > raw);
            total += 1;
            // Commands anywhere in the box, held for 5 to 50 periods; the disturbance
            // at a random corner of the box (every component at its bound), held as
            // long, so the drift it causes builds up to the observer's bound.
            if k % rng.random_range(5..50) == 0 {
                u = Command::new(rng.random_range(-vmax..vmax), rng.random_range(-wmax..wmax));
                d = bound.map(|b| if rng.random_bool(0.5) { b } else { -b });
            }
            advance(&mut x, u, d, reference);
            applied = u;
        }
        restarts += obs.restarts();
    }
    (
        out_est,
        out_raw,
        total,
        restarts,
        design.stationary_margin_m(),
        raw,
    )
}

#[test]
fn the_observers_margin_covers_its_error_under_any_disturbance_in_the_box() {
    for frame in [DisturbanceFrame::Body, DisturbanceFrame::Error] {
        let (out_est, out_raw, total, restarts, settled, raw) = coverage(frame, true);
        let rate = |n: usize| n as f64 / total as f64;
        println!(
            "observer, {frame:?} frame (margin {settled:.3} m settled, raw {raw:.3} m, 40 runs x \
             1000 periods, disturbance at the box's corners): barrier point off by more than \
             the margin in {out_est} periods ({:.2} %), the raw measurement in {out_raw} \
             ({:.2} %); {restarts} restarts",
            100.0 * rate(out_est),
            100.0 * rate(out_raw)
        );
        assert!(
            settled < 0.6 * raw,
            "{frame:?}: settled {settled} raw {raw}"
        );
        // 2 sigma per axis: the noise part's 2-D tail is exp(-4) = 1.8 %; the drift
        // part is bounded, so the observer's rate stays near the raw measurement's.
        assert!(
            rate(out_est) < 0.02,
            "{frame:?}: off beyond its margin: {}",
            rate(out_est)
        );
        assert!(rate(out_est) <= rate(out_raw) + 0.005, "{frame:?}");
        assert!(restarts <= 40, "{frame:?}: {restarts} restarts in 40 runs");
    }
    // The per-period bound is what covers a robot far behind its reference: at the
    // design's error_bound_m the same runs leave the margin far more often.
    let (at_bound, _, total, ..) = coverage(DisturbanceFrame::Error, false);
    let (per_period, ..) = coverage(DisturbanceFrame::Error, true);
    println!(
        "observer, Error frame, swing counted at error_bound_m: beyond the margin in \
         {at_bound} periods ({:.2} %)",
        100.0 * at_bound as f64 / total as f64
    );
    assert!(
        at_bound > 10 * per_period.max(1),
        "{at_bound} vs {per_period}"
    );
}
