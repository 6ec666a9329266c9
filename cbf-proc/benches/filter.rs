//! One filter step on each path: the unconstrained pass-through, the closed-form
//! projection, and the QP, answered by the exact solver (Seidel, `exact.rs`) and, for
//! comparison, by clarabel (`set_fast_path(false)`), with 1, 4, 16 and 64 barrier rows;
//! plus the exact solver alone. Before the timings it prints, per row count, the step
//! it times (path, rows violated by the clipped nominal).
//!
//! `cargo bench -p cbf-proc --bench filter`

use asmc_cbf::config::CbfConfig;
use asmc_cbf::{Command, InputLimits, Obstacle, Pose};
use cbf_proc::barrier;
use cbf_proc::{Exact, ExactQp, FilterPath, Row, SafetyFilter};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;

const PAPER_OBSTACLE: Obstacle = Obstacle {
    center_x_m: -4.0,
    center_y_m: 2.0,
    radius_m: 0.4,
};

/// `n` obstacles of radius 0.3 m on a golden-angle spiral round the origin, 0.5 m to
/// 0.5 + 0.01 n m away: a crowded room, many rows near-active at once. (The product
/// filter, `CbfConfig::default()`, acts only within a few tenths of a metre of an edge;
/// from 1.1 m out, as before the safety layer, every step was unconstrained.)
fn ring(n: usize) -> Vec<Obstacle> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 2.399_963_229_728_653;
            let d = 0.5 + 0.01 * k as f64;
            Obstacle {
                center_x_m: d * t.cos(),
                center_y_m: d * t.sin(),
                radius_m: 0.3,
            }
        })
        .collect()
}

/// Among a fixed grid of poses and nominal commands, the QP-path step with the most
/// rows violated by the clipped nominal (`Unconstrained` and `ClosedForm` steps are
/// skipped unless nothing else exists, as with one row).
fn hardest_step(cfg: &CbfConfig, o: &[Obstacle], lim: InputLimits) -> (Pose, Command, usize) {
    let mut f = SafetyFilter::new(cfg, o, lim).unwrap();
    let mut best: Option<(bool, usize, Pose, Command)> = None;
    for i in 0..24 {
        for j in 0..16 {
            let th = i as f64 * std::f64::consts::TAU / 24.0;
            let pose = Pose::new(0.1 * th.cos(), -0.1 * th.sin(), th);
            let a = j as f64 * std::f64::consts::TAU / 16.0;
            let u = Command::new(3.0 * a.cos(), 1.5 * a.sin());
            let out = f.filter(&pose, u);
            if out.infeasible || out.path == FilterPath::Fallback {
                continue;
            }
            let u0 = u.saturate(&lim);
            let violated = o
                .iter()
                .filter(|ob| {
                    let (_, r) =
                        barrier::lookahead(&pose, ob, cfg.alpha, cfg.lookahead_m, cfg.margin_m);
                    r.residual(u0) < 0.0
                })
                .count();
            let key = (out.path == FilterPath::Qp, violated);
            if best.is_none_or(|(q, v, _, _)| key > (q, v)) {
                best = Some((key.0, key.1, pose, u));
            }
        }
    }
    let (_, v, pose, u) = best.expect("some feasible constrained step");
    (pose, u, v)
}

fn bench(c: &mut Criterion) {
    let cfg = CbfConfig::default();
    let lim = InputLimits::default();
    // Approaching the paper's obstacle, slightly off axis: the first pose from 0.8 m
    // out towards its edge where one row is active and the closed form answers. Searched,
    // because how close the barrier acts follows the product settings.
    let u_nom = Command::new(2.0, 0.0);
    let mut fast = SafetyFilter::new(&cfg, &[PAPER_OBSTACLE], lim).unwrap();
    let pose = (0..16)
        .map(|k| Pose::new(-5.2 + 0.05 * k as f64, 1.95, 0.0))
        .find(|p| fast.filter(p, u_nom).path == FilterPath::ClosedForm)
        .expect("a closed-form step on the approach");
    println!("closed form: pose {pose:?}, u_nom {u_nom:?}");
    c.bench_function("filter_step_closed_form", |b| {
        b.iter(|| fast.filter(black_box(&pose), black_box(u_nom)))
    });

    let far = Pose::new(6.0, 0.0, 1.57);
    assert_eq!(fast.filter(&far, u_nom).path, FilterPath::Unconstrained);
    c.bench_function("filter_step_unconstrained", |b| {
        b.iter(|| fast.filter(black_box(&far), black_box(u_nom)))
    });

    let mut steps = c.benchmark_group("filter_step_rows");
    let mut clarabel = Vec::new();
    for n in [1usize, 4, 16, 64] {
        let o = ring(n);
        let (pose, u, violated) = hardest_step(&cfg, &o, lim);
        let mut f = SafetyFilter::new(&cfg, &o, lim).unwrap();
        let mut slow = SafetyFilter::new(&cfg, &o, lim).unwrap();
        slow.set_fast_path(false);
        let (a, b) = (f.filter(&pose, u), slow.filter(&pose, u));
        assert!((a.u.v_mps - b.u.v_mps).abs() < 1e-6 && (a.u.w_radps - b.u.w_radps).abs() < 1e-6);
        println!(
            "rows {n}: path {:?}, {violated} rows violated by clip(u_nom), pose {pose:?}, u_nom {u:?}",
            a.path
        );
        steps.bench_with_input(BenchmarkId::new("fast", n), &n, |bch, _| {
            bch.iter(|| f.filter(black_box(&pose), black_box(u)))
        });
        clarabel.push((n, pose, u, slow));
    }
    // Worst case for the closed form (tried on every violated row before the exact
    // solver): 64 obstacles in a cluster just ahead, every row violated.
    let cluster: Vec<Obstacle> = (0..64)
        .map(|k| Obstacle {
            center_x_m: 0.45 + 0.002 * k as f64,
            center_y_m: 0.05 * (k as f64).sin(),
            radius_m: 0.2,
        })
        .collect();
    let (pose, u, violated) = hardest_step(&cfg, &cluster, lim);
    let mut f = SafetyFilter::new(&cfg, &cluster, lim).unwrap();
    println!(
        "cluster of 64: path {:?}, {violated} rows violated by clip(u_nom), pose {pose:?}, u_nom {u:?}",
        f.filter(&pose, u).path
    );
    steps.bench_function("fast_cluster/64", |bch| {
        bch.iter(|| f.filter(black_box(&pose), black_box(u)))
    });
    for (n, pose, u, slow) in clarabel.iter_mut() {
        steps.bench_with_input(BenchmarkId::new("clarabel", *n), n, |bch, _| {
            bch.iter(|| slow.filter(black_box(pose), black_box(*u)))
        });
    }
    steps.finish();

    // The exact solver alone on the rows of those steps.
    let mut alone = c.benchmark_group("exact_solve");
    for n in [1usize, 4, 16, 64] {
        let o = ring(n);
        let (pose, u, _) = hardest_step(&cfg, &o, lim);
        let rows: Vec<Row> = o
            .iter()
            .map(|ob| {
                barrier::lookahead(&pose, ob, cfg.alpha, cfg.lookahead_m, cfg.margin_m)
                    .1
                    .normalized()
            })
            .collect();
        let ex = ExactQp::new(n, cfg.weights, cfg.slack_weight, lim);
        assert!(matches!(ex.solve(u, &rows), Exact::Optimal(_)));
        alone.bench_with_input(BenchmarkId::from_parameter(n), &n, |bch, _| {
            bch.iter(|| ex.solve(black_box(u), black_box(&rows)))
        });
    }
    alone.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
