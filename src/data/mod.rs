//! Logged data: a CSV of `t, u…, y…` read as a stream ([`LogReader`]), written in the same
//! format ([`LogWriter`]), and held between samples ([`Interp`], [`Segment`]).
//!
//! # The format
//!
//! * A header line naming the columns, then one row per sample. Blank lines and lines whose
//!   first non-blank character is `#` are skipped anywhere. A UTF-8 byte-order mark is
//!   accepted.
//! * The delimiter is `,`, `;` or a tab: given in [`LogSpec::delimiter`], or detected from
//!   the header line (the one of the three that occurs most often; `,` when none does).
//! * Cells may be quoted (`"a;b"`, `""` for a quote inside), within one line.
//! * A time column ([`LogSpec::time`], `t` by default) and one column per model input and
//!   output, matched by name, or renamed with [`LogSpec::map`]; every other column is
//!   ignored and listed once ([`LogReader::ignored`]).
//! * Every needed cell is a finite number (`1.5`, `-2e-3`; not `1,5`, `NaN`, `inf`), time
//!   increases strictly, and no step between two rows is more than
//!   [`LogSpec::gap_factor`] (10) times the median step unless [`LogSpec::allow_gaps`].
//!   Sampling may be irregular.
//!
//! # Bounded memory
//!
//! The reader never holds more than one line ([`MAX_LINE_BYTES`] at most) and a fixed-size
//! histogram of the time steps (64 KiB), whatever the length of the log. The median step is
//! only known at the end of the stream, so the gap check is made there: the stream's end
//! ([`LogReader::next_into`] returning `Ok(None)`, or [`LogReader::finish`]) reports the
//! largest gap if it is too large. A consumer writes its results only after the end (as the
//! CLI's atomic output does), so "nothing written" holds for this error too. The median is
//! computed from the histogram: bins of 1/32 octave, each remembering the mean of its
//! steps, so a regularly sampled log (with jitter) gets its median to a fraction of a
//! percent and any log to within 3 % — ample for a factor of 10. The alternative, a first
//! pass over the file, would have failed on a pipe and doubled the reading time.
//!
//! # Errors
//!
//! Every problem is an [`InputError`](crate::diagnostics::InputError) located by file,
//! line and column, quoting the offending text. The error's source text is the offending
//! line alone (the file is not kept in memory): its `line` and `column` are those of the
//! file.
//!
//! # Example
//!
//! ```
//! use gpebo::data::{Interp, LogHeader, LogReader, LogSpec, LogWriter, Segment};
//!
//! // Write a log (to memory here; `write_log` writes a file atomically).
//! let header = LogHeader::new(&["u"], &["y"]).with_extra(&["x1_true"]);
//! let mut w = LogWriter::new(Vec::new(), &header)?;
//! for k in 0..4 {
//!     let t = 0.1 * k as f64;
//!     w.row(t, &[1.0], &[t * t], &[0.5])?;
//! }
//! let bytes = w.finish()?;
//!
//! // Read it back, one sample at a time, allocation-free.
//! let spec = LogSpec::default();
//! let mut r = LogReader::from_reader("log.csv", &bytes[..], &spec, &["u"], &["y"])?;
//! assert_eq!(r.ignored(), ["x1_true"]);
//! let (mut u, mut y) = ([0.0], [0.0]);
//! let (mut u1, mut y1) = ([0.0], [0.0]);
//! let t0 = r.next_into(&mut u, &mut y)?.unwrap();
//! let t1 = r.next_into(&mut u1, &mut y1)?.unwrap();
//!
//! // Between the two samples: held (the default) or interpolated.
//! let seg = Segment::new(Interp::Linear, t0, &u, &y, t1, &u1, &y1);
//! let mut y_mid = [0.0];
//! seg.y_at(0.05, &mut y_mid);
//! assert!((y_mid[0] - 0.005).abs() < 1e-15);
//! while r.next_into(&mut u, &mut y)?.is_some() {}
//! assert_eq!(r.summary().rows, 4);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod hold;
mod reader;
mod writer;

pub use hold::{Interp, ParseInterpError, Segment};
pub use reader::{LogReader, LogSummary};
pub use writer::{write_log, LogHeader, LogWriter};

/// The longest line accepted, in bytes (1 MiB: tens of thousands of columns). A longer line
/// is an error rather than a reason to hold an unbounded amount of memory.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// The delimiters a log may use.
pub const DELIMITERS: [u8; 3] = [b',', b';', b'\t'];

/// How to read a log: the time column's name, the delimiter, renames and the gap check.
///
/// Build it from [`LogSpec::default`] and the `with_…` methods (the struct is
/// `#[non_exhaustive]`, so new options can be added without breaking callers):
///
/// ```
/// let spec = gpebo::data::LogSpec::default()
///     .with_time("time")
///     .with_delimiter(b';')
///     .with_map("y", "coil_current")
///     .with_allow_gaps(true);
/// assert_eq!(spec.map, [("y".to_string(), "coil_current".to_string())]);
/// ```
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct LogSpec {
    /// Name of the time column. Default `t`.
    pub time: String,
    /// The delimiter (`,`, `;` or tab); `None` (the default) detects it from the header.
    pub delimiter: Option<u8>,
    /// Renames, `(model name, column name)`: `("y", "coil_current")` reads the model's `y`
    /// from the column `coil_current`. Default: none (each signal is its own column).
    pub map: Vec<(String, String)>,
    /// Accept steps larger than `gap_factor` times the median step. Default `false`.
    pub allow_gaps: bool,
    /// A step larger than this many median steps is a gap. Default `10`.
    pub gap_factor: f64,
}

impl Default for LogSpec {
    fn default() -> Self {
        LogSpec {
            time: "t".into(),
            delimiter: None,
            map: Vec::new(),
            allow_gaps: false,
            gap_factor: 10.0,
        }
    }
}

impl LogSpec {
    /// Sets the time column's name.
    pub fn with_time(mut self, name: impl Into<String>) -> Self {
        self.time = name.into();
        self
    }

    /// Sets the delimiter (instead of detecting it).
    pub fn with_delimiter(mut self, delimiter: u8) -> Self {
        self.delimiter = Some(delimiter);
        self
    }

    /// Adds a rename: the model's `signal` is read from column `column`.
    pub fn with_map(mut self, signal: impl Into<String>, column: impl Into<String>) -> Self {
        self.map.push((signal.into(), column.into()));
        self
    }

    /// Accepts (or not) gaps in the sampling.
    pub fn with_allow_gaps(mut self, allow: bool) -> Self {
        self.allow_gaps = allow;
        self
    }

    /// Sets how many median steps make a gap.
    pub fn with_gap_factor(mut self, factor: f64) -> Self {
        self.gap_factor = factor;
        self
    }
}
