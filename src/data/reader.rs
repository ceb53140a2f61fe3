//! The streaming reader of a log (see the module documentation of [`crate::data`]).

use super::{LogSpec, DELIMITERS, MAX_LINE_BYTES};
use crate::diagnostics::InputError;
use crate::escape::num;
use crate::expr::parse::suggest;
use std::borrow::Cow;
use std::fs::File;
use std::io::{self, BufRead, BufReader, Read};
use std::ops::Range;
use std::path::Path;
use std::sync::Arc;

/// What a column of the file is to the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Time,
    Input(usize),
    Output(usize),
    Ignored,
}

/// Where the reader is.
#[derive(Debug)]
enum State {
    /// The first data row has been read (by `open`) and not handed out yet.
    Pending,
    Reading,
    Done,
    Failed(InputError),
}

/// What a whole log held, known at its end ([`LogReader::summary`]).
#[derive(Debug, Clone, PartialEq)]
pub struct LogSummary {
    /// Data rows read.
    pub rows: u64,
    /// Time of the first row.
    pub t_first: f64,
    /// Time of the last row read.
    pub t_last: f64,
    /// The median step (from the step histogram, see [`crate::data`]); `None` with one row.
    pub median_step: Option<f64>,
    /// The largest step and the 1-based line of the row it ends on.
    pub max_step: Option<(f64, usize)>,
}

/// A streaming reader of a log of `t, u…, y…` (see [`crate::data`] for the format): one
/// line in memory at a time, allocation-free per row.
#[derive(Debug)]
pub struct LogReader<R: Read = File> {
    path: String,
    src: BufReader<R>,
    /// The current line, without its line break.
    text: String,
    /// 1-based number of the line in `buf`.
    line: usize,
    delim: u8,
    roles: Vec<Role>,
    columns: Vec<String>,
    ignored: Vec<String>,
    /// What each model signal is read from: `[time, inputs…, outputs…]` → column index.
    sources: Vec<usize>,
    ni: usize,
    no: usize,
    header_line: usize,
    /// The header line's text.
    header_text: String,
    /// The values of the current row: `[t, u…, y…]`.
    row: Vec<f64>,
    state: State,
    rows: u64,
    t_first: f64,
    prev_t: f64,
    prev_line: usize,
    steps: Steps,
    allow_gaps: bool,
    gap_factor: f64,
}

impl LogReader<File> {
    /// Opens the log at `path` for a model with these inputs and outputs, reads its header
    /// and its first data row (so an empty file, a missing column or a bad first row fails
    /// here, before any work).
    ///
    /// The file is opened as every input of gpebo is (non-blocking, so a FIFO without a
    /// writer reads as empty instead of hanging; a folder is refused) but streamed, not
    /// read whole.
    pub fn open(
        path: &Path,
        spec: &LogSpec,
        inputs: &[&str],
        outputs: &[&str],
    ) -> Result<Self, InputError> {
        let shown = path.display().to_string();
        let file = open_input(path).map_err(|e| InputError::file(&shown, e))?;
        Self::from_reader(&shown, file, spec, inputs, outputs)
    }
}

/// Opens an input file without blocking on a FIFO (as [`crate::files::read_bounded`]
/// does), for streaming.
fn open_input(path: &Path) -> Result<File, String> {
    use crate::files::describe;
    let mut opts = std::fs::OpenOptions::new();
    opts.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.custom_flags(rustix::fs::OFlags::NONBLOCK.bits() as i32);
    }
    let cannot = |e: io::Error| format!("cannot read: {}", describe(&e));
    let file = opts.open(path).map_err(cannot)?;
    let meta = file.metadata().map_err(cannot)?;
    if meta.is_dir() {
        return Err("is a folder, not a file".into());
    }
    #[cfg(unix)]
    if !meta.is_file() {
        // A pipe or device: wait for a slow writer (a FIFO without one has read as empty).
        let flags = rustix::fs::fcntl_getfl(&file).map_err(|e| cannot(e.into()))?;
        rustix::fs::fcntl_setfl(&file, flags - rustix::fs::OFlags::NONBLOCK)
            .map_err(|e| cannot(e.into()))?;
    }
    Ok(file)
}

impl<R: Read> LogReader<R> {
    /// As [`LogReader::open`], from any reader; `name` is the file name used in errors.
    pub fn from_reader(
        name: &str,
        reader: R,
        spec: &LogSpec,
        inputs: &[&str],
        outputs: &[&str],
    ) -> Result<Self, InputError> {
        if let Some(d) = spec.delimiter {
            if !DELIMITERS.contains(&d) {
                return Err(InputError::file(
                    name,
                    format!(
                        "the delimiter `{}` is not one gpebo reads",
                        (d as char).escape_default()
                    ),
                )
                .with_help("use `,`, `;` or a tab (`\\t`), or let gpebo detect it"));
            }
        }
        if spec.gap_factor.is_nan() || spec.gap_factor <= 1.0 || spec.gap_factor.is_infinite() {
            return Err(InputError::file(
                name,
                format!(
                    "the gap factor must be a number above 1, not {}",
                    spec.gap_factor
                ),
            ));
        }
        let mut r = LogReader {
            path: name.to_string(),
            src: BufReader::with_capacity(1 << 16, reader),
            text: String::new(),
            line: 0,
            delim: b',',
            roles: Vec::new(),
            columns: Vec::new(),
            ignored: Vec::new(),
            sources: Vec::new(),
            ni: inputs.len(),
            no: outputs.len(),
            header_line: 0,
            header_text: String::new(),
            row: vec![0.0; 1 + inputs.len() + outputs.len()],
            state: State::Reading,
            rows: 0,
            t_first: f64::NAN,
            prev_t: f64::NAN,
            prev_line: 0,
            steps: Steps::new(),
            allow_gaps: spec.allow_gaps,
            gap_factor: spec.gap_factor,
        };
        if !r.next_content_line()? {
            return Err(InputError::file(name, "the file is empty (no header line)").with_help(
                "a log starts with a header naming its columns, e.g. `t,u,y`, then one row per sample",
            ));
        }
        r.header(spec, inputs, outputs)?;
        if !r.read_row()? {
            let text = r.header_text.clone();
            return Err(at(
                &r.path,
                &text,
                r.header_line,
                0..text.len(),
                "the log has a header but no data rows",
            )
            .with_label("no row after this header")
            .with_help("a log holds one row per sample after the header"));
        }
        r.state = State::Pending;
        Ok(r)
    }

    /// Reads the next sample into `u` (the inputs, in the order given to `open`) and `y`
    /// (the outputs) and returns its time; `Ok(None)` at the end of the log, after the gap
    /// check. After an error every further call returns the same error.
    ///
    /// # Panics
    ///
    /// If `u` or `y` does not have the length of the inputs or outputs given to `open`.
    pub fn next_into(&mut self, u: &mut [f64], y: &mut [f64]) -> Result<Option<f64>, InputError> {
        assert_eq!(
            u.len(),
            self.ni,
            "LogReader::next_into: u has the wrong length"
        );
        assert_eq!(
            y.len(),
            self.no,
            "LogReader::next_into: y has the wrong length"
        );
        match &self.state {
            State::Pending => self.state = State::Reading,
            State::Reading => match self.read_row() {
                Ok(true) => {}
                Ok(false) => {
                    let end = self.end();
                    self.state = match &end {
                        Ok(()) => State::Done,
                        Err(e) => State::Failed(e.clone()),
                    };
                    end?;
                    return Ok(None);
                }
                Err(e) => {
                    self.state = State::Failed(e.clone());
                    return Err(e);
                }
            },
            State::Done => return Ok(None),
            State::Failed(e) => return Err(e.clone()),
        }
        u.copy_from_slice(&self.row[1..1 + self.ni]);
        y.copy_from_slice(&self.row[1 + self.ni..]);
        Ok(Some(self.row[0]))
    }

    /// Reads (and checks) the rest of the log and returns its summary: for a consumer that
    /// stops early but wants the whole file validated.
    pub fn finish(&mut self) -> Result<LogSummary, InputError> {
        let (mut u, mut y) = (vec![0.0; self.ni], vec![0.0; self.no]);
        while self.next_into(&mut u, &mut y)?.is_some() {}
        Ok(self.summary())
    }

    /// What was read so far (the whole log once the end has been reached).
    pub fn summary(&self) -> LogSummary {
        LogSummary {
            rows: self.rows,
            t_first: self.t_first,
            t_last: self.prev_t,
            median_step: self.steps.median(),
            max_step: (self.steps.n > 0).then_some((self.steps.max, self.steps.max_line)),
        }
    }

    /// The file's columns that the model does not use, in file order, each once.
    pub fn ignored(&self) -> &[String] {
        &self.ignored
    }

    /// The header's column names, in file order.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// The delimiter in use (given or detected).
    pub fn delimiter(&self) -> u8 {
        self.delim
    }

    /// The file name used in errors.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The 1-based line of the last row read.
    pub fn line(&self) -> usize {
        self.line
    }

    // -----------------------------------------------------------------------------------

    /// Reads the next line into `text` (without its line break); `false` at the end. The
    /// line's buffer is reused from line to line (no allocation once it is large enough).
    fn read_line(&mut self) -> Result<bool, InputError> {
        let mut buf = std::mem::take(&mut self.text).into_bytes();
        buf.clear();
        let mut any = false;
        loop {
            let chunk = match self.src.fill_buf() {
                Ok(c) => c,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    return Err(InputError::file(
                        &self.path,
                        format!(
                            "cannot read line {}: {}",
                            self.line + 1,
                            crate::files::describe(&e)
                        ),
                    ))
                }
            };
            if chunk.is_empty() {
                break;
            }
            any = true;
            let (take, newline) = match chunk.iter().position(|&b| b == b'\n') {
                Some(i) => (i, true),
                None => (chunk.len(), false),
            };
            if buf.len() + take > MAX_LINE_BYTES {
                let line = self.line + 1;
                let shown = buf.len().min(200);
                let mut text = String::from_utf8_lossy(&buf[..shown]).into_owned();
                text.push('…');
                return Err(at(
                    &self.path,
                    &text,
                    line,
                    0..0,
                    format!("line {line} is longer than {MAX_LINE_BYTES} bytes"),
                )
                .with_help("is this a log of one sample per line? a binary file?"));
            }
            buf.extend_from_slice(&chunk[..take]);
            self.src.consume(take + usize::from(newline));
            if newline {
                break;
            }
        }
        if !any {
            return Ok(false);
        }
        self.line += 1;
        if buf.last() == Some(&b'\r') {
            buf.pop();
        }
        if self.line == 1 && buf.starts_with(b"\xEF\xBB\xBF") {
            buf.drain(..3);
        }
        match String::from_utf8(buf) {
            Ok(text) => {
                self.text = text;
                Ok(true)
            }
            Err(e) => {
                let good = e.utf8_error().valid_up_to();
                // The lossy text has the same bytes up to the first bad one.
                let text = String::from_utf8_lossy(e.as_bytes()).into_owned();
                Err(at(
                    &self.path,
                    &text,
                    self.line,
                    good..good + 1,
                    format!(
                        "line {} is not UTF-8 text (invalid byte at column {})",
                        self.line,
                        good + 1
                    ),
                )
                .with_help("a log is a text file; is this the right file?"))
            }
        }
    }

    /// Reads the next line that is neither blank nor a `#` comment.
    fn next_content_line(&mut self) -> Result<bool, InputError> {
        while self.read_line()? {
            let first = self.text.bytes().find(|b| !b.is_ascii_whitespace());
            if first.is_some_and(|b| b != b'#') {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// The current line.
    fn text(&self) -> &str {
        &self.text
    }

    fn err(&self, span: Range<usize>, message: impl Into<String>) -> InputError {
        at(&self.path, self.text(), self.line, span, message)
    }

    fn header(
        &mut self,
        spec: &LogSpec,
        inputs: &[&str],
        outputs: &[&str],
    ) -> Result<(), InputError> {
        self.header_line = self.line;
        self.header_text = self.text().to_string();
        self.delim = spec
            .delimiter
            .unwrap_or_else(|| detect(self.text.as_bytes()));
        let mut names: Vec<(String, Range<usize>)> = Vec::new();
        {
            let text = self.text();
            let mut pos = Some(0);
            while let Some(p) = pos {
                let f = field(text.as_bytes(), p, self.delim)
                    .map_err(|(span, msg)| self.err(span, msg))?;
                names.push((f.value(text).into_owned(), f.span.clone()));
                pos = f.next;
            }
        }
        self.columns = names.iter().map(|(n, _)| n.clone()).collect();
        // The model's names must be distinct from each other and from the time column.
        let signals: Vec<(&str, &str)> = inputs
            .iter()
            .map(|n| (*n, "input"))
            .chain(outputs.iter().map(|n| (*n, "output")))
            .collect();
        for (i, (a, _)) in signals.iter().enumerate() {
            if signals[..i].iter().any(|(b, _)| a == b) || *a == spec.time {
                return Err(InputError::file(
                    &self.path,
                    format!(
                        "the model's signal `{a}` is named twice (or is the time column's name)"
                    ),
                ));
            }
        }
        // Renames: each key a model signal, once.
        for (i, (key, col)) in spec.map.iter().enumerate() {
            if !signals.iter().any(|(n, _)| n == key) {
                let known: Vec<&str> = signals.iter().map(|(n, _)| *n).collect();
                let help = match suggest(key, known.iter().copied()) {
                    Some(s) => format!(
                        "did you mean `{s}`? the model's inputs and outputs are {}",
                        known.join(", ")
                    ),
                    None if key == &spec.time => {
                        "the time column is chosen with --time, not --map".into()
                    }
                    None => format!("the model's inputs and outputs are {}", known.join(", ")),
                };
                return Err(InputError::file(
                    &self.path,
                    format!("`--map {key}={col}`: the model has no input or output `{key}`"),
                )
                .with_help(help));
            }
            if spec.map[..i].iter().any(|(k, _)| k == key) {
                return Err(InputError::file(
                    &self.path,
                    format!("`--map {key}=…` is given twice"),
                ));
            }
        }
        let wanted: Vec<(String, String)> =
            std::iter::once((spec.time.clone(), "time".to_string()))
                .chain(signals.iter().map(|(n, kind)| {
                    let col = spec
                        .map
                        .iter()
                        .find(|(k, _)| k == n)
                        .map_or(n.to_string(), |(_, c)| c.clone());
                    (col, format!("{kind} `{n}`"))
                }))
                .collect();
        self.roles = vec![Role::Ignored; names.len()];
        self.sources.clear();
        for (k, (col, what)) in wanted.iter().enumerate() {
            let mut found = names.iter().enumerate().filter(|(_, (n, _))| n == col);
            let Some((j, _)) = found.next() else {
                let cols: Vec<&str> = wanted.iter().map(|(c, _)| c.as_str()).collect();
                return Err(self.missing(k, col, what, spec, &names, &cols));
            };
            if let Some((j2, (_, span))) = found.next() {
                return Err(self
                    .err(
                        span.clone(),
                        format!(
                            "the column `{col}` appears twice in the header (columns {} and {})",
                            j + 1,
                            j2 + 1
                        ),
                    )
                    .with_help("rename one of them in the file, or read the other with --map"));
            }
            let role = match k {
                0 => Role::Time,
                k if k <= inputs.len() => Role::Input(k - 1),
                k => Role::Output(k - 1 - inputs.len()),
            };
            if self.roles[j] == Role::Ignored {
                self.roles[j] = role;
            }
            self.sources.push(j);
        }
        self.ignored.clear();
        for (j, (n, _)) in names.iter().enumerate() {
            if self.roles[j] == Role::Ignored && !n.is_empty() && !self.ignored.contains(n) {
                self.ignored.push(n.clone());
            }
        }
        Ok(())
    }

    fn missing(
        &self,
        k: usize,
        col: &str,
        what: &str,
        spec: &LogSpec,
        names: &[(String, Range<usize>)],
        wanted: &[&str],
    ) -> InputError {
        let list: Vec<&str> = names.iter().map(|(n, _)| n.as_str()).collect();
        // Suggest among the columns no other signal reads, a difference of case first.
        let free: Vec<&str> = list
            .iter()
            .copied()
            .filter(|n| !wanted.iter().any(|w| w == n))
            .collect();
        let close = free
            .iter()
            .copied()
            .find(|n| n.eq_ignore_ascii_case(col))
            .or_else(|| suggest(col, free.iter().copied()));
        let mapped = spec.map.iter().find(|(_, c)| c == col && k > 0);
        let message = match (k, mapped) {
            (0, _) if spec.time == "t" => format!("no time column `{col}` in the header"),
            (0, _) => format!("no time column `{col}` (from --time) in the header"),
            (_, Some((key, _))) => {
                format!("no column `{col}` in the header (for the model's {what}, renamed by `--map {key}={col}`)")
            }
            _ => format!("no column `{col}` in the header (for the model's {what})"),
        };
        let shown = crate::escape::shorten(&list.join(", "), 200).into_owned();
        let help = match close {
            Some(s) if k == 0 => {
                format!("did you mean `{s}`? (--time {s}) the columns are {shown}")
            }
            Some(s) => {
                let signal = what.split('`').nth(1).unwrap_or(col);
                format!("did you mean `{s}`? (--map {signal}={s}) the columns are {shown}")
            }
            None if k == 0 => format!("name the time column with --time; the columns are {shown}"),
            None => format!("rename a column with --map NAME=COLUMN; the columns are {shown}"),
        };
        let text = self.text();
        self.err(0..text.len(), message)
            .with_label("this header")
            .with_help(help)
    }

    /// Reads the next data row into `self.row`; `false` at the end of the file.
    fn read_row(&mut self) -> Result<bool, InputError> {
        if !self.next_content_line()? {
            return Ok(false);
        }
        let width = self.roles.len();
        // The common case in one scan: every field well formed, as many as the header's,
        // every needed cell a finite number. Anything else falls through to the two scans
        // below, which find the first problem in the order a person reads it.
        {
            let mut pos = Some(0);
            let mut j = 0;
            let mut t_span = 0..0;
            let mut ok = true;
            while let Some(p) = pos {
                if j == width {
                    ok = false;
                    break;
                }
                let Ok(f) = field(self.text.as_bytes(), p, self.delim) else {
                    ok = false;
                    break;
                };
                let role = self.roles[j];
                if role != Role::Ignored {
                    let Ok(v) = self.cell(&f, j) else {
                        ok = false;
                        break;
                    };
                    self.store(j, v);
                    if role == Role::Time {
                        t_span = f.span.clone();
                    }
                }
                pos = f.next;
                j += 1;
            }
            if ok && j == width {
                self.step(t_span)?;
                return Ok(true);
            }
        }
        // First the shape of the row (quotes and the number of fields), then its cells: a
        // row cut by another delimiter is a wrong number of fields, not a bad number.
        let mut pos = Some(0);
        let mut j = 0;
        let mut extra_from = None;
        while let Some(p) = pos {
            let f = field(self.text.as_bytes(), p, self.delim)
                .map_err(|(span, msg)| self.err(span, msg))?;
            if j == width {
                extra_from = Some(f.span.start);
            }
            pos = f.next;
            j += 1;
        }
        let len = self.text.len();
        if let Some(start) = extra_from {
            return Err(self
                .err(
                    start..len,
                    format!(
                        "the row has {j} field{}; the header has {width}",
                        if j == 1 { "" } else { "s" }
                    ),
                )
                .with_label("extra fields")
                .with_help(self.delimiter_help()));
        }
        if j < width {
            let missing: Vec<&str> = self.columns[j..]
                .iter()
                .take(5)
                .map(|s| s.as_str())
                .collect();
            return Err(self
                .err(
                    len..len,
                    format!(
                        "the row has {j} field{}; the header has {width} (missing: {}{})",
                        if j == 1 { "" } else { "s" },
                        missing.join(", "),
                        if width - j > 5 { ", …" } else { "" }
                    ),
                )
                .with_label("the row ends here")
                .with_help(self.delimiter_help()));
        }
        let mut pos = Some(0);
        let mut j = 0;
        let mut t_span = 0..0;
        while let Some(p) = pos {
            let f = field(self.text.as_bytes(), p, self.delim)
                .map_err(|(span, msg)| self.err(span, msg))?;
            let role = self.roles[j];
            if role != Role::Ignored {
                let v = self.cell(&f, j)?;
                self.store(j, v);
                if role == Role::Time {
                    t_span = f.span.clone();
                }
            }
            pos = f.next;
            j += 1;
        }
        self.step(t_span)?;
        Ok(true)
    }

    fn delimiter_help(&self) -> String {
        let d = match self.delim {
            b'\t' => "tab".to_string(),
            d => format!("`{}`", d as char),
        };
        format!("every row has one value per header column, separated by {d}")
    }

    /// Stores a value read from column `j` into every signal that reads that column.
    fn store(&mut self, j: usize, v: f64) {
        for (k, &src) in self.sources.iter().enumerate() {
            if src == j {
                self.row[k] = v;
            }
        }
    }

    /// Parses one needed cell.
    fn cell(&self, f: &Field, j: usize) -> Result<f64, InputError> {
        let text = self.text();
        let s = f.value(text);
        let col = &self.columns[j];
        if s.is_empty() {
            return Err(self
                .err(f.span.clone(), format!("empty cell in column `{col}`"))
                .with_label("no value")
                .with_help("every needed column has a number in every row; remove the row or fill in the value"));
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => {
                let lower = s.to_ascii_lowercase();
                let why = if lower.contains("nan") || lower.contains("inf") {
                    "a missing or invalid sample"
                } else {
                    "too large for a 64-bit float"
                };
                Err(self
                    .err(
                        f.content.clone(),
                        format!("`{s}` in column `{col}` is not a finite number ({why})"),
                    )
                    .with_help(
                        "gpebo does not fill gaps in a log: remove the row, or fill in the value",
                    ))
            }
            Err(_) => {
                let help = if s.contains(',') && s.replace(',', ".").parse::<f64>().is_ok() {
                    "decimal commas are not read: write `1.5`, not `1,5`".to_string()
                } else {
                    "a cell holds one number such as `0.25` or `-1.5e-3`".to_string()
                };
                Err(self
                    .err(
                        f.content.clone(),
                        format!("`{s}` in column `{col}` is not a number"),
                    )
                    .with_help(help))
            }
        }
    }

    /// The time checks of a new row: strictly increasing; records the step.
    fn step(&mut self, t_span: Range<usize>) -> Result<(), InputError> {
        let t = self.row[0];
        if self.rows > 0 {
            if t <= self.prev_t {
                return Err(self
                    .err(
                        t_span,
                        format!(
                            "time does not increase: {} after {} on line {}",
                            num(t),
                            num(self.prev_t),
                            self.prev_line
                        ),
                    )
                    .with_help("rows are in order of strictly increasing time (a repeated time is a duplicated sample)"));
            }
            let h = t - self.prev_t;
            if self.steps.add(h, self.line) {
                self.steps.max_text.clear();
                self.steps.max_text.push_str(&self.text);
                self.steps.max_span = t_span;
                self.steps.max_from = (self.prev_t, self.prev_line);
            }
        } else {
            self.t_first = t;
        }
        self.prev_t = t;
        self.prev_line = self.line;
        self.rows += 1;
        Ok(())
    }

    /// At the end of the file: the gap check.
    fn end(&self) -> Result<(), InputError> {
        if self.allow_gaps || self.steps.n < 2 {
            return Ok(());
        }
        let Some(median) = self.steps.median() else {
            return Ok(());
        };
        let s = &self.steps;
        if s.max > self.gap_factor * median {
            return Err(at(
                &self.path,
                &s.max_text,
                s.max_line,
                s.max_span.clone(),
                format!(
                    "a gap in the sampling: time jumps from {} (line {}) to {}, a step of {}, {} times the median step {}",
                    num(s.max_from.0),
                    s.max_from.1,
                    num(s.max_from.0 + s.max),
                    num(s.max),
                    num(s.max / median),
                    num(median)
                ),
            )
            .with_label("the largest step ends here")
            .with_help(format!(
                "a step over {} median steps is taken for lost samples; pass --allow-gaps if the log is meant to be sampled so",
                num(self.gap_factor)
            )));
        }
        Ok(())
    }
}

/// An error on line `line` whose text is `text`, at byte range `span` of it.
fn at(
    path: &str,
    text: &str,
    line: usize,
    span: Range<usize>,
    message: impl Into<String>,
) -> InputError {
    let mut e = InputError::at(path, &Arc::new(text.to_string()), span, message);
    e.line = line;
    e
}

/// The delimiter of a header line: the most frequent of `,`, `;`, tab (`,` first on a tie
/// or when none occurs).
fn detect(header: &[u8]) -> u8 {
    let mut best = (0, b',');
    for d in DELIMITERS {
        let n = header.iter().filter(|&&b| b == d).count();
        if n > best.0 {
            best = (n, d);
        }
    }
    best.1
}

/// One field of a line.
#[derive(Debug)]
struct Field {
    /// The field between delimiters, blanks trimmed (quotes included).
    span: Range<usize>,
    /// Its content (inside the quotes for a quoted field).
    content: Range<usize>,
    /// The content has `""` to unescape.
    escaped: bool,
    /// Where the next field starts, if there is one.
    next: Option<usize>,
}

impl Field {
    fn value<'a>(&self, text: &'a str) -> Cow<'a, str> {
        let s = &text[self.content.clone()];
        if self.escaped {
            Cow::Owned(s.replace("\"\"", "\""))
        } else {
            Cow::Borrowed(s)
        }
    }
}

fn is_blank(b: u8, delim: u8) -> bool {
    (b == b' ' || b == b'\t') && b != delim
}

/// The field starting at byte `pos` of `line`, or an error span and message.
fn field(line: &[u8], pos: usize, delim: u8) -> Result<Field, (Range<usize>, String)> {
    let n = line.len();
    let mut i = pos;
    while i < n && is_blank(line[i], delim) {
        i += 1;
    }
    if i < n && line[i] == b'"' {
        let open = i;
        let mut k = i + 1;
        let mut escaped = false;
        loop {
            if k >= n {
                return Err((open..n, "a quoted cell is not closed on its line".into()));
            }
            if line[k] == b'"' {
                if k + 1 < n && line[k + 1] == b'"' {
                    escaped = true;
                    k += 2;
                    continue;
                }
                break;
            }
            k += 1;
        }
        let close = k;
        let mut e = close + 1;
        while e < n && is_blank(line[e], delim) {
            e += 1;
        }
        let next = if e == n {
            None
        } else if line[e] == delim {
            Some(e + 1)
        } else {
            let end = line[e..]
                .iter()
                .position(|&b| b == delim)
                .map_or(n, |p| e + p);
            return Err((e..end, "text after a quoted cell's closing quote".into()));
        };
        return Ok(Field {
            span: open..close + 1,
            content: open + 1..close,
            escaped,
            next,
        });
    }
    let end = line[i..]
        .iter()
        .position(|&b| b == delim)
        .map_or(n, |p| i + p);
    let mut e = end;
    while e > i && is_blank(line[e - 1], delim) {
        e -= 1;
    }
    Ok(Field {
        span: i..e,
        content: i..e,
        escaped: false,
        next: (end < n).then_some(end + 1),
    })
}

/// Bins per octave of the step histogram.
const PER_OCTAVE: i64 = 32;
/// Octaves covered: steps from 2⁻⁶⁴ to 2⁶⁴ (smaller or larger ones fall in the end bins).
const OCTAVES: i64 = 128;
const BINS: usize = (PER_OCTAVE * OCTAVES) as usize;

/// A fixed-size histogram of the time steps: count and sum per bin (1/32 octave, read from
/// the float's exponent and top mantissa bits), and the largest step with its row.
#[derive(Debug)]
struct Steps {
    count: Vec<u64>,
    sum: Vec<f64>,
    n: u64,
    max: f64,
    max_line: usize,
    max_text: String,
    max_span: Range<usize>,
    max_from: (f64, usize),
}

impl Steps {
    fn new() -> Self {
        Steps {
            count: vec![0; BINS],
            sum: vec![0.0; BINS],
            n: 0,
            max: 0.0,
            max_line: 0,
            max_text: String::new(),
            max_span: 0..0,
            max_from: (0.0, 0),
        }
    }

    fn bin(h: f64) -> usize {
        if h.is_infinite() {
            return BINS - 1;
        }
        let bits = h.to_bits();
        let e = ((bits >> 52) & 0x7ff) as i64 - 1023;
        let m = ((bits >> 47) & 31) as i64;
        ((e + OCTAVES / 2) * PER_OCTAVE + m).clamp(0, BINS as i64 - 1) as usize
    }

    /// Records a step (> 0); `true` if it is the largest so far.
    fn add(&mut self, h: f64, line: usize) -> bool {
        let b = Self::bin(h);
        self.count[b] += 1;
        self.sum[b] += h;
        self.n += 1;
        if h > self.max {
            self.max = h;
            self.max_line = line;
            true
        } else {
            false
        }
    }

    /// The median step, each order statistic taken as the mean of its bin.
    fn median(&self) -> Option<f64> {
        if self.n == 0 {
            return None;
        }
        let (k1, k2) = ((self.n - 1) / 2, self.n / 2);
        let (mut v1, mut v2) = (None, None);
        let mut seen = 0;
        for (c, s) in self.count.iter().zip(&self.sum) {
            if *c == 0 {
                continue;
            }
            seen += c;
            let mean = s / *c as f64;
            if v1.is_none() && seen > k1 {
                v1 = Some(mean);
            }
            if seen > k2 {
                v2 = Some(mean);
                break;
            }
        }
        Some(0.5 * (v1? + v2?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_are_monotone_and_fine() {
        let mut last = 0;
        let mut h = 1e-12;
        while h < 1e12 {
            let b = Steps::bin(h);
            assert!(b >= last);
            last = b;
            h *= 1.01;
        }
        assert_eq!(Steps::bin(1.0), Steps::bin(1.0 + 1e-9));
        assert_ne!(Steps::bin(1.0), Steps::bin(1.04));
    }

    #[test]
    fn median_of_regular_steps_is_exact_enough() {
        let mut s = Steps::new();
        for k in 0..1001 {
            s.add(0.01 * (1.0 + 1e-4 * ((k % 7) as f64 - 3.0)), k);
        }
        let m = s.median().unwrap();
        assert!((m - 0.01).abs() < 1e-5, "{m}");
    }

    #[test]
    fn detects_delimiters() {
        assert_eq!(detect(b"t,u,y"), b',');
        assert_eq!(detect(b"t;u;y"), b';');
        assert_eq!(detect(b"t\tu\ty"), b'\t');
        assert_eq!(detect(b"t"), b',');
    }
}
