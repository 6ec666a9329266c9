//! The rows of a live run on disk, streamed as they happen, so that no process's death
//! loses what was already measured.
//!
//! **Who writes.** The plant is the one writer of `log.csv` and `live.csv` ([`RowWriter`]):
//! it has every period's record first, and it outlives the supervisor when the
//! supervisor is killed (the stages get [`super::PARENT_DEATH_SIGNAL`] through
//! `PR_SET_PDEATHSIG`; the plant
//! then logs its stop row and flushes). Lines are buffered in memory and written as
//! whole lines at least every [`FLUSH_NS`] (and at every exit of the plant's loop), so a
//! killed plant loses at most the last [`FLUSH_NS`] of rows and never leaves half a line
//! mid-file (a torn last line, if any, is dropped by the readers here).
//!
//! **Who completes.** When the plant itself died (SIGKILL) its last buffered rows are
//! not on disk, but the supervisor has them as records: at the end of the run it appends
//! every record newer than the last row on disk ([`append_missing`]). When the
//! supervisor died, `runtime recover DIR` rebuilds `report.json` from the rows on disk
//! ([`read_back`]).

use anyhow::{Context, Result};
use asmc_cbf::log::{csv_header, csv_line, read_csv_from, LogRow};
use asmc_cbf::msg::{now_ns, CommandSource, Fault, Record};
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Longest time rows stay in the plant's memory before they are written, ns.
pub const FLUSH_NS: u64 = 250_000_000;

/// `live.csv`'s header.
pub const LIVE_HEADER: &str = "seq,t_s,fault,command,faults_total,e2e_ns,plant_to_controller_ns,\
     controller_to_cbf_ns,cbf_to_plant_ns,controller_compute_ns,cbf_compute_ns,\
     plant_compute_ns,tick_overshoot_ns,stale_seqs";

/// One `live.csv` line (no newline) of record `r`.
pub fn live_line(r: &Record, out: &mut String) {
    use std::fmt::Write as _;
    let s = &r.stamps;
    let d = |a: u64, b: u64| {
        if a != 0 && b >= a {
            (b - a).to_string()
        } else {
            String::new()
        }
    };
    let fresh = r.plant_recv_ns != 0;
    let opt = |v: u64| if fresh { v.to_string() } else { String::new() };
    let _ = write!(
        out,
        "{},{:?},{},{},{},{},{},{},{},{},{},{},{}",
        r.seq,
        r.t_s,
        r.fault().as_str(),
        r.source().as_str(),
        r.faults_total,
        d(s.state_pub_ns, r.plant_recv_ns),
        d(s.state_pub_ns, s.ctrl_recv_ns),
        d(s.ctrl_pub_ns, s.cbf_recv_ns),
        d(s.cbf_pub_ns, r.plant_recv_ns),
        opt(s.ctrl_compute_ns),
        opt(s.cbf_compute_ns),
        r.plant_compute_ns,
        r.tick_overshoot_ns
    );
    // The earlier ticks whose commands arrived in this period, `;`-separated.
    out.push(',');
    for (i, j) in asmc_cbf::msg::stale_seqs(r.seq, r.stale_mask).enumerate() {
        if i > 0 {
            out.push(';');
        }
        let _ = write!(out, "{j}");
    }
}

fn push_record(r: &Record, n_obstacles: usize, log: &mut String, live: &mut String) {
    csv_line(&r.to_log_row(), n_obstacles, log);
    log.push('\n');
    live_line(r, live);
    live.push('\n');
}

/// The plant's streaming writer of `log.csv` and `live.csv`.
pub struct RowWriter {
    log: std::fs::File,
    live: std::fs::File,
    log_buf: String,
    live_buf: String,
    n_obstacles: usize,
    last_flush_ns: u64,
    path: PathBuf,
}

impl RowWriter {
    /// Create (truncate) both files in `dir` and write their headers.
    pub fn create(dir: &Path, n_obstacles: usize) -> Result<Self> {
        let open = |name: &str| {
            let p = dir.join(name);
            std::fs::File::create(&p).with_context(|| format!("creating {}", p.display()))
        };
        let mut w = RowWriter {
            log: open(crate::report::LOG_FILE)?,
            live: open(LIVE_FILE)?,
            log_buf: csv_header(n_obstacles) + "\n",
            live_buf: format!("{LIVE_HEADER}\n"),
            n_obstacles,
            last_flush_ns: now_ns(),
            path: dir.to_path_buf(),
        };
        w.flush()?;
        Ok(w)
    }

    /// Buffer one period's record; write the buffer when it is [`FLUSH_NS`] old.
    pub fn push(&mut self, r: &Record) -> Result<()> {
        push_record(r, self.n_obstacles, &mut self.log_buf, &mut self.live_buf);
        if now_ns().saturating_sub(self.last_flush_ns) >= FLUSH_NS {
            self.flush()?;
        }
        Ok(())
    }

    /// Write every buffered line (whole lines only, one `write` per file).
    pub fn flush(&mut self) -> Result<()> {
        self.last_flush_ns = now_ns();
        for (f, buf) in [
            (&mut self.log, &mut self.log_buf),
            (&mut self.live, &mut self.live_buf),
        ] {
            if !buf.is_empty() {
                f.write_all(buf.as_bytes())
                    .with_context(|| format!("writing the rows in {}", self.path.display()))?;
                buf.clear();
            }
        }
        Ok(())
    }
}

/// `live.csv`, the per-period timing and failsafe log.
pub const LIVE_FILE: &str = "live.csv";

/// The text of a file up to its last complete line ("" when absent).
fn complete_lines(path: &Path) -> Result<String> {
    let mut text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(String::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let keep = text.rfind('\n').map_or(0, |i| i + 1);
    text.truncate(keep);
    Ok(text)
}

/// One `live.csv` row as read back: seq, fault name, command source name.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveRow {
    pub seq: u64,
    pub fault: String,
    pub command: String,
}

/// One `live.csv` row as `lab replay` needs it: what the plant found and applied.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveEntry {
    pub seq: u64,
    pub t_s: f64,
    pub fault: Fault,
    pub source: CommandSource,
    /// Earlier ticks whose commands arrived in this period (oldest first).
    pub stale: Vec<u64>,
}

/// Every row of `live.csv` in `dir`, strictly: the header must be this version's and
/// every row complete and well-formed (the error names the line and the field).
pub fn read_live(dir: &Path) -> Result<Vec<LiveEntry>> {
    let path = dir.join(LIVE_FILE);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    if header != LIVE_HEADER {
        anyhow::bail!(
            "{}: the header is not this version's (a run folder from an older version, or not              a live run)
  found:    {header}
  expected: {LIVE_HEADER}",
            path.display()
        );
    }
    let columns = LIVE_HEADER.split(',').count();
    let mut out = Vec::new();
    for (i, l) in lines.enumerate() {
        let line_no = i + 2;
        let bad = |what: &str| anyhow::anyhow!("{} line {line_no}: {what}", path.display());
        let f: Vec<&str> = l.split(',').collect();
        if f.len() != columns {
            return Err(bad(&format!(
                "{} fields, expected {columns} (a torn or edited line)",
                f.len()
            )));
        }
        let seq = f[0].parse().map_err(|_| bad(&format!("seq `{}`", f[0])))?;
        let t_s = f[1].parse().map_err(|_| bad(&format!("t_s `{}`", f[1])))?;
        let fault = Fault::parse(f[2]).ok_or_else(|| bad(&format!("fault `{}`", f[2])))?;
        let source =
            CommandSource::parse(f[3]).ok_or_else(|| bad(&format!("command `{}`", f[3])))?;
        let last = f[columns - 1];
        let stale = if last.is_empty() {
            Vec::new()
        } else {
            last.split(';')
                .map(|x| x.parse::<u64>())
                .collect::<Result<_, _>>()
                .map_err(|_| bad(&format!("stale_seqs `{last}`")))?
        };
        out.push(LiveEntry {
            seq,
            t_s,
            fault,
            source,
            stale,
        });
    }
    Ok(out)
}

/// The rows on disk in `dir`: `log.csv` and `live.csv` up to their last complete line
/// (a file that does not exist yet reads as no rows). The files are rewritten without
/// a torn last line, so that appending continues them cleanly.
pub fn read_back(dir: &Path) -> Result<(Vec<LogRow>, Vec<LiveRow>)> {
    let log_path = dir.join(crate::report::LOG_FILE);
    let live_path = dir.join(LIVE_FILE);
    let log_text = complete_lines(&log_path)?;
    let live_text = complete_lines(&live_path)?;
    let rows = if log_text.is_empty() {
        Vec::new()
    } else {
        read_csv_from(log_text.as_bytes()).with_context(|| format!("{}", log_path.display()))?
    };
    let mut live = Vec::new();
    for l in live_text.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        if let (Some(seq), Some(fault), Some(command)) = (f.first(), f.get(2), f.get(3)) {
            if let Ok(seq) = seq.parse() {
                live.push(LiveRow {
                    seq,
                    fault: fault.to_string(),
                    command: command.to_string(),
                });
            }
        }
    }
    for (p, t) in [(&log_path, &log_text), (&live_path, &live_text)] {
        if p.exists() && std::fs::metadata(p).map(|m| m.len()).unwrap_or(0) != t.len() as u64 {
            std::fs::write(p, t).with_context(|| format!("rewriting {}", p.display()))?;
        }
    }
    Ok((rows, live))
}

/// Append to `log.csv` and `live.csv` in `dir` every record newer than the last row on
/// disk (the rows a killed plant had not written yet). Creates the files when the plant
/// never did. Returns how many rows were appended.
pub fn append_missing(dir: &Path, n_obstacles: usize, records: &[Record]) -> Result<usize> {
    let (rows, _) = read_back(dir)?;
    let next = rows.last().map_or(0, |r| r.seq + 1);
    let missing: Vec<&Record> = records.iter().filter(|r| r.seq >= next).collect();
    let log_path = dir.join(crate::report::LOG_FILE);
    if missing.is_empty() && log_path.exists() {
        return Ok(0);
    }
    let mut log = String::new();
    let mut live = String::new();
    if !log_path.exists() {
        log = csv_header(n_obstacles) + "\n";
        live = format!("{LIVE_HEADER}\n");
    }
    for r in &missing {
        push_record(r, n_obstacles, &mut log, &mut live);
    }
    for (name, text) in [(crate::report::LOG_FILE, log), (LIVE_FILE, live)] {
        let p = dir.join(name);
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&p)
            .with_context(|| format!("opening {}", p.display()))?;
        f.write_all(text.as_bytes())
            .with_context(|| format!("appending to {}", p.display()))?;
    }
    Ok(missing.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use asmc_cbf::msg::{CommandSource, RecordKind};

    fn rec(seq: u64) -> Record {
        Record {
            seq,
            kind: RecordKind::Period as u8,
            source: CommandSource::Fresh as u8,
            t_s: seq as f64 * 0.02,
            u_applied: [1.0, 0.5],
            ..Record::default()
        }
    }

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rows-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn streamed_rows_read_back_and_a_torn_line_is_dropped() {
        let d = scratch("torn");
        let mut w = RowWriter::create(&d, 0).unwrap();
        for k in 0..5 {
            w.push(&rec(k)).unwrap();
        }
        w.flush().unwrap();
        drop(w);
        // A plant killed in the middle of a write.
        let p = d.join(crate::report::LOG_FILE);
        let mut f = std::fs::OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"0.1,5,1.0,2").unwrap();
        let (rows, live) = read_back(&d).unwrap();
        assert_eq!(
            rows.iter().map(|r| r.seq).collect::<Vec<_>>(),
            [0, 1, 2, 3, 4]
        );
        assert_eq!(live.len(), 5);
        assert_eq!(live[4].command, "fresh");
        // The supervisor's records complete the file after the last row on disk.
        let all: Vec<Record> = (0..8).map(rec).collect();
        assert_eq!(append_missing(&d, 0, &all).unwrap(), 3);
        let (rows, live) = read_back(&d).unwrap();
        assert_eq!(
            rows.iter().map(|r| r.seq).collect::<Vec<_>>(),
            (0..8).collect::<Vec<_>>()
        );
        assert_eq!(
            live.iter().map(|r| r.seq).collect::<Vec<_>>(),
            (0..8).collect::<Vec<_>>()
        );
        assert_eq!(append_missing(&d, 0, &all).unwrap(), 0);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_folder_the_plant_never_wrote_gets_the_supervisors_records() {
        let d = scratch("none");
        assert_eq!(read_back(&d).unwrap().0.len(), 0);
        assert_eq!(append_missing(&d, 0, &[rec(0), rec(1)]).unwrap(), 2);
        assert_eq!(read_back(&d).unwrap().0.len(), 2);
        let _ = std::fs::remove_dir_all(&d);
    }
}
