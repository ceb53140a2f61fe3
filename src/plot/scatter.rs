//! Scatter plots on log–log axes ([`Scatter`], [`write_scatter`]): groups of points, each
//! with a colour and a marker and one legend entry, optional caption lines under the title
//! and reference lines `y = slope · x`.
//!
//! Both axes are logarithmic and span whole decades (from the decade at or below the
//! smallest value to the decade at or above the largest), so every axis shows at least two
//! labelled powers of ten. A value that is not finite and positive has no place on such an
//! axis and is refused ([`PlotError::NotPositive`]); callers decide what to do with zeros
//! (clamp and say so, or leave them out) before they get here.

use super::*;

/// The shape of a group's markers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marker {
    /// A filled circle.
    Circle,
    /// A diagonal cross `×`.
    Cross,
    /// A filled triangle.
    Triangle,
}

/// One group of points (one legend entry).
#[derive(Clone, Debug)]
pub struct PointGroup<'a> {
    /// Legend label.
    pub label: String,
    /// The points `(x, y)`, finite and positive.
    pub points: &'a [(f64, f64)],
    /// Marker shape.
    pub marker: Marker,
    /// Colour: an index into the line palette (the same index as the `k`-th line of a line
    /// figure, so an observer keeps its colour across figures).
    pub color: usize,
}

/// A reference line `y = slope · x` across the plot (thin, grey).
#[derive(Clone, Debug)]
pub struct Guide {
    /// Legend label.
    pub label: String,
    /// Its slope on the log–log axes' linear scale (`y = slope · x`), finite and positive.
    pub slope: f64,
}

/// A log–log scatter plot.
#[derive(Clone, Debug)]
pub struct Scatter<'a> {
    /// Title at the top; empty for none.
    pub title: String,
    /// Lines of text under the title (what the markers mean, what was clamped or left out).
    pub caption: Vec<String>,
    /// Label of the horizontal axis.
    pub x_label: String,
    /// Label of the vertical axis.
    pub y_label: String,
    /// The groups, drawn in order (later ones on top).
    pub groups: Vec<PointGroup<'a>>,
    /// Reference lines.
    pub guides: Vec<Guide>,
    /// Width in pixels, 300..=16384.
    pub width: u32,
    /// Height in pixels, 200..=16384.
    pub height: u32,
}

/// Writes `<stem>.png` and `<stem>.svg` of a scatter plot and returns their paths, as
/// [`write_figure`] does (checked first, rendered in memory, each file written whole or not
/// at all; never panics).
///
/// # Errors
///
/// [`PlotError::InvalidSize`], [`PlotError::NoPanels`] when there is no point at all,
/// [`PlotError::NotPositive`] for a value that is not finite and positive, and the
/// rendering and I/O errors of [`write_figure`].
pub fn write_scatter(sc: &Scatter, stem: &Path) -> Result<Vec<PathBuf>, PlotError> {
    validate_scatter(sc, stem)?;
    let font = bundled_font().ok_or_else(|| PlotError::Font {
        path: stem.to_path_buf(),
    })?;
    let sc = &safe_scatter_text(sc);
    let png_path = with_suffix(stem, ".png");
    let svg_path = with_suffix(stem, ".svg");
    let layout = ScatterLayout::new(sc, font);

    let (w, h) = (sc.width, sc.height);
    let mut pixels = vec![255u8; w as usize * h as usize * 3];
    {
        let backend = PngBackend {
            inner: BitMapBackend::with_buffer(&mut pixels, (w, h)),
            font,
        };
        let root = backend.into_drawing_area();
        draw_scatter(&root, sc, &layout).map_err(|e| PlotError::Render {
            path: png_path.clone(),
            message: e.to_string(),
        })?;
    }
    let png = encode_png(&pixels, w, h).map_err(|source| PlotError::Encode {
        path: png_path.clone(),
        source,
    })?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        draw_scatter(&root, sc, &layout).map_err(|e| PlotError::Render {
            path: svg_path.clone(),
            message: e.to_string(),
        })?;
    }
    write_atomically(&png_path, &png)?;
    write_atomically(&svg_path, svg.as_bytes())?;
    Ok(vec![png_path, svg_path])
}

fn encode_png(pixels: &[u8], w: u32, h: u32) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::with_capacity(pixels.len() / 8);
    {
        let mut encoder = png::Encoder::new(&mut out, w, h);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(png::Compression::Default);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(pixels)?;
        writer.finish()?;
    }
    Ok(out)
}

fn validate_scatter(sc: &Scatter, stem: &Path) -> Result<(), PlotError> {
    let path = || stem.to_path_buf();
    let side_ok = |v: u32, min: u32| (min..=MAX_SIDE).contains(&v);
    if !side_ok(sc.width, MIN_WIDTH) || !side_ok(sc.height, MIN_HEIGHT) {
        return Err(PlotError::InvalidSize {
            path: path(),
            width: sc.width,
            height: sc.height,
        });
    }
    if sc.groups.iter().all(|g| g.points.is_empty()) {
        return Err(PlotError::NoPanels { path: path() });
    }
    let bad = |v: f64| !(v.is_finite() && v > 0.0);
    for g in &sc.groups {
        for (index, &(x, y)) in g.points.iter().enumerate() {
            if let Some(value) = [x, y].into_iter().find(|v| bad(*v)) {
                return Err(PlotError::NotPositive {
                    path: path(),
                    series: g.label.clone(),
                    index,
                    value,
                });
            }
        }
    }
    if let Some(g) = sc.guides.iter().find(|g| bad(g.slope)) {
        return Err(PlotError::NotPositive {
            path: path(),
            series: g.label.clone(),
            index: 0,
            value: g.slope,
        });
    }
    Ok(())
}

fn safe_scatter_text<'a>(sc: &Scatter<'a>) -> Scatter<'a> {
    use crate::escape::plot_text;
    let mut s = sc.clone();
    s.title = plot_text(&sc.title).into_owned();
    s.x_label = plot_text(&sc.x_label).into_owned();
    s.y_label = plot_text(&sc.y_label).into_owned();
    for c in &mut s.caption {
        *c = plot_text(c).into_owned();
    }
    for g in &mut s.groups {
        g.label = plot_text(&g.label).into_owned();
    }
    for g in &mut s.guides {
        g.label = plot_text(&g.label).into_owned();
    }
    s
}

/// The decades `[10^a, 10^b]` (`a < b`) that hold every value of `v` (finite, positive).
pub(crate) fn decade_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0) {
        return (0.1, 10.0);
    }
    let a = lo.log10().floor();
    let mut b = hi.log10().ceil();
    if b <= a {
        b = a + 1.0;
    }
    (10f64.powf(a), 10f64.powf(b))
}

/// A log axis' tick label: `1`, `10`, `0.01` in the middle decades, `1e−5` beyond.
pub(crate) fn log_tick(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return String::new();
    }
    let e = v.log10().floor() as i32;
    let s = if (-3..=4).contains(&e) {
        let decimals = (-e).max(0) as usize + 1;
        trim_zeros(&format!("{v:.decimals$}")).to_string()
    } else {
        let m = v / 10f64.powi(e);
        let m = trim_zeros(&format!("{m:.1}")).to_string();
        if m == "1" {
            format!("1e{e}")
        } else {
            format!("{m}e{e}")
        }
    };
    s.replace('-', "\u{2212}")
}

struct ScatterLayout {
    title_size: f64,
    caption_size: f64,
    desc_size: f64,
    tick_size: f64,
    legend_size: f64,
    marker: u32,
    margin: i32,
    y_label_area: i32,
    x_label_area: i32,
    legend_width: i32,
    caption_height: i32,
}

impl ScatterLayout {
    fn new(sc: &Scatter, font: &FontRef) -> ScatterLayout {
        let s = (f64::from(sc.width) / 1200.0)
            .min(f64::from(sc.height) / 800.0)
            .clamp(0.4, 4.0);
        let px = |v: f64| (v * s).round() as i32;
        let tick_size = 25.0 * s;
        let legend_size = 25.0 * s;
        let caption_size = 23.0 * s;
        let desc_size = 28.0 * s;
        let (y0, y1) = decade_range(sc.groups.iter().flat_map(|g| g.points.iter().map(|p| p.1)));
        let tick_w = [y0, y1, y0 * 2.0, y1 / 2.0]
            .iter()
            .map(|v| text_width(font, tick_size, &log_tick(*v)))
            .fold(0.0, f64::max);
        let y_label_area = (desc_size * SIZE_TO_EM * 1.25 + tick_w + 18.0 * s).ceil() as i32;
        let label_w = sc
            .groups
            .iter()
            .map(|g| text_width(font, legend_size, &g.label))
            .chain(
                sc.guides
                    .iter()
                    .map(|g| text_width(font, legend_size, &g.label)),
            )
            .fold(0.0, f64::max);
        let legend_width =
            ((label_w + 80.0 * s).ceil() as i32).min((f64::from(sc.width) * 0.4) as i32);
        let caption_height =
            (sc.caption.len() as f64 * caption_size * SIZE_TO_EM * 1.4).ceil() as i32;
        ScatterLayout {
            title_size: 34.0 * s,
            caption_size,
            desc_size,
            tick_size,
            legend_size,
            marker: ((5.0 * s).round() as u32).max(3),
            margin: px(12.0),
            y_label_area,
            x_label_area: px(72.0),
            legend_width,
            caption_height,
        }
    }
}

fn marker_element<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    marker: Marker,
    at: (i32, i32),
    size: u32,
    color: RGBColor,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let w = (size / 2).max(2);
    match marker {
        Marker::Circle => root.draw(&Circle::new(at, size, color.filled())),
        Marker::Cross => root.draw(&Cross::new(at, size + 1, color.stroke_width(w))),
        Marker::Triangle => root.draw(&TriangleMarker::new(at, size + 1, color.filled())),
    }
}

fn draw_scatter<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    sc: &Scatter,
    layout: &ScatterLayout,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let m = layout.margin;
    let mut area = root.margin(m, m / 2, m, m);
    if !sc.title.is_empty() {
        area = area.titled(&sc.title, text_style(layout.title_size))?;
    }
    if layout.caption_height > 0 {
        let (cap, rest) = area.split_vertically(layout.caption_height);
        let row = (layout.caption_size * SIZE_TO_EM * 1.4).round() as i32;
        let style = text_style(layout.caption_size).pos(Pos::new(HPos::Center, VPos::Top));
        let (w, _) = cap.dim_in_pixel();
        for (i, line) in sc.caption.iter().enumerate() {
            cap.draw_text(line, &style, ((w / 2) as i32, i as i32 * row))?;
        }
        area = rest;
    }
    let (x0, x1) = decade_range(sc.groups.iter().flat_map(|g| g.points.iter().map(|p| p.0)));
    let (y0, y1) = decade_range(sc.groups.iter().flat_map(|g| g.points.iter().map(|p| p.1)));
    // The ranges a hair wider than the decades: plotters places the first labelled power of
    // ten at 10^ceil(log10(start)), which rounding can push past a start of exactly 10^a.
    let widen = 1.0 + 1e-6;
    let (x0, x1, y0, y1) = (x0 / widen, x1 * widen, y0 / widen, y1 * widen);
    let mut chart = ChartBuilder::on(&area)
        .margin_top(m / 2)
        .margin_right(layout.legend_width)
        .set_label_area_size(LabelAreaPosition::Left, layout.y_label_area)
        .set_label_area_size(LabelAreaPosition::Bottom, layout.x_label_area)
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())?;
    let fmt = |v: &f64| log_tick(*v);
    chart
        .configure_mesh()
        .bold_line_style(RGBColor(210, 210, 210).stroke_width(1))
        .light_line_style(RGBColor(238, 238, 238).stroke_width(1))
        .axis_style(BLACK.stroke_width(1))
        // Few enough that plotters labels the powers of ten only (more would add 2, 3, … 9
        // times each, which crowd a single decade).
        .x_labels(5)
        .y_labels(5)
        .label_style(text_style(layout.tick_size))
        .axis_desc_style(text_style(layout.desc_size))
        .x_label_formatter(&fmt)
        .y_label_formatter(&fmt)
        .x_desc(sc.x_label.as_str())
        .y_desc(sc.y_label.as_str())
        .set_all_tick_mark_size((layout.tick_size * 0.25).max(3.0) as i32)
        .draw()?;
    let guide_color = RGBColor(120, 120, 120);
    for g in &sc.guides {
        // y = slope · x over the x range, cut to the y range (a straight line on log axes).
        let xa = x0.max(y0 / g.slope);
        let xb = x1.min(y1 / g.slope);
        if xb > xa {
            chart.draw_series(LineSeries::new(
                [(xa, g.slope * xa), (xb, g.slope * xb)],
                guide_color.stroke_width(1),
            ))?;
        }
    }
    // Where colours overlap (two observers with the same estimates), the later colour's
    // markers are smaller, so the earlier ones show as a ring around them.
    let last_color = sc.groups.iter().map(|g| g.color).max().unwrap_or(0);
    for g in &sc.groups {
        let color = PALETTE[g.color % PALETTE.len()];
        let size = layout.marker + 2 * (last_color - g.color).min(4) as u32;
        let w = (layout.marker / 2).max(2);
        match g.marker {
            Marker::Circle => {
                chart.draw_series(
                    g.points
                        .iter()
                        .map(|&p| Circle::new(p, size, color.mix(0.75).filled())),
                )?;
            }
            Marker::Cross => {
                chart.draw_series(
                    g.points
                        .iter()
                        .map(|&p| Cross::new(p, size + 1, color.stroke_width(w))),
                )?;
            }
            Marker::Triangle => {
                chart.draw_series(
                    g.points
                        .iter()
                        .map(|&p| TriangleMarker::new(p, size + 1, color.filled())),
                )?;
            }
        }
    }
    // Close the frame: the axes already draw the left and bottom edges.
    chart.plotting_area().draw(&PathElement::new(
        vec![(x0, y1), (x1, y1), (x1, y0)],
        BLACK.stroke_width(1),
    ))?;

    // Legend column right of the plot.
    let (px_range, py_range) = chart.plotting_area().get_pixel_range();
    let lx = px_range.end + (layout.legend_size * 0.5) as i32;
    let row = (layout.legend_size * SIZE_TO_EM * 1.45).round() as i32;
    let sample = (layout.legend_size * 1.2) as i32;
    let text = text_style(layout.legend_size).pos(Pos::new(HPos::Left, VPos::Center));
    let mut k = 0;
    for g in &sc.groups {
        let y = py_range.start + row / 2 + k * row;
        let color = PALETTE[g.color % PALETTE.len()];
        marker_element(root, g.marker, (lx + sample / 2, y), layout.marker, color)?;
        root.draw_text(
            &g.label,
            &text,
            (lx + sample + (layout.legend_size * 0.35) as i32, y),
        )?;
        k += 1;
    }
    for g in &sc.guides {
        let y = py_range.start + row / 2 + k * row;
        root.draw(&PathElement::new(
            vec![(lx, y), (lx + sample, y)],
            guide_color.stroke_width(1),
        ))?;
        root.draw_text(
            &g.label,
            &text,
            (lx + sample + (layout.legend_size * 0.35) as i32, y),
        )?;
        k += 1;
    }
    root.present()?;
    Ok(())
}
