//! One replan from the robot (`cbf.shaping.replan`, [`asmc_cbf::govern`]) on suite
//! seed 47's case 216 (`tests/data/late-216.toml`, sixteen circles), 3.06 s in, the
//! robot where it was at that run's first replan, just past the trigger:
//! - `starts_a_replan`: the period that starts it (the search's thread started; the
//!   window is taken on that thread); the controller stage answers after this;
//! - `whole_replan`: that period and the one [`REPLAN_DELAY_S`] on that takes the
//!   replan up, waiting for the search: the search's own time, which must stay well
//!   inside the delay for the realtime stage never to wait on it;
//! - `on_its_sample`: a period that does not replan (the robot on its sample).
//!
//! The bench asserts that its replan finds a path.
//!
//! Run: `cargo bench -p controller-proc --bench replan`.

use asmc_cbf::govern::REPLAN_DELAY_S;
use asmc_cbf::{Pose, Scenario};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use std::hint::black_box;
use std::path::Path;

fn replan(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/late-216.toml");
    let s = Scenario::load(&path).expect("tests/data/late-216.toml");
    let t = 3.06;
    let robot = Pose::new(-3.655_547_498_988_034, -0.203_429_736_504_325, 3.0);
    let mut once = s.governor();
    once.tracked(&s, t, &robot);
    once.tracked(&s, t + REPLAN_DELAY_S, &robot);
    assert_eq!(once.replans(), 1, "the bench's replan must find a path");
    let on = s.tracked_sample(t);
    let on = Pose::new(on.x_m, on.y_m, on.theta_rad);
    let mut g = c.benchmark_group("governor_period");
    // fresh governors each stepped through `periods`; they are returned, so the wait
    // for their searches (when a governor is dropped) falls outside the timing
    let mut bench = |name: &str, periods: &[(f64, Pose)]| {
        g.bench_function(name, |b| {
            b.iter_batched(
                || s.governor(),
                |mut gov| {
                    for (t, pose) in periods {
                        gov.tracked(black_box(&s), black_box(*t), black_box(pose));
                    }
                    gov
                },
                BatchSize::SmallInput,
            )
        });
    };
    bench("starts_a_replan", &[(t, robot)]);
    bench("whole_replan", &[(t, robot), (t + REPLAN_DELAY_S, robot)]);
    bench("on_its_sample", &[(t, on)]);
    g.finish();
}

criterion_group!(benches, replan);
criterion_main!(benches);
