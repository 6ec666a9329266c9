//! Control-barrier-function safety filter for the unicycle (paper section 4,
//! eq. 64-80; PAPER-NOTES section 5).
//!
//! [`SafetyFilter::filter`] takes the measured pose and the nominal command `u_nom`
//! of the tracking controller and returns the command closest to it, in the metric
//! `W = diag(cbf.weights)`, that keeps every obstacle's barrier condition and the input
//! box `|v| <= v_max`, `|w| <= w_max`.
//!
//! * [`barrier`]: the convex look-ahead barrier (default; squared or distance form,
//!   robustly tightened against the disturbance box, `asmc_cbf::layer`), the hard
//!   centre row of the `centre` formulation, the heading-aware barrier of the
//!   `heading` formulation (candidate G, `asmc_cbf::layer::heading` holds its
//!   argument), and the paper's literal eq. 77/80
//!   condition, with the proof that `h_l >= 0` keeps the robot centre at least
//!   `R + margin` from the obstacle centre.
//! * [`filter`]: the filter, its fast path (unconstrained, closed-form projection,
//!   the exact QP solver), the clarabel QP with slack, and the fallbacks.
//! * [`exact`]: the QP solved exactly by Seidel's algorithm (expected `O(n)`, fixed row
//!   order, bit-for-bit repeatable), and when its answer is the slack problem's.
//! * [`qp`]: the clarabel problem with slack, built once and updated each step.
//!
//! The product defaults (the safety layer of issues 8 and 14: distance-form robust
//! rows, l = 0.07 m, alpha 10, with the reference shaped ahead of the filter) and the
//! measurements that chose them are in the README, "Safety layer". The weight study
//! below was made on the filter before that layer ([`asmc_cbf::config::CbfConfig::paper`]).
//!
//! # Example
//!
//! ```
//! use cbf_proc::{FilterPath, SafetyFilter};
//! use asmc_cbf::config::CbfConfig;
//! use asmc_cbf::{Command, InputLimits, Obstacle, Pose};
//!
//! let obstacle = Obstacle { center_x_m: 2.0, center_y_m: 0.0, radius_m: 0.4 };
//! // The filter before the safety layer (l = 0.3 m, squared barrier, alpha 2.25).
//! let mut f = SafetyFilter::new(&CbfConfig::paper(), &[obstacle], InputLimits::default())?;
//! // Driving straight at the obstacle, 1.2 m away: the filter intervenes.
//! let out = f.filter(&Pose::new(0.8, 0.0, 0.0), Command::new(1.5, 0.0));
//! assert!(out.active && !out.infeasible);
//! assert!(out.u.v_mps < 1.5);
//! // Far away it passes the (clipped) nominal command through.
//! let out = f.filter(&Pose::new(-5.0, 0.0, 0.0), Command::new(1.5, 0.0));
//! assert_eq!(out.path, FilterPath::Unconstrained);
//! assert_eq!(out.u, Command::new(1.5, 0.0));
//! # Ok::<(), cbf_proc::FilterError>(())
//! ```
//!
//! # Choice of the default weights
//!
//! The filter minimises `(u - u_nom)' W (u - u_nom)`, `W = diag(W_v, W_w)`; the
//! barrier only says which commands are safe, `W` says which safe command is "closest".
//! The paper's cost (eq. 73) is `||u - u_nom||^2`, i.e. `W = [1, 1]`. The default
//! (`asmc_cbf::config::CbfConfig`) is **`W = [10, 1]`**, kept after this experiment
//! (`tests/weights.rs`, run with `--nocapture` for the numbers).
//!
//! *Why equal weights brake.* The row constrains the look-ahead point's velocity
//! `p' = v e1 + l w e2`. Moving it sideways by `d` m/s costs `W_w (d / l)^2` (a yaw
//! rate of `d / l`), moving it along the heading costs `W_v d^2`. With `l = 0.3 m` and
//! equal weights, swerving is `1 / l^2 = 11` times dearer than braking, so the
//! minimal-cost safe command is almost pure braking. `W_v / W_w = 1 / l^2 ~ 10` makes
//! the cost isotropic in `p'`: the filter then makes the smallest change to the
//! point's velocity, and steering is as cheap as braking.
//!
//! *The experiment.* Test-local unicycle, RK4 with 10 substeps, command held over each
//! 20 ms, limits 3.5 m/s and 2 rad/s, defaults `alpha = 2.25`, `l = 0.3`,
//! `margin = 0.05`. (1) The paper's ellipse (eq. 81-82), which comes within 0.215 m of the
//! centre of the obstacle (-4, 2), r = 0.4, at 2.45 m/s, tracked by the Kanayama law.
//! (2) Goal pursuit at 1.5 m/s at a point straight behind an obstacle set 0.01-0.3 m
//! off the line. Numbers (min commanded speed / reference speed within 1 m of the
//! obstacle; time below 30 %; min clearance of the robot centre; RMS error after 7 s):
//!
//! | W | ellipse: min v/vd | < 30 % | clearance | passes | RMSE t>7 s | line, offset 0.05: min v/v_nom | line: offsets 0.01-0.3 passed |
//! |---|---|---|---|---|---|---|---|
//! | [1, 1] | 0.048 | 2.64 s | 0.34 m | no | 1.31 m | 0.000 (stops) | 0 of 5 |
//! | [3, 1] | 0.057 | 1.80 s | 0.35 m | yes | 0.46 m | 0.000 (stops) | - |
//! | **[10, 1]** | **0.70** | **0 s** | **0.55 m** | **yes** | **0.014 m** | **0.23** | **5 of 5** |
//! | [30, 1] | 0.93 | 0 s | 0.58 m | yes | 0.011 m | 0.54 | 5 of 5 |
//! | [100, 1] | 0.98 | 0 s | 0.58 m | yes | 0.010 m | 0.93 | 5 of 5 |
//!
//! Equal weights reproduce the independent finding: the robot crawls in front of the
//! obstacle (under 5 % of the reference speed, 2.6 s below 30 %) and never gets round
//! it within the 15 s; on the line it stops dead. `[10, 1]` steers round in every case
//! and is back on the ellipse afterwards. Larger ratios keep more speed but turn harder:
//! the total variation of `w` over the ellipse run is 11.9 rad/s at `[10, 1]` against
//! 13.7 at `[30, 1]` and 14.7 at `[100, 1]` (13.5 at `[1, 1]`, 15.8 at `[3, 1]`), so `[10, 1]`, the
//! isotropic choice, is the least aggressive weight that steers. Safety does not depend
//! on `W` (the barrier rows do that; `tests/invariance.rs` runs weights 0.5-100).
//! PSO tuning (issue 5) may move it.
//!
//! *Look-ahead and margin.* `l = 0.2` steers less well (ellipse min v/vd 0.36, line
//! offset 0.05: 1.3 s below 30 %); `l = 0.5` keeps speed but detours wider (ellipse
//! clearance 0.66 m) and stops 1.05 m short in a head-on approach. `margin = 0.1`
//! changes little (ellipse 0.71, clearance 0.59 m). The defaults `l = 0.3 m`,
//! `margin = 0.05 m` stay.
//!
//! *Known limit.* Exactly head-on (obstacle centre on the line of travel) the row's
//! steering term `(p - c) . e2` is 0, so no weight makes the filter turn: it brakes and
//! waits (the symmetric deadlock of any CBF-QP; 1 cm of offset is enough to break it).

pub mod barrier;
pub mod exact;
pub mod filter;
pub mod qp;
pub mod stage;

pub use barrier::Row;
pub use exact::{Exact, ExactQp};
pub use filter::{closed_form, FilterError, FilterOutput, FilterPath, SafetyFilter};
pub use qp::{BuildError, CbfQp, FreshError, QpError, QpSolution};
