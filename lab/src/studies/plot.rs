//! The studies' PNG figures: several controllers on one axis (paper Figs. 3-11), the
//! PSO convergence curve (Fig. 17), sensitivity paths (Figs. 18-19) and the step-time
//! figures (Figs. 12-13). Built on `runtime::plots` (one stack for every figure of the
//! project: its lines, panels, XY plot, palette, tick labels and mesh style).

use asmc_cbf::Obstacle;
use plotters::coord::Shift;
use plotters::prelude::*;
use runtime::plots::{self, draw_legend, house_mesh, panel, register_font, FONT};
pub use runtime::plots::{Line, Panel, PALETTE, SIZE_PX};
use std::path::Path;

fn e<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> anyhow::Error + '_ {
    move |x| anyhow::anyhow!("plot {}: {x}", path.display())
}

/// Stacked panels sharing a figure.
pub fn panels(path: &Path, ps: &[Panel]) -> anyhow::Result<()> {
    plots::panels(path, ps).map_err(anyhow::Error::from)
}

/// Paths in the plane with the obstacles, equal scale on both axes.
pub fn xy(path: &Path, title: &str, obstacles: &[Obstacle], lines: &[Line]) -> anyhow::Result<()> {
    register_font();
    let root = BitMapBackend::new(path, SIZE_PX).into_drawing_area();
    root.fill(&WHITE).map_err(e(path))?;
    xy_on(&root, title, obstacles, lines).map_err(e(path))?;
    root.present().map_err(e(path))
}

fn xy_on(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    obstacles: &[Obstacle],
    lines: &[Line],
) -> Result<(), String> {
    plots::xy_on(area, title, 24, obstacles, lines, None)
}

fn xy_on_sized(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    title_px: u32,
    obstacles: &[Obstacle],
    lines: &[Line],
) -> Result<(), String> {
    plots::xy_on(area, title, title_px, obstacles, lines, None)
}

/// An XY panel beside a time-series panel (Figs. 18-19: paths and error norm).
pub fn xy_and_panel(
    path: &Path,
    xy_title: &str,
    obstacles: &[Obstacle],
    xy_lines: &[Line],
    right: &Panel,
) -> anyhow::Result<()> {
    register_font();
    let root = BitMapBackend::new(path, (1600, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(e(path))?;
    let (l, r) = root.split_horizontally(800);
    xy_on(&l, xy_title, obstacles, xy_lines).map_err(e(path))?;
    panel(&r, right, 10).map_err(e(path))?;
    root.present().map_err(e(path))
}

/// A small XY plot of one run (`lab suite`'s worst runs).
#[derive(Clone, Debug)]
pub struct Thumbnail {
    pub title: String,
    pub obstacles: Vec<Obstacle>,
    pub lines: Vec<Line>,
}

/// A time-series panel across the top and a grid of XY thumbnails, `cols` per row,
/// below (`lab suite`'s figure).
pub fn panel_and_thumbnails(
    path: &Path,
    top: &Panel,
    thumbs: &[Thumbnail],
    cols: usize,
) -> anyhow::Result<()> {
    register_font();
    let cols = cols.max(1);
    let rows = thumbs.len().div_ceil(cols);
    let (w, top_h, cell_h) = (1800u32, 600u32, 450u32);
    let root = BitMapBackend::new(path, (w, top_h + cell_h * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(e(path))?;
    let (upper, lower) = root.split_vertically(top_h);
    panel(&upper, top, 10).map_err(e(path))?;
    if rows > 0 {
        let cells = lower.split_evenly((rows, cols));
        for (a, t) in cells.iter().zip(thumbs) {
            xy_on_sized(a, &t.title, 15, &t.obstacles, &t.lines).map_err(e(path))?;
        }
    }
    root.present().map_err(e(path))
}

/// Fig. 17: best cost per iteration (iteration 0 = the initial swarm).
pub fn convergence(path: &Path, history: &[f64]) -> anyhow::Result<()> {
    let pts = history
        .iter()
        .enumerate()
        .map(|(i, &c)| (i as f64, c))
        .collect();
    panels(
        path,
        &[Panel {
            title: "PSO convergence: best cost J (eq. 63 + safety penalty) per iteration (Fig. 17)"
                .into(),
            x_label: "iteration".into(),
            y_label: "best J".into(),
            lines: vec![Line::new("global best", pts, PALETTE[0])],
        }],
    )
}

/// Grouped bars on a log value axis (the values span several decades):
/// `groups[i] = (label, values per series)`, one colour per series.
pub fn bars(
    path: &Path,
    title: &str,
    y_label: &str,
    series: &[&str],
    groups: &[(String, Vec<f64>)],
) -> anyhow::Result<()> {
    register_font();
    let root = BitMapBackend::new(path, SIZE_PX).into_drawing_area();
    root.fill(&WHITE).map_err(e(path))?;
    let vals = || {
        groups
            .iter()
            .flat_map(|g| g.1.iter().copied())
            .filter(|v| v.is_finite() && *v > 0.0)
    };
    let ymax = vals().fold(1e-9, f64::max) * 3.0;
    let ymin = (vals().fold(f64::INFINITY, f64::min) / 3.0).min(ymax / 10.0);
    let n = groups.len().max(1) as f64;
    let k = series.len().max(1) as f64;
    let labels: Vec<String> = groups.iter().map(|g| g.0.clone()).collect();
    let fx = move |v: &f64| {
        let i = v.floor() as usize;
        if (v - v.floor() - 0.5).abs() < 1e-6 && i < labels.len() {
            labels[i].clone()
        } else {
            String::new()
        }
    };
    let fy = |v: &f64| {
        if *v >= 1.0 {
            format!("{v:.0}")
        } else {
            format!("{v}")
        }
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 24))
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(90)
        .build_cartesian_2d(0.0..n, (ymin..ymax).log_scale())
        .map_err(e(path))?;
    house_mesh(
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(2 * groups.len() + 1)
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .y_desc(y_label),
    )
    .draw()
    .map_err(e(path))?;
    let w = 0.8 / k;
    for (j, name) in series.iter().enumerate() {
        let c = PALETTE[j % PALETTE.len()];
        let rects: Vec<Rectangle<(f64, f64)>> = groups
            .iter()
            .enumerate()
            .filter(|(_, g)| g.1.get(j).is_some_and(|v| v.is_finite() && *v > 0.0))
            .map(|(i, g)| {
                let x = i as f64 + 0.1 + j as f64 * w;
                Rectangle::new([(x, ymin), (x + w * 0.92, g.1[j])], c.filled())
            })
            .collect();
        chart
            .draw_series(rects)
            .map_err(e(path))?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 7), (x + 28, y + 7)], c.filled()));
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperLeft).map_err(e(path))?;
    root.present().map_err(e(path))
}

/// Fig. 13: empirical CDF of step times on a log time axis, with the deadline.
pub fn cdf_log(
    path: &Path,
    title: &str,
    curves: &[(String, Vec<f64>)],
    deadline_us: f64,
) -> anyhow::Result<()> {
    register_font();
    let root = BitMapBackend::new(path, SIZE_PX).into_drawing_area();
    root.fill(&WHITE).map_err(e(path))?;
    let lo = curves
        .iter()
        .flat_map(|c| c.1.iter().copied())
        .filter(|v| *v > 0.0)
        .fold(f64::INFINITY, f64::min)
        .min(deadline_us)
        .max(1e-3)
        / 2.0;
    let hi = deadline_us * 2.0;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 24))
        .margin(14)
        .x_label_area_size(52)
        .y_label_area_size(80)
        .build_cartesian_2d((lo..hi).log_scale(), 0.0..1.02)
        .map_err(e(path))?;
    house_mesh(
        chart
            .configure_mesh()
            .x_desc("step time [us] (log scale)")
            .y_desc("fraction of steps <= t")
            .x_label_formatter(&|v: &f64| {
                if *v >= 1.0 {
                    format!("{v:.0}")
                } else {
                    format!("{v:.2}")
                }
            }),
    )
    .draw()
    .map_err(e(path))?;
    for (i, (name, v)) in curves.iter().enumerate() {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| *x > 0.0).collect();
        s.sort_by(f64::total_cmp);
        let n = s.len().max(1) as f64;
        let pts: Vec<(f64, f64)> = s
            .iter()
            .enumerate()
            .map(|(k, &t)| (t, (k + 1) as f64 / n))
            .collect();
        let c = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(3)))
            .map_err(e(path))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 28, y)], c.stroke_width(3)));
    }
    chart
        .draw_series(DashedLineSeries::new(
            vec![(deadline_us, 0.0), (deadline_us, 1.02)],
            10,
            6,
            BLACK.stroke_width(3),
        ))
        .map_err(e(path))?
        .label(format!("deadline {:.0} ms (50 Hz)", deadline_us / 1000.0))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 28, y)], BLACK.stroke_width(3)));
    draw_legend(&mut chart, SeriesLabelPosition::LowerRight).map_err(e(path))?;
    root.present().map_err(e(path))
}
