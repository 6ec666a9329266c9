//! The validation machinery every section shares: [`Range`] (each section's numeric
//! ranges are `const`s of it, written once), [`Checker`] (collects [`FieldError`]s) and
//! [`Invalid`] (all of them together).

// `!(x > lo)` is deliberate throughout: unlike `x <= lo` it is true for NaN, so a NaN
// can never pass a range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::{ECHO_MAX, HEADING_MAX_RAD, NAME_MAX, WORKSPACE_M};
use std::fmt;

/// A numeric range, `[lo, hi]` or `(lo, hi]`: the one place a field's bounds are
/// written. Validation ([`Checker::within`]), its error message (`Display`) and the
/// doc comments (which name the constant) all read it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub lo: f64,
    pub hi: f64,
    /// `(lo, hi]` instead of `[lo, hi]`.
    pub lo_open: bool,
}

impl Range {
    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Self {
            lo,
            hi,
            lo_open: false,
        }
    }

    /// `(lo, hi]`.
    pub const fn open_lo(lo: f64, hi: f64) -> Self {
        Self {
            lo,
            hi,
            lo_open: true,
        }
    }

    /// `value` is inside; NaN never is.
    pub fn contains(&self, value: f64) -> bool {
        let above = if self.lo_open {
            value > self.lo
        } else {
            value >= self.lo
        };
        above && value <= self.hi
    }

    /// An integer inside (the integer fields' ranges have integer bounds).
    pub fn contains_int(&self, value: u64) -> bool {
        self.contains(value as f64)
    }
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.lo_open { '(' } else { '[' };
        write!(f, "{open}{}, {}]", show_bound(self.lo), show_bound(self.hi))
    }
}

/// A position coordinate, m: inside the workspace ([`WORKSPACE_M`]).
pub const POSITION: Range = Range::closed(-WORKSPACE_M, WORKSPACE_M);
/// A heading, rad: at most [`HEADING_MAX_RAD`] in magnitude.
pub const HEADING: Range = Range::closed(-HEADING_MAX_RAD, HEADING_MAX_RAD);

/// One or more validation failures, each naming its field.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid(pub Vec<FieldError>);

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, "; ")?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for Invalid {}

/// A single field that failed validation.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    /// Dotted path of the field, e.g. `obstacles[0].radius_m`.
    pub field: String,
    pub message: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

/// Collects field errors while validating.
#[derive(Default)]
pub struct Checker {
    errors: Vec<FieldError>,
}

impl Checker {
    /// Some error so far is on `field` or on a field under it (`field.` / `field[`).
    pub fn failed(&self, field: &str) -> bool {
        self.errors.iter().any(|e| {
            e.field == field
                || e.field
                    .strip_prefix(field)
                    .is_some_and(|rest| rest.starts_with('.') || rest.starts_with('['))
        })
    }

    pub fn fail(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.errors.push(FieldError {
            field: field.into(),
            message: message.into(),
        });
    }

    /// `value` inside `range`; NaN fails. The message names the range and the value.
    pub fn within(&mut self, field: &str, value: f64, range: Range) {
        if !range.contains(value) {
            self.fail(field, format!("must be in {range}, got {}", show(value)));
        }
    }

    /// An integer `value` inside `range`.
    pub fn within_int(&mut self, field: &str, value: u64, range: Range) {
        if !range.contains_int(value) {
            self.fail(field, format!("must be in {range}, got {value}"));
        }
    }

    /// Finite value; NaN and infinities fail.
    pub fn finite(&mut self, field: &str, value: f64) {
        if !value.is_finite() {
            self.fail(
                field,
                format!("must be a finite number, got {}", show(value)),
            );
        }
    }

    /// A position coordinate: within the workspace ([`WORKSPACE_M`]).
    pub fn position(&mut self, field: &str, value: f64) {
        self.within(field, value, POSITION);
    }

    /// A heading: within [`HEADING_MAX_RAD`] in magnitude.
    pub fn heading(&mut self, field: &str, value: f64) {
        self.within(field, value, HEADING);
    }

    /// `run.name`: it names the run's folder, so a plain file name.
    pub fn file_name(&mut self, field: &str, name: &str) {
        let plain = name
            .chars()
            .all(|ch| ch.is_ascii_alphanumeric() || matches!(ch, '-' | '_' | '.'));
        let problem = if name.trim().is_empty() {
            Some("must not be empty".to_string())
        } else if name.chars().count() > NAME_MAX {
            Some(format!(
                "must be at most {NAME_MAX} characters (it names the run's folder), got {}",
                name.chars().count()
            ))
        } else if !plain || name.starts_with('.') {
            Some(format!(
                "must be a plain file name (letters, digits, `-`, `_`, `.`, not starting with `.`): it names the run's folder under runs/, got \"{}\"",
                clip(&name.escape_default().to_string(), ECHO_MAX)
            ))
        } else {
            None
        };
        if let Some(m) = problem {
            self.fail(field, m);
        }
    }

    /// Errors so far.
    pub fn count(&self) -> usize {
        self.errors.len()
    }

    pub fn finish(self) -> Result<(), Invalid> {
        if self.errors.is_empty() {
            Ok(())
        } else {
            Err(Invalid(self.errors))
        }
    }
}

/// A number as a message shows it: short (`1e308`, not 309 digits).
pub(crate) fn show(v: f64) -> String {
    if v.is_nan() {
        "NaN".to_string()
    } else if v != 0.0 && v.is_finite() && !(1e-4..1e7).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A range's bound as a message shows it: `1e6`, not `1000000`.
fn show_bound(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// `text` cut to at most `max` characters (with how much was cut).
pub fn clip(text: &str, max: usize) -> String {
    let n = text.chars().count();
    if n <= max {
        return text.to_string();
    }
    let kept: String = text.chars().take(max).collect();
    format!("{kept}... ({} more characters)", n - max)
}

/// A parse error's message with every line cut to [`ECHO_MAX`] characters, at most
/// 20 lines (TOML errors quote the offending line, which may be huge).
pub(super) fn clip_message(message: &str) -> String {
    let mut lines: Vec<String> = message
        .lines()
        .take(20)
        .map(|l| clip(l, ECHO_MAX))
        .collect();
    if message.lines().count() > 20 {
        lines.push("...".into());
    }
    lines.join("\n")
}
