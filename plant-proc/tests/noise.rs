//! Sensor noise (paper section 7): zero-mean white Gaussian, position variance 0.002
//! m^2 per axis, heading variance 0.0025 rad^2, seeded and repeatable.

// Index loops over the three pose components read closest to the maths.
#![allow(clippy::needless_range_loop)]

mod common;

use asmc_cbf::config::NoiseConfig;
use asmc_cbf::Command;
use plant_proc::{Plant, SensorNoise, SENSOR_NOISE_STREAM};

const ON: &str = "[plant.noise]\nenabled = true\n";

struct Stats {
    mean: [f64; 3],
    var: [f64; 3],
    /// Correlation of (x, y), (x, th), (consecutive x).
    corr: [f64; 3],
}

fn stats(samples: &[[f64; 3]]) -> Stats {
    let n = samples.len() as f64;
    let mut mean = [0.0; 3];
    for s in samples {
        for i in 0..3 {
            mean[i] += s[i] / n;
        }
    }
    let mut var = [0.0; 3];
    let (mut cxy, mut cxt, mut clag) = (0.0, 0.0, 0.0);
    for (k, s) in samples.iter().enumerate() {
        for i in 0..3 {
            var[i] += (s[i] - mean[i]).powi(2) / (n - 1.0);
        }
        cxy += (s[0] - mean[0]) * (s[1] - mean[1]) / (n - 1.0);
        cxt += (s[0] - mean[0]) * (s[2] - mean[2]) / (n - 1.0);
        if k > 0 {
            clag += (s[0] - mean[0]) * (samples[k - 1][0] - mean[0]) / (n - 2.0);
        }
    }
    Stats {
        mean,
        var,
        corr: [
            cxy / (var[0] * var[1]).sqrt(),
            cxt / (var[0] * var[2]).sqrt(),
            clag / var[0],
        ],
    }
}

fn check_paper_statistics(st: &Stats, n: usize) {
    let want = [0.002, 0.002, 0.0025];
    // The sample variance of n Gaussian draws has relative sd sqrt(2 / n): 0.45 % at
    // n = 100 000. 3 % is more than 6 sd; the seed is fixed, so this never flakes.
    for i in 0..3 {
        let rel = (st.var[i] - want[i]).abs() / want[i];
        assert!(
            rel < 0.03,
            "variance {i}: {} vs {} ({rel:.4})",
            st.var[i],
            want[i]
        );
        // Mean: sd of the sample mean is sqrt(var / n); allow 5 sd.
        let tol = 5.0 * (want[i] / n as f64).sqrt();
        assert!(
            st.mean[i].abs() < tol,
            "mean {i}: {} (tol {tol})",
            st.mean[i]
        );
    }
    // Independent axes and white in time: |correlation| ~ 1/sqrt(n) = 0.003.
    for (i, c) in st.corr.iter().enumerate() {
        assert!(c.abs() < 0.02, "correlation {i}: {c}");
    }
}

#[test]
fn noise_source_has_the_papers_variances_and_is_white() {
    let cfg = NoiseConfig {
        enabled: true,
        ..NoiseConfig::default()
    };
    let mut noise = SensorNoise::new(&cfg, 7, SENSOR_NOISE_STREAM);
    let n = 100_000;
    let samples: Vec<[f64; 3]> = (0..n).map(|_| noise.draw()).collect();
    let st = stats(&samples);
    eprintln!(
        "variances {:?}, means {:?}, correlations {:?}",
        st.var, st.mean, st.corr
    );
    check_paper_statistics(&st, n);
}

#[test]
fn measured_minus_true_pose_has_the_papers_variances() {
    let s = common::scenario(50.0, common::ELLIPSE, ON);
    let mut plant = Plant::new(&s);
    let n = 100_000;
    let mut samples = Vec::with_capacity(n);
    for _ in 0..n {
        let y = plant.measure();
        let p = plant.true_pose();
        samples.push([y.x_m - p.x_m, y.y_m - p.y_m, y.theta_rad - p.theta_rad]);
        plant.advance(Command::new(0.5, 0.3));
    }
    check_paper_statistics(&stats(&samples), n);
}

fn measurements(seed: u64, ticks: usize) -> Vec<[f64; 3]> {
    let text = format!(
        "[run]\nname = \"seeded\"\nduration_s = 15.0\nseed = {seed}\n\
         [reference]\n{}\n{ON}",
        common::ELLIPSE
    );
    let s = asmc_cbf::Scenario::from_toml_str(&text, "seeded").unwrap();
    assert_eq!(s.seed(), seed);
    let mut plant = Plant::new(&s);
    (0..ticks)
        .map(|k| {
            let y = plant.measure();
            plant.advance(Command::new(1.0 + 0.01 * k as f64, 0.5));
            [y.x_m, y.y_m, y.theta_rad]
        })
        .collect()
}

#[test]
fn same_seed_repeats_the_measurements_bit_for_bit() {
    let a = measurements(42, 500);
    let b = measurements(42, 500);
    let c = measurements(43, 500);
    let bits = |v: &[[f64; 3]]| -> Vec<u64> { v.iter().flatten().map(|x| x.to_bits()).collect() };
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
    assert!(
        a.iter().zip(&c).all(|(p, q)| p != q),
        "seeds give unrelated noise"
    );
}

#[test]
fn measuring_twice_in_one_tick_returns_the_same_draw() {
    let s = common::scenario(50.0, common::ELLIPSE, ON);
    let mut once = Plant::new(&s);
    let mut twice = Plant::new(&s);
    for _ in 0..100 {
        let a = once.measure();
        let b = twice.measure();
        assert_eq!(b, twice.measure());
        assert_eq!(a, b, "an extra call must not shift the noise sequence");
        once.advance(Command::new(1.0, 0.2));
        twice.advance(Command::new(1.0, 0.2));
    }
}

#[test]
fn disabled_noise_measures_the_true_pose() {
    let s = common::scenario(50.0, common::ELLIPSE, "");
    assert!(
        !s.plant().noise.enabled,
        "noise is off by default (paper's simulations)"
    );
    let mut plant = Plant::new(&s);
    for _ in 0..50 {
        assert_eq!(plant.measure(), plant.true_pose());
        plant.advance(Command::new(1.0, 0.2));
    }
}

#[test]
fn noise_variances_come_from_the_config() {
    let s = common::scenario(
        50.0,
        common::ELLIPSE,
        "[plant.noise]\nenabled = true\nposition_variance_m2 = 0.0\nheading_variance_rad2 = 0.01\n",
    );
    let mut plant = Plant::new(&s);
    let mut sum_th2 = 0.0;
    let n = 20_000;
    for _ in 0..n {
        let y = plant.measure();
        let p = plant.true_pose();
        assert_eq!((y.x_m, y.y_m), (p.x_m, p.y_m));
        sum_th2 += (y.theta_rad - p.theta_rad).powi(2);
        plant.advance(Command::ZERO);
    }
    let var = sum_th2 / n as f64;
    assert!((var - 0.01).abs() < 0.05 * 0.01, "{var}");
}
