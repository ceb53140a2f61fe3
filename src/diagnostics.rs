//! Errors in user input (model, scenario and data files), located by file, line and column.
//!
//! One type serves every loader so that the CLI prints them all the same way: through miette
//! (with the offending text underlined) on a terminal, and as `file:line:col: message` in JSON
//! or logs.

use miette::{NamedSource, SourceSpan};
use std::ops::Range;
use std::sync::Arc;

/// One located problem in an input file (boxed: errors stay one pointer wide on the happy
/// path; the fields are reached through `Deref`).
#[derive(Debug, Clone, thiserror::Error)]
#[error("{}", .0.message)]
pub struct InputError(Box<Details>);

impl std::ops::Deref for InputError {
    type Target = Details;
    fn deref(&self) -> &Details {
        &self.0
    }
}

impl std::ops::DerefMut for InputError {
    fn deref_mut(&mut self) -> &mut Details {
        &mut self.0
    }
}

/// What an [`InputError`] says.
#[derive(Debug, Clone)]
pub struct Details {
    /// What is wrong, for a person.
    pub message: String,
    /// The file's path as given.
    pub path: String,
    /// 1-based line (0 when the error is about the whole file).
    pub line: usize,
    /// 1-based column in characters (0 when the error is about the whole file).
    pub column: usize,
    /// What to do about it.
    pub help: Option<String>,
    label: String,
    span: Option<Range<usize>>,
    text: Option<Arc<String>>,
}

impl InputError {
    /// An error at byte range `span` of `source` (the whole file text).
    pub fn at(
        path: &str,
        source: &Arc<String>,
        span: Range<usize>,
        message: impl Into<String>,
    ) -> Self {
        let start = span.start.min(source.len());
        let end = span.end.clamp(start, source.len());
        let (line, column) = line_col(source, start);
        InputError(Box::new(Details {
            message: message.into(),
            path: path.to_string(),
            line,
            column,
            help: None,
            label: "here".into(),
            span: Some(start..end),
            text: Some(source.clone()),
        }))
    }

    /// An error about a file as a whole (cannot be read, too large, ...).
    pub fn file(path: &str, message: impl Into<String>) -> Self {
        InputError(Box::new(Details {
            message: message.into(),
            path: path.to_string(),
            line: 0,
            column: 0,
            help: None,
            label: String::new(),
            span: None,
            text: None,
        }))
    }

    /// Adds advice.
    pub fn with_help(mut self, help: impl Into<String>) -> Self {
        self.help = Some(help.into());
        self
    }

    /// Sets the label under the underlined text.
    pub fn with_label(mut self, label: impl Into<String>) -> Self {
        self.label = label.into();
        self
    }

    /// `path:line:col` (or just the path).
    pub fn location(&self) -> String {
        if self.line == 0 {
            self.path.clone()
        } else {
            format!("{}:{}:{}", self.path, self.line, self.column)
        }
    }

    /// The text under the error's span, if any.
    pub fn snippet(&self) -> Option<&str> {
        match (&self.text, &self.span) {
            (Some(s), Some(r)) => s.get(r.clone()),
            _ => None,
        }
    }

    /// One line for logs: `path:line:col: message (help)`.
    pub fn one_line(&self) -> String {
        let mut s = format!("{}: {}", self.location(), self.message);
        if let Some(t) = self
            .snippet()
            .filter(|t| !t.is_empty() && t.len() < 60 && !t.contains('\n'))
        {
            s.push_str(&format!(" (at `{t}`)"));
        }
        if let Some(h) = &self.help {
            s.push_str(&format!("; {h}"));
        }
        s
    }
}

/// A miette report with source code attached, for the terminal.
pub fn to_report(e: &InputError) -> miette::Report {
    #[derive(Debug, thiserror::Error, miette::Diagnostic)]
    #[error("{message}")]
    struct Located {
        message: String,
        #[source_code]
        src: NamedSource<Arc<String>>,
        #[label("{label}")]
        span: SourceSpan,
        label: String,
        #[help]
        help: Option<String>,
    }
    #[derive(Debug, thiserror::Error, miette::Diagnostic)]
    #[error("{path}: {message}")]
    struct Whole {
        path: String,
        message: String,
        #[help]
        help: Option<String>,
    }
    match (&e.text, &e.span) {
        (Some(src), Some(span)) => miette::Report::new(Located {
            message: e.message.clone(),
            src: NamedSource::new(&e.path, src.clone()),
            span: SourceSpan::from(
                span.start
                    ..span.end.max(
                        span.start + usize::from(span.end == span.start && span.start < src.len()),
                    ),
            ),
            label: e.label.clone(),
            help: e.help.clone(),
        }),
        _ => miette::Report::new(Whole {
            path: e.path.clone(),
            message: e.message.clone(),
            help: e.help.clone(),
        }),
    }
}

/// 1-based line and character column of a byte offset.
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(src.len());
    let before = &src[..floor_char_boundary(src, offset)];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

fn floor_char_boundary(s: &str, mut i: usize) -> usize {
    while i > 0 && !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// Reads a text file with a size limit, as an [`InputError`] on failure.
pub fn read_text(path: &std::path::Path, limit: u64) -> Result<Arc<String>, InputError> {
    let shown = path.display().to_string();
    let meta = std::fs::metadata(path)
        .map_err(|e| InputError::file(&shown, format!("cannot read: {e}")))?;
    if meta.is_dir() {
        return Err(InputError::file(&shown, "is a directory, not a file"));
    }
    if meta.len() > limit {
        return Err(InputError::file(
            &shown,
            format!(
                "file is {} bytes, larger than the limit of {limit}",
                meta.len()
            ),
        )
        .with_help("model and scenario files are small; is this the right file?"));
    }
    let bytes =
        std::fs::read(path).map_err(|e| InputError::file(&shown, format!("cannot read: {e}")))?;
    String::from_utf8(bytes).map(Arc::new).map_err(|e| {
        InputError::file(
            &shown,
            format!(
                "not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}
