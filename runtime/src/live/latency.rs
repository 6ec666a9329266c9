//! Latency of the live ring, from the plant's per-period [`Record`]s: HdrHistograms per
//! hop and end to end, per stage compute time and the plant's tick overshoot; the
//! deadline-miss and fault counts; the `report.json` keys, the printed table, the
//! histogram files (HdrHistogram V2 format) and the plot against the deadline.
//!
//! Definitions (all on CLOCK_MONOTONIC, ns):
//! - `latency.e2e`: plant published `State k` -> plant took `Safe k` from its queue;
//! - `latency.plant_to_controller`, `latency.controller_to_cbf`, `latency.cbf_to_plant`:
//!   publish -> receive of each hop (the receiver's wake-up included);
//! - `compute.controller|cbf|plant`: each stage's own work per tick;
//! - `tick_overshoot`: how late the plant woke for a deadline (realtime only);
//! - `deadline_misses`: periods in which command k was not there by tick k+1
//!   (missing, late or stale); `faults.*` counts every fault kind.
//!
//! Each histogram gives `count`, `mean`, `p50`, `p90`, `p99`, `p99_9` (the 99.9th
//! percentile) and `max` in ns. `latency.margin_ns.p99` and `.max` are the period minus
//! the e2e p99 / max (negative: the ring needed more than a period).

use anyhow::{Context, Result};
use asmc_cbf::msg::{Fault, Record};
use hdrhistogram::serialization::{Serializer, V2Serializer};
use hdrhistogram::Histogram;
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};

/// Highest value a histogram tracks: 60 s (a paused VM), 3 significant digits.
const MAX_NS: u64 = 60_000_000_000;

/// New empty histogram with the runtime's bounds.
pub fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, MAX_NS, 3).expect("static bounds are valid")
}

/// Percentiles of one histogram, ns.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Summary {
    pub count: u64,
    pub mean: f64,
    pub p50: u64,
    pub p90: u64,
    pub p99: u64,
    pub p99_9: u64,
    pub max: u64,
}

impl Summary {
    pub fn of(h: &Histogram<u64>) -> Summary {
        if h.is_empty() {
            return Summary::default();
        }
        Summary {
            count: h.len(),
            mean: h.mean(),
            p50: h.value_at_quantile(0.50),
            p90: h.value_at_quantile(0.90),
            p99: h.value_at_quantile(0.99),
            p99_9: h.value_at_quantile(0.999),
            max: h.max(),
        }
    }

    /// Insert `prefix.count`, `prefix.mean`, `prefix.p50`, ... into `m`.
    pub fn insert(&self, m: &mut Map<String, Value>, prefix: &str) {
        m.insert(format!("{prefix}.count"), json!(self.count));
        m.insert(format!("{prefix}.mean"), json!(self.mean));
        m.insert(format!("{prefix}.p50"), json!(self.p50));
        m.insert(format!("{prefix}.p90"), json!(self.p90));
        m.insert(format!("{prefix}.p99"), json!(self.p99));
        m.insert(format!("{prefix}.p99_9"), json!(self.p99_9));
        m.insert(format!("{prefix}.max"), json!(self.max));
    }
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// One named histogram.
pub struct Series {
    /// Key in `report.json` (and the histogram's file name).
    pub key: &'static str,
    /// Label in the table and the plot.
    pub label: &'static str,
    pub hist: Histogram<u64>,
}

/// Everything the supervisor learns about timing from the records.
pub struct Latency {
    pub period_ns: u64,
    pub series: Vec<Series>,
    pub faults: [u64; 6],
    pub periods: u64,
    pub holds: u64,
    pub brakes: u64,
    /// Which remote stage's span the bridge series subtracts (split runs).
    pub split: Option<SplitSpan>,
}

/// The stage behind the bridge in a split run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SplitSpan {
    Controller,
    Filter,
}

/// Index of each series in [`Latency::series`].
pub const E2E: usize = 0;
const HOP_PC: usize = 1;
const HOP_CF: usize = 2;
const HOP_FP: usize = 3;
const C_CTRL: usize = 4;
const C_CBF: usize = 5;
const C_PLANT: usize = 6;
const OVERSHOOT: usize = 7;
/// Split runs only ([`Latency::label_split`]).
const BRIDGE: usize = 8;

impl Latency {
    pub fn new(period_ns: u64) -> Self {
        let s = |key, label| Series {
            key,
            label,
            hist: histogram(),
        };
        Self {
            period_ns,
            series: vec![
                s("latency.e2e", "end to end (State -> Safe)"),
                s("latency.plant_to_controller", "hop plant -> controller"),
                s("latency.controller_to_cbf", "hop controller -> cbf"),
                s("latency.cbf_to_plant", "hop cbf -> plant"),
                s("compute.controller", "compute controller"),
                s("compute.cbf", "compute cbf"),
                s("compute.plant", "compute plant"),
                s("tick_overshoot", "plant tick overshoot"),
            ],
            faults: [0; 6],
            periods: 0,
            holds: 0,
            brakes: 0,
            split: None,
        }
    }

    /// A split run (`runtime run --split`): `stage` runs behind the Zenoh bridge. Adds
    /// the series `latency.bridge`: the host bridge's round trip (input sent to Zenoh
    /// -> answer published into iceoryx2, both on the host's clock) minus the remote
    /// stage's own span (input received -> answer published, on the remote's clock):
    /// the time the two bridges, Zenoh and the remote's iceoryx2 hops took, both ways.
    /// Valid across hosts (each term is a difference of one clock's stamps).
    pub fn label_split(&mut self, stage: SplitSpan) {
        self.split = Some(stage);
        if self.series.len() == BRIDGE {
            self.series.push(Series {
                key: "latency.bridge",
                label: "hop bridge (Zenoh, both ways)",
                hist: histogram(),
            });
        }
    }

    /// A HIL run: the controller stage is `hil-gateway`, whose compute time (state
    /// received -> nominal published) is the HIL hop, the serial round trip to the
    /// board; the row says so (the report key stays `compute.controller`).
    pub fn label_hil(&mut self) {
        self.series[C_CTRL].label = "HIL hop (serial round trip)";
    }

    fn rec(&mut self, i: usize, from: u64, to: u64) {
        if from != 0 && to >= from {
            self.series[i].hist.saturating_record((to - from).max(1));
        }
    }

    /// Account one `Period` record.
    pub fn add(&mut self, r: &Record) {
        self.periods += 1;
        let f = r.fault();
        self.faults[f as usize] += 1;
        match r.source() {
            asmc_cbf::msg::CommandSource::Hold => self.holds += 1,
            asmc_cbf::msg::CommandSource::Brake => self.brakes += 1,
            asmc_cbf::msg::CommandSource::Fresh | asmc_cbf::msg::CommandSource::Stop => {}
        }
        let s = &r.stamps;
        if r.plant_recv_ns != 0 && s.state_pub_ns != 0 {
            self.rec(E2E, s.state_pub_ns, r.plant_recv_ns);
            self.rec(HOP_PC, s.state_pub_ns, s.ctrl_recv_ns);
            self.rec(HOP_CF, s.ctrl_pub_ns, s.cbf_recv_ns);
            self.rec(HOP_FP, s.cbf_pub_ns, r.plant_recv_ns);
            if s.ctrl_recv_ns != 0 {
                self.series[C_CTRL]
                    .hist
                    .saturating_record(s.ctrl_compute_ns.max(1));
            }
            if s.cbf_recv_ns != 0 {
                self.series[C_CBF]
                    .hist
                    .saturating_record(s.cbf_compute_ns.max(1));
            }
            if let Some(split) = self.split {
                let (recv, publ) = match split {
                    SplitSpan::Controller => (s.ctrl_recv_ns, s.ctrl_pub_ns),
                    SplitSpan::Filter => (s.cbf_recv_ns, s.cbf_pub_ns),
                };
                if s.bridge_out_ns != 0 && s.bridge_in_ns >= s.bridge_out_ns && publ >= recv {
                    let round = s.bridge_in_ns - s.bridge_out_ns;
                    let span = publ - recv;
                    self.series[BRIDGE]
                        .hist
                        .saturating_record(round.saturating_sub(span).max(1));
                }
            }
        }
        if r.plant_compute_ns != 0 {
            self.series[C_PLANT]
                .hist
                .saturating_record(r.plant_compute_ns);
        }
        self.series[OVERSHOOT]
            .hist
            .saturating_record(r.tick_overshoot_ns.max(1));
    }

    /// Periods without a usable command k by tick k+1 because of timing.
    pub fn deadline_misses(&self) -> u64 {
        Fault::ALL
            .iter()
            .filter(|f| f.is_deadline_miss())
            .map(|f| self.faults[*f as usize])
            .sum()
    }

    pub fn faults_total(&self) -> u64 {
        self.faults.iter().skip(1).sum()
    }

    pub fn e2e(&self) -> Summary {
        Summary::of(&self.series[E2E].hist)
    }

    /// The `report.json` keys.
    pub fn to_json(&self) -> Map<String, Value> {
        let mut m = Map::new();
        for s in &self.series {
            Summary::of(&s.hist).insert(&mut m, s.key);
        }
        let e = self.e2e();
        m.insert("latency.period_ns".into(), json!(self.period_ns));
        m.insert(
            "latency.margin_ns.p99".into(),
            json!(self.period_ns as i64 - e.p99 as i64),
        );
        m.insert(
            "latency.margin_ns.max".into(),
            json!(self.period_ns as i64 - e.max as i64),
        );
        m.insert("deadline_misses".into(), json!(self.deadline_misses()));
        m.insert("live.periods".into(), json!(self.periods));
        m.insert("live.failsafe_hold_periods".into(), json!(self.holds));
        m.insert("live.failsafe_brake_periods".into(), json!(self.brakes));
        for f in Fault::ALL.iter().skip(1) {
            m.insert(
                format!("faults.{}", f.as_str()),
                json!(self.faults[*f as usize]),
            );
        }
        m.insert("faults.total".into(), json!(self.faults_total()));
        m
    }

    /// The printed latency table (ms).
    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<30} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
            "latency (ms)", "count", "p50", "p90", "p99", "p99.9", "max"
        );
        for s in &self.series {
            let x = Summary::of(&s.hist);
            out += &format!(
                "{:<30} {:>7} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3}\n",
                s.label,
                x.count,
                ms(x.p50),
                ms(x.p90),
                ms(x.p99),
                ms(x.p99_9),
                ms(x.max)
            );
        }
        let e = self.e2e();
        out += &format!(
            "period {:.3} ms; margin to the period: {:.3} ms at e2e p99, {:.3} ms at e2e max\n",
            ms(self.period_ns),
            ms(self.period_ns) - ms(e.p99),
            ms(self.period_ns) - ms(e.max)
        );
        out += &format!(
            "deadline misses: {} of {} periods; faults: {} (",
            self.deadline_misses(),
            self.periods,
            self.faults_total()
        );
        let parts: Vec<String> = Fault::ALL
            .iter()
            .skip(1)
            .map(|f| format!("{} {}", f.as_str(), self.faults[*f as usize]))
            .collect();
        out += &parts.join(", ");
        out += &format!(
            "); failsafe: {} hold, {} brake periods\n",
            self.holds, self.brakes
        );
        out
    }

    /// Save every histogram as `latency/<key>.hdr` (HdrHistogram V2, binary).
    pub fn write_histograms(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        let sub = dir.join("latency");
        std::fs::create_dir_all(&sub).with_context(|| format!("creating {}", sub.display()))?;
        let mut paths = Vec::new();
        for s in &self.series {
            let p = sub.join(format!("{}.hdr", s.key));
            write_hdr(&s.hist, &p)?;
            paths.push(p);
        }
        Ok(paths)
    }
}

/// Write one histogram in HdrHistogram's V2 serialization.
pub fn write_hdr(h: &Histogram<u64>, path: &Path) -> Result<()> {
    let mut buf = Vec::new();
    V2Serializer::new()
        .serialize(h, &mut buf)
        .map_err(|e| anyhow::anyhow!("serialising histogram: {e:?}"))?;
    std::fs::write(path, buf).with_context(|| format!("writing {}", path.display()))
}

/// Read a histogram written by [`write_hdr`].
pub fn read_hdr(path: &Path) -> Result<Histogram<u64>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    hdrhistogram::serialization::Deserializer::new()
        .deserialize(&mut bytes.as_slice())
        .map_err(|e| anyhow::anyhow!("{}: not an HdrHistogram V2 file: {e:?}", path.display()))
}

/// Percentile plot (HdrHistogram style) of the end-to-end latency and each hop against
/// the deadline (one period): x is the percentile on a "nines" axis (1 = p90,
/// 2 = p99, 3 = p99.9), y the latency in ms on a log axis.
pub fn plot(l: &Latency, path: &Path) -> Result<()> {
    use crate::plots::{draw_legend, house_mesh, register_font, FONT};
    use plotters::prelude::*;
    register_font();
    let period_ms = ms(l.period_ns);
    let shown = [E2E, HOP_PC, HOP_CF, HOP_FP];
    let colors = [
        RGBColor(214, 39, 40),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
    ];
    let max_nines = shown
        .iter()
        .map(|&i| (l.series[i].hist.len().max(10) as f64).log10())
        .fold(1.0f64, f64::max)
        .min(5.0)
        .ceil();
    let ymax = shown
        .iter()
        .map(|&i| ms(l.series[i].hist.max()))
        .fold(period_ms * 2.0, f64::max)
        * 12.0; // head room: the legend sits above the deadline line
    let ymin = shown
        .iter()
        .filter(|&&i| !l.series[i].hist.is_empty())
        .map(|&i| ms(l.series[i].hist.min()))
        .fold(period_ms / 100.0, f64::min)
        .max(1e-4)
        / 1.5;
    let root = BitMapBackend::new(path, (1200, 800)).into_drawing_area();
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("{}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Live loop latency against the deadline (one period)",
            (FONT, 26),
        )
        .margin(14)
        .margin_right(48)
        .x_label_area_size(56)
        .y_label_area_size(86)
        .build_cartesian_2d(0.0..max_nines, (ymin..ymax).log_scale())
        .map_err(|e| err(&e))?;
    house_mesh(
        chart
            .configure_mesh()
            .x_desc("percentile")
            .x_labels(max_nines as usize + 1)
            .y_desc("latency, ms (log scale)")
            .x_label_formatter(&|x| {
                let p = 100.0 * (1.0 - 10f64.powf(-*x));
                format!("p{p:.3}")
                    .trim_end_matches('0')
                    .trim_end_matches('.')
                    .to_string()
            })
            .y_label_formatter(&|y| format!("{y}")),
    )
    .draw()
    .map_err(|e| err(&e))?;
    for (n, &i) in shown.iter().enumerate() {
        let h = &l.series[i].hist;
        if h.is_empty() {
            continue;
        }
        let pts: Vec<(f64, f64)> = (0..=400)
            .map(|j| j as f64 * max_nines / 400.0)
            .map(|x| {
                let q = (1.0 - 10f64.powf(-x)).min(1.0);
                (x, ms(h.value_at_quantile(q)).max(ymin))
            })
            .collect();
        let c = colors[n];
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(3)))
            .map_err(|e| err(&e))?
            .label(l.series[i].label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 28, y)], c.stroke_width(3)));
    }
    let deadline = RGBColor(0, 0, 0);
    chart
        .draw_series(DashedLineSeries::new(
            vec![(0.0, period_ms), (max_nines, period_ms)],
            12,
            6,
            deadline.stroke_width(2),
        ))
        .map_err(|e| err(&e))?
        .label(format!(
            "deadline {period_ms:.3} ms ({} misses)",
            l.deadline_misses()
        ))
        .legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 28, y)], deadline.stroke_width(2))
        });
    draw_legend(&mut chart, SeriesLabelPosition::UpperLeft).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use asmc_cbf::msg::Stamps;

    #[test]
    fn hops_and_e2e_come_from_the_stamps() {
        let mut l = Latency::new(20_000_000);
        let r = Record {
            stamps: Stamps {
                state_pub_ns: 100,
                ctrl_recv_ns: 200,
                ctrl_pub_ns: 250,
                cbf_recv_ns: 400,
                cbf_pub_ns: 410,
                ctrl_compute_ns: 300,
                cbf_compute_ns: 50,
                ..Stamps::default()
            },
            plant_recv_ns: 500,
            tick_overshoot_ns: 70_000,
            ..Record::default()
        };
        l.add(&r);
        let m = l.to_json();
        assert_eq!(m["latency.e2e.max"], json!(400));
        assert_eq!(m["latency.plant_to_controller.p50"], json!(100));
        assert_eq!(m["latency.controller_to_cbf.p50"], json!(150));
        assert_eq!(m["latency.cbf_to_plant.p50"], json!(90));
        assert_eq!(m["deadline_misses"], json!(0));
        assert_eq!(m["latency.margin_ns.max"], json!(20_000_000 - 400));
        let missing = Record {
            fault: Fault::Missing as u8,
            source: asmc_cbf::msg::CommandSource::Hold as u8,
            ..Record::default()
        };
        l.add(&missing);
        assert_eq!(l.deadline_misses(), 1);
        assert_eq!(l.e2e().count, 1, "a missing command has no latency");
        assert!(l.table().contains("deadline misses: 1 of 2"));
    }

    #[test]
    fn a_split_run_adds_the_bridge_hop_without_the_remote_stage() {
        let mut l = Latency::new(20_000_000);
        assert!(!l.to_json().contains_key("latency.bridge.p50"));
        l.label_split(SplitSpan::Controller);
        let r = Record {
            stamps: Stamps {
                state_pub_ns: 100,
                bridge_out_ns: 150,
                // The remote's clock: only the span 5_000 -> 5_300 counts.
                ctrl_recv_ns: 5_000,
                ctrl_pub_ns: 5_300,
                bridge_in_ns: 1_150,
                ..Stamps::default()
            },
            plant_recv_ns: 1_200,
            ..Record::default()
        };
        l.add(&r);
        assert_eq!(l.to_json()["latency.bridge.p50"], json!(700));
        assert!(l.table().contains("hop bridge (Zenoh, both ways)"));
    }

    #[test]
    fn histograms_round_trip_through_v2_files() {
        let mut h = histogram();
        for v in [1_000u64, 20_000, 5_000_000, 61_000_000_000] {
            h.saturating_record(v);
        }
        let dir = std::env::temp_dir().join(format!("hdr-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.hdr");
        write_hdr(&h, &p).unwrap();
        let back = read_hdr(&p).unwrap();
        assert_eq!(back.len(), 4);
        assert_eq!(back.max(), h.max());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
