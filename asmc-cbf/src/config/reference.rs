//! `[reference]` (the trajectory to track) and `[initial]` (the start pose).

use super::check::{Checker, Range};
use crate::reference::{Reference, Segment};
use serde::{Deserialize, Serialize};

/// `reference.corner_blend_s` of the paper's line, s: its segments are 6 s long, so the
/// blend window must fit in half of one.
pub const PAPER_LINE_BLEND_S: Range = Range::closed(0.0, 6.0);
/// `reference.semi_axes_m` (ellipse) and `reference.amplitude_m` (figure eight), m.
pub const SIZE_M: Range = Range::open_lo(0.0, 1e4);
/// `reference.velocity_mps` (line), each component, m/s.
pub const VELOCITY_MPS: Range = Range::closed(-100.0, 100.0);
/// `reference.speed_mps` (waypoints), m/s.
pub const SPEED_MPS: Range = Range::open_lo(0.0, 100.0);
/// `reference.corner_blend_s` (waypoints), s; also at most the shortest segment.
pub const BLEND_S: Range = Range::closed(0.0, 1e4);

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RawReference {
    /// The paper's ellipse, eq. 81-82 (no parameters).
    PaperEllipse {},
    /// The paper's line, eq. 84-85, corner smoothed over `corner_blend_s` (default 0.5 s).
    PaperLine {
        #[serde(default = "default_blend")]
        corner_blend_s: f64,
    },
    /// `X = cx + a cos(w t + phase)`, `Y = cy + b sin(w t + phase)`.
    Ellipse {
        #[serde(default)]
        center_m: [f64; 2],
        semi_axes_m: [f64; 2],
        omega_radps: f64,
        #[serde(default)]
        phase_rad: f64,
    },
    /// `X = start + velocity t`.
    Line {
        #[serde(default)]
        start_m: [f64; 2],
        velocity_mps: [f64; 2],
    },
    /// `X = cx + a sin(w t)`, `Y = cy + b sin(2 w t)`.
    FigureEight {
        #[serde(default)]
        center_m: [f64; 2],
        amplitude_m: [f64; 2],
        omega_radps: f64,
    },
    /// Piecewise-linear path through `points_m` at `speed_mps`, corners smoothed.
    Waypoints {
        points_m: Vec<[f64; 2]>,
        speed_mps: f64,
        #[serde(default = "default_blend")]
        corner_blend_s: f64,
    },
}

pub(super) fn default_blend() -> f64 {
    0.5
}

/// `[initial]`: the start pose. Default: on the reference at t = 0 with zero error.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialConfig {
    /// Absolute start pose `[x_m, y_m, theta_rad]`; overrides `offset`.
    #[serde(default)]
    pub pose: Option<[f64; 3]>,
    /// Offset `[dx_m, dy_m, dtheta_rad]` from the reference's start pose.
    #[serde(default)]
    pub offset: [f64; 3],
}

impl RawReference {
    /// Check the reference's parameters and build it; `None` when any failed.
    pub fn checked(&self, c: &mut Checker) -> Option<Reference> {
        let before = c.count();
        let r = match self {
            RawReference::PaperEllipse {} => Reference::paper_ellipse(),
            RawReference::PaperLine { corner_blend_s } => {
                c.within(
                    "reference.corner_blend_s",
                    *corner_blend_s,
                    PAPER_LINE_BLEND_S,
                );
                Reference::paper_line(*corner_blend_s)
            }
            RawReference::Ellipse {
                center_m,
                semi_axes_m,
                omega_radps,
                phase_rad,
            } => {
                c.position("reference.center_m[0]", center_m[0]);
                c.position("reference.center_m[1]", center_m[1]);
                c.within("reference.semi_axes_m[0]", semi_axes_m[0], SIZE_M);
                c.within("reference.semi_axes_m[1]", semi_axes_m[1], SIZE_M);
                c.finite("reference.omega_radps", *omega_radps);
                c.heading("reference.phase_rad", *phase_rad);
                Reference::Ellipse {
                    center_m: *center_m,
                    semi_axes_m: *semi_axes_m,
                    omega_radps: *omega_radps,
                    phase_rad: *phase_rad,
                }
            }
            RawReference::Line {
                start_m,
                velocity_mps,
            } => {
                for i in 0..2 {
                    c.position(&format!("reference.start_m[{i}]"), start_m[i]);
                    c.within(
                        &format!("reference.velocity_mps[{i}]"),
                        velocity_mps[i],
                        VELOCITY_MPS,
                    );
                }
                Reference::Piecewise {
                    start_m: *start_m,
                    segments: vec![Segment {
                        duration_s: f64::INFINITY,
                        velocity_mps: *velocity_mps,
                    }],
                    corner_blend_s: 0.0,
                }
            }
            RawReference::FigureEight {
                center_m,
                amplitude_m,
                omega_radps,
            } => {
                c.position("reference.center_m[0]", center_m[0]);
                c.position("reference.center_m[1]", center_m[1]);
                c.within("reference.amplitude_m[0]", amplitude_m[0], SIZE_M);
                c.within("reference.amplitude_m[1]", amplitude_m[1], SIZE_M);
                c.finite("reference.omega_radps", *omega_radps);
                Reference::FigureEight {
                    center_m: *center_m,
                    amplitude_m: *amplitude_m,
                    omega_radps: *omega_radps,
                }
            }
            RawReference::Waypoints {
                points_m,
                speed_mps,
                corner_blend_s,
            } => {
                if points_m.len() < 2 {
                    c.fail(
                        "reference.points_m",
                        format!("needs at least 2 points, got {}", points_m.len()),
                    );
                }
                for (i, p) in points_m.iter().enumerate() {
                    c.position(&format!("reference.points_m[{i}][0]"), p[0]);
                    c.position(&format!("reference.points_m[{i}][1]"), p[1]);
                }
                for (i, w) in points_m.windows(2).enumerate() {
                    if w[0] == w[1] {
                        c.fail(
                            format!("reference.points_m[{}]", i + 1),
                            "repeats the point before it (a zero-length segment)",
                        );
                    }
                }
                c.within("reference.speed_mps", *speed_mps, SPEED_MPS);
                c.within("reference.corner_blend_s", *corner_blend_s, BLEND_S);
                if c.count() > before {
                    return None;
                }
                let r = Reference::waypoints(points_m, *speed_mps, *corner_blend_s);
                if let Reference::Piecewise { segments, .. } = &r {
                    for (i, s) in segments.iter().enumerate() {
                        if *corner_blend_s > s.duration_s {
                            c.fail(
                                "reference.corner_blend_s",
                                format!(
                                    "must be at most the shortest segment's duration \
                                     ({:.3} s, segment {i}), got {corner_blend_s}",
                                    s.duration_s
                                ),
                            );
                        }
                    }
                }
                r
            }
        };
        (c.count() == before).then_some(r)
    }
}

impl InitialConfig {
    /// Every coordinate inside the workspace, every heading bounded.
    pub fn check(&self, c: &mut Checker) {
        check_pose(c, "initial.offset", &self.offset);
        if let Some(pose) = &self.pose {
            check_pose(c, "initial.pose", pose);
        }
    }
}

fn check_pose(c: &mut Checker, name: &str, pose: &[f64; 3]) {
    for (i, v) in pose.iter().enumerate() {
        let field = format!("{name}[{i}]");
        if i < 2 {
            c.position(&field, *v);
        } else {
            c.heading(&field, *v);
        }
    }
}
