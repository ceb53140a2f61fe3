//! Escaping of user text (names, descriptions, file contents) for each output format, one
//! function per format: whatever a model file holds, the terminal gets no control sequence,
//! an SVG stays valid XML, a LaTeX comment stays a comment, a CSV cell stays one cell.

use std::borrow::Cow;

/// Characters a terminal would act on: C0 and C1 controls, DEL, and the bidirectional
/// overrides that reorder what is shown ("Trojan source").
fn is_unsafe(c: char, keep_newlines: bool) -> bool {
    if keep_newlines && (c == '\n' || c == '\t') {
        return false;
    }
    c.is_control() || matches!(c, '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}')
}

/// A character [`terminal`] would escape (newline and tab are safe).
pub fn is_unsafe_char(c: char) -> bool {
    is_unsafe(c, true)
}

/// Text for a terminal: control characters other than newline and tab are shown escaped
/// (`\u{1b}`), so text from a file can neither colour the screen nor set a window title.
pub fn terminal(s: &str) -> Cow<'_, str> {
    if !s.chars().any(|c| is_unsafe(c, true)) {
        return Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        if is_unsafe(c, true) {
            out.push_str(&format!("\\u{{{:x}}}", c as u32));
        } else {
            out.push(c);
        }
    }
    Cow::Owned(out)
}

/// Like [`terminal`] but of the same length in bytes (each unsafe character becomes as many
/// `?` as it has bytes), so byte spans into the text stay valid: for source excerpts.
pub fn terminal_same_len(s: &str) -> Cow<'_, str> {
    if !s.chars().any(|c| is_unsafe(c, true)) {
        return Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        if is_unsafe(c, true) {
            for _ in 0..c.len_utf8() {
                out.push('?');
            }
        } else {
            out.push(c);
        }
    }
    Cow::Owned(out)
}

/// Text for a figure (SVG is XML 1.0, which forbids most control characters even escaped;
/// `<`, `&` are escaped by the SVG writer): one line, controls replaced by U+FFFD.
pub fn plot_text(s: &str) -> Cow<'_, str> {
    if !s.chars().any(|c| is_unsafe(c, false)) {
        return Cow::Borrowed(s);
    }
    Cow::Owned(
        s.chars()
            .map(|c| if is_unsafe(c, false) { '\u{FFFD}' } else { c })
            .collect(),
    )
}

/// Text inside a LaTeX `%` comment: a newline would end the comment and let the rest be
/// typeset (or run: `\immediate\write18`), so every control character becomes a space.
pub fn latex_comment(s: &str) -> Cow<'_, str> {
    if !s.chars().any(|c| is_unsafe(c, false)) {
        return Cow::Borrowed(s);
    }
    Cow::Owned(
        s.chars()
            .map(|c| if is_unsafe(c, false) { ' ' } else { c })
            .collect(),
    )
}

/// One CSV cell (RFC 4180): quoted when it holds a comma, quote or line break.
pub fn csv_field(s: &str) -> Cow<'_, str> {
    if !s.contains([',', '"', '\n', '\r']) {
        return Cow::Borrowed(s);
    }
    Cow::Owned(format!("\"{}\"", s.replace('"', "\"\"")))
}

/// At most `max` characters, the end replaced by `…` when cut (for titles).
pub fn shorten(s: &str, max: usize) -> Cow<'_, str> {
    if s.chars().count() <= max {
        return Cow::Borrowed(s);
    }
    let mut out: String = s.chars().take(max.saturating_sub(1)).collect();
    out.push('…');
    Cow::Owned(out)
}

/// A number for a message: short (`1e-300`, not 317 characters), exact enough to find the
/// place (six significant digits).
pub fn num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if (1e-4..1e6).contains(&a) {
        // Six significant digits, trailing zeros dropped.
        let digits = (5 - a.log10().floor() as i32).clamp(0, 10) as usize;
        let s = format!("{v:.digits$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        let s = format!("{v:.5e}");
        // 1.50000e-300 -> 1.5e-300
        match s.split_once('e') {
            Some((m, e)) if m.contains('.') => {
                format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.'))
            }
            _ => s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_format() {
        assert_eq!(terminal("a\x1b[31mb\x07"), "a\\u{1b}[31mb\\u{7}");
        assert_eq!(terminal("a\nb\tc"), "a\nb\tc");
        assert_eq!(
            terminal_same_len("a\x1bb\u{202e}").len(),
            "a\x1bb\u{202e}".len()
        );
        assert_eq!(plot_text("a\nb\x0c"), "a\u{FFFD}b\u{FFFD}");
        assert_eq!(
            latex_comment("m\n\\input{/etc/passwd}"),
            "m \\input{/etc/passwd}"
        );
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("a\"b"), "\"a\"\"b\"");
        assert_eq!(csv_field("x1"), "x1");
        assert_eq!(shorten("abcdef", 4), "abc…");
    }

    #[test]
    fn numbers_stay_short() {
        assert_eq!(num(1e-300), "1e-300");
        assert_eq!(num(0.5), "0.5");
        assert_eq!(num(40.0), "40");
        assert_eq!(num(12.345678), "12.3457");
        assert_eq!(num(1.5e9), "1.5e9");
        assert_eq!(num(f64::MAX).len(), "1.79769e308".len());
    }
}
