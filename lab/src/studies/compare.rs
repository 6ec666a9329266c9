//! `lab compare`: every controller (ASMC, PD, backstepping, MPC) on one scenario, each
//! under the same CBF filter (and, optionally, without it), scored with the same
//! metrics as `lab sim`, printed as one table with the paper's values beside ours where
//! it has them (Table 2: ellipse RMSE; Table 3: line ISE), and drawn as the paper's
//! comparison figures (Figs. 3-11), one PNG per figure.

use super::exec::{self, RunOptions, StudyRun, Which};
use super::plot::{self, Line, Panel, PALETTE};
use anyhow::Context;
use asmc_cbf::config::RawReference;
use asmc_cbf::Scenario;
use rayon::prelude::*;
use runtime::plots::unwrap_angles;
use std::path::{Path, PathBuf};

/// Paper Table 2 (ellipse, RMSE X, Y, theta).
pub fn paper_table2(w: Which) -> Option<[f64; 3]> {
    match w {
        Which::Asmc => Some([0.11772, 0.078428, 0.048034]),
        Which::Pd => Some([0.12749, 0.13997, 0.060488]),
        _ => None,
    }
}

/// Paper Table 3 (line, ISE X, Y, theta).
pub fn paper_table3(w: Which) -> Option<[f64; 3]> {
    match w {
        Which::Asmc => Some([0.1379, 0.5442, 0.9688]),
        Which::Mpc => Some([0.7982, 0.7994, 0.7482]),
        _ => None,
    }
}

/// Which of the paper's tables a scenario corresponds to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PaperTable {
    /// The paper's ellipse (eq. 81-82): Table 2, RMSE.
    Table2,
    /// The paper's line (eq. 84-85): Table 3, ISE.
    Table3,
    None,
}

impl PaperTable {
    /// The paper's table for `s`: its reference and exactly the paper's obstacle
    /// (centre (-4, 2), radius 0.4), or none.
    pub fn of(s: &Scenario) -> PaperTable {
        let paper_obstacle = s.obstacles().len() == 1
            && s.obstacles()[0].center_x_m == -4.0
            && s.obstacles()[0].center_y_m == 2.0
            && s.obstacles()[0].radius_m == 0.4;
        match s.raw().reference {
            _ if !paper_obstacle => PaperTable::None,
            RawReference::PaperEllipse {} => PaperTable::Table2,
            RawReference::PaperLine { .. } => PaperTable::Table3,
            _ => PaperTable::None,
        }
    }
}

/// All runs of one scenario.
#[derive(Clone, Debug)]
pub struct Comparison {
    pub scenario: Scenario,
    pub runs: Vec<StudyRun>,
}

/// Run every controller on `s` under the filter, and also without it when
/// `unfiltered`. Runs in parallel; the result is in [`Which::ALL`] order (filtered
/// first).
pub fn compare(s: &Scenario, unfiltered: bool) -> anyhow::Result<Comparison> {
    let mut jobs: Vec<(Which, bool)> = Which::ALL.iter().map(|&w| (w, true)).collect();
    if unfiltered {
        jobs.extend(Which::ALL.iter().map(|&w| (w, false)));
    }
    let runs = jobs
        .par_iter()
        .map(|&(w, f)| {
            exec::run(
                s,
                w,
                RunOptions {
                    filter: f,
                    timing: false,
                },
            )
            .with_context(|| format!("running {} on {}", w.label(f), s.name()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok(Comparison {
        scenario: s.clone(),
        runs,
    })
}

fn f4(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.4}")
    } else {
        "n/a".into()
    }
}

/// The comparison as a Markdown table (also what `lab compare` prints).
pub fn table(c: &Comparison) -> String {
    let pt = PaperTable::of(&c.scenario);
    let mut t = String::new();
    t.push_str(
        "| controller | RMSE X [m] | RMSE Y [m] | RMSE th [rad] | ISE X [m^2 s] | ISE Y [m^2 s] | ISE th [rad^2 s] \
         | IAE X | IAE Y | IAE th | effort v^2 [m^2/s] | effort w^2 [rad^2/s] | TV v [m/s] | TV w [rad/s] \
         | min clearance [m] | collision | filter active (barrier) | MPC fallbacks |\n",
    );
    t.push_str(&format!("|{}\n", "---|".repeat(18)));
    for r in &c.runs {
        let m = &r.metrics;
        let clear = m.min_clearance_m.map_or("n/a".into(), f4);
        t.push_str(&format!(
            "| {} (ours) | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} % ({:.1} %) | {} |\n",
            r.which.label(r.filtered),
            f4(m.rmse.x),
            f4(m.rmse.y),
            f4(m.rmse.theta),
            f4(m.ise.x),
            f4(m.ise.y),
            f4(m.ise.theta),
            f4(m.iae.x),
            f4(m.iae.y),
            f4(m.iae.theta),
            f4(m.effort_v),
            f4(m.effort_w),
            f4(m.tv_v),
            f4(m.tv_w),
            clear,
            if m.collision { "**yes**" } else { "no" },
            100.0 * m.filter_active_fraction,
            100.0 * m.barrier_active_fraction,
            if r.which == Which::Mpc {
                r.mpc_fallbacks.to_string()
            } else {
                "-".into()
            },
        ));
        if !r.filtered {
            continue;
        }
        let paper = match pt {
            PaperTable::Table2 => paper_table2(r.which).map(|p| (p, true)),
            PaperTable::Table3 => paper_table3(r.which).map(|p| (p, false)),
            PaperTable::None => None,
        };
        if let Some((p, rmse)) = paper {
            let (a, b) = if rmse {
                (
                    format!("{} | {} | {}", p[0], p[1], p[2]),
                    "- | - | -".to_string(),
                )
            } else {
                (
                    "- | - | -".to_string(),
                    format!("{} | {} | {}", p[0], p[1], p[2]),
                )
            };
            t.push_str(&format!(
                "| {} (paper, {}) | {a} | {b} | - | - | - | - | - | - | - | - | no | - | - |\n",
                r.which.label(true),
                if rmse { "Table 2" } else { "Table 3" }
            ));
        }
    }
    t
}

/// The paper's table for this scenario, ours beside theirs: `| controller | ours X |
/// paper X | ... |`, or `None` when the paper has no table for it.
pub fn paper_table(c: &Comparison) -> Option<String> {
    let pt = PaperTable::of(&c.scenario);
    type PaperValues = fn(Which) -> Option<[f64; 3]>;
    let (name, get, metric): (&str, PaperValues, &str) = match pt {
        PaperTable::Table2 => ("Table 2 (ellipse)", paper_table2, "RMSE"),
        PaperTable::Table3 => ("Table 3 (line)", paper_table3, "ISE"),
        PaperTable::None => return None,
    };
    let mut t = format!(
        "{name}, {metric}: ours beside the paper's\n\n| controller | X ours | X paper | Y ours | Y paper | th ours | th paper |\n|---|---|---|---|---|---|---|\n"
    );
    for r in c.runs.iter().filter(|r| r.filtered) {
        let m = &r.metrics;
        let ours = if metric == "RMSE" {
            [m.rmse.x, m.rmse.y, m.rmse.theta]
        } else {
            [m.ise.x, m.ise.y, m.ise.theta]
        };
        let p = get(r.which);
        let ps = |i: usize| p.map_or("-".to_string(), |p| format!("{}", p[i]));
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            r.which.label(true),
            f4(ours[0]),
            ps(0),
            f4(ours[1]),
            ps(1),
            f4(ours[2]),
            ps(2)
        ));
    }
    Some(t)
}

fn series(r: &StudyRun, f: impl Fn(&asmc_cbf::log::LogRow) -> f64) -> Vec<(f64, f64)> {
    r.rows.iter().map(|row| (row.t_s, f(row))).collect()
}

fn color(w: Which) -> plotters::style::RGBColor {
    PALETTE[match w {
        Which::Asmc => 0,
        Which::Pd => 1,
        Which::Backstepping => 2,
        Which::Mpc => 3,
    }]
}

fn states_panels(c: &Comparison, runs: &[&StudyRun], fig: &str) -> Vec<Panel> {
    let first = runs[0];
    let th_ref = unwrap_angles(first.rows.iter().map(|r| r.thd_rad));
    let shift = |th: &[f64]| -> f64 {
        match (th.first(), th_ref.first()) {
            (Some(a), Some(b)) => std::f64::consts::TAU * ((b - a) / std::f64::consts::TAU).round(),
            _ => 0.0,
        }
    };
    let t: Vec<f64> = first.rows.iter().map(|r| r.t_s).collect();
    let mut px = vec![Line::reference("reference Xd", series(first, |r| r.xd_m))];
    let mut py = vec![Line::reference("reference Yd", series(first, |r| r.yd_m))];
    let mut pth = vec![Line::reference(
        "reference thd",
        t.iter().copied().zip(th_ref.iter().copied()).collect(),
    )];
    for r in runs {
        let l = r.which.label(r.filtered);
        px.push(Line::new(
            l.clone(),
            series(r, |row| row.pose.x_m),
            color(r.which),
        ));
        py.push(Line::new(
            l.clone(),
            series(r, |row| row.pose.y_m),
            color(r.which),
        ));
        let th = unwrap_angles(r.rows.iter().map(|row| row.pose.theta_rad));
        let off = shift(&th);
        pth.push(Line::new(
            l,
            r.rows
                .iter()
                .zip(&th)
                .map(|(row, v)| (row.t_s, v + off))
                .collect(),
            color(r.which),
        ));
    }
    let n = &c.scenario.name();
    vec![
        Panel {
            title: format!("{n}: X position ({fig})"),
            x_label: "time t [s]".into(),
            y_label: "X [m]".into(),
            lines: px,
        },
        Panel {
            title: format!("{n}: Y position ({fig})"),
            x_label: "time t [s]".into(),
            y_label: "Y [m]".into(),
            lines: py,
        },
        Panel {
            title: format!("{n}: heading, unwrapped ({fig})"),
            x_label: "time t [s]".into(),
            y_label: "theta [rad]".into(),
            lines: pth,
        },
    ]
}

fn xy_lines(runs: &[&StudyRun]) -> Vec<Line> {
    let first = runs[0];
    let mut v = vec![Line::reference(
        "reference (Xd, Yd)",
        first.rows.iter().map(|r| (r.xd_m, r.yd_m)).collect(),
    )];
    for r in runs {
        v.push(Line::new(
            r.which.label(r.filtered),
            r.rows
                .iter()
                .map(|row| (row.pose.x_m, row.pose.y_m))
                .collect(),
            color(r.which),
        ));
    }
    v
}

/// Write the comparison figures into `dir` with the scenario's name as prefix;
/// returns `(figure label, path)` for each. Figs. 3-7 show every filtered controller;
/// Figs. 8-9 ASMC against backstepping, Figs. 10-11 ASMC against MPC.
pub fn write_figures(c: &Comparison, dir: &Path) -> anyhow::Result<Vec<(String, PathBuf)>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let n = c.scenario.name().to_string();
    let p = |f: &str| dir.join(format!("{n}_{f}.png"));
    let all: Vec<&StudyRun> = c.runs.iter().filter(|r| r.filtered).collect();
    let pick = |ws: &[Which]| -> Vec<&StudyRun> {
        ws.iter()
            .filter_map(|w| all.iter().copied().find(|r| r.which == *w))
            .collect()
    };
    let obstacles = &c.scenario.obstacles();
    let mut out = Vec::new();

    let st = states_panels(c, &all, "Fig. 3");
    let f = p("fig3_positions");
    plot::panels(&f, &st[..2])?;
    out.push(("Fig. 3: positions X, Y".to_string(), f));

    let st4 = states_panels(c, &all, "Fig. 4");
    let f = p("fig4_heading");
    plot::panels(&f, &st4[2..])?;
    out.push(("Fig. 4: heading".to_string(), f));

    let f = p("fig5_xy");
    plot::xy(
        &f,
        &format!("{n}: path in the plane with the obstacle (Fig. 5)"),
        obstacles,
        &xy_lines(&all),
    )?;
    out.push((
        "Fig. 5: XY path with the obstacle (phase plane)".to_string(),
        f,
    ));

    let f = p("fig6_controls");
    plot::panels(&f, &control_panels(c, &all, &n))?;
    out.push(("Fig. 6: control inputs".to_string(), f));

    let f = p("fig7_errors");
    plot::panels(&f, &error_panels(&all, &n))?;
    out.push(("Fig. 7: tracking errors".to_string(), f));

    for (other, figs, name) in [
        (Which::Backstepping, ("Fig. 8", "Fig. 9"), "backstepping"),
        (Which::Mpc, ("Fig. 10", "Fig. 11"), "mpc"),
    ] {
        let two = pick(&[Which::Asmc, other]);
        if two.len() < 2 {
            continue;
        }
        let a = figs.0.replace("Fig. ", "fig");
        let b = figs.1.replace("Fig. ", "fig");
        let f = p(&format!("{a}_states_vs_{name}"));
        plot::panels(&f, &states_panels(c, &two, figs.0))?;
        out.push((
            format!("{}: states, ASMC+CBF vs {}", figs.0, other.label(true)),
            f,
        ));
        let f = p(&format!("{b}_xy_vs_{name}"));
        plot::xy(
            &f,
            &format!(
                "{n}: phase plane, ASMC+CBF vs {} ({})",
                other.label(true),
                figs.1
            ),
            obstacles,
            &xy_lines(&two),
        )?;
        out.push((
            format!("{}: phase plane, ASMC+CBF vs {}", figs.1, other.label(true)),
            f,
        ));
    }
    Ok(out)
}

/// Fig. 6: the applied v and w of every run, with the reference's feed-forward.
fn control_panels(c: &Comparison, all: &[&StudyRun], n: &str) -> [Panel; 2] {
    let first = all[0];
    let mut pv = vec![Line::reference("reference vd", series(first, |r| r.vd_mps))];
    let mut pw = vec![Line::reference(
        "reference wd",
        series(first, |r| r.wd_radps),
    )];
    for r in all {
        pv.push(Line::new(
            r.which.label(true),
            series(r, |row| row.u_applied.v_mps),
            color(r.which),
        ));
        pw.push(Line::new(
            r.which.label(true),
            series(r, |row| row.u_applied.w_radps),
            color(r.which),
        ));
    }
    [
        Panel {
            title: format!(
                "{n}: applied forward speed v (Fig. 6; |v| <= {} m/s)",
                c.scenario.limits().v_max_mps
            ),
            x_label: "time t [s]".into(),
            y_label: "v [m/s]".into(),
            lines: pv,
        },
        Panel {
            title: format!(
                "{n}: applied yaw rate w (Fig. 6; |w| <= {} rad/s)",
                c.scenario.limits().w_max_radps
            ),
            x_label: "time t [s]".into(),
            y_label: "w [rad/s]".into(),
            lines: pw,
        },
    ]
}

/// Fig. 7: the tracking errors of every run.
fn error_panels(all: &[&StudyRun], n: &str) -> [Panel; 3] {
    let mut ex = Vec::new();
    let mut ey = Vec::new();
    let mut eth = Vec::new();
    for r in all {
        let l = r.which.label(true);
        ex.push(Line::new(
            l.clone(),
            series(r, |row| row.err_x_m),
            color(r.which),
        ));
        ey.push(Line::new(
            l.clone(),
            series(r, |row| row.err_y_m),
            color(r.which),
        ));
        eth.push(Line::new(
            l,
            series(r, |row| row.err_theta_rad),
            color(r.which),
        ));
    }
    [
        Panel {
            title: format!("{n}: error Xd - X (Fig. 7)"),
            x_label: "time t [s]".into(),
            y_label: "e_x [m]".into(),
            lines: ex,
        },
        Panel {
            title: format!("{n}: error Yd - Y (Fig. 7)"),
            x_label: "time t [s]".into(),
            y_label: "e_y [m]".into(),
            lines: ey,
        },
        Panel {
            title: format!("{n}: heading error wrap(thd - theta) (Fig. 7)"),
            x_label: "time t [s]".into(),
            y_label: "e_theta [rad]".into(),
            lines: eth,
        },
    ]
}
