//! One full 15 s ellipse simulation (750 control periods, 10 RK4 substeps each), the
//! lab's unit of work for studies. Target on the 2-core machine: under 5 ms with the
//! filter's closed-form fast path. The clarabel-only variant (closed form off, so every
//! constrained filter step is a QP solve) shows what the fast path saves. Run: `cargo bench -p lab --bench sim`.

use asmc_cbf::Scenario;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;

fn ellipse() -> Scenario {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/ellipse.toml");
    Scenario::load(p).expect("configs/ellipse.toml")
}

fn full_sim(c: &mut Criterion) {
    let s = ellipse();
    let mut g = c.benchmark_group("sim_ellipse_15s");
    g.bench_function("closed_form", |b| {
        b.iter(|| lab::simulate(black_box(&s)).unwrap())
    });
    g.bench_function("clarabel_only", |b| {
        b.iter(|| {
            lab::simulate_with(
                black_box(&s),
                lab::SimOptions {
                    fast_path: false,
                    ..Default::default()
                },
            )
            .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, full_sim);
criterion_main!(benches);
