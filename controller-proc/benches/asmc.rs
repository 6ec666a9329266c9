//! One ASMC step (eq. 27-43): the controller's per-period cost. Target: under 200 ns.
//!
//! Run: `cargo bench -p controller-proc`.

use asmc_cbf::config::AsmcConfig;
use asmc_cbf::{Pose, Reference};
use controller_proc::Asmc;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn asmc_step(c: &mut Criterion) {
    let r = Reference::paper_ellipse().sample(4.2);
    // Off the reference by a few centimetres so every term of eq. 42-43 is live.
    let pose = Pose::new(r.x_m - 0.05, r.y_m + 0.03, r.theta_rad + 0.02);
    let mut asmc = Asmc::new(&AsmcConfig::default(), 2.0);
    c.bench_function("asmc_step", |b| {
        b.iter(|| asmc.step(black_box(&r), black_box(&pose), black_box(0.02)))
    });
}

criterion_group!(benches, asmc_step);
criterion_main!(benches);
