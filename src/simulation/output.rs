//! Files of a run: `simulation.csv`, `summary.json` and the figures `states`, `theta_error`,
//! `state_error` (PNG and SVG); a failed run writes only `failure.json` and
//! `failed-samples.csv`. The files of a run are one [`OutputSet`]: put in place together, so
//! a folder never holds files of two runs. The data is written first; a figure that cannot
//! be drawn (too many panels) is skipped with a note and never costs the data.

use super::run::Recorder;
use super::summary::Summary;
use super::Columns;
use crate::files::{FileError, OutputSet, SetError, SetKind};
use std::io::Write;
use std::path::PathBuf;

/// Files a successful run writes.
pub const RESULT_FILES: [&str; 8] = [
    "simulation.csv",
    "summary.json",
    "states.png",
    "states.svg",
    "theta_error.png",
    "theta_error.svg",
    "state_error.png",
    "state_error.svg",
];
/// Files a failed run writes.
pub const FAILURE_FILES: [&str; 2] = ["failure.json", "failed-samples.csv"];

/// Every file of a `simulate` run, good or failed: the set replaced as a whole.
pub const SIMULATE_SET: SetKind = SetKind {
    own: &[
        "simulation.csv",
        "summary.json",
        "states.png",
        "states.svg",
        "theta_error.png",
        "theta_error.svg",
        "state_error.png",
        "state_error.svg",
        "failure.json",
        "failed-samples.csv",
    ],
};

/// Writing the outputs failed.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The folder, the lock, or writing a file.
    #[error(transparent)]
    Set(#[from] SetError),
    /// I/O on one file.
    #[error(transparent)]
    File(#[from] FileError),
}

impl OutputError {
    /// Known before any work: exit code 2.
    pub fn is_usage(&self) -> bool {
        matches!(self, OutputError::Set(e) if e.is_usage())
    }
}

/// What a run wrote, and what it skipped with the reason (a figure that does not fit).
#[derive(Debug, Default)]
pub struct Written {
    /// The files, at their final paths.
    pub files: Vec<PathBuf>,
    /// One line per figure skipped.
    pub notes: Vec<String>,
}

/// Writes the samples as CSV: a header, one row per sample, numbers in the shortest form
/// that reads back to the same `f64` (with an exponent where that is shorter), streamed.
pub fn write_csv(w: &mut dyn Write, columns: &[String], rec: &Recorder) -> std::io::Result<()> {
    for (i, c) in columns.iter().enumerate() {
        if i > 0 {
            w.write_all(b",")?;
        }
        w.write_all(crate::escape::csv_field(c).as_bytes())?;
    }
    w.write_all(b"\n")?;
    let mut buf = zmij::Buffer::new();
    for row in rec.data.chunks(rec.width.max(1)) {
        for (i, v) in row.iter().enumerate() {
            if i > 0 {
                w.write_all(b",")?;
            }
            w.write_all(number(&mut buf, *v).as_bytes())?;
        }
        w.write_all(b"\n")?;
    }
    Ok(())
}

/// `1` rather than `1.0` (as the CSV always had), `1e-304` rather than 322 digits.
fn number(buf: &mut zmij::Buffer, v: f64) -> &str {
    let s = buf.format(v);
    s.strip_suffix(".0").unwrap_or(s)
}

/// A number for a CSV file: the shortest text that reads back to the same `f64`.
pub(crate) fn csv_number(v: f64) -> String {
    number(&mut zmij::Buffer::new(), v).to_string()
}

/// The samples as CSV text (tests; files are written by [`write_csv`]).
pub fn csv(columns: &[String], rec: &Recorder) -> String {
    let mut out = Vec::new();
    let _ = write_csv(&mut out, columns, rec);
    String::from_utf8(out).unwrap_or_default()
}

fn json(w: &mut dyn Write, summary: &Summary) -> std::io::Result<()> {
    serde_json::to_writer_pretty(&mut *w, summary)?;
    w.write_all(b"\n")
}

#[cfg(feature = "plot")]
fn subscript(s: &str) -> String {
    s.chars()
        .map(|c| match c {
            '0'..='9' => char::from_u32(0x2080 + c as u32 - '0' as u32).unwrap_or(c),
            _ => c,
        })
        .collect()
}

/// `x1` → `x₁`, with a combining mark (`x̃₁`, `x̂₁`) when given.
#[cfg(feature = "plot")]
pub(super) fn pretty(name: &str, mark: Option<char>) -> String {
    let split = name
        .find(|c: char| c.is_ascii_digit())
        .unwrap_or(name.len());
    let (base, digits) = name.split_at(split);
    let mut s = String::from(base);
    if let Some(m) = mark {
        s.push(m);
    }
    s + &subscript(digits)
}

/// Most panels of one figure: more would exceed the largest figure side.
pub const MAX_PANELS: usize = 60;

/// Writes the result files of a successful run into `set` (committed by the caller).
#[allow(clippy::too_many_arguments)]
pub fn write_results(
    set: &OutputSet,
    columns: &Columns,
    rec: &Recorder,
    summary: &Summary,
    plots: bool,
) -> Result<Written, OutputError> {
    let mut written = Written::default();
    // The data first: a figure never costs it.
    written
        .files
        .push(set.write("simulation.csv", |w| write_csv(w, columns.names(), rec))?);
    written
        .files
        .push(set.write("summary.json", |w| json(w, summary))?);
    if plots {
        #[cfg(feature = "plot")]
        super::figures::figures(set, columns, rec, summary, &mut written)?;
        #[cfg(not(feature = "plot"))]
        written
            .notes
            .push("figures skipped: this build of gpebo has no `plot` feature".to_string());
    }
    Ok(written)
}

/// Writes the files of a failed run into `set`; committed, they replace every file of the
/// earlier run, so nothing there looks like a good result.
pub fn write_failure(
    set: &OutputSet,
    columns: &[String],
    rec: &Recorder,
    summary: &Summary,
) -> Result<Written, OutputError> {
    let a = set.write("failed-samples.csv", |w| write_csv(w, columns, rec))?;
    let b = set.write("failure.json", |w| json(w, summary))?;
    Ok(Written {
        files: vec![a, b],
        notes: Vec::new(),
    })
}
