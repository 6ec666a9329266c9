//! One plant period: 10 RK4 substeps of the disturbed unicycle (eq. 1 + eq. 83),
//! plus the measurement. A 15 s run at 50 Hz is 750 of these.
//!
//! Run: `cargo bench -p plant-proc`.

use asmc_cbf::{Command, Scenario};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use plant_proc::Plant;
use std::hint::black_box;

fn scenario(extra: &str) -> Scenario {
    let text = format!(
        "[run]\nname = \"bench\"\nduration_s = 15.0\n[reference]\nkind = \"paper_ellipse\"\n\
         [initial]\noffset = [0.1, -0.1, 0.05]\n{extra}"
    );
    Scenario::from_toml_str(&text, "bench").expect("valid bench scenario")
}

fn advance(c: &mut Criterion) {
    // At t >= 10 s every disturbance term is live, including dth, which needs the
    // reference at each RK4 stage: the most expensive period.
    let s = scenario("[plant.noise]\nenabled = true\n");
    let mut at_11s = Plant::new(&s);
    while at_11s.time_s() < 11.0 {
        at_11s.advance(Command::new(1.5, 0.5));
    }
    c.bench_function("plant_period_dth_on", |b| {
        b.iter_batched_ref(
            || at_11s.clone(),
            |p| {
                let y = p.measure();
                black_box(y);
                p.advance(black_box(Command::new(1.5, 0.5)))
            },
            BatchSize::SmallInput,
        )
    });
    let quiet = scenario("[plant.disturbance]\nenabled = false\n");
    let p0 = Plant::new(&quiet);
    c.bench_function("plant_period_no_disturbance", |b| {
        b.iter_batched_ref(
            || p0.clone(),
            |p| {
                black_box(p.measure());
                p.advance(black_box(Command::new(1.5, 0.5)))
            },
            BatchSize::SmallInput,
        )
    });
    c.bench_function("plant_full_15s_run", |b| {
        b.iter(|| {
            let mut p = Plant::new(&s);
            for _ in 0..s.steps() {
                black_box(p.measure());
                p.advance(Command::new(1.5, 0.5));
            }
            p.true_pose()
        })
    });
}

criterion_group!(benches, advance);
criterion_main!(benches);
