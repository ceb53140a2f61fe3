//! Writing a log in the format [`super::LogReader`] reads.

use crate::files::{write_atomic, FileError, Overwrite};
use std::io::{self, Write};
use std::path::Path;

/// The columns of a log: time, inputs, outputs, then extra columns (true states, …) that
/// an estimator ignores.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogHeader {
    /// Name of the time column (`t`).
    pub time: String,
    /// The model's inputs, in order.
    pub inputs: Vec<String>,
    /// The model's outputs, in order.
    pub outputs: Vec<String>,
    /// Further columns, e.g. `x1_true`.
    pub extra: Vec<String>,
}

impl LogHeader {
    /// Time `t`, the given inputs and outputs, no extra column.
    pub fn new(inputs: &[&str], outputs: &[&str]) -> Self {
        LogHeader {
            time: "t".into(),
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            outputs: outputs.iter().map(|s| s.to_string()).collect(),
            extra: Vec::new(),
        }
    }

    /// Adds extra columns after the outputs.
    pub fn with_extra(mut self, extra: &[&str]) -> Self {
        self.extra.extend(extra.iter().map(|s| s.to_string()));
        self
    }

    /// Renames the time column.
    pub fn with_time(mut self, name: &str) -> Self {
        self.time = name.into();
        self
    }
}

/// A streaming CSV writer of `t, u…, y…, extra…` rows, comma-delimited, numbers in the
/// shortest form that reads back to the same `f64`.
///
/// Write to a file through [`write_log`] (atomic: the file appears whole or not at all),
/// or to any [`Write`] (e.g. inside [`crate::files::OutputSet::write`]).
pub struct LogWriter<W: Write> {
    w: W,
    widths: [usize; 3],
    buf: zmij::Buffer,
    rows: u64,
}

impl<W: Write> std::fmt::Debug for LogWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogWriter")
            .field("widths", &self.widths)
            .field("rows", &self.rows)
            .finish_non_exhaustive()
    }
}

impl<W: Write> LogWriter<W> {
    /// Writes the header line and returns the writer.
    pub fn new(mut w: W, header: &LogHeader) -> io::Result<Self> {
        let names = std::iter::once(&header.time)
            .chain(&header.inputs)
            .chain(&header.outputs)
            .chain(&header.extra);
        for (i, c) in names.enumerate() {
            if i > 0 {
                w.write_all(b",")?;
            }
            w.write_all(crate::escape::csv_field(c).as_bytes())?;
        }
        w.write_all(b"\n")?;
        Ok(LogWriter {
            w,
            widths: [
                header.inputs.len(),
                header.outputs.len(),
                header.extra.len(),
            ],
            buf: zmij::Buffer::new(),
            rows: 0,
        })
    }

    /// Writes one row. The slices must have the header's lengths (an
    /// [`io::ErrorKind::InvalidInput`] error otherwise). A non-finite value is written as
    /// `NaN`, `inf` or `-inf` (which the reader rejects in a needed column).
    pub fn row(&mut self, t: f64, u: &[f64], y: &[f64], extra: &[f64]) -> io::Result<()> {
        if [u.len(), y.len(), extra.len()] != self.widths {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "a log row has {} inputs, {} outputs and {} extra values; the header has {}, {} and {}",
                    u.len(),
                    y.len(),
                    extra.len(),
                    self.widths[0],
                    self.widths[1],
                    self.widths[2]
                ),
            ));
        }
        self.number(t)?;
        for &v in u.iter().chain(y).chain(extra) {
            self.w.write_all(b",")?;
            self.number(v)?;
        }
        self.w.write_all(b"\n")?;
        self.rows += 1;
        Ok(())
    }

    fn number(&mut self, v: f64) -> io::Result<()> {
        let s = if v.is_nan() {
            "NaN"
        } else if v.is_infinite() {
            if v > 0.0 {
                "inf"
            } else {
                "-inf"
            }
        } else {
            let s = self.buf.format(v);
            s.strip_suffix(".0").unwrap_or(s)
        };
        self.w.write_all(s.as_bytes())
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.w.flush()?;
        Ok(self.w)
    }
}

/// Writes a log file atomically ([`crate::files::write_atomic`]): `fill` writes the rows
/// into the [`LogWriter`] as they are produced (streaming); if it fails, or the disk is
/// full, `path` is left as it was.
///
/// ```no_run
/// use gpebo::data::{write_log, LogHeader};
/// use gpebo::files::Overwrite;
/// let header = LogHeader::new(&["u"], &["y"]);
/// write_log("log.csv".as_ref(), Overwrite::Replace, &header, |w| {
///     for k in 0..100 {
///         let t = 0.01 * k as f64;
///         w.row(t, &[1.0], &[t.sin()], &[])?;
///     }
///     Ok(())
/// })?;
/// # Ok::<(), gpebo::files::FileError>(())
/// ```
pub fn write_log(
    path: &Path,
    overwrite: Overwrite,
    header: &LogHeader,
    fill: impl FnOnce(&mut LogWriter<&mut dyn Write>) -> io::Result<()>,
) -> Result<(), FileError> {
    write_atomic(path, overwrite, |w| {
        let mut lw = LogWriter::new(w, header)?;
        fill(&mut lw)?;
        lw.finish().map(drop)
    })
}
