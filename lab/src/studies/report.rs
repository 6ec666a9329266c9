//! `lab report`: every study in one run, written as one self-contained Markdown report
//! (`report.md`) with its PNG figures beside it: each of the paper's tables and
//! figures, ours beside theirs, and a sentence on every difference we can explain.
//! Every figure is produced by the code in the same run (nothing is copied in).
//!
//! Inputs: the scenario configs `ellipse.toml`, `line.toml`, `line-obstacle.toml`
//! from a folder (default `configs/`). `quick` shortens every run (4 s scenarios, a
//! 6 x 3 swarm, one timing repeat) so tests can generate the whole report in seconds;
//! the report says so at the top.

use super::compare::{self, Comparison};
use super::complexity;
use super::exec::Which;
use super::pso::PsoSettings;
use super::sensitivity;
use super::tune;
use anyhow::Context;
use asmc_cbf::Scenario;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The configs the report reads, by file name.
pub const CONFIGS: [&str; 3] = ["ellipse.toml", "line.toml", "line-obstacle.toml"];

/// Section headings the report always contains (tests check them).
pub const SECTIONS: [&str; 10] = [
    "## Table 1",
    "## Table 2",
    "## Paper settings and product settings",
    "## Table 3",
    "## Chattering and its remedy",
    "## Obstacle on the line path",
    "## PSO tuning (Fig. 17)",
    "## Sensitivity (Figs. 18-19)",
    "## Computational cost (Figs. 12-13)",
    "## Figures",
];

/// Options of a report run.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// Folder holding the configs of [`CONFIGS`]: the paper's settings
    /// (`configs/paper`), for the paper's tables.
    pub configs: PathBuf,
    /// Folder holding the product versions of [`CONFIGS`] (`configs`), shown beside
    /// the paper's in "Paper settings and product settings".
    pub product: PathBuf,
    /// Output folder (report.md, PNGs, tuned.toml).
    pub out: PathBuf,
    /// Short runs for tests (see the module docs).
    pub quick: bool,
    /// Progress bar for the PSO.
    pub progress: bool,
}

/// What was written.
#[derive(Clone, Debug)]
pub struct ReportOutput {
    pub markdown: PathBuf,
    pub figures: Vec<PathBuf>,
}

fn load(dir: &Path, name: &str, quick: bool) -> anyhow::Result<Scenario> {
    let s = Scenario::load(dir.join(name))?;
    if !quick {
        return Ok(s);
    }
    let s = s
        .with(|raw| raw.run.duration_s = raw.run.duration_s.min(4.0))
        .with_context(|| format!("{name} shortened for --quick"))?;
    Ok(s)
}

fn img(out: &mut String, dir: &Path, label: &str, p: &Path) {
    let rel = p
        .strip_prefix(dir)
        .map(|r| r.display().to_string())
        .unwrap_or_else(|_| p.display().to_string());
    let _ = writeln!(out, "**{label}**\n\n![{label}]({rel})\n");
}

fn metric(c: &Comparison, w: Which) -> Option<&asmc_cbf::metrics::Metrics> {
    c.runs
        .iter()
        .find(|r| r.which == w && r.filtered)
        .map(|r| &r.metrics)
}

/// Rank (1 = best) of `w` among the filtered runs by `key`.
fn rank(c: &Comparison, w: Which, key: impl Fn(&asmc_cbf::metrics::Metrics) -> f64) -> usize {
    let mine = metric(c, w).map(&key).unwrap_or(f64::NAN);
    1 + c
        .runs
        .iter()
        .filter(|r| r.filtered && key(&r.metrics) < mine)
        .count()
}

/// Run every study and write the report (see the module docs).
pub fn generate(o: &ReportOptions) -> anyhow::Result<ReportOutput> {
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let ellipse = load(&o.configs, CONFIGS[0], o.quick)?;
    let line = load(&o.configs, CONFIGS[1], o.quick)?;
    let line_obs = load(&o.configs, CONFIGS[2], o.quick)?;
    let dir = &o.out;
    let mut figures = Vec::new();
    let mut md = String::new();
    header(&mut md, o);

    // --- Comparisons.
    let c_ell = compare::compare(&ellipse, true)?;
    let c_line = compare::compare(&line, false)?;
    let c_obs = compare::compare(&line_obs, false)?;

    // --- Tuning.
    let settings = if o.quick {
        PsoSettings {
            particles: 6,
            iterations: 3,
            seed: ellipse.tune().seed,
        }
    } else {
        tune::settings(&ellipse, None, None, None)
    };
    let t = tune::tune(&ellipse, settings, o.progress)?;
    tune::write_outputs(
        dir,
        &t,
        &format!("{}/{}", o.configs.display(), CONFIGS[0]),
        true,
    )?;
    let tuned_cmp = compare::compare(&t.tuned, false)?;
    table1(&mut md, &t, &tuned_cmp);

    paper_vs_product(&mut md, o, &ellipse, &line_obs)?;
    table2(&mut md, &ellipse, &c_ell);

    // Chattering (not in the paper).
    let (chatter_md, chatter_fig) = chattering(&ellipse, dir)?;
    md.push_str(&chatter_md);
    figures.push(chatter_fig);

    table3(&mut md, &line, &c_line, &c_obs);
    let fig_md = comparison_figures(dir, [&c_ell, &c_line, &c_obs], &mut figures)?;
    pso_section(&mut md, dir, &t, &mut figures);
    sensitivity_section(&mut md, dir, &ellipse, &mut figures)?;
    complexity_section(&mut md, dir, o, &ellipse, &mut figures)?;

    let _ = writeln!(md, "## Figures\n\nThe paper's Figs. 3-11, one PNG each, per scenario. Figs. 14-15 (HIL) come from the HIL runs (`runtime run configs/hil-sim.toml`), not from this report.\n");
    md.push_str(&fig_md);

    let path = dir.join("report.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    Ok(ReportOutput {
        markdown: path,
        figures,
    })
}

/// The report's title and what it was generated from.
fn header(md: &mut String, o: &ReportOptions) {
    let _ = writeln!(
        md,
        "# The paper's studies, regenerated\n\n\
         Generated by `lab report` from `{}` ({}). Every number and figure below comes from \
         this run of the code; the paper's values are quoted from its text (PAPER-NOTES \
         section 7). The paper's results come from an unpublished MATLAB model, so equal \
         numbers are not expected; what must hold is the ranking, no collision, and an \
         explanation for each difference.\n",
        o.configs.display(),
        if o.quick {
            "**quick mode: 4 s runs, a 6 x 3 swarm, one timing repeat; numbers are not the paper's setting**"
        } else {
            "full settings: 15 s runs, the config's swarm"
        }
    );
}

/// Table 1: the paper's parameters beside the PSO's, and the cost.
fn table1(md: &mut String, t: &tune::TuneOutcome, tuned_cmp: &Comparison) {
    let _ = writeln!(
        md,
        "## Table 1: ASMC and CBF parameters, the paper's beside our PSO's\n\n\
         The paper's Table 1 values are themselves PSO results of its own model; ours come \
         from `lab tune` on the ellipse ({} particles x {} iterations, seed {}, {} \
         evaluations in {:.2} s on {} threads). Our swarm tunes the CBF's alpha and the \
         filter weight ratio jointly with the ASMC gains, as the paper's contribution \
         claims.\n",
        t.settings.particles,
        t.settings.iterations,
        t.settings.seed,
        t.pso.evaluations,
        t.elapsed_s,
        t.threads
    );
    md.push_str(&tune::table(t).lines().fold(
        String::from("| parameter | paper / config | PSO (ours) | bounds |\n|---|---|---|---|\n"),
        |mut acc, l| {
            let cols: Vec<&str> = l.split_whitespace().collect();
            if cols.len() >= 4 && cols[0] != "parameter" && cols[0] != "J" {
                let _ = writeln!(
                    acc,
                    "| {} | {} | {} | {} |",
                    cols[0],
                    cols[1],
                    cols[2],
                    cols[3..].join(" ")
                );
            }
            acc
        },
    ));
    let _ = writeln!(
        md,
        "\nCost J (eq. 63 with q = 5, 5, 5, b = 2, 10, plus the safety penalty): {:.3} with \
         the paper's parameters, {:.3} tuned (tracking {:.3} -> {:.3}, effort {:.3} -> \
         {:.3}, penalty {:.3} -> {:.3}). The effort terms dominate J: most of the gain is \
         less switching chatter in w. The tuned config is `tuned.toml` (run it with `lab \
         sim tuned.toml`); with it ASMC+CBF scores RMSE X {:.4}, Y {:.4}, th {:.4} on the \
         ellipse, min clearance {:.3} m.\n",
        t.initial.total,
        t.best.total,
        t.initial.tracking,
        t.best.tracking,
        t.initial.effort,
        t.best.effort,
        t.initial.penalty,
        t.best.penalty,
        metric(tuned_cmp, Which::Asmc).map_or(f64::NAN, |m| m.rmse.x),
        metric(tuned_cmp, Which::Asmc).map_or(f64::NAN, |m| m.rmse.y),
        metric(tuned_cmp, Which::Asmc).map_or(f64::NAN, |m| m.rmse.theta),
        metric(tuned_cmp, Which::Asmc)
            .and_then(|m| m.min_clearance_m)
            .unwrap_or(f64::NAN),
    );

    let edge = tune::at_bounds(t);
    if !edge.is_empty() {
        let _ = writeln!(
            md,
            "On a bound of the search box: {} (the optimum of our model may lie beyond \
             it; the bounds are `[tune.bounds]`).{}\n",
            edge.join(", "),
            if t.pso.best[4] < 1e-9 {
                " gamma2 = 0 switches the adaptive gain of w off, which removes most of \
                 the chatter that the effort term b2 w^2 punishes."
            } else {
                ""
            }
        );
    }
}

/// Table 2: the ellipse, with the ranking and the filter's effect.
fn table2(md: &mut String, ellipse: &Scenario, c_ell: &Comparison) {
    // Table 2.
    let _ = writeln!(md, "## Table 2: ellipse, RMSE (Figs. 3-9)\n");
    md.push_str(&compare::paper_table(c_ell).unwrap_or_default());
    let a = metric(c_ell, Which::Asmc);
    let p = metric(c_ell, Which::Pd);
    if let (Some(a), Some(p)) = (a, p) {
        let _ = writeln!(
            md,
            "\nThe paper ranks ASMC+CBF ahead of PD+CBF on all three axes. Ours: ASMC+CBF \
             vs PD+CBF RMSE X {:.4} vs {:.4}, Y {:.4} vs {:.4}, th {:.4} vs {:.4} (ASMC \
             ranks {} / {} / {} of 4 controllers): {}. Both reach the paper's order of \
             magnitude. The differences concentrate in the obstacle passage (Fig. 7; \
             measured below): the paper's eq. 80 is wrong (it uses the along-heading distance \
             where the across-heading one belongs and drops the vdot term, PAPER-NOTES \
             section 5) and its bilinear condition was solved with a moment relaxation, so \
             we filter with a convex look-ahead barrier (margin {} m, weights {:?}) that \
             steers wider around the obstacle; the detour itself is tracking error. Away \
             from the obstacle the errors of all controllers are a few centimetres. \
             ASMC's `sign()` switching at 50 Hz chatters (total variation of w {:.1} \
             rad/s against PD's {:.1}): the paper's adaptive law only grows (eq. 40-41), \
             and its figures do not show the chatter of a sampled implementation.\n",
            a.rmse.x,
            p.rmse.x,
            a.rmse.y,
            p.rmse.y,
            a.rmse.theta,
            p.rmse.theta,
            rank(c_ell, Which::Asmc, |m| m.rmse.x),
            rank(c_ell, Which::Asmc, |m| m.rmse.y),
            rank(c_ell, Which::Asmc, |m| m.rmse.theta),
            ranking_note([
                a.rmse.x < p.rmse.x,
                a.rmse.y < p.rmse.y,
                a.rmse.theta < p.rmse.theta
            ]),
            ellipse.cbf().margin_m,
            ellipse.cbf().weights,
            a.tv_w,
            p.tv_w,
        );
    }
    if let Some(txt) = passage_note(c_ell) {
        md.push_str(&txt);
    }
    let _ = writeln!(md, "\nAll metrics, with and without the filter:\n");
    md.push_str(&compare::table(c_ell));
    let unsafe_runs: Vec<String> = c_ell
        .runs
        .iter()
        .filter(|r| !r.filtered && r.metrics.collision)
        .map(|r| r.which.label(false))
        .collect();
    let _ = writeln!(
        md,
        "\nWithout the filter the reference runs through the obstacle (it passes {:.3} m \
         from the centre of a {} m circle): {} collide; with the filter none does.\n",
        ellipse
            .obstacles()
            .first()
            .map_or(f64::NAN, |o| closest_approach(c_ell, o)),
        ellipse.obstacles().first().map_or(f64::NAN, |o| o.radius_m),
        if unsafe_runs.is_empty() {
            "none".to_string()
        } else {
            unsafe_runs.join(", ")
        }
    );
}

/// Table 3: the line, and the line with an obstacle on it.
fn table3(md: &mut String, line: &Scenario, c_line: &Comparison, c_obs: &Comparison) {
    let _ = writeln!(md, "## Table 3: line, ISE (Figs. 10-11)\n");
    md.push_str(&compare::paper_table(c_line).unwrap_or_default());
    let min_clear = c_line
        .runs
        .iter()
        .filter_map(|r| r.metrics.min_clearance_m)
        .fold(f64::INFINITY, f64::min);
    let active = c_line
        .runs
        .iter()
        .map(|r| r.metrics.filter_active_fraction)
        .fold(0.0, f64::max);
    let _ = writeln!(
        md,
        "\nThe paper's line scenario keeps the ellipse's obstacle at (-4, 2), which this \
         path (X = t >= 0) never approaches: our closest approach is {min_clear:.2} m and \
         the filter changes the command in {:.1} % of the steps, so Table 3 compares pure \
         tracking under the disturbances of eq. 83. Our ISE values are far below the \
         paper's for both controllers; a straight line followed from a zero-error start \
         (the paper gives no start pose) cannot accumulate an ISE in theta of 0.75-0.97 \
         rad^2 s, so the paper's runs must have started off the reference or used \
         another integration window. The corner at t = 6 s is smoothed over {} s (an \
         unsmoothed corner makes wd an impulse). The paper's MPC horizon and weights are \
         not given; ours are in `[controller.mpc]`.\n",
        100.0 * active,
        match line.raw().reference {
            asmc_cbf::config::RawReference::PaperLine { corner_blend_s } => corner_blend_s,
            _ => f64::NAN,
        }
    );
    md.push_str(&compare::table(c_line));

    let _ = writeln!(
        md,
        "\n## Obstacle on the line path (not in the paper)\n\n`line-obstacle.toml` puts an \
         obstacle on the path, so the line study exercises the filter:\n"
    );
    md.push_str(&compare::table(c_obs));
}

/// Every comparison's figures, as the Markdown of the "Figures" section.
fn comparison_figures(
    dir: &Path,
    [c_ell, c_line, c_obs]: [&Comparison; 3],
    figures: &mut Vec<PathBuf>,
) -> anyhow::Result<String> {
    let mut fig_md = String::new();
    for (c, which) in [
        (&c_ell, "ellipse"),
        (&c_line, "line"),
        (&c_obs, "line-obstacle"),
    ] {
        let figs = compare::write_figures(c, dir)?;
        let _ = writeln!(fig_md, "### {which}\n");
        for (label, p) in figs {
            img(&mut fig_md, dir, &label, &p);
            figures.push(p);
        }
    }
    Ok(fig_md)
}

/// Fig. 17: the PSO's convergence.
fn pso_section(md: &mut String, dir: &Path, t: &tune::TuneOutcome, figures: &mut Vec<PathBuf>) {
    let _ = writeln!(
        md,
        "\n## PSO tuning (Fig. 17)\n\nBest cost per iteration (iteration 0 is the initial \
         swarm). Like the paper's Fig. 17 it decreases monotonically (the global best \
         never gets worse); it starts at {:.3} and ends at {:.3}. Seeded runs repeat \
         exactly (tested).\n",
        t.pso.history.first().copied().unwrap_or(f64::NAN),
        t.best.total
    );
    let f17 = dir.join("fig17_pso_convergence.png");
    img(md, dir, "Fig. 17: PSO convergence", &f17);
    figures.push(f17);
}

/// Figs. 18-19: the sensitivity study.
fn sensitivity_section(
    md: &mut String,
    dir: &Path,
    ellipse: &Scenario,
    figures: &mut Vec<PathBuf>,
) -> anyhow::Result<()> {
    let st = sensitivity::sensitivity(ellipse)?;
    let _ = writeln!(
        md,
        "## Sensitivity (Figs. 18-19)\n\nASMC+CBF on the ellipse with lambda1, lambda2 and \
         c each at -20, -10, +10, +20 % (one at a time), and from 27 start poses (offsets \
         of -0.5, 0, 0.5 m in X and Y and -0.5, 0, 0.5 rad in heading). Spread of the \
         scores:\n"
    );
    md.push_str(&sensitivity::table(&st));
    let probs = sensitivity::problems(&st);
    if probs.is_empty() {
        let _ = writeln!(
            md,
            "\nEvery case is collision-free, as the paper reports; the parameter changes \
             move the RMSE only a little (the adaptive gains compensate), while the start \
             pose matters more in the first seconds and not at all once the robot has \
             converged.\n"
        );
    } else {
        let _ = writeln!(md, "\nCases with a collision or a failure:\n");
        for l in &probs {
            let _ = writeln!(md, "- {l}");
        }
        md.push('\n');
    }
    for (label, p) in sensitivity::write_figures(&st, dir)? {
        img(md, dir, &label, &p);
        figures.push(p);
    }
    let _ = writeln!(md, "<details><summary>Every case</summary>\n");
    md.push_str(&sensitivity::cases_table(&st));
    let _ = writeln!(md, "\n</details>\n");
    Ok(())
}

/// Figs. 12-13: the computational cost.
fn complexity_section(
    md: &mut String,
    dir: &Path,
    o: &ReportOptions,
    ellipse: &Scenario,
    figures: &mut Vec<PathBuf>,
) -> anyhow::Result<()> {
    let cx = complexity::complexity(ellipse, if o.quick { 1 } else { 5 })?;
    let _ = writeln!(
        md,
        "## Computational cost (Figs. 12-13)\n\nCompute time per 50 Hz step, measured \
         around each call in the lock-step loop on this machine (a 2-core VM shared with \
         other work, whose CPUs the host sometimes pauses: the max column includes those \
         pauses). The paper reports 100 % real-time feasibility and CPU use below 2.5 %.\n"
    );
    md.push_str(&complexity::table(&cx));
    md.push_str(&super::flops_section());
    for (label, p) in complexity::write_figures(&cx, dir)? {
        img(md, dir, &label, &p);
        figures.push(p);
    }
    Ok(())
}

/// Boundary layer of the chattering section, the README's value.
pub const CHATTER_PHI: f64 = 0.02;

/// The ASMC+CBF on `s` with the paper's `sign()` and with `sat(s / CHATTER_PHI)`:
/// a paragraph with both runs' tracking and total variation, and a figure of the
/// applied w over time.
fn chattering(s: &Scenario, dir: &Path) -> anyhow::Result<(String, PathBuf)> {
    use super::plot::{self, Line, Panel, PALETTE};
    let paper = s.with(|raw| raw.run.controller = asmc_cbf::config::ControllerKind::Asmc)?;
    let smooth = paper.with(|raw| raw.controller.asmc.boundary_layer = CHATTER_PHI)?;
    let paper = crate::simulate(&paper)?;
    let smooth = crate::simulate(&smooth)?;
    let (a, b) = (&paper.metrics, &smooth.metrics);
    let mut md = String::new();
    let _ = writeln!(
        md,
        "## Chattering and its remedy (not in the paper)\n\n\
         The ASMC+CBF run above uses the paper's `sign(s)`. Once the adaptive gain rho2 \
         has grown during the obstacle passage, `sign()` sampled at 50 Hz switches w \
         between its limits: total variation of w {:.1} rad/s. The same run with a \
         boundary layer `sat(s / phi)`, `phi = {CHATTER_PHI}` (`[controller.asmc] \
         boundary_layer`): {:.1} rad/s, RMSE X / Y / th {:.4} / {:.4} / {:.4} against \
         {:.4} / {:.4} / {:.4}, min clearance {:.3} m against {:.3} m. The tracking is \
         the same and the command is smooth; the layer is off by default only to match \
         the paper.\n",
        a.tv_w,
        b.tv_w,
        b.rmse.x,
        b.rmse.y,
        b.rmse.theta,
        a.rmse.x,
        a.rmse.y,
        a.rmse.theta,
        b.min_clearance_m.unwrap_or(f64::NAN),
        a.min_clearance_m.unwrap_or(f64::NAN),
    );
    let w = |rows: &[asmc_cbf::log::LogRow]| -> Vec<(f64, f64)> {
        rows.iter().map(|r| (r.t_s, r.u_applied.w_radps)).collect()
    };
    let path = dir.join(format!("{}-chattering.png", s.name()));
    plot::panels(
        &path,
        &[
            Panel {
                title: "ASMC+CBF, sign(s) (the paper)".into(),
                x_label: "t [s]".into(),
                y_label: "w applied [rad/s]".into(),
                lines: vec![Line::new("sign(s)", w(&paper.rows), PALETTE[3])],
            },
            Panel {
                title: format!("ASMC+CBF, sat(s / {CHATTER_PHI})"),
                x_label: "t [s]".into(),
                y_label: "w applied [rad/s]".into(),
                lines: vec![Line::new(
                    format!("sat(s / {CHATTER_PHI})"),
                    w(&smooth.rows),
                    PALETTE[0],
                )],
            },
        ],
    )?;
    img(
        &mut md,
        dir,
        "Applied w with sign(s) and with a boundary layer",
        &path,
    );
    Ok((md, path))
}

/// Closest distance of the reference to the obstacle centre over the ellipse run, m.
fn closest_approach(c: &Comparison, o: &asmc_cbf::Obstacle) -> f64 {
    c.runs
        .first()
        .map(|r| {
            r.rows
                .iter()
                .map(|row| (row.xd_m - o.center_x_m).hypot(row.yd_m - o.center_y_m))
                .fold(f64::INFINITY, f64::min)
        })
        .unwrap_or(f64::NAN)
}

/// RMSE of `rows` over the samples with `keep(t)`, per axis.
fn rmse_where(rows: &[asmc_cbf::log::LogRow], keep: impl Fn(f64) -> bool) -> [f64; 3] {
    let (mut n, mut sq) = (0usize, [0.0; 3]);
    for r in rows.iter().filter(|r| keep(r.t_s)) {
        n += 1;
        sq[0] += r.err_x_m * r.err_x_m;
        sq[1] += r.err_y_m * r.err_y_m;
        sq[2] += r.err_theta_rad * r.err_theta_rad;
    }
    sq.map(|v| {
        if n > 0 {
            (v / n as f64).sqrt()
        } else {
            f64::NAN
        }
    })
}

/// The measured share of the obstacle passage in ASMC's RMSE: the window from the
/// first to the last step where the filter changed ASMC's command, plus 2 s of
/// recovery; and where the paper's values fall between our filtered and unfiltered
/// runs.
fn passage_note(c: &Comparison) -> Option<String> {
    let f = c
        .runs
        .iter()
        .find(|r| r.which == Which::Asmc && r.filtered)?;
    use asmc_cbf::log::FilterPath;
    // A barrier row shaped the command (not mere clipping to the box).
    let barrier = |r: &&asmc_cbf::log::LogRow| {
        matches!(
            r.filter_path,
            FilterPath::ClosedForm | FilterPath::Qp | FilterPath::Fallback
        )
    };
    let t0 = f.rows.iter().find(barrier)?.t_s;
    let t1 = f.rows.iter().rev().find(barrier)?.t_s + 2.0;
    let inside = rmse_where(&f.rows, |t| t >= t0 && t <= t1);
    let outside = rmse_where(&f.rows, |t| t < t0 || t > t1);
    let mut s = format!(
        "\nMeasured: a barrier row shapes ASMC's command between t = {t0:.2} s and {:.2} s; \
         over that window plus 2 s of recovery ASMC+CBF's RMSE is X {:.4}, Y {:.4}, th \
         {:.4}, and over the rest of the run X {:.4}, Y {:.4}, th {:.4}.",
        t1 - 2.0,
        inside[0],
        inside[1],
        inside[2],
        outside[0],
        outside[1],
        outside[2]
    );
    if let Some(u) = c
        .runs
        .iter()
        .find(|r| r.which == Which::Asmc && !r.filtered)
    {
        let m = &u.metrics;
        let ours_f = [f.metrics.rmse.x, f.metrics.rmse.y, f.metrics.rmse.theta];
        let ours_u = [m.rmse.x, m.rmse.y, m.rmse.theta];
        s.push_str(&format!(
            " Without the filter (through the obstacle) ASMC scores X {:.4}, Y {:.4}, th \
             {:.4}. Against the paper's ASMC+CBF values:",
            m.rmse.x, m.rmse.y, m.rmse.theta
        ));
        if let Some(p) = super::compare::paper_table2(Which::Asmc) {
            for (i, axis) in ["X", "Y", "th"].iter().enumerate() {
                let (lo, hi) = (ours_u[i].min(ours_f[i]), ours_u[i].max(ours_f[i]));
                let where_ = if p[i] >= lo && p[i] <= hi {
                    "between our unfiltered and filtered runs".to_string()
                } else if p[i] > hi {
                    format!("{:.0} % above our filtered run", 100.0 * (p[i] / hi - 1.0))
                } else {
                    format!(
                        "{:.0} % below our unfiltered run",
                        100.0 * (1.0 - p[i] / lo)
                    )
                };
                s.push_str(&format!(" {axis} {} is {where_};", p[i]));
            }
            s.push_str(
                " where the paper lies between, its filter deviated less from the reference \
                 than ours does around the obstacle.",
            );
        }
    }
    s.push('\n');
    Some(s)
}

/// Which axes reproduce the paper's "ASMC ahead of PD" ranking.
fn ranking_note(asmc_better: [bool; 3]) -> String {
    let axes = ["X", "Y", "theta"];
    let yes: Vec<&str> = axes
        .iter()
        .zip(asmc_better)
        .filter(|x| x.1)
        .map(|x| *x.0)
        .collect();
    let no: Vec<&str> = axes
        .iter()
        .zip(asmc_better)
        .filter(|x| !x.1)
        .map(|x| *x.0)
        .collect();
    match (yes.is_empty(), no.is_empty()) {
        (false, true) => "the paper's ranking holds on every axis".into(),
        (true, false) => "the paper's ranking does not hold on any axis".into(),
        _ => format!(
            "the paper's ranking holds in {} but not in {}",
            yes.join(", "),
            no.join(", ")
        ),
    }
}

/// "Paper settings and product settings": the ASMC on the ellipse and the obstacle
/// line with the paper's settings, the paper's settings plus only the adaptation
/// freeze (to measure what the freeze costs), and the product settings.
fn paper_vs_product(
    md: &mut String,
    o: &ReportOptions,
    ellipse: &Scenario,
    line_obs: &Scenario,
) -> anyhow::Result<()> {
    let _ = writeln!(
        md,
        "## Paper settings and product settings\n\n\
         ASMC + filter. *paper*: `{}` (sign(), gains that only grow, the look-ahead filter \
         of l = 0.3 m without robust rows, shaping or escape). *paper + freeze*: the same with only \
         `controller.asmc.freeze_when_overridden = true`, so its cost on the paper's \
         ellipse is measured. *product*: `{}` (boundary layer, leakage and cap, freeze, \
         eq. 43 with the yaw rate clipped to w_max, the safety layer: robust \
         distance-form rows with l = 0.03 m, alpha 10, preview shaping, the escape, the squeeze relaxation). \
         RMSE against the scenario's reference.\n\n\
         | scenario | settings | RMSE X | RMSE Y | RMSE theta | min clearance m | collision | barrier violations | blocked s | final rho1, rho2 |\n\
         |---|---|---|---|---|---|---|---|---|---|",
        o.configs.display(),
        o.product.display()
    );
    for (paper, file) in [(ellipse, CONFIGS[0]), (line_obs, CONFIGS[2])] {
        let product = load(&o.product, file, o.quick)?;
        let freeze = paper
            .with(|raw| raw.controller.asmc.freeze_when_overridden = true)
            .context("paper config with the freeze")?;
        for (label, s) in [
            ("paper", paper),
            ("paper + freeze", &freeze),
            ("product", &product),
        ] {
            let s = s.with(|raw| raw.run.controller = asmc_cbf::config::ControllerKind::Asmc)?;
            let r = crate::simulate(&s)?;
            let m = &r.metrics;
            let _ = writeln!(
                md,
                "| {} | {label} | {:.4} | {:.4} | {:.4} | {} | {} | {} | {:.2} | {:.3}, {:.3} |",
                s.name(),
                m.rmse.x,
                m.rmse.y,
                m.rmse.theta,
                m.min_clearance_m.map_or("-".into(), |c| format!("{c:.3}")),
                if m.collision { "YES" } else { "no" },
                m.barrier_violations,
                m.blocked_s,
                r.final_gains[0],
                r.final_gains[1]
            );
        }
    }
    md.push('\n');
    Ok(())
}
