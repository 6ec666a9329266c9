//! The suite's scenarios: the shipped configs, a few fixed cases, and a seeded
//! generator.
//!
//! Generated case `i` (0-based) uses reference kind `KINDS[i % 6]` and category
//! `Category::GENERATED[i % 11]`; 6 and 11 are coprime, so any 66 consecutive cases
//! hold every (kind, category) pair and any 11 hold every category. Its random numbers
//! come from ChaCha8 seeded with the suite's seed on stream `i`, so a case does not
//! depend on `--count` or on the other cases. A draw that fails the project's config
//! validation, puts the start pose inside an inflated obstacle (closer than
//! `margin + 2 GEN_LOOKAHEAD_M` to an edge, where a filter may start from an unsafe state),
//! has more than 16 obstacles, or misses its category's blockedness (a wall that does
//! not block, say) is discarded and the next draw of the same stream is taken.
//!
//! Every scenario keeps the code's defaults (disturbances of eq. 83 on, no sensor
//! noise, the default filter) and runs [`DURATION_S`].

use super::corridor;
use anyhow::Context;
use asmc_cbf::config::{InitialConfig, ObstacleConfig, RawReference, RawScenario};
use asmc_cbf::{RefSample, Scenario};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt;
use std::path::{Path, PathBuf};

/// Length of every generated and fixed scenario, s.
pub const DURATION_S: f64 = 12.0;
/// Most obstacles a generated scenario has (the config's limit at the time of writing).
pub const MAX_GENERATED_OBSTACLES: usize = 16;
/// The look-ahead length the generator's geometry is drawn around, m: the open
/// `narrow_gap`s are narrower than `2 (margin + GEN_LOOKAHEAD_M)` and starts keep
/// `margin + 2 GEN_LOOKAHEAD_M` from every edge. It was the default `cbf.lookahead_m`
/// when the suite was written; it is fixed here so that the benchmark does not move
/// when the safety layer's settings do.
pub const GEN_LOOKAHEAD_M: f64 = 0.07;
/// Draws per generated case before the generator gives up (never reached in practice:
/// the tests generate hundreds of cases).
const MAX_ATTEMPTS: usize = 500;

/// Every `[reference] kind` of the config, in the generator's order.
pub const KINDS: [&str; 6] = [
    "line",
    "paper_line",
    "waypoints",
    "ellipse",
    "paper_ellipse",
    "figure_eight",
];

/// What a case exercises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Category {
    /// A shipped config (`configs/*.toml`).
    Shipped,
    /// One obstacle centred on the path.
    HeadOn,
    /// One obstacle whose edge the path grazes: the path passes at 0.5 to 1.1 times
    /// radius + margin from its centre.
    Grazing,
    /// One obstacle on the path where the reference is fastest.
    Fastest,
    /// 2 to 6 circles in a chain, gaps between edges narrower than twice the margin (the
    /// inflated circles overlap).
    Cluster,
    /// 1 to 4 obstacles near the path, which the reference itself does not enter.
    Near,
    /// A centred obstacle and a start pose off the reference (up to 1 m, 90 degrees).
    StartOffset,
    /// A start pose aimed at an obstacle 1 to 2.5 m ahead.
    AimedStart,
    /// 1 to 16 obstacles, each centred, grazing or near.
    Mixed,
    /// A row of 5 to 9 overlapping circles across the path: blocked.
    Wall,
    /// A pocket open towards the robot (a wall across the path and two side walls along
    /// it): blocked.
    DeadEnd,
    /// A wall with a gap on the path: half of them narrower than twice the margin
    /// (blocked), half wider but narrower than the look-ahead filter's own need of
    /// 2 (margin + lookahead) (open).
    NarrowGap,
}

impl Category {
    /// The generator's categories, in its order.
    pub const GENERATED: [Category; 11] = [
        Category::HeadOn,
        Category::Grazing,
        Category::Fastest,
        Category::Cluster,
        Category::Near,
        Category::StartOffset,
        Category::AimedStart,
        Category::Mixed,
        Category::Wall,
        Category::DeadEnd,
        Category::NarrowGap,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Category::Shipped => "shipped",
            Category::HeadOn => "head_on",
            Category::Grazing => "grazing",
            Category::Fastest => "fastest",
            Category::Cluster => "cluster",
            Category::Near => "near",
            Category::StartOffset => "start_offset",
            Category::AimedStart => "aimed_start",
            Category::Mixed => "mixed",
            Category::Wall => "wall",
            Category::DeadEnd => "dead_end",
            Category::NarrowGap => "narrow_gap",
        }
    }
}

impl std::str::FromStr for Category {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        std::iter::once(Category::Shipped)
            .chain(Category::GENERATED)
            .find(|c| c.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = std::iter::once(Category::Shipped)
                    .chain(Category::GENERATED)
                    .map(Category::name)
                    .collect();
                format!(
                    "unknown category `{s}` (expected one of {})",
                    names.join(", ")
                )
            })
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where a case comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Origin {
    /// A shipped config file (its path as given).
    Shipped(String),
    /// One of [`fixed`]'s cases.
    Fixed,
    /// Generated case `index`, accepted at draw `attempt` (0-based) of its stream.
    Generated { index: usize, attempt: usize },
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Origin::Shipped(p) => write!(f, "shipped {p}"),
            Origin::Fixed => f.write_str("fixed"),
            Origin::Generated { index, attempt } => {
                write!(f, "generated #{index} (draw {attempt})")
            }
        }
    }
}

/// One scenario of the suite.
#[derive(Clone, Debug)]
pub struct Case {
    /// Unique within the suite: `<index>-<category>-<kind>`, the fixed case's name, or
    /// the shipped file's stem.
    pub name: String,
    pub category: Category,
    pub origin: Origin,
    /// `[reference] kind`.
    pub kind: &'static str,
    /// The validated scenario (controller: `run.controller` of the draw, overridden per
    /// run).
    pub scenario: Scenario,
    /// No collision-free path follows the corridor ([`corridor::blocked`]).
    pub blocked: bool,
}

/// The name of a reference's `kind`.
pub fn kind_of(r: &RawReference) -> &'static str {
    match r {
        RawReference::PaperEllipse {} => "paper_ellipse",
        RawReference::PaperLine { .. } => "paper_line",
        RawReference::Ellipse { .. } => "ellipse",
        RawReference::Line { .. } => "line",
        RawReference::FigureEight { .. } => "figure_eight",
        RawReference::Waypoints { .. } => "waypoints",
    }
}

/// `s`'s blockedness ([`corridor::blocked`] with the filter's margin).
pub fn is_blocked(s: &Scenario) -> bool {
    corridor::blocked(
        s.reference(),
        s.duration_s(),
        s.obstacles(),
        s.cbf().margin_m,
    )
}

/// The whole suite: the shipped configs of `configs` (if given), the fixed cases, then
/// `count` generated cases of `seed`.
pub fn suite(count: usize, seed: u64, configs: Option<&Path>) -> anyhow::Result<Vec<Case>> {
    Ok(suite_with(count, seed, configs, false, &|_| true, &|| {})?.0)
}

/// The category of generated case `index` (known before it is drawn).
pub fn category_of(index: usize) -> Category {
    Category::GENERATED[index % Category::GENERATED.len()]
}

/// [`suite`], drawing only the generated cases whose category `keep` accepts (a case
/// keeps its number, so it is the same case as in the whole suite; the shipped and
/// fixed cases are all returned) and calling `tick` once per case drawn, from rayon's
/// threads. The cases are drawn in parallel: each has its own random stream
/// ([`generate`]), so the result is the same as drawn one after the other. With
/// `skip_invalid` a shipped config that does not load is left out and returned as a
/// [`LeftOut`]; without, it is an error naming every such file ([`shipped_with`]).
pub fn suite_with(
    count: usize,
    seed: u64,
    configs: Option<&Path>,
    skip_invalid: bool,
    keep: &(dyn Fn(Category) -> bool + Sync),
    tick: &(dyn Fn() + Sync),
) -> anyhow::Result<(Vec<Case>, Vec<LeftOut>)> {
    let (mut cases, left_out) = match configs {
        Some(dir) if keep(Category::Shipped) => shipped_with(dir, skip_invalid, tick)?,
        _ => (Vec::new(), Vec::new()),
    };
    cases.extend(fixed());
    let drawn: anyhow::Result<Vec<Case>> = (0..count)
        .into_par_iter()
        .filter(|&i| keep(category_of(i)))
        .map(|i| {
            let c = generate(seed, i);
            tick();
            c
        })
        .collect();
    cases.extend(drawn?);
    Ok((cases, left_out))
}

/// Why a case is not in the suite.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LeftOutBy {
    /// A shipped config that does not load (`lab suite --skip-invalid`).
    Config,
    /// A case the `--layer` / `--disturbance-frame` / `--noise` settings refuse.
    Settings,
}

impl LeftOutBy {
    /// The name in suite.json.
    pub fn name(self) -> &'static str {
        match self {
            LeftOutBy::Config => "config",
            LeftOutBy::Settings => "settings",
        }
    }
}

/// A case left out of the suite, with the reason, so that nothing leaves the suite
/// unsaid (suite.json's `suite.left_out`, and the printed summary).
#[derive(Clone, Debug)]
pub struct LeftOut {
    /// The case's name, or for a config that does not load, its path.
    pub case: String,
    pub by: LeftOutBy,
    /// The error with its causes (`{:#}`); a TOML parse error spans several lines.
    pub reason: String,
}

impl LeftOut {
    /// The reason with its continuation lines indented, for a line of its own.
    pub fn reason_indented(&self) -> String {
        self.reason.replace('\n', "\n  ")
    }
}

/// Every `*.toml` directly in `dir`, in file-name order.
pub fn shipped_paths(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir)
        .with_context(|| format!("reading the configs folder {}", dir.display()))?;
    let mut paths: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "toml"))
        .collect();
    paths.sort();
    Ok(paths)
}

/// Every `*.toml` directly in `dir`, in file-name order, as run by `lab sim` except
/// that a `[hil]` section is dropped (the suite simulates the controller; the rest of
/// the scenario is unchanged).
pub fn shipped(dir: &Path) -> anyhow::Result<Vec<Case>> {
    Ok(shipped_with(dir, false, &|| {})?.0)
}

/// [`shipped`], loading the files in parallel (each plans its shaped reference),
/// calling `tick` once per file loaded. A file that does not load is, with
/// `skip_invalid`, left out and returned with its reason; without, the error names
/// every such file of the folder, in file-name order, and the flag.
fn shipped_with(
    dir: &Path,
    skip_invalid: bool,
    tick: &(dyn Fn() + Sync),
) -> anyhow::Result<(Vec<Case>, Vec<LeftOut>)> {
    let paths = shipped_paths(dir)?;
    let loaded: Vec<anyhow::Result<Case>> = paths
        .par_iter()
        .map(|p| {
            let c = shipped_case(p);
            tick();
            c
        })
        .collect();
    let mut cases = Vec::with_capacity(loaded.len());
    let mut left_out = Vec::new();
    for (p, c) in paths.iter().zip(loaded) {
        match c {
            Ok(c) => cases.push(c),
            Err(e) => left_out.push(LeftOut {
                case: p.display().to_string(),
                by: LeftOutBy::Config,
                reason: format!("{e:#}"),
            }),
        }
    }
    if !left_out.is_empty() && !skip_invalid {
        let mut msg = format!(
            "{} of the {} configs in {} do not load (fix them, or pass --skip-invalid to \
             run the suite without them):",
            left_out.len(),
            paths.len(),
            dir.display()
        );
        // Each error names its file; a multi-line one stays under its bullet.
        for l in &left_out {
            msg.push_str(&format!("\n- {}", l.reason_indented()));
        }
        anyhow::bail!(msg);
    }
    Ok((cases, left_out))
}

/// The shipped config at `p` as a case, without its `[hil]` section.
fn shipped_case(p: &Path) -> anyhow::Result<Case> {
    let mut s = Scenario::load(p)?;
    if s.raw().hil.is_some() {
        s = s
            .with(|raw| raw.hil = None)
            .with_context(|| format!("{} without [hil]", p.display()))?;
    }
    let name = p.file_stem().map_or_else(
        || s.name().to_string(),
        |x| x.to_string_lossy().into_owned(),
    );
    Ok(Case {
        name,
        category: Category::Shipped,
        origin: Origin::Shipped(p.display().to_string()),
        kind: kind_of(&s.raw().reference),
        blocked: is_blocked(&s),
        scenario: s,
    })
}

/// A scenario with the code's defaults, `reference` and nothing else.
fn base(name: &str, reference: RawReference) -> RawScenario {
    let mut raw: RawScenario = toml::from_str(&format!(
        "[run]\nname = \"{name}\"\nduration_s = {DURATION_S:?}\n[reference]\nkind = \"line\"\nvelocity_mps = [1.0, 0.0]\n"
    ))
    .expect("the base scenario parses");
    raw.reference = reference;
    raw
}

fn circle(x: f64, y: f64, r: f64) -> ObstacleConfig {
    ObstacleConfig {
        center_m: [x, y],
        radius_m: r,
    }
}

/// The fixed cases of issue 14 (blocked, with long contact: the wall is reached at
/// about 3 s of 12) and two open ones, all on a straight 1 m/s line along +X from the
/// origin, disturbances on.
pub fn fixed() -> Vec<Case> {
    let line = RawReference::Line {
        start_m: [0.0, 0.0],
        velocity_mps: [1.0, 0.0],
    };
    let mut out = Vec::new();
    let mut add = |name: &str, category: Category, obstacles: Vec<ObstacleConfig>| {
        let mut raw = base(name, line.clone());
        raw.obstacles = obstacles;
        let s = raw.validate().expect("the fixed cases are valid");
        out.push(Case {
            name: name.to_string(),
            category,
            origin: Origin::Fixed,
            kind: "line",
            blocked: is_blocked(&s),
            scenario: s,
        });
    };
    // Seven r 0.4 circles 0.8 m apart (touching) across the path at X = 4.
    add(
        "wall-7",
        Category::Wall,
        (0..7)
            .map(|i| circle(4.0, -2.4 + 0.8 * i as f64, 0.4))
            .collect(),
    );
    // A pocket 1.6 m wide (1.5 m inflated), 2.4 m deep, closed at X = 5.
    let mut pocket: Vec<ObstacleConfig> = [-1.2, -0.4, 0.4, 1.2]
        .iter()
        .map(|&y| circle(5.0, y, 0.4))
        .collect();
    for x in [4.2, 3.4, 2.6] {
        pocket.push(circle(x, 1.2, 0.4));
        pocket.push(circle(x, -1.2, 0.4));
    }
    add("dead-end", Category::DeadEnd, pocket);
    // Eight r 0.4 circles across the path with a 0.06 m gap on it (< 2 margin = 0.1 m).
    let gap_wall = |gap: f64| -> Vec<ObstacleConfig> {
        (0..4)
            .flat_map(|i| {
                let y = gap / 2.0 + 0.4 + 0.8 * i as f64;
                [circle(4.0, y, 0.4), circle(4.0, -y, 0.4)]
            })
            .collect()
    };
    add("narrow-gap", Category::NarrowGap, gap_wall(0.06));
    // The same wall with a 0.4 m gap: open (> 0.1 m), narrower than 2 (margin + l) = 0.7 m.
    add("open-gap", Category::NarrowGap, gap_wall(0.4));
    // One r 0.4 circle centred on the path: open (the corridor is 2 m wide).
    add("head-on", Category::HeadOn, vec![circle(4.0, 0.0, 0.4)]);
    out
}

/// Generated case `index` of `seed` (see the module docs).
pub fn generate(seed: u64, index: usize) -> anyhow::Result<Case> {
    let kind = KINDS[index % KINDS.len()];
    let category = category_of(index);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    let name = format!("{index:03}-{category}-{kind}");
    for attempt in 0..MAX_ATTEMPTS {
        if let Some((s, blocked)) = draw(&mut rng, &name, kind, category) {
            return Ok(Case {
                name,
                category,
                origin: Origin::Generated { index, attempt },
                kind,
                scenario: s,
                blocked,
            });
        }
    }
    anyhow::bail!("generator: no valid draw for case {name} (seed {seed}) in {MAX_ATTEMPTS} draws")
}

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

fn sign(rng: &mut ChaCha8Rng) -> f64 {
    if rng.random_bool(0.5) {
        1.0
    } else {
        -1.0
    }
}

fn draw_reference(rng: &mut ChaCha8Rng, kind: &str) -> RawReference {
    let mut centre = || [uniform(rng, -2.0, 2.0), uniform(rng, -2.0, 2.0)];
    match kind {
        "line" => {
            let start_m = centre();
            let a = uniform(rng, -PI, PI);
            let v = uniform(rng, 0.5, 2.0);
            RawReference::Line {
                start_m,
                velocity_mps: [v * a.cos(), v * a.sin()],
            }
        }
        "paper_line" => RawReference::PaperLine {
            corner_blend_s: uniform(rng, 0.2, 1.0),
        },
        "waypoints" => {
            let mut p = centre();
            let mut heading = uniform(rng, -PI, PI);
            let n = rng.random_range(3..=5usize);
            let mut points_m = vec![p];
            for k in 1..n {
                if k > 1 {
                    heading += uniform(rng, -1.7, 1.7);
                }
                let len = uniform(rng, 3.0, 6.0);
                p = [p[0] + len * heading.cos(), p[1] + len * heading.sin()];
                points_m.push(p);
            }
            RawReference::Waypoints {
                points_m,
                speed_mps: uniform(rng, 0.5, 2.0),
                corner_blend_s: 0.5,
            }
        }
        "ellipse" => {
            let center_m = centre();
            let semi_axes_m = [uniform(rng, 3.0, 7.0), uniform(rng, 2.0, 4.0)];
            let v_peak = uniform(rng, 0.8, 2.5);
            let w = sign(rng) * v_peak / semi_axes_m[0].max(semi_axes_m[1]);
            RawReference::Ellipse {
                center_m,
                semi_axes_m,
                omega_radps: w,
                phase_rad: uniform(rng, 0.0, 2.0 * PI),
            }
        }
        "paper_ellipse" => RawReference::PaperEllipse {},
        "figure_eight" => {
            let center_m = centre();
            let amplitude_m = [uniform(rng, 3.0, 6.0), uniform(rng, 1.5, 3.0)];
            let v_peak = uniform(rng, 0.8, 2.0);
            let w = v_peak / amplitude_m[0].hypot(2.0 * amplitude_m[1]);
            RawReference::FigureEight {
                center_m,
                amplitude_m,
                omega_radps: w,
            }
        }
        other => unreachable!("KINDS lists only the config's kinds, got {other}"),
    }
}

/// The reference sampled every 0.02 s over the run.
fn samples(s: &Scenario) -> Vec<RefSample> {
    let n = (s.duration_s() / 0.02).round() as usize;
    (0..=n)
        .map(|k| s.reference().sample(k as f64 * 0.02))
        .collect()
}

/// A point `along` ahead and `lateral` to the left of the reference at `r`.
fn offset(r: &RefSample, along: f64, lateral: f64) -> [f64; 2] {
    let (s, c) = r.theta_rad.sin_cos();
    [
        r.x_m + along * c - lateral * s,
        r.y_m + along * s + lateral * c,
    ]
}

/// A random sample with `t` in `[t0, t1]`.
fn pick<'a>(rng: &mut ChaCha8Rng, p: &'a [RefSample], t0: f64, t1: f64) -> &'a RefSample {
    let i0 = (t0 / 0.02) as usize;
    let i1 = ((t1 / 0.02) as usize).min(p.len() - 1);
    &p[rng.random_range(i0..=i1)]
}

/// A row of `n` circles of radius `r`, `spacing` apart, centred `shift` to the left of
/// the path at `at`, turned by `tilt` from the path's normal.
fn row(
    at: &RefSample,
    n: usize,
    r: f64,
    spacing: f64,
    shift: f64,
    tilt: f64,
) -> Vec<ObstacleConfig> {
    let centre = offset(at, 0.0, shift);
    let dir = at.theta_rad + FRAC_PI_2 + tilt;
    (0..n)
        .map(|k| {
            let d = (k as f64 - (n as f64 - 1.0) / 2.0) * spacing;
            circle(centre[0] + d * dir.cos(), centre[1] + d * dir.sin(), r)
        })
        .collect()
}

/// What every placement of one draw reads: the reference sampled every 0.02 s, the
/// filter's margin and look-ahead, the run's length.
struct Draw {
    p: Vec<RefSample>,
    margin: f64,
    look: f64,
    t_end: f64,
}

impl Draw {
    /// One circle centred on the path (within 5 cm), radius 0.2 to `r_hi`.
    fn centred(&self, rng: &mut ChaCha8Rng, obs: &mut Vec<ObstacleConfig>, r_hi: f64) {
        let at = pick(rng, &self.p, 2.0, self.t_end - 2.0);
        let r = uniform(rng, 0.2, r_hi);
        let c = offset(at, 0.0, uniform(rng, -0.05, 0.05));
        obs.push(circle(c[0], c[1], r));
    }

    /// One circle the path passes at 0.5 to 1.1 times radius + margin, after `t0`.
    fn grazing(&self, rng: &mut ChaCha8Rng, obs: &mut Vec<ObstacleConfig>, t0: f64) {
        let at = pick(rng, &self.p, t0, self.t_end - 1.0);
        let r = uniform(rng, 0.2, 0.6);
        let c = offset(
            at,
            0.0,
            sign(rng) * (r + self.margin) * uniform(rng, 0.5, 1.1),
        );
        obs.push(circle(c[0], c[1], r));
    }

    /// One circle beside the path, which the reference does not enter.
    fn near(&self, rng: &mut ChaCha8Rng, obs: &mut Vec<ObstacleConfig>, t0: f64) {
        let at = pick(rng, &self.p, t0, self.t_end - 1.0);
        let r = uniform(rng, 0.2, 0.6);
        let lateral = r + self.margin + uniform(rng, 0.05, 1.2);
        let c = offset(at, 0.0, sign(rng) * lateral);
        obs.push(circle(c[0], c[1], r));
    }

    /// `fastest`: one circle where the reference is fastest.
    fn fastest(&self, rng: &mut ChaCha8Rng, obs: &mut Vec<ObstacleConfig>) {
        let n = (2.0 / 0.02) as usize;
        let window = &self.p[n..self.p.len() - n];
        let v_max = window.iter().map(|r| r.v_mps).fold(0.0, f64::max);
        // Every sample within 1e-9 of the peak speed is a candidate (a line is
        // equally fast everywhere).
        let fast: Vec<&RefSample> = window.iter().filter(|r| r.v_mps >= v_max - 1e-9).collect();
        let at = fast[rng.random_range(0..fast.len())];
        let r = uniform(rng, 0.2, 0.6);
        let c = offset(at, 0.0, uniform(rng, -0.1, 0.1));
        obs.push(circle(c[0], c[1], r));
    }

    /// `cluster`: 2 to 6 circles chained with gaps narrower than twice the margin.
    fn cluster(&self, rng: &mut ChaCha8Rng, obs: &mut Vec<ObstacleConfig>) {
        let at = pick(rng, &self.p, 2.0, self.t_end - 2.0);
        let n = rng.random_range(2..=6usize);
        let mut r = uniform(rng, 0.2, 0.5);
        let mut c = offset(at, 0.0, uniform(rng, -0.5, 0.5));
        obs.push(circle(c[0], c[1], r));
        for _ in 1..n {
            let r_next = uniform(rng, 0.2, 0.5);
            let gap = uniform(rng, 0.0, 0.9 * 2.0 * self.margin);
            let dir = uniform(rng, -PI, PI);
            let d = r + r_next + gap;
            c = [c[0] + d * dir.cos(), c[1] + d * dir.sin()];
            r = r_next;
            obs.push(circle(c[0], c[1], r));
        }
    }

    /// `aimed_start`: the start heading points at a circle 1 to 2.5 m ahead.
    fn aimed_start(&self, rng: &mut ChaCha8Rng, obs: &mut Vec<ObstacleConfig>) -> [f64; 3] {
        let s = &self.p[0];
        let start = [
            s.x_m + uniform(rng, -0.5, 0.5),
            s.y_m + uniform(rng, -0.5, 0.5),
        ];
        let aim = s.theta_rad + uniform(rng, -FRAC_PI_2, FRAC_PI_2);
        let d = uniform(rng, 1.0, 2.5);
        obs.push(circle(
            start[0] + d * aim.cos(),
            start[1] + d * aim.sin(),
            uniform(rng, 0.2, 0.6),
        ));
        [start[0], start[1], aim]
    }

    /// `wall`: 5 to 9 overlapping circles across the path, reached after 2.5 to 5 s.
    fn wall(&self, rng: &mut ChaCha8Rng) -> Vec<ObstacleConfig> {
        let at = pick(rng, &self.p, 2.5, 5.0);
        let n = rng.random_range(5..=9usize);
        let r = uniform(rng, 0.3, 0.5);
        let spacing = 2.0 * r * uniform(rng, 0.8, 1.0);
        let shift = uniform(rng, -0.3, 0.3);
        row(at, n, r, spacing, shift, uniform(rng, -0.35, 0.35))
    }

    /// `dead_end`: a pocket open towards the robot.
    fn dead_end(&self, rng: &mut ChaCha8Rng) -> Vec<ObstacleConfig> {
        let at = pick(rng, &self.p, 3.0, 5.0);
        let r = uniform(rng, 0.35, 0.5);
        let h = uniform(rng, 0.6, 0.9);
        let depth = uniform(rng, 1.2, 2.0);
        let back = (2.0 * h / (1.8 * r)).ceil() as usize + 1;
        let mut obs = row(at, back, r, 2.0 * h / (back - 1) as f64, 0.0, 0.0);
        let q = (depth / (1.8 * r)).ceil() as usize;
        for j in 1..=q {
            let along = -(j as f64) * depth / q as f64;
            for side in [h, -h] {
                let c = offset(at, along, side);
                obs.push(circle(c[0], c[1], r));
            }
        }
        obs
    }

    /// `narrow_gap`: a wall with a gap on the path, closed (narrower than twice the
    /// margin) or open; the obstacles and whether it is closed.
    fn narrow_gap(&self, rng: &mut ChaCha8Rng) -> (Vec<ObstacleConfig>, bool) {
        let at = pick(rng, &self.p, 2.5, 5.0);
        let r = uniform(rng, 0.3, 0.45);
        let closed = rng.random_bool(0.5);
        let margin = self.margin;
        let gap = if closed {
            uniform(rng, 0.2, 0.9) * 2.0 * margin
        } else {
            uniform(rng, 2.0 * margin + 0.06, 2.0 * (margin + self.look))
        };
        let per_side = rng.random_range(3..=4usize);
        let shift = uniform(rng, -0.2, 0.2);
        let mut obs = Vec::new();
        for k in 0..per_side {
            let y = gap / 2.0 + r + k as f64 * 2.0 * r * 0.95;
            for side in [y, -y] {
                let c = offset(at, 0.0, shift + side);
                obs.push(circle(c[0], c[1], r));
            }
        }
        (obs, closed)
    }

    /// The obstacles of category `cat`, the start, and the blockedness the category
    /// requires (if any).
    fn place(
        &self,
        rng: &mut ChaCha8Rng,
        cat: Category,
    ) -> (Vec<ObstacleConfig>, InitialConfig, Option<bool>) {
        let mut obs = Vec::new();
        let mut initial = InitialConfig::default();
        let mut want_blocked = None;
        match cat {
            Category::Shipped => unreachable!("shipped cases are not generated"),
            Category::HeadOn => self.centred(rng, &mut obs, 0.8),
            Category::Grazing => self.grazing(rng, &mut obs, 2.0),
            Category::Fastest => self.fastest(rng, &mut obs),
            Category::Cluster => self.cluster(rng, &mut obs),
            Category::Near => {
                for _ in 0..rng.random_range(1..=4usize) {
                    self.near(rng, &mut obs, 1.5);
                }
            }
            Category::StartOffset => {
                self.centred(rng, &mut obs, 0.6);
                initial.offset = [
                    uniform(rng, -1.0, 1.0),
                    uniform(rng, -1.0, 1.0),
                    uniform(rng, -FRAC_PI_2, FRAC_PI_2),
                ];
            }
            Category::AimedStart => initial.pose = Some(self.aimed_start(rng, &mut obs)),
            Category::Mixed => {
                for _ in 0..rng.random_range(1..=MAX_GENERATED_OBSTACLES) {
                    match rng.random_range(0..3) {
                        0 => self.centred(rng, &mut obs, 0.5),
                        1 => self.grazing(rng, &mut obs, 1.5),
                        _ => self.near(rng, &mut obs, 1.5),
                    }
                }
            }
            Category::Wall => {
                obs = self.wall(rng);
                want_blocked = Some(true);
            }
            Category::DeadEnd => {
                obs = self.dead_end(rng);
                want_blocked = Some(true);
            }
            Category::NarrowGap => {
                let (o, closed) = self.narrow_gap(rng);
                obs = o;
                want_blocked = Some(closed);
            }
        }
        (obs, initial, want_blocked)
    }
}

/// One draw: the scenario and its blockedness, or `None` to draw again.
fn draw(rng: &mut ChaCha8Rng, name: &str, kind: &str, cat: Category) -> Option<(Scenario, bool)> {
    let mut raw = base(name, draw_reference(rng, kind));
    let s0 = raw.validate().ok()?;
    let d = Draw {
        p: samples(&s0),
        margin: s0.cbf().margin_m,
        look: GEN_LOOKAHEAD_M,
        t_end: s0.duration_s(),
    };
    let (obs, initial, want_blocked) = d.place(rng, cat);
    if obs.is_empty() || obs.len() > MAX_GENERATED_OBSTACLES {
        return None;
    }
    // Blockedness first: it needs only the reference and the circles, while validating
    // the scenario plans its shaped reference, the most of a draw's time.
    let circles: Vec<_> = obs.iter().map(|o| o.obstacle()).collect();
    let blocked = corridor::blocked(s0.reference(), s0.duration_s(), &circles, d.margin);
    if want_blocked.is_some_and(|w| w != blocked) {
        return None;
    }
    raw.obstacles = obs;
    raw.initial = initial;
    let s = raw.validate().ok()?;
    let safe_start = s
        .obstacles()
        .iter()
        .all(|o| o.clearance_m(s.initial().x_m, s.initial().y_m) >= d.margin + 2.0 * d.look);
    if !safe_start {
        return None;
    }
    Some((s, blocked))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_case_does_not_depend_on_the_others() {
        let a = generate(7, 13).unwrap();
        let b = generate(7, 13).unwrap();
        assert_eq!(a.scenario.raw(), b.scenario.raw());
        assert_ne!(generate(8, 13).unwrap().scenario.raw(), a.scenario.raw());
    }

    #[test]
    fn drawing_in_parallel_gives_the_cases_drawn_one_by_one_and_keep_draws_only_its_categories() {
        let n = 2 * Category::GENERATED.len();
        let ticks = std::sync::atomic::AtomicUsize::new(0);
        let tick = || {
            ticks.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        };
        let (all, _) = suite_with(n, 3, None, false, &|_| true, &tick).unwrap();
        let fixed_n = fixed().len();
        assert_eq!(all.len(), fixed_n + n);
        assert_eq!(ticks.load(std::sync::atomic::Ordering::Relaxed), n);
        for (i, c) in all[fixed_n..].iter().enumerate() {
            let one = generate(3, i).unwrap();
            assert_eq!(c.name, one.name);
            assert_eq!(c.scenario.raw(), one.scenario.raw(), "case {i}");
            assert_eq!(c.blocked, one.blocked, "case {i}");
        }
        let (heads, _) = suite_with(n, 3, None, false, &|c| c == Category::HeadOn, &|| {}).unwrap();
        let drawn = &heads[fixed_n..];
        assert_eq!(drawn.len(), 2);
        for c in drawn {
            assert_eq!(c.category, Category::HeadOn);
            let twin = all
                .iter()
                .find(|a| a.name == c.name)
                .expect("the same case");
            assert_eq!(c.scenario.raw(), twin.scenario.raw());
        }
    }
}
