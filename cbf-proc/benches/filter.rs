//! One filter step on each path: the closed-form projection (fast path) and the same
//! step forced through clarabel (`set_fast_path(false)`), plus the unconstrained
//! pass-through and a two-obstacle step that only clarabel can answer; and `polish`
//! (the exact active-set enumeration that runs after every clarabel solve) alone on
//! that two-row problem, to show what the QP path would cost without clarabel.
//!
//! `cargo bench -p cbf-proc`

use asmc_cbf::config::CbfConfig;
use asmc_cbf::{Command, InputLimits, Obstacle, Pose};
use cbf_proc::barrier::{self, Row};
use cbf_proc::qp::polish;
use cbf_proc::{FilterPath, SafetyFilter};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

const PAPER_OBSTACLE: Obstacle = Obstacle {
    center_x_m: -4.0,
    center_y_m: 2.0,
    radius_m: 0.4,
};

fn bench(c: &mut Criterion) {
    let cfg = CbfConfig::default();
    let lim = InputLimits::default();
    // Approaching the paper's obstacle, slightly off axis: one active row.
    let pose = Pose::new(-5.2, 1.95, 0.0);
    let u_nom = Command::new(2.0, 0.0);

    let mut fast = SafetyFilter::new(&cfg, &[PAPER_OBSTACLE], lim).unwrap();
    assert_eq!(fast.filter(&pose, u_nom).path, FilterPath::ClosedForm);
    c.bench_function("filter_step_closed_form", |b| {
        b.iter(|| fast.filter(black_box(&pose), black_box(u_nom)))
    });

    let mut qp = SafetyFilter::new(&cfg, &[PAPER_OBSTACLE], lim).unwrap();
    qp.set_fast_path(false);
    assert_eq!(qp.filter(&pose, u_nom).path, FilterPath::Qp);
    c.bench_function("filter_step_clarabel", |b| {
        b.iter(|| qp.filter(black_box(&pose), black_box(u_nom)))
    });

    let far = Pose::new(6.0, 0.0, 1.57);
    assert_eq!(fast.filter(&far, u_nom).path, FilterPath::Unconstrained);
    c.bench_function("filter_step_unconstrained", |b| {
        b.iter(|| fast.filter(black_box(&far), black_box(u_nom)))
    });

    // Two obstacles either side of the heading: no single projection is feasible.
    let pair = [
        Obstacle {
            center_x_m: 1.0,
            center_y_m: 0.55,
            radius_m: 0.4,
        },
        Obstacle {
            center_x_m: 1.0,
            center_y_m: -0.55,
            radius_m: 0.4,
        },
    ];
    let mut two = SafetyFilter::new(&cfg, &pair, lim).unwrap();
    let origin = Pose::new(0.0, 0.0, 0.0);
    let u3 = Command::new(3.0, 0.0);
    assert_eq!(two.filter(&origin, u3).path, FilterPath::Qp);
    c.bench_function("filter_step_clarabel_two_rows", |b| {
        b.iter(|| two.filter(black_box(&origin), black_box(u3)))
    });

    let rows: Vec<Row> = pair
        .iter()
        .map(|o| {
            barrier::lookahead(&origin, o, cfg.alpha, cfg.lookahead_m, cfg.margin_m)
                .1
                .normalized()
        })
        .collect();
    let exact = two.filter(&origin, u3).u;
    let p = polish(u3, exact, &rows, cfg.weights, &lim).expect("feasible inside the box");
    assert!((p.v_mps - exact.v_mps).abs() < 1e-9 && (p.w_radps - exact.w_radps).abs() < 1e-9);
    c.bench_function("polish_two_rows", |b| {
        b.iter(|| {
            polish(
                black_box(u3),
                black_box(exact),
                black_box(&rows),
                cfg.weights,
                &lim,
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
