//! Control-barrier-function safety filter for the unicycle (paper section 4,
//! eq. 64-80; PAPER-NOTES section 5).
//!
//! [`SafetyFilter::filter`] takes the measured pose and the nominal command `u_nom`
//! of the tracking controller and returns the command closest to it, in the metric
//! `W = diag(cbf.weights)`, that keeps every obstacle's barrier condition and the input
//! box `|v| <= v_max`, `|w| <= w_max`.
//!
//! * [`barrier`]: the convex look-ahead barrier (default) and the paper's literal
//!   eq. 77/80 condition, with the proof that `h_l >= 0` keeps the robot centre at
//!   least `R + margin` from the obstacle centre.
//! * [`filter`]: the filter, its fast path (unconstrained, closed-form projection),
//!   the clarabel QP with slack, and the fallbacks.
//! * [`qp`]: the clarabel problem, built once and updated each step.
//!
//! # Example
//!
//! ```
//! use cbf_proc::{FilterPath, SafetyFilter};
//! use runtime::config::CbfConfig;
//! use runtime::{Command, InputLimits, Obstacle, Pose};
//!
//! let obstacle = Obstacle { center_x_m: 2.0, center_y_m: 0.0, radius_m: 0.4 };
//! let mut f = SafetyFilter::new(&CbfConfig::default(), &[obstacle], InputLimits::default())?;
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
//! WEIGHTS-DOC

pub mod barrier;
pub mod filter;
pub mod qp;

pub use barrier::Row;
pub use filter::{closed_form, FilterError, FilterOutput, FilterPath, SafetyFilter};
pub use qp::{CbfQp, QpError, QpSolution};
