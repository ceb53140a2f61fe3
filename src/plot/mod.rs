//! Paper-style time plots (states, parameter errors, estimation errors), and log–log
//! scatter plots ([`Scatter`], [`write_scatter`]: a sweep's final against initial errors).
//!
//! A [`Figure`] is a shared time axis with one or more vertically stacked
//! [`Panel`]s; each panel holds one or more [`Series`] and gets its own
//! legend to the right of its plotting area, so the legend never hides data.
//! [`write_figure`] renders the figure to `<stem>.png` and `<stem>.svg`.
//!
//! Text is rendered with the bundled DejaVu Sans font (through `ab_glyph`, no
//! system font libraries), which covers Greek letters, sub-/superscript digits
//! and combining accents, so labels such as `"x̃₁"` or `"θ̃₂"` render as such.
//! The PNG renderer places combining marks (U+0300–U+036F) over their base
//! letter itself, because plotters' own glyph loop would draw them beside it.
//!
//! Long series are decimated before drawing: each pixel column keeps the
//! first, minimum, maximum and last sample of that column (in time order),
//! which preserves the envelope of the curve while bounding the number of
//! drawn points by four times the plot width.

use std::ffi::OsString;

use std::path::{Path, PathBuf};

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, GlyphId, OutlinedGlyph, PxScale, ScaleFont};
use plotters::backend::{BitMapBackend, SVGBackend};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontFamily, FontStyle};
// `BackendStyle` is not imported: its `stroke_width` would clash with `Color`'s.
use plotters_backend::{BackendColor, BackendCoord, BackendTextStyle, DrawingErrorKind};

/// The bundled font (DejaVu Sans 2.37, Bitstream Vera licence; see
/// `assets/fonts/LICENSE-DejaVu.txt`).
const FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Family name under which the bundled font is registered with plotters.
/// `sans-serif` is also what the SVG files name, so SVG viewers fall back to
/// their own sans-serif font.
const FONT_FAMILY: &str = "sans-serif";

/// Plotters' convention: a text style of size `s` has an em of `s / 1.24`
/// pixels (this is the `font-size` it writes into SVG files).
const SIZE_TO_EM: f64 = 1.0 / 1.24;

/// Line colours (the matplotlib "tab10" palette, distinct on screen and paper).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Smallest and largest accepted figure side, in pixels.
const MIN_WIDTH: u32 = 300;
const MIN_HEIGHT: u32 = 200;
const MAX_SIDE: u32 = 16_384;

/// One line of a panel.
#[derive(Debug, Clone)]
pub struct Series<'a> {
    /// Legend label (Unicode allowed, e.g. `"x̃₁"`).
    pub label: String,
    /// One value per entry of [`Figure::time`].
    pub values: &'a [f64],
}

/// One panel: a title, axis labels, lines sharing the time axis.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// Caption above the panel; empty for none.
    pub title: String,
    /// Label of the vertical axis; empty for none.
    pub y_label: String,
    /// The lines of this panel, drawn in order with distinct colours.
    pub series: Vec<Series<'a>>,
}

/// A figure: a shared time axis and one or more vertically stacked panels
/// (like the paper's Figs 3–8, where each is one panel with a legend, or a
/// stack of subplots one per signal).
#[derive(Debug, Clone)]
pub struct Figure<'a> {
    /// Figure title at the top; empty for none.
    pub title: String,
    /// Label of the shared time axis (shown under the bottom panel).
    pub x_label: String,
    /// Sample times, finite and non-decreasing; the x-range is
    /// `[time[0], time[last]]`.
    pub time: &'a [f64],
    /// Panels from top to bottom; at least one.
    pub panels: Vec<Panel<'a>>,
    /// Width in pixels (PNG pixels, SVG user units), 300..=16384.
    /// Text and lines scale with `min(width / 1200, height / 800)`.
    pub width: u32,
    /// Height in pixels, 200..=16384.
    pub height: u32,
}

/// Why a figure could not be written. Every variant names the path concerned
/// (the stem for data errors, the output file for I/O and rendering errors).
#[derive(thiserror::Error, Debug)]
pub enum PlotError {
    /// The figure has no panel.
    #[error("cannot plot {}: the figure has no panel", path.display())]
    NoPanels {
        /// Output stem.
        path: PathBuf,
    },
    /// The time axis is empty.
    #[error("cannot plot {}: the time axis is empty", path.display())]
    EmptyTime {
        /// Output stem.
        path: PathBuf,
    },
    /// A time value is NaN or infinite.
    #[error("cannot plot {}: time value at index {index} is not finite ({value})", path.display())]
    NonFiniteTime {
        /// Output stem.
        path: PathBuf,
        /// Index of the offending sample.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// The time axis decreases somewhere.
    #[error(
        "cannot plot {}: time decreases at index {index} ({prev} then {value})",
        path.display()
    )]
    TimeNotMonotonic {
        /// Output stem.
        path: PathBuf,
        /// Index of the first sample smaller than its predecessor.
        index: usize,
        /// The predecessor's value.
        prev: f64,
        /// The offending value.
        value: f64,
    },
    /// A series does not have one value per time sample.
    #[error(
        "cannot plot {}: series `{series}` in panel `{panel}` has {len} values but the time axis has {expected}",
        path.display()
    )]
    LengthMismatch {
        /// Output stem.
        path: PathBuf,
        /// Title of the panel holding the series (or `#<index>` if untitled).
        panel: String,
        /// Label of the series.
        series: String,
        /// Number of values of the series.
        len: usize,
        /// Number of time samples.
        expected: usize,
    },
    /// A series holds a NaN or infinite value.
    #[error(
        "cannot plot {}: series `{series}` in panel `{panel}` has a non-finite value ({value}) at index {index}",
        path.display()
    )]
    NonFinite {
        /// Output stem.
        path: PathBuf,
        /// Title of the panel holding the series (or `#<index>` if untitled).
        panel: String,
        /// Label of the series.
        series: String,
        /// Index of the offending sample.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// Width or height outside the accepted range.
    #[error(
        "cannot plot {}: size {width}x{height} is outside {MIN_WIDTH}..={MAX_SIDE} x {MIN_HEIGHT}..={MAX_SIDE}",
        path.display()
    )]
    InvalidSize {
        /// Output stem.
        path: PathBuf,
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
    },
    /// The bundled font could not be loaded (a build problem, not a data one).
    #[error("cannot plot {}: the bundled font could not be loaded", path.display())]
    Font {
        /// Output stem.
        path: PathBuf,
    },
    /// A value of a log axis is not finite and positive.
    #[error(
        "cannot plot {}: point {index} of `{series}` has {value}, which a log axis cannot show",
        path.display()
    )]
    NotPositive {
        /// Output stem.
        path: PathBuf,
        /// Label of the group (or reference line).
        series: String,
        /// Index of the point.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// Plotters failed while drawing.
    #[error("cannot render {}: {message}", path.display())]
    Render {
        /// Output file.
        path: PathBuf,
        /// Plotters' error message.
        message: String,
    },
    /// PNG encoding failed.
    #[error("cannot encode {}: {source}", path.display())]
    Encode {
        /// Output file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: png::EncodingError,
    },
    /// Creating, writing or renaming a file failed.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file concerned (the temporary file or the final one).
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// Writes `<stem>.png` and `<stem>.svg` (the extensions are appended, so a
/// stem `out/fig.v2` gives `out/fig.v2.png`) and returns their paths.
///
/// The data are checked first: an empty figure, an empty or non-monotonic
/// time axis, a series whose length differs from the time axis, or any NaN or
/// infinite value is refused with an error naming the panel and series, and
/// nothing is written. Both images are then rendered in memory; each file is
/// written to a temporary file in the same directory and renamed over the
/// target, so it is written whole or not at all (on error the temporary file
/// is removed). The directory must exist. Never panics.
pub fn write_figure(fig: &Figure, stem: &Path) -> Result<Vec<PathBuf>, PlotError> {
    validate(fig, stem)?;
    let font = bundled_font().ok_or_else(|| PlotError::Font {
        path: stem.to_path_buf(),
    })?;
    let fig = &safe_text(fig, font);
    let png_path = with_suffix(stem, ".png");
    let svg_path = with_suffix(stem, ".svg");
    let layout = Layout::new(fig, font);

    let png = render_png(fig, &layout, font).map_err(|e| match e {
        RenderFailure::Draw(message) => PlotError::Render {
            path: png_path.clone(),
            message,
        },
        RenderFailure::Encode(source) => PlotError::Encode {
            path: png_path.clone(),
            source,
        },
    })?;
    let svg = render_svg(fig, &layout).map_err(|message| PlotError::Render {
        path: svg_path.clone(),
        message,
    })?;

    write_atomically(&png_path, &png)?;
    write_atomically(&svg_path, svg.as_bytes())?;
    Ok(vec![png_path, svg_path])
}

/// The figure with every text made safe for SVG/XML ([`crate::escape::plot_text`]) and a
/// title that fits the width: a long head (the model's name) is cut with `…`, the part
/// after the last `: ` (what the figure shows) is kept.
fn safe_text<'a>(fig: &Figure<'a>, font: &FontRef) -> Figure<'a> {
    use crate::escape::plot_text;
    let mut f = fig.clone();
    f.title = plot_text(&fig.title).into_owned();
    f.x_label = plot_text(&fig.x_label).into_owned();
    for p in &mut f.panels {
        p.title = plot_text(&p.title).into_owned();
        p.y_label = plot_text(&p.y_label).into_owned();
        for s in &mut p.series {
            s.label = plot_text(&s.label).into_owned();
        }
    }
    let layout = Layout::new(&f, font);
    let room = f64::from(f.width) * 0.94;
    let fits = |t: &str| text_width(font, layout.title_size, t) <= room;
    if !fits(&f.title) {
        let (head, tail) = match f.title.rfind(": ") {
            Some(i) => (f.title[..i].to_string(), f.title[i..].to_string()),
            None => (f.title.clone(), String::new()),
        };
        let chars: Vec<char> = head.chars().take(200).collect();
        let mut keep = chars.len();
        let mut title = f.title.clone();
        while keep > 0 {
            keep -= 1;
            title = chars[..keep].iter().collect::<String>() + "…" + &tail;
            if fits(&title) {
                break;
            }
        }
        f.title = title;
    }
    f
}

// ---------------------------------------------------------------------------
// Validation and data helpers
// ---------------------------------------------------------------------------

fn panel_name(panel: &Panel, index: usize) -> String {
    if panel.title.is_empty() {
        format!("#{index}")
    } else {
        panel.title.clone()
    }
}

fn validate(fig: &Figure, stem: &Path) -> Result<(), PlotError> {
    let path = || stem.to_path_buf();
    let side_ok = |v: u32, min: u32| (min..=MAX_SIDE).contains(&v);
    if !side_ok(fig.width, MIN_WIDTH) || !side_ok(fig.height, MIN_HEIGHT) {
        return Err(PlotError::InvalidSize {
            path: path(),
            width: fig.width,
            height: fig.height,
        });
    }
    if fig.panels.is_empty() {
        return Err(PlotError::NoPanels { path: path() });
    }
    if fig.time.is_empty() {
        return Err(PlotError::EmptyTime { path: path() });
    }
    for (index, &value) in fig.time.iter().enumerate() {
        if !value.is_finite() {
            return Err(PlotError::NonFiniteTime {
                path: path(),
                index,
                value,
            });
        }
        if index > 0 && value < fig.time[index - 1] {
            return Err(PlotError::TimeNotMonotonic {
                path: path(),
                index,
                prev: fig.time[index - 1],
                value,
            });
        }
    }
    for (p, panel) in fig.panels.iter().enumerate() {
        for series in &panel.series {
            if series.values.len() != fig.time.len() {
                return Err(PlotError::LengthMismatch {
                    path: path(),
                    panel: panel_name(panel, p),
                    series: series.label.clone(),
                    len: series.values.len(),
                    expected: fig.time.len(),
                });
            }
            if let Some((index, &value)) = series
                .values
                .iter()
                .enumerate()
                .find(|(_, v)| !v.is_finite())
            {
                return Err(PlotError::NonFinite {
                    path: path(),
                    panel: panel_name(panel, p),
                    series: series.label.clone(),
                    index,
                    value,
                });
            }
        }
    }
    Ok(())
}

fn with_suffix(stem: &Path, suffix: &str) -> PathBuf {
    let mut name: OsString = stem.as_os_str().to_owned();
    name.push(suffix);
    PathBuf::from(name)
}

/// `[lo, hi]` padded by 5 % of its span; a constant (or empty) range gets a
/// span of 20 % of its magnitude, or `[-1, 1]` around zero.
fn padded_range(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) || lo > hi {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let mag = lo.abs().max(hi.abs());
    if span <= mag * 1e-12 || span == 0.0 {
        let mid = 0.5 * (lo + hi);
        let half = if mid == 0.0 { 1.0 } else { 0.1 * mid.abs() };
        return (mid - half, mid + half);
    }
    let pad = 0.05 * span;
    let (a, b) = (lo - pad, hi + pad);
    if a.is_finite() && b.is_finite() {
        (a, b)
    } else {
        (lo, hi)
    }
}

fn time_range(time: &[f64]) -> (f64, f64) {
    let (t0, t1) = (time[0], time[time.len() - 1]);
    if t1 > t0 {
        (t0, t1)
    } else {
        (t0 - 0.5, t0 + 0.5)
    }
}

fn value_range(panel: &Panel) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in panel.series.iter().flat_map(|s| s.values.iter()) {
        lo = lo.min(*v);
        hi = hi.max(*v);
    }
    if lo > hi {
        (-1.0, 1.0)
    } else {
        padded_range(lo, hi)
    }
}

/// Points to draw for one series: all of them if few, otherwise for each of
/// `columns` equal time buckets its first, minimum, maximum and last sample
/// in time order (so the envelope and the joins between columns are exact).
fn decimate(time: &[f64], values: &[f64], t0: f64, t1: f64, columns: usize) -> Vec<(f64, f64)> {
    let n = time.len().min(values.len());
    let columns = columns.max(1);
    if n <= 8 * columns || t1 <= t0 {
        return time.iter().copied().zip(values.iter().copied()).collect();
    }
    let scale = columns as f64 / (t1 - t0);
    let mut out = Vec::with_capacity(4 * columns);
    let mut i = 0;
    while i < n {
        let col = (((time[i] - t0) * scale) as usize).min(columns - 1);
        let (mut imin, mut imax) = (i, i);
        let mut j = i + 1;
        while j < n && (((time[j] - t0) * scale) as usize).min(columns - 1) == col {
            if values[j] < values[imin] {
                imin = j;
            }
            if values[j] > values[imax] {
                imax = j;
            }
            j += 1;
        }
        let (a, b) = if imin <= imax {
            (imin, imax)
        } else {
            (imax, imin)
        };
        let mut last = usize::MAX;
        for k in [i, a, b, j - 1] {
            if k != last {
                out.push((time[k], values[k]));
                last = k;
            }
        }
        i = j;
    }
    out
}

/// Tick label text: fixed-point with as many decimals as the tick spacing
/// needs (trailing zeros trimmed), scientific for very large/small magnitudes;
/// minus signs are U+2212 as in typeset figures.
fn format_tick(v: f64, step: f64, max_abs: f64) -> String {
    if v.abs() <= step.abs() * 1e-9 {
        return "0".to_string();
    }
    let step_exp = step.abs().log10().floor() as i32;
    let mag_exp = if max_abs > 0.0 {
        max_abs.log10().floor() as i32
    } else {
        0
    };
    if mag_exp >= 5 || mag_exp <= -4 {
        let digits = (mag_exp - step_exp).clamp(0, 6) as usize + 1;
        let s = format!("{v:.digits$e}");
        let s = match s.split_once('e') {
            Some((m, e)) => format!("{}e{e}", trim_zeros(m)),
            None => s,
        };
        return s.replace('-', "\u{2212}");
    }
    let decimals = (1 - step_exp).clamp(0, 9) as usize;
    let s = trim_zeros(&format!("{v:.decimals$}")).to_string();
    if s == "-0" {
        "0".to_string()
    } else {
        s.replace('-', "\u{2212}")
    }
}

fn trim_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

// ---------------------------------------------------------------------------
// Fonts and text measurement
// ---------------------------------------------------------------------------

/// The bundled font, parsed once and registered with plotters once (for text
/// measurement and the SVG backend). `None` if the font is unusable.
fn bundled_font() -> Option<&'static FontRef<'static>> {
    static FONT: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FONT.get_or_init(|| {
        let font = FontRef::try_from_slice(FONT_BYTES).ok()?;
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).ok()?;
        Some(font)
    })
    .as_ref()
}

/// `ab_glyph` pixel scale giving an em of `size / 1.24` pixels (plotters'
/// text size convention, see [`SIZE_TO_EM`]).
fn px_scale(font: &FontRef, size: f64) -> PxScale {
    let em = (size * SIZE_TO_EM) as f32;
    let upem = font.units_per_em().unwrap_or(2048.0);
    PxScale::from(em * font.height_unscaled() / upem)
}

/// Width in pixels of `text` at plotters text size `size`.
fn text_width(font: &FontRef, size: f64, text: &str) -> f64 {
    let scaled = font.as_scaled(px_scale(font, size));
    let mut width = 0.0f32;
    let mut prev: Option<GlyphId> = None;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(p) = prev {
            width += scaled.kern(p, id);
        }
        width += scaled.h_advance(id);
        prev = Some(id);
    }
    f64::from(width)
}

fn is_combining_mark(c: char) -> bool {
    matches!(c as u32, 0x0300..=0x036F | 0x1AB0..=0x1AFF | 0x1DC0..=0x1DFF | 0x20D0..=0x20FF)
}

/// Glyph outlines of `text` with the pen starting at (0, `baseline`):
/// honours side bearings and kerning, and centres combining marks over their
/// base glyph, raising them above tall bases (the font's marks are drawn for
/// an x-height base). Also returns the advance width.
fn layout_glyphs(
    font: &FontRef,
    size: f64,
    text: &str,
    baseline: f32,
) -> (Vec<OutlinedGlyph>, f32) {
    let scale = px_scale(font, size);
    let scaled = font.as_scaled(scale);
    let x_height_top = font
        .outline_glyph(scaled.scaled_glyph('x'))
        .map(|g| g.px_bounds().min.y)
        .unwrap_or(-0.55 * scale.y);
    let mut out: Vec<OutlinedGlyph> = Vec::with_capacity(text.len());
    let mut pen = 0.0f32;
    let mut prev: Option<GlyphId> = None;
    // Bounds of the last base glyph (min x, max x, top y) and the top of the
    // marks stacked on it so far.
    let mut base: Option<(f32, f32, f32)> = None;
    let mut stack_top = 0.0f32;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if is_combining_mark(c) {
            if let Some((bx0, bx1, btop)) = base {
                let glyph = id.with_scale_and_position(scale, ab_glyph::point(0.0, baseline));
                if let Some(mark) = font.outline_glyph(glyph) {
                    let b = mark.px_bounds();
                    let dx = 0.5 * (bx0 + bx1) - 0.5 * (b.min.x + b.max.x);
                    // Keep the mark's designed gap above an x-height base.
                    let gap = (x_height_top + baseline) - b.max.y;
                    let want_bottom = btop.min(stack_top) - gap.max(0.08 * scale.y);
                    let dy = (want_bottom - b.max.y).min(0.0);
                    let glyph = id.with_scale_and_position(
                        scale,
                        ab_glyph::point(dx.round(), baseline + dy.round()),
                    );
                    if let Some(mark) = font.outline_glyph(glyph) {
                        stack_top = mark.px_bounds().min.y;
                        out.push(mark);
                    }
                }
                continue;
            }
        }
        if let Some(p) = prev {
            pen += scaled.kern(p, id);
        }
        let glyph = id.with_scale_and_position(scale, ab_glyph::point(pen.round(), baseline));
        match font.outline_glyph(glyph) {
            Some(g) => {
                let b = g.px_bounds();
                base = Some((b.min.x, b.max.x, b.min.y));
                stack_top = b.min.y;
                out.push(g);
            }
            None => {
                // A space: marks after it centre on the advance.
                let top = baseline + x_height_top;
                base = Some((pen, pen + scaled.h_advance(id), top));
                stack_top = top;
            }
        }
        pen += scaled.h_advance(id);
        prev = Some(id);
    }
    (out, pen)
}

// ---------------------------------------------------------------------------
// PNG backend: plotters' bitmap backend with our own glyph placement
// ---------------------------------------------------------------------------

/// Wraps [`BitMapBackend`], delegating everything except text, which is laid
/// out by [`layout_glyphs`] (plotters' ab_glyph loop ignores side bearings,
/// which puts combining marks beside their letter).
struct PngBackend<'a> {
    inner: BitMapBackend<'a>,
    font: &'static FontRef<'static>,
}

type BitmapError = <BitMapBackend<'static> as DrawingBackend>::ErrorType;

impl DrawingBackend for PngBackend<'_> {
    type ErrorType = BitmapError;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: plotters_backend::BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: plotters_backend::BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: plotters_backend::BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let width = style.stroke_width();
        if width <= 1 {
            return self.inner.draw_path(path, style);
        }
        // The bitmap backend fills one polygon around the whole path, and
        // where a zig-zagging path (a decimated envelope) overlaps itself the
        // fill cancels out, leaving holes. Draw each segment on its own, with
        // round joins for wide lines.
        let mut prev: Option<BackendCoord> = None;
        for p in path {
            if let Some(q) = prev {
                if q == p {
                    continue;
                }
                self.inner.draw_line(q, p, style)?;
                if width >= 3 {
                    self.inner.draw_circle(p, width / 2, &style.color(), true)?;
                }
            }
            prev = Some(p);
        }
        Ok(())
    }

    fn draw_circle<S: plotters_backend::BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: plotters_backend::BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        (iw, ih): (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.blit_bitmap(pos, (iw, ih), src)
    }

    fn estimate_text_size<TStyle: BackendTextStyle>(
        &self,
        text: &str,
        style: &TStyle,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        let size = style.size();
        Ok((
            text_width(self.font, size, text).ceil() as u32,
            (size * SIZE_TO_EM).round() as u32,
        ))
    }

    fn draw_text<TStyle: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &TStyle,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let color = style.color();
        if color.alpha == 0.0 || text.is_empty() {
            return Ok(());
        }
        let size = style.size();
        let em = (size * SIZE_TO_EM) as f32;
        // Same box as the SVG backend: one em high, baseline 0.76 em below
        // its top.
        let (glyphs, width) = layout_glyphs(self.font, size, text, 0.76 * em);
        let (w, h) = (width.round() as i32, em.round() as i32);
        let anchor = style.anchor();
        let dx = match anchor.h_pos {
            HPos::Left => 0,
            HPos::Right => -w,
            HPos::Center => -w / 2,
        };
        let dy = match anchor.v_pos {
            VPos::Top => 0,
            VPos::Center => -h / 2,
            VPos::Bottom => -h,
        };
        let trans = style.transform();
        let (fw, fh) = self.inner.get_size();
        let mut result = Ok(());
        for glyph in &glyphs {
            let b = glyph.px_bounds();
            let (ox, oy) = (b.min.x as i32, b.min.y as i32);
            glyph.draw(|gx, gy, coverage| {
                if result.is_err() || coverage <= 0.0 {
                    return;
                }
                let (x, y) = trans.transform(ox + gx as i32 + dx, oy + gy as i32 + dy);
                let (x, y) = (pos.0 + x, pos.1 + y);
                if x >= 0 && y >= 0 && (x as u32) < fw && (y as u32) < fh {
                    let c = BackendColor {
                        alpha: color.alpha * f64::from(coverage.min(1.0)),
                        rgb: color.rgb,
                    };
                    result = self.inner.draw_pixel((x, y), c);
                }
            });
            if result.is_err() {
                break;
            }
        }
        result
    }
}

// ---------------------------------------------------------------------------
// Layout and drawing
// ---------------------------------------------------------------------------

/// Sizes (pixels, plotters text sizes) shared by the PNG and SVG renderings.
struct Layout {
    title_size: f64,
    caption_size: f64,
    desc_size: f64,
    tick_size: f64,
    legend_size: f64,
    line_width: u32,
    margin: i32,
    y_label_area: i32,
    x_label_area: i32,
    legend_width: i32,
    /// Requested number of tick labels per y axis / on the x axis.
    y_labels: usize,
    x_labels: usize,
}

impl Layout {
    fn new(fig: &Figure, font: &FontRef) -> Layout {
        let s = (f64::from(fig.width) / 1200.0)
            .min(f64::from(fig.height) / 800.0)
            .clamp(0.4, 4.0);
        let px = |v: f64| (v * s).round() as i32;
        let title_size = 34.0 * s;
        let caption_size = 29.0 * s;
        let desc_size = 28.0 * s;
        let tick_size = 25.0 * s;
        let legend_size = 27.0 * s;
        let n = fig.panels.len() as f64;
        let avail = f64::from(fig.height) - 60.0 * s - 80.0 * s;
        let panel_h = (avail / n).max(40.0);
        let y_labels = ((panel_h / (55.0 * s)) as usize).clamp(2, 8);
        let x_labels = ((f64::from(fig.width) / (130.0 * s)) as usize).clamp(3, 12);

        // Y label area: rotated axis description + widest tick label.
        let mut tick_w: f64 = 0.0;
        for panel in &fig.panels {
            let (lo, hi) = value_range(panel);
            let step = nice_step(hi - lo, y_labels);
            let max_abs = lo.abs().max(hi.abs());
            let mut v = (lo / step).ceil() * step;
            let mut count = 0;
            while v <= hi && count < 50 {
                let label = format_tick(v, step, max_abs);
                tick_w = tick_w.max(text_width(font, tick_size, &label));
                v += step;
                count += 1;
            }
        }
        let has_y_desc = fig.panels.iter().any(|p| !p.y_label.is_empty());
        let desc_w = if has_y_desc {
            desc_size * SIZE_TO_EM * 1.25
        } else {
            0.0
        };
        let y_label_area = (desc_w + tick_w + 18.0 * s).ceil() as i32;

        let x_label_area = px(if fig.x_label.is_empty() { 42.0 } else { 72.0 });

        // Legend column to the right of the plots.
        let label_w = fig
            .panels
            .iter()
            .flat_map(|p| p.series.iter())
            .map(|se| text_width(font, legend_size, &se.label))
            .fold(0.0, f64::max);
        let legend_width = if label_w > 0.0 {
            ((label_w + 80.0 * s).ceil() as i32).min((f64::from(fig.width) * 0.35) as i32)
        } else {
            px(20.0)
        };

        Layout {
            title_size,
            caption_size,
            desc_size,
            tick_size,
            legend_size,
            line_width: ((2.0 * s).round() as u32).max(2),
            margin: px(12.0),
            y_label_area,
            x_label_area,
            legend_width,
            y_labels,
            x_labels,
        }
    }
}

/// Approximate tick spacing (1, 2 or 5 times a power of ten) for `count`
/// ticks over `span`.
fn nice_step(span: f64, count: usize) -> f64 {
    let raw = (span / count.max(1) as f64).abs();
    if raw <= 0.0 || !raw.is_finite() {
        return 1.0;
    }
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    let nice = if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

/// Colour of series `k` of panel `p`: by position in the panel, except in a
/// stack of single-series panels, where each panel gets the next colour.
fn series_color(fig: &Figure, p: usize, k: usize) -> RGBColor {
    let one_each = fig.panels.len() > 1 && fig.panels.iter().all(|p| p.series.len() == 1);
    PALETTE[if one_each { p } else { k } % PALETTE.len()]
}

fn text_style(size: f64) -> TextStyle<'static> {
    TextStyle::from((FontFamily::Name(FONT_FAMILY), size).into_font()).color(&BLACK)
}

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &Figure,
    layout: &Layout,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let m = layout.margin;
    let mut area = root.margin(m, m / 2, m, m);
    if !fig.title.is_empty() {
        area = area.titled(&fig.title, text_style(layout.title_size))?;
    }
    let (t0, t1) = time_range(fig.time);
    let n = fig.panels.len();
    // Panel heights: equal plot heights, the bottom one also holds the
    // shared x axis labels.
    let (_, total_h) = area.dim_in_pixel();
    let total_h = total_h as i32;
    let inner = ((total_h - layout.x_label_area) / n as i32).max(1);
    let breaks: Vec<i32> = (1..n as i32).map(|i| i * inner).collect();
    let panels_area = area.split_by_breakpoints::<i32, i32, _, _>([], &breaks);

    let step_t = nice_step(t1 - t0, layout.x_labels);
    let max_t = t0.abs().max(t1.abs());
    let x_fmt = move |v: &f64| format_tick(*v, step_t, max_t);
    let no_fmt = |_: &f64| String::new();

    for (i, (panel, parea)) in fig.panels.iter().zip(panels_area.iter()).enumerate() {
        let bottom = i + 1 == n;
        let (y0, y1) = value_range(panel);
        let step_y = nice_step(y1 - y0, layout.y_labels);
        let max_y = y0.abs().max(y1.abs());
        let y_fmt = move |v: &f64| format_tick(*v, step_y, max_y);

        let mut builder = ChartBuilder::on(parea);
        builder
            .margin_top(m / 2)
            .margin_right(layout.legend_width)
            .set_label_area_size(LabelAreaPosition::Left, layout.y_label_area)
            .set_label_area_size(
                LabelAreaPosition::Bottom,
                if bottom { layout.x_label_area } else { m },
            );
        if !panel.title.is_empty() {
            builder.caption(&panel.title, text_style(layout.caption_size));
        }
        let mut chart = builder.build_cartesian_2d(t0..t1, y0..y1)?;

        let mut mesh = chart.configure_mesh();
        mesh.bold_line_style(RGBColor(210, 210, 210).stroke_width(1))
            .light_line_style(RGBColor(238, 238, 238).stroke_width(1))
            .max_light_lines(1)
            .axis_style(BLACK.stroke_width(1))
            .x_labels(layout.x_labels)
            .y_labels(layout.y_labels)
            .label_style(text_style(layout.tick_size))
            .axis_desc_style(text_style(layout.desc_size))
            .y_label_formatter(&y_fmt)
            .set_all_tick_mark_size((layout.tick_size * 0.25).max(3.0) as i32);
        if !panel.y_label.is_empty() {
            mesh.y_desc(panel.y_label.as_str());
        }
        if bottom {
            mesh.x_label_formatter(&x_fmt);
            if !fig.x_label.is_empty() {
                mesh.x_desc(fig.x_label.as_str());
            }
        } else {
            mesh.x_label_formatter(&no_fmt);
        }
        mesh.draw()?;

        let plot = chart.plotting_area();
        let (px_range, py_range) = plot.get_pixel_range();
        let columns = (px_range.end - px_range.start).max(1) as usize;
        for (k, series) in panel.series.iter().enumerate() {
            let color = series_color(fig, i, k);
            let points = decimate(fig.time, series.values, t0, t1, columns);
            chart.draw_series(LineSeries::new(
                points,
                color.stroke_width(layout.line_width),
            ))?;
        }
        // Close the frame: the axes already draw the left and bottom edges.
        chart.plotting_area().draw(&PathElement::new(
            vec![(t0, y1), (t1, y1), (t1, y0)],
            BLACK.stroke_width(1),
        ))?;

        // Legend column right of the plot: line sample + label per series.
        let lx = px_range.end + (layout.legend_size * 0.5) as i32;
        let row = (layout.legend_size * SIZE_TO_EM * 1.45).round() as i32;
        let sample = (layout.legend_size * 1.2) as i32;
        let legend_text = text_style(layout.legend_size).pos(Pos::new(HPos::Left, VPos::Center));
        for (k, series) in panel.series.iter().enumerate() {
            let color = series_color(fig, i, k);
            let y = py_range.start + row / 2 + (layout.legend_size * 0.2) as i32 + k as i32 * row;
            root.draw(&PathElement::new(
                vec![(lx, y), (lx + sample, y)],
                color.stroke_width(layout.line_width + 1),
            ))?;
            root.draw_text(
                &series.label,
                &legend_text,
                (lx + sample + (layout.legend_size * 0.35) as i32, y),
            )?;
        }
    }
    root.present()?;
    Ok(())
}

enum RenderFailure {
    Draw(String),
    Encode(png::EncodingError),
}

fn render_png(
    fig: &Figure,
    layout: &Layout,
    font: &'static FontRef<'static>,
) -> Result<Vec<u8>, RenderFailure> {
    let (w, h) = (fig.width, fig.height);
    let mut pixels = vec![255u8; w as usize * h as usize * 3];
    {
        let backend = PngBackend {
            inner: BitMapBackend::with_buffer(&mut pixels, (w, h)),
            font,
        };
        let root = backend.into_drawing_area();
        draw_figure(&root, fig, layout).map_err(|e| RenderFailure::Draw(e.to_string()))?;
    }
    let mut out = Vec::with_capacity(pixels.len() / 8);
    {
        let mut encoder = png::Encoder::new(&mut out, w, h);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(png::Compression::Default);
        let mut writer = encoder.write_header().map_err(RenderFailure::Encode)?;
        writer
            .write_image_data(&pixels)
            .map_err(RenderFailure::Encode)?;
        writer.finish().map_err(RenderFailure::Encode)?;
    }
    Ok(out)
}

fn render_svg(fig: &Figure, layout: &Layout) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (fig.width, fig.height)).into_drawing_area();
        draw_figure(&root, fig, layout).map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

/// Writes through the crate's one atomic writer ([`crate::files::write_atomic`]).
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    crate::files::write_bytes(path, bytes).map_err(|e| PlotError::Io {
        path: e.path,
        source: e.source,
    })
}

mod scatter;
pub(crate) use scatter::log_tick as scatter_tick;
pub use scatter::{write_scatter, Guide, Marker, PointGroup, Scatter};

#[cfg(test)]
mod tests;
