//! The run log: one [`LogRow`] per control period, and its CSV form.
//!
//! Both executors (the lab's lock-step loop and the live multi-process runtime) write
//! the same rows, so a live run folder can be compared with a lab one line by line.
//!
//! **What row k holds.** Everything is sampled at tick `k` (`t_s = k * dt`): the true
//! pose of the plant and the pose it measured, the reference sample, the errors, the
//! nominal command the controller computed from the measurement, the safe command the
//! filter returned, the command the plant actually applied over `[t_k, t_{k+1})`
//! (equal to the safe one unless the live plant's failsafe stepped in), the adaptive
//! gains *used* for `u_k`, the barrier values, and the smallest robot-centre-to-edge
//! clearance per obstacle over the plant's integrator substeps of that period
//! (start point included).
//!
//! Errors are of the **true** pose (that is what eq. 13-15 describe and what the
//! metrics score); the controller itself only ever sees the measured pose.
//!
//! **CSV.** A header line naming every column (units in the names), then one line per
//! row. Floats are written with Rust's shortest round-trip representation (`{:?}`), so
//! [`read_csv`] gives back bit-identical numbers: two logs can be compared exactly.
//! Obstacle columns (`h_0_m2`, ..., `clearance_0_m`, ...) repeat once per obstacle.

use crate::config::MAX_OBSTACLES;
use crate::geometry::{wrap_angle, BodyError, Command, Pose};
use crate::reference::RefSample;
use std::fmt::Write as _;
use std::io::{BufRead, Write};
use std::path::Path;

/// Which code path of the safety filter produced the safe command (`cbf-proc`
/// re-exports this enum as `cbf_proc::FilterPath`; the CSV writes its name).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FilterPath {
    /// Filter switched off in config (`cbf.enabled = false`): `u_safe = clip(u_nom)`.
    #[default]
    Disabled,
    /// `clip(u_nom)` met every barrier row.
    Unconstrained,
    /// One active barrier row: its W-metric projection (exactly the QP optimum).
    ClosedForm,
    /// Solved by the QP solver: exactly (Seidel) when no slack is used, else clarabel.
    Qp,
    /// Nothing usable (non-finite pose or rows, or a solver failure): `u = 0`.
    Fallback,
}

impl FilterPath {
    pub const ALL: [FilterPath; 5] = [
        FilterPath::Disabled,
        FilterPath::Unconstrained,
        FilterPath::ClosedForm,
        FilterPath::Qp,
        FilterPath::Fallback,
    ];

    /// The name written in the CSV `filter_path` column.
    pub fn as_str(self) -> &'static str {
        match self {
            FilterPath::Disabled => "disabled",
            FilterPath::Unconstrained => "unconstrained",
            FilterPath::ClosedForm => "closed_form",
            FilterPath::Qp => "qp",
            FilterPath::Fallback => "fallback",
        }
    }

    pub fn parse(s: &str) -> Option<FilterPath> {
        Self::ALL.into_iter().find(|p| p.as_str() == s)
    }

    /// A barrier row decided the command (closed form, QP or the braking fallback),
    /// not only the box clipping of an already safe nominal.
    pub fn barrier_decided(self) -> bool {
        matches!(
            self,
            FilterPath::ClosedForm | FilterPath::Qp | FilterPath::Fallback
        )
    }
}

/// One control period of a run (see the module docs for what each instant means).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    /// Time of the tick, `k * dt`, s.
    pub t_s: f64,
    /// Tick number k (the live messages' `seq`).
    pub seq: u64,
    /// True pose of the plant at `t_s`.
    pub pose: Pose,
    /// Pose the controller was given (delayed, noisy when configured).
    pub measured: Pose,
    /// Reference position `Xd, Yd` (m), heading `thd` (rad), speed `vd` (m/s), yaw rate
    /// `wd` (rad/s) at `t_s` (eq. 9).
    pub xd_m: f64,
    pub yd_m: f64,
    pub thd_rad: f64,
    pub vd_mps: f64,
    pub wd_radps: f64,
    /// World-frame errors of the true pose: `Xd - X`, `Yd - Y` (m) and
    /// `wrap(thd - th)` (rad).
    pub err_x_m: f64,
    pub err_y_m: f64,
    pub err_theta_rad: f64,
    /// Body-frame errors of the true pose (eq. 7-8).
    pub body: BodyError,
    /// Nominal command from the controller (not saturated).
    pub u_nom: Command,
    /// Safe command from the filter.
    pub u_safe: Command,
    /// Command the plant applied over the period (saturated; the failsafe's in live).
    pub u_applied: Command,
    /// Adaptive gains `rho1_hat, rho2_hat` used for this period's command (eq. 40-41);
    /// 0 for controllers without them.
    pub rho: [f64; 2],
    /// Sliding variables `s1 = ex`, `s2 = ey + c eth` of the measured pose (eq. 28); 0
    /// when not applicable.
    pub s: [f64; 2],
    /// Number of obstacles; entries of `h` and `clearance_m` beyond it are 0.
    pub n_obstacles: usize,
    /// Barrier value per obstacle (the one the filter's formulation uses), m^2.
    pub h: [f64; MAX_OBSTACLES],
    /// Smallest robot-centre-to-edge clearance per obstacle over this period's
    /// integrator substeps, start point included, m.
    pub clearance_m: [f64; MAX_OBSTACLES],
    pub filter_path: FilterPath,
    /// The filter changed the command (beyond 1e-9).
    pub filter_active: bool,
    /// The barrier could not be met within the input box (slack or fallback used).
    pub filter_infeasible: bool,
    /// The pose the filter's rows were built at: its pose observer's estimate under
    /// sensor noise, else the measured pose.
    pub filter_pose: Pose,
    /// The sensor margin the filter's rows added to every radius, m.
    pub sensor_margin_m: f64,
}

impl Default for LogRow {
    fn default() -> Self {
        Self {
            t_s: 0.0,
            seq: 0,
            pose: Pose::default(),
            measured: Pose::default(),
            xd_m: 0.0,
            yd_m: 0.0,
            thd_rad: 0.0,
            vd_mps: 0.0,
            wd_radps: 0.0,
            err_x_m: 0.0,
            err_y_m: 0.0,
            err_theta_rad: 0.0,
            body: BodyError::default(),
            u_nom: Command::ZERO,
            u_safe: Command::ZERO,
            u_applied: Command::ZERO,
            rho: [0.0; 2],
            s: [0.0; 2],
            n_obstacles: 0,
            h: [0.0; MAX_OBSTACLES],
            clearance_m: [0.0; MAX_OBSTACLES],
            filter_path: FilterPath::Disabled,
            filter_active: false,
            filter_infeasible: false,
            filter_pose: Pose::default(),
            sensor_margin_m: 0.0,
        }
    }
}

impl LogRow {
    /// A row with time, poses, reference and every error filled in from the true pose;
    /// commands, gains, barrier values and clearances are left at 0 for the caller.
    pub fn new(seq: u64, t_s: f64, pose: Pose, measured: Pose, r: &RefSample) -> Self {
        Self {
            t_s,
            seq,
            pose,
            measured,
            xd_m: r.x_m,
            yd_m: r.y_m,
            thd_rad: r.theta_rad,
            vd_mps: r.v_mps,
            wd_radps: r.w_radps,
            err_x_m: r.x_m - pose.x_m,
            err_y_m: r.y_m - pose.y_m,
            err_theta_rad: wrap_angle(r.theta_rad - pose.theta_rad),
            body: BodyError::between(r.x_m, r.y_m, r.theta_rad, &pose),
            ..Self::default()
        }
    }

    /// Barrier values of the obstacles that exist.
    pub fn h(&self) -> &[f64] {
        &self.h[..self.n_obstacles]
    }

    /// Step clearances of the obstacles that exist, m.
    pub fn clearance(&self) -> &[f64] {
        &self.clearance_m[..self.n_obstacles]
    }
}

/// What went wrong reading or writing a log.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("log line {line}: {message}")]
    Format { line: usize, message: String },
    #[error("log rows disagree on the number of obstacles ({first} then {other} at seq {seq})")]
    MixedObstacleCount {
        first: usize,
        other: usize,
        seq: u64,
    },
}

/// Float columns after `t_s, seq`, in order (see [`LogRow::floats`]).
const FLOATS: [&str; 31] = [
    "x_m",
    "y_m",
    "theta_rad",
    "meas_x_m",
    "meas_y_m",
    "meas_theta_rad",
    "xd_m",
    "yd_m",
    "thd_rad",
    "vd_mps",
    "wd_radps",
    "err_x_m",
    "err_y_m",
    "err_theta_rad",
    "ex_m",
    "ey_m",
    "eth_rad",
    "v_nom_mps",
    "w_nom_radps",
    "v_safe_mps",
    "w_safe_radps",
    "v_applied_mps",
    "w_applied_radps",
    "rho1",
    "rho2",
    "s1",
    "s2",
    "filter_x_m",
    "filter_y_m",
    "filter_theta_rad",
    "sensor_margin_m",
];
/// Flag and path columns after the floats.
const FLAGS: [&str; 3] = ["filter_active", "filter_infeasible", "filter_path"];

impl LogRow {
    /// The float columns in [`FLOATS`] order.
    fn floats(&self) -> [f64; 31] {
        [
            self.pose.x_m,
            self.pose.y_m,
            self.pose.theta_rad,
            self.measured.x_m,
            self.measured.y_m,
            self.measured.theta_rad,
            self.xd_m,
            self.yd_m,
            self.thd_rad,
            self.vd_mps,
            self.wd_radps,
            self.err_x_m,
            self.err_y_m,
            self.err_theta_rad,
            self.body.ex_m,
            self.body.ey_m,
            self.body.eth_rad,
            self.u_nom.v_mps,
            self.u_nom.w_radps,
            self.u_safe.v_mps,
            self.u_safe.w_radps,
            self.u_applied.v_mps,
            self.u_applied.w_radps,
            self.rho[0],
            self.rho[1],
            self.s[0],
            self.s[1],
            self.filter_pose.x_m,
            self.filter_pose.y_m,
            self.filter_pose.theta_rad,
            self.sensor_margin_m,
        ]
    }

    /// Inverse of [`LogRow::floats`].
    fn set_floats(&mut self, v: &[f64; 31]) {
        self.pose = Pose::new(v[0], v[1], v[2]);
        self.measured = Pose::new(v[3], v[4], v[5]);
        self.xd_m = v[6];
        self.yd_m = v[7];
        self.thd_rad = v[8];
        self.vd_mps = v[9];
        self.wd_radps = v[10];
        self.err_x_m = v[11];
        self.err_y_m = v[12];
        self.err_theta_rad = v[13];
        self.body = BodyError {
            ex_m: v[14],
            ey_m: v[15],
            eth_rad: v[16],
        };
        self.u_nom = Command::new(v[17], v[18]);
        self.u_safe = Command::new(v[19], v[20]);
        self.u_applied = Command::new(v[21], v[22]);
        self.rho = [v[23], v[24]];
        self.s = [v[25], v[26]];
        self.filter_pose = Pose::new(v[27], v[28], v[29]);
        self.sensor_margin_m = v[30];
    }
}

/// The CSV header for `n` obstacles (no trailing newline).
pub fn csv_header(n_obstacles: usize) -> String {
    let mut s = String::from("t_s,seq");
    for name in FLOATS.iter().chain(&FLAGS) {
        s.push(',');
        s.push_str(name);
    }
    for i in 0..n_obstacles {
        let _ = write!(s, ",h_{i}_m2");
    }
    for i in 0..n_obstacles {
        let _ = write!(s, ",clearance_{i}_m");
    }
    s
}

/// Append one row as a CSV line (no trailing newline) for `n` obstacles. Floats use
/// the shortest representation that parses back to the same bits.
pub fn csv_line(row: &LogRow, n_obstacles: usize, out: &mut String) {
    let _ = write!(out, "{:?},{}", row.t_s, row.seq);
    for v in row.floats() {
        let _ = write!(out, ",{v:?}");
    }
    let _ = write!(
        out,
        ",{},{},{}",
        u8::from(row.filter_active),
        u8::from(row.filter_infeasible),
        row.filter_path.as_str()
    );
    for v in &row.h[..n_obstacles] {
        let _ = write!(out, ",{v:?}");
    }
    for v in &row.clearance_m[..n_obstacles] {
        let _ = write!(out, ",{v:?}");
    }
}

/// Number of obstacles of a set of rows (they must agree).
fn obstacle_count(rows: &[LogRow]) -> Result<usize, LogError> {
    let n = rows.first().map_or(0, |r| r.n_obstacles);
    if let Some(r) = rows.iter().find(|r| r.n_obstacles != n) {
        return Err(LogError::MixedObstacleCount {
            first: n,
            other: r.n_obstacles,
            seq: r.seq,
        });
    }
    Ok(n.min(MAX_OBSTACLES))
}

/// Write rows as CSV (header + one line per row) to any writer.
pub fn write_csv_to(rows: &[LogRow], w: &mut impl Write) -> Result<(), LogError> {
    let io = |source| LogError::Io {
        path: "log".into(),
        source,
    };
    let n = obstacle_count(rows)?;
    let mut buf = csv_header(n);
    buf.push('\n');
    for row in rows {
        csv_line(row, n, &mut buf);
        buf.push('\n');
        if buf.len() > 1 << 16 {
            w.write_all(buf.as_bytes()).map_err(io)?;
            buf.clear();
        }
    }
    w.write_all(buf.as_bytes()).map_err(io)?;
    w.flush().map_err(io)
}

/// Write rows as a CSV file.
pub fn write_csv(rows: &[LogRow], path: impl AsRef<Path>) -> Result<(), LogError> {
    let path = path.as_ref();
    let at = |source| LogError::Io {
        path: path.display().to_string(),
        source,
    };
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(at)?);
    write_csv_to(rows, &mut f).map_err(|e| match e {
        LogError::Io { source, .. } => at(source),
        other => other,
    })
}

/// Rows as CSV text.
pub fn to_csv_string(rows: &[LogRow]) -> Result<String, LogError> {
    let mut v = Vec::new();
    write_csv_to(rows, &mut v)?;
    Ok(String::from_utf8(v).expect("CSV is ASCII"))
}

/// Parse CSV text written by [`write_csv_to`]. Columns are found by name, so their
/// order does not matter; every fixed column must be present.
pub fn read_csv_from(r: impl BufRead) -> Result<Vec<LogRow>, LogError> {
    let mut lines = r.lines();
    let fmt = |line: usize, message: String| LogError::Format { line, message };
    let header = match lines.next() {
        Some(h) => h.map_err(|source| LogError::Io {
            path: "log".into(),
            source,
        })?,
        None => return Err(fmt(1, "empty log: no header line".into())),
    };
    let names: Vec<&str> = header.trim_end().split(',').collect();
    let col = |name: &str| -> Result<usize, LogError> {
        names
            .iter()
            .position(|n| *n == name)
            .ok_or_else(|| fmt(1, format!("missing column `{name}`")))
    };
    let t_col = col("t_s")?;
    let seq_col = col("seq")?;
    let float_cols: Vec<usize> = FLOATS.iter().map(|n| col(n)).collect::<Result<_, _>>()?;
    let [active_col, infeasible_col, path_col] = [col(FLAGS[0])?, col(FLAGS[1])?, col(FLAGS[2])?];
    let mut n = 0;
    while names.contains(&format!("h_{n}_m2").as_str()) {
        n += 1;
    }
    if n > MAX_OBSTACLES {
        return Err(fmt(1, format!("{n} obstacles, at most {MAX_OBSTACLES}")));
    }
    let h_cols: Vec<usize> = (0..n)
        .map(|i| col(&format!("h_{i}_m2")))
        .collect::<Result<_, _>>()?;
    let c_cols: Vec<usize> = (0..n)
        .map(|i| col(&format!("clearance_{i}_m")))
        .collect::<Result<_, _>>()?;

    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let lineno = i + 2;
        let line = line.map_err(|source| LogError::Io {
            path: "log".into(),
            source,
        })?;
        let line = line.trim_end();
        if line.is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != names.len() {
            return Err(fmt(
                lineno,
                format!("{} cells, header has {}", cells.len(), names.len()),
            ));
        }
        let num = |c: usize| -> Result<f64, LogError> {
            cells[c].parse::<f64>().map_err(|_| {
                fmt(
                    lineno,
                    format!("column `{}`: `{}` is not a number", names[c], cells[c]),
                )
            })
        };
        let flag = |c: usize| -> Result<bool, LogError> {
            match cells[c] {
                "0" => Ok(false),
                "1" => Ok(true),
                other => Err(fmt(
                    lineno,
                    format!("column `{}`: `{other}` is not 0 or 1", names[c]),
                )),
            }
        };
        let seq = cells[seq_col].parse::<u64>().map_err(|_| {
            fmt(
                lineno,
                format!("column `seq`: `{}` is not an integer", cells[seq_col]),
            )
        })?;
        let mut v = [0.0; 31];
        for (slot, &c) in v.iter_mut().zip(&float_cols) {
            *slot = num(c)?;
        }
        let mut row = LogRow {
            t_s: num(t_col)?,
            seq,
            filter_active: flag(active_col)?,
            filter_infeasible: flag(infeasible_col)?,
            filter_path: FilterPath::parse(cells[path_col]).ok_or_else(|| {
                fmt(
                    lineno,
                    format!("column `filter_path`: unknown path `{}`", cells[path_col]),
                )
            })?,
            n_obstacles: n,
            ..LogRow::default()
        };
        row.set_floats(&v);
        for j in 0..n {
            row.h[j] = num(h_cols[j])?;
            row.clearance_m[j] = num(c_cols[j])?;
        }
        rows.push(row);
    }
    Ok(rows)
}

/// Read a CSV file written by [`write_csv`].
pub fn read_csv(path: impl AsRef<Path>) -> Result<Vec<LogRow>, LogError> {
    let path = path.as_ref();
    let f = std::fs::File::open(path).map_err(|source| LogError::Io {
        path: path.display().to_string(),
        source,
    })?;
    read_csv_from(std::io::BufReader::new(f))
}

/// Parse CSV text.
pub fn from_csv_str(text: &str) -> Result<Vec<LogRow>, LogError> {
    read_csv_from(text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn awkward_row(seq: u64) -> LogRow {
        let mut r = LogRow {
            t_s: seq as f64 * 0.02,
            seq,
            pose: Pose::new(0.1 + 0.2, -1e-300, std::f64::consts::PI),
            measured: Pose::new(1.0 / 3.0, 5e-324, -0.0),
            xd_m: 6.0,
            yd_m: f64::MAX,
            thd_rad: f64::MIN_POSITIVE,
            vd_mps: 1.5,
            wd_radps: -1e22,
            err_x_m: 123_456_789.123_456_79,
            err_y_m: 2.0f64.sqrt(),
            err_theta_rad: -std::f64::consts::E,
            body: BodyError {
                ex_m: 1e-7,
                ey_m: -7.77e-17,
                eth_rad: 0.5,
            },
            u_nom: Command::new(3.0000000000000004, -2.0),
            u_safe: Command::new(0.0, f64::EPSILON),
            u_applied: Command::new(3.5, 2.0),
            rho: [0.123, 9.87654321e5],
            s: [-0.25, 0.75],
            n_obstacles: 2,
            filter_path: FilterPath::ClosedForm,
            filter_active: true,
            filter_infeasible: seq % 2 == 0,
            ..LogRow::default()
        };
        r.h[0] = 0.84;
        r.h[1] = -0.1;
        r.clearance_m[0] = 0.6 + seq as f64 * 1e-15;
        r.clearance_m[1] = 1.0 / 7.0;
        r
    }

    #[test]
    fn csv_round_trip_is_bit_exact() {
        let rows: Vec<LogRow> = (0..50).map(awkward_row).collect();
        let text = to_csv_string(&rows).unwrap();
        let back = from_csv_str(&text).unwrap();
        assert_eq!(back.len(), rows.len());
        for (a, b) in rows.iter().zip(&back) {
            // PartialEq on f64 would accept -0.0 == 0.0; compare bits instead.
            assert_eq!(format!("{a:?}"), format!("{b:?}"));
            assert_eq!(
                a.measured.theta_rad.to_bits(),
                b.measured.theta_rad.to_bits()
            );
            assert_eq!(a, b);
        }
        // And writing again gives the same bytes.
        assert_eq!(to_csv_string(&back).unwrap(), text);
    }

    #[test]
    fn header_names_per_obstacle_columns() {
        let h = csv_header(2);
        assert!(h.starts_with("t_s,seq,x_m,"));
        assert!(h.ends_with("filter_path,h_0_m2,h_1_m2,clearance_0_m,clearance_1_m"));
        let rows = vec![LogRow::default(); 3];
        let text = to_csv_string(&rows).unwrap();
        assert_eq!(text.lines().count(), 4);
        assert_eq!(from_csv_str(&text).unwrap(), rows);
    }

    #[test]
    fn row_new_computes_world_and_body_errors_of_true_pose() {
        let r = crate::reference::Reference::paper_ellipse().sample(0.0);
        let pose = Pose::new(5.0, 0.0, std::f64::consts::FRAC_PI_2 + 0.1);
        let row = LogRow::new(0, 0.0, pose, Pose::default(), &r);
        assert_eq!(row.err_x_m, 1.0);
        assert_eq!(row.err_y_m, 0.0);
        assert!((row.err_theta_rad + 0.1).abs() < 1e-12);
        // Facing ~+Y, a target 1 m along world +X is ~1 m to the robot's right.
        assert!((row.body.ey_m + (0.1f64).cos()).abs() < 1e-12);
    }

    #[test]
    fn malformed_logs_name_line_and_column() {
        let rows = vec![awkward_row(1)];
        let text = to_csv_string(&rows).unwrap();
        let bad = text.replacen("0.84", "zz", 1);
        let e = from_csv_str(&bad).unwrap_err().to_string();
        assert!(
            e.contains("line 2") && e.contains("h_0_m2") && e.contains("zz"),
            "{e}"
        );
        let e = from_csv_str("t_s,seq\n").unwrap_err().to_string();
        assert!(e.contains("missing column `x_m`"), "{e}");
        let mixed = vec![awkward_row(1), LogRow::default()];
        assert!(matches!(
            to_csv_string(&mixed),
            Err(LogError::MixedObstacleCount { .. })
        ));
    }
}
