//! One replan from the robot (`cbf.shaping.replan`, [`asmc_cbf::govern`]): the period
//! in which the governor plans a path from the robot back onto its reference, on suite
//! seed 47's case 216 (`tests/data/late-216.toml`, sixteen circles), 3.06 s in, the
//! robot where it was at that run's first replan, just past the trigger (the bench
//! asserts that this period replans). Against it, a period
//! that does not replan (the robot on its sample). The controller stage answers in
//! the period it replans in, so this is the time that period's answer waits for.
//!
//! Run: `cargo bench -p controller-proc --bench replan`.

use asmc_cbf::{Pose, Scenario};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;

fn replan(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/late-216.toml");
    let s = Scenario::load(&path).expect("tests/data/late-216.toml");
    let t = 3.06;
    let robot = Pose::new(-3.655_547_498_988_034, -0.203_429_736_504_325, 3.0);
    let fresh = s.governor();
    let mut once = fresh.clone();
    once.tracked(&s, t, &robot);
    assert_eq!(once.replans(), 1, "the bench's period must replan");
    let on = s.tracked_sample(t);
    let on = Pose::new(on.x_m, on.y_m, on.theta_rad);
    let mut g = c.benchmark_group("governor_period");
    g.bench_function("replans", |b| {
        b.iter(|| {
            let mut gov = fresh.clone();
            gov.tracked(black_box(&s), black_box(t), black_box(&robot))
        })
    });
    g.bench_function("on_its_sample", |b| {
        b.iter(|| {
            let mut gov = fresh.clone();
            gov.tracked(black_box(&s), black_box(t), black_box(&on))
        })
    });
    g.finish();
}

criterion_group!(benches, replan);
criterion_main!(benches);
