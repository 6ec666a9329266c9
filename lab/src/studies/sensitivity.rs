//! `lab sensitivity`: the paper's section 8. ASMC + CBF on one scenario with
//! (a) `lambda1`, `lambda2` and `c` each perturbed by -20 %, -10 %, +10 %, +20 % from
//! the config's values, one at a time (Fig. 18), and (b) a grid of initial poses,
//! offsets `dx, dy in {-0.5, 0, 0.5} m` and `dtheta in {-0.5, 0, 0.5} rad` from the
//! reference's start (Fig. 19). Every case is a full, validated scenario run lock-step;
//! a table gives the spread of RMSE and of the minimum clearance, and every case that
//! collides (or fails) is listed by name.

use super::exec::{self, RunOptions, StudyRun, Which};
use super::plot::{self, Line, Panel, PALETTE};
use anyhow::Context;
use asmc_cbf::config::ConfigError;
use asmc_cbf::Scenario;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Relative perturbations of lambda1, lambda2, c.
pub const FACTORS: [f64; 4] = [-0.2, -0.1, 0.1, 0.2];
/// Initial-pose offsets: position (m) and heading (rad).
pub const POS_OFFSETS_M: [f64; 3] = [-0.5, 0.0, 0.5];
pub const HEADING_OFFSETS_RAD: [f64; 3] = [-0.5, 0.0, 0.5];

/// Which family a case belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Group {
    Nominal,
    Lambda1,
    Lambda2,
    C,
    Initial,
}

impl Group {
    pub fn name(self) -> &'static str {
        match self {
            Group::Nominal => "nominal",
            Group::Lambda1 => "lambda1 +-20 %",
            Group::Lambda2 => "lambda2 +-20 %",
            Group::C => "c +-20 %",
            Group::Initial => "initial pose grid",
        }
    }
}

/// One case and its run.
#[derive(Clone, Debug)]
pub struct Case {
    pub group: Group,
    pub label: String,
    /// Heading offset of an initial-pose case (colours Fig. 19), rad.
    pub dtheta_rad: f64,
    pub run: Result<StudyRun, String>,
}

/// Every case of the study.
#[derive(Clone, Debug)]
pub struct Sensitivity {
    pub scenario: Scenario,
    pub cases: Vec<Case>,
}

/// Build and run every case (in parallel).
pub fn sensitivity(s: &Scenario) -> anyhow::Result<Sensitivity> {
    let mut specs: Vec<(Group, String, f64, Result<Scenario, ConfigError>)> =
        vec![(Group::Nominal, "nominal".into(), 0.0, Ok(s.clone()))];
    for (g, name) in [
        (Group::Lambda1, "lambda1"),
        (Group::Lambda2, "lambda2"),
        (Group::C, "c"),
    ] {
        for f in FACTORS {
            let sc = s.with(|r| {
                let a = &mut r.controller.asmc;
                match g {
                    Group::Lambda1 => a.lambda1 *= 1.0 + f,
                    Group::Lambda2 => a.lambda2 *= 1.0 + f,
                    _ => a.c *= 1.0 + f,
                }
            });
            specs.push((g, format!("{name} {:+.0} %", 100.0 * f), 0.0, sc));
        }
    }
    for &dth in &HEADING_OFFSETS_RAD {
        for &dx in &POS_OFFSETS_M {
            for &dy in &POS_OFFSETS_M {
                let sc = s.with(|r| {
                    r.initial.pose = None;
                    r.initial.offset = [
                        r.initial.offset[0] + dx,
                        r.initial.offset[1] + dy,
                        r.initial.offset[2] + dth,
                    ];
                });
                specs.push((
                    Group::Initial,
                    format!("start offset ({dx:+.1} m, {dy:+.1} m, {dth:+.1} rad)"),
                    dth,
                    sc,
                ));
            }
        }
    }
    let cases = specs
        .into_par_iter()
        .map(|(group, label, dtheta_rad, sc)| {
            let run = sc.map_err(|e| e.to_string()).and_then(|sc| {
                exec::run(&sc, Which::Asmc, RunOptions::default()).map_err(|e| format!("{e:#}"))
            });
            Case {
                group,
                label,
                dtheta_rad,
                run,
            }
        })
        .collect();
    Ok(Sensitivity {
        scenario: s.clone(),
        cases,
    })
}

fn spread(v: &[f64]) -> String {
    if v.is_empty() {
        return "n/a".into();
    }
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    format!("{lo:.4} .. {hi:.4}")
}

/// The spread table (Markdown): per group, min .. max of each RMSE and of the minimum
/// clearance, and the number of collisions.
pub fn table(st: &Sensitivity) -> String {
    let mut t = String::from(
        "| cases | n | RMSE X [m] | RMSE Y [m] | RMSE th [rad] | min clearance [m] | collisions | failed |\n|---|---|---|---|---|---|---|---|\n",
    );
    for g in [
        Group::Nominal,
        Group::Lambda1,
        Group::Lambda2,
        Group::C,
        Group::Initial,
    ] {
        let cs: Vec<&Case> = st.cases.iter().filter(|c| c.group == g).collect();
        let ok: Vec<&StudyRun> = cs.iter().filter_map(|c| c.run.as_ref().ok()).collect();
        let col = |f: &dyn Fn(&StudyRun) -> f64| ok.iter().map(|r| f(r)).collect::<Vec<_>>();
        let clear: Vec<f64> = ok
            .iter()
            .filter_map(|r| r.metrics.min_clearance_m)
            .collect();
        let collisions = ok.iter().filter(|r| r.metrics.collision).count();
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
            g.name(),
            cs.len(),
            spread(&col(&|r| r.metrics.rmse.x)),
            spread(&col(&|r| r.metrics.rmse.y)),
            spread(&col(&|r| r.metrics.rmse.theta)),
            spread(&clear),
            collisions,
            cs.len() - ok.len()
        ));
    }
    t
}

/// Cases that collided or failed, one line each; empty when every case is safe.
pub fn problems(st: &Sensitivity) -> Vec<String> {
    st.cases
        .iter()
        .filter_map(|c| match &c.run {
            Err(e) => Some(format!("{}: failed: {e}", c.label)),
            Ok(r) if r.metrics.collision => Some(format!(
                "{}: COLLISION (min clearance {:.4} m)",
                c.label,
                r.metrics.min_clearance_m.unwrap_or(f64::NAN)
            )),
            Ok(_) => None,
        })
        .collect()
}

/// Every case, one Markdown row each.
pub fn cases_table(st: &Sensitivity) -> String {
    let mut t = String::from(
        "| case | RMSE X [m] | RMSE Y [m] | RMSE th [rad] | min clearance [m] | collision |\n|---|---|---|---|---|---|\n",
    );
    for c in &st.cases {
        match &c.run {
            Ok(r) => {
                let m = &r.metrics;
                t.push_str(&format!(
                    "| {} | {:.4} | {:.4} | {:.4} | {} | {} |\n",
                    c.label,
                    m.rmse.x,
                    m.rmse.y,
                    m.rmse.theta,
                    m.min_clearance_m
                        .map_or("n/a".into(), |v| format!("{v:.4}")),
                    if m.collision { "**yes**" } else { "no" }
                ));
            }
            Err(e) => t.push_str(&format!("| {} | failed: {e} | | | | |\n", c.label)),
        }
    }
    t
}

fn err_norm(r: &StudyRun) -> Vec<(f64, f64)> {
    r.rows
        .iter()
        .map(|row| (row.t_s, row.err_x_m.hypot(row.err_y_m)))
        .collect()
}

/// Figs. 18 and 19: paths (left) and the position-error norm (right).
pub fn write_figures(st: &Sensitivity, dir: &Path) -> anyhow::Result<Vec<(String, PathBuf)>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let n = &st.scenario.name();
    let obstacles = &st.scenario.obstacles();
    let mut out = Vec::new();
    let nominal = st.cases.iter().find(|c| c.group == Group::Nominal);
    let reference: Vec<(f64, f64)> = nominal
        .and_then(|c| c.run.as_ref().ok())
        .map(|r| r.rows.iter().map(|row| (row.xd_m, row.yd_m)).collect())
        .unwrap_or_default();

    // Fig. 18: colour per parameter, the nominal in black (drawn first, below).
    let mut xy = vec![Line::reference("reference", reference.clone())];
    let mut en = Vec::new();
    if let Some(Ok(r)) = nominal.map(|c| &c.run) {
        let mut l = Line::new(
            "nominal (below)",
            r.rows
                .iter()
                .map(|row| (row.pose.x_m, row.pose.y_m))
                .collect(),
            plotters::style::RGBColor(0, 0, 0),
        );
        l.width = 4;
        xy.push(l);
        let mut l = Line::new(
            "nominal (below)",
            err_norm(r),
            plotters::style::RGBColor(0, 0, 0),
        );
        l.width = 4;
        en.push(l);
    }
    for (gi, g) in [Group::Lambda1, Group::Lambda2, Group::C]
        .iter()
        .enumerate()
    {
        for (k, c) in st.cases.iter().filter(|c| c.group == *g).enumerate() {
            if let Ok(r) = &c.run {
                let label = if k == 0 {
                    g.name().to_string()
                } else {
                    String::new()
                };
                xy.push(Line::new(
                    label.clone(),
                    r.rows
                        .iter()
                        .map(|row| (row.pose.x_m, row.pose.y_m))
                        .collect(),
                    PALETTE[gi],
                ));
                en.push(Line::new(label, err_norm(r), PALETTE[gi]));
            }
        }
    }
    let f = dir.join(format!("{n}_fig18_sensitivity_parameters.png"));
    plot::xy_and_panel(
        &f,
        &format!("{n}: lambda1, lambda2, c at -20..+20 % (Fig. 18)"),
        obstacles,
        &xy,
        &Panel {
            title: "position error norm |(Xd - X, Yd - Y)| (Fig. 18)".into(),
            x_label: "time t [s]".into(),
            y_label: "error norm [m]".into(),
            lines: en,
        },
    )?;
    out.push((
        "Fig. 18: sensitivity to lambda1, lambda2, c (+-20 %)".to_string(),
        f,
    ));

    // Fig. 19: colour per heading offset.
    let mut xy = vec![Line::reference("reference", reference)];
    let mut en = Vec::new();
    for (hi, dth) in HEADING_OFFSETS_RAD.iter().enumerate() {
        for (k, c) in st
            .cases
            .iter()
            .filter(|c| c.group == Group::Initial && c.dtheta_rad == *dth)
            .enumerate()
        {
            if let Ok(r) = &c.run {
                let label = if k == 0 {
                    format!("start heading offset {dth:+.1} rad")
                } else {
                    String::new()
                };
                xy.push(Line::new(
                    label.clone(),
                    r.rows
                        .iter()
                        .map(|row| (row.pose.x_m, row.pose.y_m))
                        .collect(),
                    PALETTE[hi + 3],
                ));
                en.push(Line::new(label, err_norm(r), PALETTE[hi + 3]));
            }
        }
    }
    let f = dir.join(format!("{n}_fig19_sensitivity_initial_pose.png"));
    plot::xy_and_panel(
        &f,
        &format!("{n}: 27 start poses, +-0.5 m, +-0.5 rad (Fig. 19)"),
        obstacles,
        &xy,
        &Panel {
            title: "position error norm (Fig. 19)".into(),
            x_label: "time t [s]".into(),
            y_label: "error norm [m]".into(),
            lines: en,
        },
    )?;
    out.push(("Fig. 19: sensitivity to the initial pose".to_string(), f));
    Ok(out)
}
