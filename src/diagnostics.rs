//! Errors in user input (model, scenario and data files), located by file, line and column.
//!
//! One type serves every loader so that the CLI prints them all the same way: through miette
//! (with the offending text underlined) on a terminal, and as `file:line:col: message` in JSON
//! or logs.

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

/// Longest message shown (a message may quote a name from the file).
#[cfg(feature = "cli")]
const MAX_MESSAGE: usize = 400;
/// Characters of each source line shown around the error.
#[cfg(feature = "cli")]
const WINDOW: usize = 160;
/// Lines of a multi-line span shown.
#[cfg(feature = "cli")]
const MAX_SPAN_LINES: usize = 12;

#[cfg(feature = "cli")]
/// A miette report with source code attached, for the terminal: the excerpt is cut to a
/// window around the error (a 1 MB line shows 160 characters) and made safe for a terminal
/// ([`crate::escape`]); the header keeps the true line and column.
pub fn to_report(e: &InputError) -> miette::Report {
    use crate::escape::{shorten, terminal};
    #[derive(Debug, thiserror::Error, miette::Diagnostic)]
    #[error("{message}")]
    struct Located {
        message: String,
        #[source_code]
        src: Excerpt,
        #[label("{label}")]
        span: miette::SourceSpan,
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
    let clean = |s: &str| terminal(&shorten(s, MAX_MESSAGE)).into_owned();
    let help = e.help.as_deref().map(clean);
    match (&e.text, &e.span) {
        (Some(src), Some(span)) => {
            let (text, range) = excerpt(src, span.clone());
            let len = (range.end - range.start).max(usize::from(
                range.end == range.start && range.start < text.len(),
            ));
            miette::Report::new(Located {
                message: clean(&e.message),
                src: Excerpt {
                    name: clean(&e.path),
                    text,
                    line: e.line.saturating_sub(1),
                    column: e.column.saturating_sub(1),
                },
                span: miette::SourceSpan::from(range.start..range.start + len),
                label: clean(&e.label),
                help,
            })
        }
        _ => miette::Report::new(Whole {
            path: clean(&e.path),
            message: clean(&e.message),
            help,
        }),
    }
}

#[cfg(feature = "cli")]
/// Source text for miette: the lines around an error, each cut to a window and made safe
/// for a terminal; earlier lines are kept as empty lines so the line numbers stay true.
#[derive(Debug)]
struct Excerpt {
    name: String,
    text: String,
    /// 0-based line and column of the error in the real file.
    line: usize,
    column: usize,
}

#[cfg(feature = "cli")]
impl miette::SourceCode for Excerpt {
    fn read_span<'a>(
        &'a self,
        span: &miette::SourceSpan,
        before: usize,
        after: usize,
    ) -> Result<Box<dyn miette::SpanContents<'a> + 'a>, miette::MietteError> {
        let c = self.text.as_str().read_span(span, before, after)?;
        // miette asks for (span, 0, 0) for the `[file:line:col]` header: the true position.
        let (line, column) = if before == 0 && after == 0 {
            (self.line, self.column)
        } else {
            (c.line(), c.column())
        };
        Ok(Box::new(miette::MietteSpanContents::new_named(
            self.name.clone(),
            c.data(),
            *c.span(),
            line,
            column,
            c.line_count(),
        )))
    }
}

#[cfg(feature = "cli")]
/// The excerpt text and the span in it (see [`Excerpt`]).
fn excerpt(src: &str, span: Range<usize>) -> (String, Range<usize>) {
    let start = floor_char_boundary(src, span.start.min(src.len()));
    let mut end = floor_char_boundary(src, span.end.clamp(start, src.len()));
    if src[start..end].matches('\n').count() > MAX_SPAN_LINES {
        end = src[start..].find('\n').map_or(src.len(), |i| start + i);
    }
    let l0 = src[..start].matches('\n').count();
    let l1 = l0 + src[start..end].matches('\n').count();
    let col0 = src[..start]
        .rsplit('\n')
        .next()
        .map_or(0, |l| l.chars().count());
    // Long lines are shown from a little before the error's column.
    let c0 = if col0 > WINDOW / 2 {
        col0 - WINDOW / 4
    } else {
        0
    };
    let mut text = String::new();
    let (mut ns, mut ne) = (None, None);
    let mut offset = 0;
    for (k, line) in src.split_inclusive('\n').enumerate() {
        if k > l1 + 1 {
            break;
        }
        if k + 1 < l0 {
            // Outside the context miette shows; kept as an empty line for the numbering.
            text.push('\n');
            offset += line.len();
            continue;
        }
        let body = line.strip_suffix('\n').unwrap_or(line);
        if c0 > 0 {
            text.push('…');
        }
        let mut shown = 0;
        for (ci, (p, ch)) in body.char_indices().enumerate() {
            if ci < c0 {
                continue;
            }
            if shown == WINDOW {
                text.push('…');
                break;
            }
            let at = offset + p;
            if ns.is_none() && at >= start {
                ns = Some(text.len());
            }
            if ne.is_none() && at >= end {
                ne = Some(text.len());
            }
            text.push(if crate::escape::is_unsafe_char(ch) {
                '?'
            } else {
                ch
            });
            shown += 1;
        }
        let at_end = offset + body.len();
        if ns.is_none() && start <= at_end {
            ns = Some(text.len());
        }
        if ne.is_none() && ns.is_some() && end <= at_end {
            ne = Some(text.len());
        }
        text.push('\n');
        offset += line.len();
    }
    let s = ns.unwrap_or(text.len());
    let e = ne.unwrap_or(text.len()).max(s);
    (text, s..e)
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

/// Reads a text file with a size limit, as an [`InputError`] on failure (through the one
/// bounded reader, [`crate::files::read_bounded`]).
pub fn read_text(path: &std::path::Path, limit: u64) -> Result<Arc<String>, InputError> {
    use crate::files::ReadError;
    let shown = path.display().to_string();
    let bytes = crate::files::read_bounded(path, limit).map_err(|e| match e {
        ReadError::TooLarge { .. } => InputError::file(&shown, format!("the file {e}"))
            .with_help("model and scenario files are small; is this the right file?"),
        _ => InputError::file(&shown, e.to_string()),
    })?;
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
