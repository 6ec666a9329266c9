//! PNG plots of a run, after the paper's figures: the XY path with the reference and
//! the obstacles (Fig. 5), X and Y against their references (Fig. 3), the heading
//! (Fig. 4, unwrapped so it is continuous), v and w nominal vs safe (Fig. 6), the
//! tracking errors (Fig. 7), the barrier values h(t) with the clearance, and the
//! adaptive gains.
//!
//! Drawn with plotters' bitmap backend; text uses the DejaVu Sans font compiled into the
//! binary (`assets/DejaVuSans.ttf`, registered with `ab_glyph` on first use), so no
//! system font library is needed.

use asmc_cbf::config::Scenario;
pub use asmc_cbf::geometry::unwrap_angles;
use asmc_cbf::log::LogRow;
use asmc_cbf::Obstacle;
use plotters::chart::MeshStyle;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

/// The font family every figure uses (DejaVu Sans, compiled in; see [`register_font`]).
pub const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../assets/DejaVuSans.ttf"
));
static REGISTER: Once = Once::new();

/// Width and height of every plot, px.
pub const SIZE_PX: (u32, u32) = (1200, 800);

/// File names [`write_all`] produces, in order.
pub const PLOT_FILES: [&str; 7] = [
    "xy.png",
    "position.png",
    "heading.png",
    "controls.png",
    "errors.png",
    "barrier.png",
    "gains.png",
];

/// A plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("plot {file}: {message}")]
pub struct PlotError {
    pub file: String,
    pub message: String,
}

/// Register the compiled-in font with plotters (once per process); call before drawing.
pub fn register_font() {
    REGISTER.call_once(|| {
        // The font is compiled in and known to be valid; a failure would only mean
        // text is missing, which the plot tests would catch, so it is not fatal.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

const BLUE_: RGBColor = RGBColor(31, 119, 180);
const ORANGE_: RGBColor = RGBColor(255, 127, 14);
const GREEN_: RGBColor = RGBColor(44, 160, 44);
const RED_: RGBColor = RGBColor(214, 39, 40);
const PURPLE_: RGBColor = RGBColor(148, 103, 189);
const BROWN_: RGBColor = RGBColor(140, 86, 75);
const GREY_: RGBColor = RGBColor(110, 110, 110);
/// The house palette, for up to 10 lines (matplotlib's tab10; the named colours above
/// are its first entries).
pub const PALETTE: [RGBColor; 10] = [
    BLUE_,
    ORANGE_,
    GREEN_,
    RED_,
    PURPLE_,
    BROWN_,
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// A legend sample at `(x, y)`: a line, or two dashes for a dashed series.
macro_rules! legend_line {
    ($x:expr, $y:expr, $c:expr, $dashed:expr) => {{
        let st = $c.stroke_width(3);
        let gap = if $dashed { 6 } else { 0 };
        EmptyElement::at(($x, $y))
            + PathElement::new(vec![(0, 0), (11, 0)], st)
            + PathElement::new(vec![(11 + gap, 0), (28, 0)], st)
    }};
}

/// One line of a figure.
#[derive(Clone, Debug)]
pub struct Line {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub dashed: bool,
    /// Stroke width, px.
    pub width: u32,
}

impl Line {
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            label: label.into(),
            points,
            color,
            dashed: false,
            width: 2,
        }
    }
    /// A dashed black reference line.
    pub fn reference(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self::new(label, points, BLACK).dashed()
    }
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
}

/// One panel of a figure: lines against a shared x axis.
#[derive(Clone, Debug)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<Line>,
}

/// The grid, tick-label and axis-title style every figure of the project uses
/// (`runtime` and `lab`): call it on `chart.configure_mesh()` before `.draw()`.
pub fn house_mesh<'m, 'a, 'b, X, Y, DB>(
    m: &'m mut MeshStyle<'a, 'b, X, Y, DB>,
) -> &'m mut MeshStyle<'a, 'b, X, Y, DB>
where
    X: Ranged,
    Y: Ranged,
    DB: DrawingBackend,
{
    m.label_style((FONT, 18))
        .axis_desc_style((FONT, 20))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
}

/// Draw the legend of the labelled series at `pos`, in the project's style.
pub fn draw_legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .label_font((FONT, 18))
        .background_style(WHITE.mix(0.85))
        .border_style(GREY_)
        .position(pos)
        .draw()
        .map_err(|e| e.to_string())
}

/// Finite range of the series' y values (x if `use_x`), padded by 5 %; a flat or
/// empty range is widened so the axis is still drawn.
pub fn range_of(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    if span < 1e-9 {
        let pad = lo.abs().max(1.0) * 0.1;
        return (lo - pad, hi + pad);
    }
    (lo - 0.05 * span, hi + 0.05 * span)
}

fn err(file: &str) -> impl Fn(String) -> PlotError + '_ {
    move |message| PlotError {
        file: file.to_string(),
        message,
    }
}

/// Tick label with a precision suited to a tick step of about `step`, never "-0".
pub fn tick_label(v: f64, step: f64) -> String {
    let prec = (-step.abs().max(1e-12).log10().floor()).clamp(0.0, 6.0) as usize;
    let s = format!("{v:.prec$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// The corner of the plot with the fewest data points under a legend-sized box
/// (a third of the width, `frac_h` of the height), so the legend hides the least.
fn emptiest_corner(
    points: impl Iterator<Item = (f64, f64)>,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    frac_h: f64,
) -> SeriesLabelPosition {
    let (wx, wy) = ((x1 - x0) / 3.0, (y1 - y0) * frac_h);
    // Upper right, upper left, lower right, lower left (preference on ties).
    let mut count = [0usize; 4];
    for (x, y) in points {
        let right = x > x1 - wx;
        let left = x < x0 + wx;
        let top = y > y1 - wy;
        let bottom = y < y0 + wy;
        count[0] += usize::from(top && right);
        count[1] += usize::from(top && left);
        count[2] += usize::from(bottom && right);
        count[3] += usize::from(bottom && left);
    }
    let best = (0..4).min_by_key(|&i| count[i]).unwrap_or(0);
    [
        SeriesLabelPosition::UpperRight,
        SeriesLabelPosition::UpperLeft,
        SeriesLabelPosition::LowerRight,
        SeriesLabelPosition::LowerLeft,
    ][best]
        .clone()
}

/// Draw `lines` into `chart`, each labelled line with its legend sample.
pub fn draw_lines<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    lines: &[Line],
) -> Result<(), String> {
    for l in lines {
        let style = l.color.stroke_width(l.width);
        let pts = l
            .points
            .iter()
            .copied()
            .filter(|p| p.0.is_finite() && p.1.is_finite());
        let anno = if l.dashed {
            chart
                .draw_series(DashedLineSeries::new(pts, 10, 6, style))
                .map_err(|e| e.to_string())?
        } else {
            chart
                .draw_series(LineSeries::new(pts, style))
                .map_err(|e| e.to_string())?
        };
        if !l.label.is_empty() {
            let (c, dashed) = (l.color, l.dashed);
            anno.label(l.label.as_str())
                .legend(move |(x, y)| legend_line!(x, y, c, dashed));
        }
    }
    Ok(())
}

/// Draw a panel into `area`, the legend in its emptiest corner; `y_ticks` bounds the
/// number of y labels (fewer for short stacked panels).
pub fn panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    p: &Panel,
    y_ticks: usize,
) -> Result<(), String> {
    let lines = &p.lines;
    let (x0, x1) = range_of(lines.iter().flat_map(|s| s.points.iter().map(|q| q.0)));
    let (y0, y1) = range_of(lines.iter().flat_map(|s| s.points.iter().map(|q| q.1)));
    // Legend height: about 28 px per entry out of the panel's plot height.
    let plot_h = (area.dim_in_pixel().1 as f64 - 110.0).max(50.0);
    let labelled = lines.iter().filter(|l| !l.label.is_empty()).count();
    let frac_h = ((labelled as f64 * 28.0 + 16.0) / plot_h).min(0.9);
    let legend_at = emptiest_corner(
        lines.iter().flat_map(|s| s.points.iter().copied()),
        (x0, x1),
        (y0, y1),
        frac_h,
    );
    let (xs, ys) = (x1 - x0, y1 - y0);
    let fx = move |v: &f64| tick_label(*v, xs / 10.0);
    let fy = move |v: &f64| tick_label(*v, ys / y_ticks as f64);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FONT, 26))
        .margin(12)
        .x_label_area_size(52)
        .y_label_area_size(86)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    house_mesh(
        chart
            .configure_mesh()
            .x_desc(&p.x_label)
            .y_desc(&p.y_label)
            .y_labels(y_ticks)
            .x_label_formatter(&fx)
            .y_label_formatter(&fy),
    )
    .draw()
    .map_err(|e| e.to_string())?;
    draw_lines(&mut chart, lines)?;
    if labelled > 0 {
        draw_legend(&mut chart, legend_at)?;
    }
    Ok(())
}

/// A figure of stacked panels written to `path` (1200 x 800 px, the house style).
pub fn panels(path: &Path, ps: &[Panel]) -> Result<(), PlotError> {
    register_font();
    let file = path.display().to_string();
    let e = err(&file);
    let root = BitMapBackend::new(path, SIZE_PX).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let areas = root.split_evenly((ps.len().max(1), 1));
    let y_ticks = match ps.len() {
        1 => 12,
        2 => 8,
        _ => 6,
    };
    for (area, p) in areas.iter().zip(ps) {
        panel(area, p, y_ticks).map_err(&e)?;
    }
    root.present().map_err(|x| e(x.to_string()))
}

/// Stacked time-series panels, `(title, y label, lines)` each, against time.
fn figure(path: &Path, ps: &[(&str, &str, Vec<Line>)]) -> Result<(), PlotError> {
    let ps: Vec<Panel> = ps
        .iter()
        .map(|(title, y_label, lines)| Panel {
            title: title.to_string(),
            x_label: "time t [s]".into(),
            y_label: y_label.to_string(),
            lines: lines.clone(),
        })
        .collect();
    panels(path, &ps)
}

fn ts(rows: &[LogRow], f: impl Fn(&LogRow) -> f64) -> Vec<(f64, f64)> {
    rows.iter().map(|r| (r.t_s, f(r))).collect()
}

/// 97 points on the circle of centre `(cx, cy)` and radius `r`, closed.
pub fn circle_points(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..=96)
        .map(|i| {
            let a = i as f64 / 96.0 * std::f64::consts::TAU;
            (cx + r * a.cos(), cy + r * a.sin())
        })
        .collect()
}

/// Fig. 5: the path in the plane, equal scale on both axes.
/// Paths in the plane with the obstacles (filled circles), equal scale on both axes,
/// the legend in the emptiest corner; `start` marks a start point.
pub fn xy_on(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    title_px: u32,
    obstacles: &[Obstacle],
    lines: &[Line],
    start: Option<(f64, f64)>,
) -> Result<(), String> {
    let mut xs: Vec<f64> = lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.0))
        .collect();
    let mut ys: Vec<f64> = lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.1))
        .collect();
    for o in obstacles {
        xs.extend([o.center_x_m - o.radius_m, o.center_x_m + o.radius_m]);
        ys.extend([o.center_y_m - o.radius_m, o.center_y_m + o.radius_m]);
    }
    let (mut x0, mut x1) = range_of(xs.iter().copied());
    let (mut y0, mut y1) = range_of(ys.iter().copied());
    // Equal scale: widen the narrower axis to the plot area's aspect ratio
    // (approximate plot area: the area minus label areas and caption).
    let (w_px, h_px) = area.dim_in_pixel();
    let aspect = (w_px as f64 - 130.0) / (h_px as f64 - 130.0).max(1.0);
    let (w, h) = (x1 - x0, y1 - y0);
    if w / h < aspect {
        let grow = (h * aspect - w) / 2.0;
        x0 -= grow;
        x1 += grow;
    } else {
        let grow = (w / aspect - h) / 2.0;
        y0 -= grow;
        y1 += grow;
    }
    let (xs_, ys_) = (x1 - x0, y1 - y0);
    let fx = move |v: &f64| tick_label(*v, xs_ / 10.0);
    let fy = move |v: &f64| tick_label(*v, ys_ / 10.0);
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, title_px))
        .margin(14)
        .x_label_area_size(56)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|x| x.to_string())?;
    house_mesh(
        chart
            .configure_mesh()
            .x_desc("X [m]")
            .y_desc("Y [m]")
            .x_label_formatter(&fx)
            .y_label_formatter(&fy),
    )
    .draw()
    .map_err(|x| x.to_string())?;
    let pts_xy = lines.iter().flat_map(|l| l.points.iter().copied()).chain(
        obstacles
            .iter()
            .flat_map(|o| circle_points(o.center_x_m, o.center_y_m, o.radius_m)),
    );
    let legend_at = emptiest_corner(pts_xy, (x0, x1), (y0, y1), 0.22);
    for (i, o) in obstacles.iter().enumerate() {
        let pts = circle_points(o.center_x_m, o.center_y_m, o.radius_m);
        chart
            .draw_series(std::iter::once(Polygon::new(
                pts.clone(),
                RED_.mix(0.3).filled(),
            )))
            .map_err(|x| x.to_string())?;
        let anno = chart
            .draw_series(std::iter::once(PathElement::new(pts, RED_.stroke_width(2))))
            .map_err(|x| x.to_string())?;
        if i == 0 {
            anno.label("obstacle").legend(|(x, y)| {
                Rectangle::new([(x, y - 7), (x + 28, y + 7)], RED_.mix(0.3).filled())
            });
        }
    }
    draw_lines(&mut chart, lines)?;
    if let Some(p0) = start.filter(|p| p.0.is_finite() && p.1.is_finite()) {
        chart
            .draw_series(std::iter::once(Circle::new(p0, 7, GREEN_.filled())))
            .map_err(|x| x.to_string())?
            .label("start")
            .legend(|(x, y)| Circle::new((x + 14, y), 6, GREEN_.filled()));
    }
    draw_legend(&mut chart, legend_at)
}

fn xy_plot(path: &Path, s: &Scenario, rows: &[LogRow]) -> Result<(), PlotError> {
    let file = path.display().to_string();
    let e = err(&file);
    let root = BitMapBackend::new(path, SIZE_PX).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let reference = Line::reference(
        "reference (Xd, Yd)",
        rows.iter().map(|r| (r.xd_m, r.yd_m)).collect(),
    );
    let robot = Line {
        width: 3,
        ..Line::new(
            "robot (X, Y)",
            rows.iter().map(|r| (r.pose.x_m, r.pose.y_m)).collect(),
            BLUE_,
        )
    };
    let mut lines = vec![reference];
    // The reference the controller tracked, where the config shapes it round the
    // obstacles (the metrics still score against the scenario's reference): its
    // governor run again over the logged measurements, as the controller ran it.
    if s.shaped().is_some() {
        let mut governor = s.governor();
        lines.push(
            Line::new(
                "shaped reference (tracked)",
                rows.iter()
                    .map(|r| {
                        let t = governor.tracked(s, r.t_s, &r.measured);
                        (t.x_m, t.y_m)
                    })
                    .collect(),
                ORANGE_,
            )
            .dashed(),
        );
    }
    lines.push(robot);
    xy_on(
        &root,
        &format!("{}: path in the plane ({})", s.name(), s.controller()),
        28,
        s.obstacles(),
        &lines,
        rows.first().map(|r| (r.pose.x_m, r.pose.y_m)),
    )
    .map_err(&e)?;
    root.present().map_err(|x| e(x.to_string()))
}

/// Write every plot of [`PLOT_FILES`] into `dir`; returns the paths written.
pub fn write_all(dir: &Path, s: &Scenario, rows: &[LogRow]) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let p = |name: &str| dir.join(name);
    xy_plot(&p(PLOT_FILES[0]), s, rows)?;
    position_plot(&p(PLOT_FILES[1]), s, rows)?;
    heading_plot(&p(PLOT_FILES[2]), s, rows)?;
    controls_plot(&p(PLOT_FILES[3]), s, rows)?;
    errors_plot(&p(PLOT_FILES[4]), rows)?;
    barrier_plot(&p(PLOT_FILES[5]), s, rows)?;
    gains_plot(&p(PLOT_FILES[6]), rows)?;
    Ok(PLOT_FILES.iter().map(|f| p(f)).collect())
}

/// X and Y against their references (Fig. 3).
fn position_plot(path: &Path, s: &Scenario, rows: &[LogRow]) -> Result<(), PlotError> {
    let ctl = s.controller().to_string();
    figure(
        path,
        &[
            (
                "X position against reference (Fig. 3)",
                "X [m]",
                vec![
                    Line::new("reference Xd", ts(rows, |r| r.xd_m), BLACK).dashed(),
                    Line::new(format!("{ctl} X"), ts(rows, |r| r.pose.x_m), BLUE_),
                ],
            ),
            (
                "Y position against reference (Fig. 3)",
                "Y [m]",
                vec![
                    Line::new("reference Yd", ts(rows, |r| r.yd_m), BLACK).dashed(),
                    Line::new(format!("{ctl} Y"), ts(rows, |r| r.pose.y_m), BLUE_),
                ],
            ),
        ],
    )
}

/// Heading against the reference heading, unwrapped (Fig. 4).
fn heading_plot(path: &Path, s: &Scenario, rows: &[LogRow]) -> Result<(), PlotError> {
    let ctl = s.controller().to_string();
    let t: Vec<f64> = rows.iter().map(|r| r.t_s).collect();
    let th = unwrap_angles(rows.iter().map(|r| r.pose.theta_rad));
    let thd = unwrap_angles(rows.iter().map(|r| r.thd_rad));
    // Put the reference on the same branch as the robot's heading at the start.
    let shift = match (th.first(), thd.first()) {
        (Some(a), Some(b)) if a.is_finite() && b.is_finite() => {
            std::f64::consts::TAU * ((a - b) / std::f64::consts::TAU).round()
        }
        _ => 0.0,
    };
    let zip = |v: &[f64], off: f64| t.iter().zip(v).map(|(a, b)| (*a, b + off)).collect();
    figure(
        path,
        &[(
            "Heading against reference, unwrapped (Fig. 4)",
            "heading [rad]",
            vec![
                Line::new("reference thd", zip(&thd, shift), BLACK).dashed(),
                Line::new(format!("{ctl} theta"), zip(&th, 0.0), BLUE_),
            ],
        )],
    )
}

/// v and w: nominal against safe (applied), with the references (Fig. 6).
fn controls_plot(path: &Path, s: &Scenario, rows: &[LogRow]) -> Result<(), PlotError> {
    let lim = s.limits();
    let v_title = format!(
        "Forward speed v: nominal and safe (Fig. 6; limit |v| <= {} m/s)",
        lim.v_max_mps
    );
    let w_title = format!(
        "Yaw rate w: nominal and safe (Fig. 6; limit |w| <= {} rad/s)",
        lim.w_max_radps
    );
    figure(
        path,
        &[
            (
                &v_title,
                "v [m/s]",
                vec![
                    Line::new("nominal v", ts(rows, |r| r.u_nom.v_mps), ORANGE_),
                    Line::new("safe v (applied)", ts(rows, |r| r.u_applied.v_mps), BLUE_),
                    Line::new("reference vd", ts(rows, |r| r.vd_mps), BLACK).dashed(),
                ],
            ),
            (
                &w_title,
                "w [rad/s]",
                vec![
                    Line::new("nominal w", ts(rows, |r| r.u_nom.w_radps), ORANGE_),
                    Line::new("safe w (applied)", ts(rows, |r| r.u_applied.w_radps), BLUE_),
                    Line::new("reference wd", ts(rows, |r| r.wd_radps), BLACK).dashed(),
                ],
            ),
        ],
    )
}

/// The three tracking errors (Fig. 7).
fn errors_plot(path: &Path, rows: &[LogRow]) -> Result<(), PlotError> {
    figure(
        path,
        &[
            (
                "Error in X: Xd - X (Fig. 7)",
                "e_x [m]",
                vec![Line::new("Xd - X", ts(rows, |r| r.err_x_m), BLUE_)],
            ),
            (
                "Error in Y: Yd - Y (Fig. 7)",
                "e_y [m]",
                vec![Line::new("Yd - Y", ts(rows, |r| r.err_y_m), ORANGE_)],
            ),
            (
                "Heading error: wrap(thd - theta) (Fig. 7)",
                "e_theta [rad]",
                vec![Line::new(
                    "wrap(thd - theta)",
                    ts(rows, |r| r.err_theta_rad),
                    GREEN_,
                )],
            ),
        ],
    )
}

/// Barrier value and clearance per obstacle.
fn barrier_plot(path: &Path, s: &Scenario, rows: &[LogRow]) -> Result<(), PlotError> {
    let flat = |v: f64| vec![(0.0, v), (s.duration_s(), v)];
    let n = rows.first().map_or(0, |r| r.n_obstacles);
    let mut h_series: Vec<Line> = (0..n)
        .map(|i| {
            Line::new(
                format!("h_{i}"),
                ts(rows, |r| r.h[i]),
                PALETTE[i % PALETTE.len()],
            )
        })
        .collect();
    let mut clear: Vec<Line> = (0..n)
        .map(|i| {
            Line::new(
                format!("obstacle {i}"),
                ts(rows, |r| r.clearance_m[i]),
                PALETTE[i % PALETTE.len()],
            )
        })
        .collect();
    if n > 0 {
        h_series.push(Line::new("boundary h = 0", flat(0.0), RED_).dashed());
        clear.push(Line::new("collision (0)", flat(0.0), RED_).dashed());
    }
    figure(
        path,
        &[
            (
                "Barrier value h(t) per obstacle (filter's formulation)",
                "h [m^2]",
                h_series,
            ),
            (
                "Clearance: robot centre to obstacle edge (min over substeps)",
                "clearance [m]",
                clear,
            ),
        ],
    )
}

/// The ASMC's adaptive gains (eq. 40-41).
fn gains_plot(path: &Path, rows: &[LogRow]) -> Result<(), PlotError> {
    figure(
        path,
        &[(
            "Adaptive gains (eq. 40-41)",
            "rho1_hat [m/s], rho2_hat [m rad/s]",
            vec![
                Line::new("rho1_hat", ts(rows, |r| r.rho[0]), BLUE_),
                Line::new("rho2_hat", ts(rows, |r| r.rho[1]), ORANGE_),
            ],
        )],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwrap_removes_two_pi_jumps() {
        let a = [3.0, -3.1, -2.9, 3.1];
        let u = unwrap_angles(a);
        for w in u.windows(2) {
            assert!((w[1] - w[0]).abs() < std::f64::consts::PI, "{u:?}");
        }
        assert!((u[1] - (-3.1 + std::f64::consts::TAU)).abs() < 1e-12);
    }

    #[test]
    fn tick_labels_fit_the_span_and_never_show_minus_zero() {
        assert_eq!(tick_label(-0.0001, 0.05), "0.00");
        assert_eq!(tick_label(0.25, 0.05), "0.25");
        assert_eq!(tick_label(12.0, 10.0), "12");
        assert_eq!(tick_label(2.0, 1.5), "2");
    }

    #[test]
    fn ranges_survive_nan_and_flat_data() {
        assert_eq!(range_of([f64::NAN].into_iter()), (-1.0, 1.0));
        let (lo, hi) = range_of([2.0, 2.0].into_iter());
        assert!(lo < 2.0 && hi > 2.0);
    }
}
