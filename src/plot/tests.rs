use super::*;
use std::fs;

fn sines(n: usize, t_end: f64) -> (Vec<f64>, Vec<Vec<f64>>) {
    let time: Vec<f64> = (0..n).map(|i| t_end * i as f64 / (n - 1) as f64).collect();
    let series = (1..=4)
        .map(|k| {
            time.iter()
                .map(|t| (k as f64 * t).sin() * (-0.1 * t).exp() / k as f64)
                .collect()
        })
        .collect();
    (time, series)
}

fn figure<'a>(time: &'a [f64], data: &'a [Vec<f64>]) -> Figure<'a> {
    Figure {
        title: "Observer test figure".into(),
        x_label: "t [s]".into(),
        time,
        panels: vec![
            Panel {
                title: "States".into(),
                y_label: "x".into(),
                series: vec![
                    Series {
                        label: "x₁".into(),
                        values: &data[0],
                    },
                    Series {
                        label: "x̃₁".into(),
                        values: &data[1],
                    },
                ],
            },
            Panel {
                title: "Parameter errors".into(),
                y_label: "θ̃".into(),
                series: vec![Series {
                    label: "θ̃₂".into(),
                    values: &data[2],
                }],
            },
        ],
        width: 1200,
        height: 800,
    }
}

fn dir_entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn be_u32(bytes: &[u8]) -> u32 {
    u32::from_be_bytes([bytes[0], bytes[1], bytes[2], bytes[3]])
}

#[test]
fn writes_png_and_svg() {
    let dir = tempfile::tempdir().unwrap();
    let (time, data) = sines(2_000, 20.0);
    let fig = figure(&time, &data);
    let stem = dir.path().join("fig3");
    let paths = write_figure(&fig, &stem).unwrap();
    assert_eq!(
        paths,
        vec![dir.path().join("fig3.png"), dir.path().join("fig3.svg")]
    );
    for p in &paths {
        assert!(
            fs::metadata(p).unwrap().len() > 0,
            "{} is empty",
            p.display()
        );
    }

    let png = fs::read(&paths[0]).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(&png[12..16], b"IHDR");
    assert_eq!(be_u32(&png[16..20]), 1200);
    assert_eq!(be_u32(&png[20..24]), 800);
    assert_eq!(png[24], 8, "bit depth");
    assert_eq!(png[25], 2, "colour type RGB");
    assert_eq!(&png[png.len() - 8..png.len() - 4], b"IEND");

    let svg = fs::read_to_string(&paths[1]).unwrap();
    assert!(svg.starts_with("<svg"));
    for text in [
        "Observer test figure",
        "States",
        "Parameter errors",
        "t [s]",
        "x₁",
        "x̃₁",
        "θ̃₂",
    ] {
        assert!(svg.contains(text), "SVG lacks {text:?}");
    }
    assert_eq!(dir_entries(dir.path()), vec!["fig3.png", "fig3.svg"]);
}

#[test]
fn overwrites_existing_files_and_appends_extensions() {
    let dir = tempfile::tempdir().unwrap();
    let (time, data) = sines(100, 5.0);
    let fig = figure(&time, &data);
    fs::write(dir.path().join("run.v2.png"), b"old").unwrap();
    let paths = write_figure(&fig, &dir.path().join("run.v2")).unwrap();
    assert_eq!(paths[0], dir.path().join("run.v2.png"));
    assert!(fs::read(&paths[0]).unwrap().starts_with(b"\x89PNG"));
    assert_eq!(dir_entries(dir.path()), vec!["run.v2.png", "run.v2.svg"]);
}

#[test]
fn nan_is_refused_and_names_the_series() {
    let dir = tempfile::tempdir().unwrap();
    let (time, mut data) = sines(50, 5.0);
    data[2][17] = f64::NAN;
    let fig = figure(&time, &data);
    let err = write_figure(&fig, &dir.path().join("bad")).unwrap_err();
    match &err {
        PlotError::NonFinite {
            series,
            panel,
            index,
            ..
        } => {
            assert_eq!(series, "θ̃₂");
            assert_eq!(panel, "Parameter errors");
            assert_eq!(*index, 17);
        }
        other => panic!("unexpected error {other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("θ̃₂") && msg.contains("NaN") && msg.contains("bad"),
        "{msg}"
    );
    assert!(dir_entries(dir.path()).is_empty());
}

#[test]
fn infinity_is_refused_in_time_and_values() {
    let dir = tempfile::tempdir().unwrap();
    let (mut time, mut data) = sines(50, 5.0);
    data[0][3] = f64::INFINITY;
    let err = write_figure(&figure(&time, &data), &dir.path().join("f")).unwrap_err();
    assert!(matches!(err, PlotError::NonFinite { ref series, .. } if series == "x₁"));
    data[0][3] = 0.0;
    time[4] = f64::NEG_INFINITY;
    let err = write_figure(&figure(&time, &data), &dir.path().join("f")).unwrap_err();
    assert!(matches!(err, PlotError::NonFiniteTime { index: 4, .. }));
    time[4] = -1.0;
    let err = write_figure(&figure(&time, &data), &dir.path().join("f")).unwrap_err();
    assert!(matches!(err, PlotError::TimeNotMonotonic { index: 4, .. }));
    assert!(dir_entries(dir.path()).is_empty());
}

#[test]
fn length_mismatch_is_refused_and_names_the_series() {
    let dir = tempfile::tempdir().unwrap();
    let (time, mut data) = sines(50, 5.0);
    data[1].pop();
    let fig = figure(&time, &data);
    let err = write_figure(&fig, &dir.path().join("bad")).unwrap_err();
    assert!(
        matches!(&err, PlotError::LengthMismatch { series, len: 49, expected: 50, .. } if series == "x̃₁"),
        "{err:?}"
    );
    assert!(err.to_string().contains("x̃₁"));
    assert!(dir_entries(dir.path()).is_empty());
}

#[test]
fn empty_and_bad_sizes_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (time, data) = sines(50, 5.0);
    let stem = dir.path().join("f");
    let mut fig = figure(&time, &data);
    fig.width = 10;
    assert!(matches!(
        write_figure(&fig, &stem),
        Err(PlotError::InvalidSize { width: 10, .. })
    ));
    let mut fig = figure(&time, &data);
    fig.panels.clear();
    assert!(matches!(
        write_figure(&fig, &stem),
        Err(PlotError::NoPanels { .. })
    ));
    let mut fig = figure(&time, &data);
    fig.time = &[];
    assert!(matches!(
        write_figure(&fig, &stem),
        Err(PlotError::EmptyTime { .. })
    ));
    assert!(dir_entries(dir.path()).is_empty());
}

#[test]
fn failed_rename_leaves_no_temp_file() {
    let dir = tempfile::tempdir().unwrap();
    // A non-empty directory where the PNG should go makes the rename fail
    // after the temporary file has been written.
    let blocker = dir.path().join("fig.png");
    fs::create_dir(&blocker).unwrap();
    fs::write(blocker.join("keep"), b"x").unwrap();
    let (time, data) = sines(100, 5.0);
    let err = write_figure(&figure(&time, &data), &dir.path().join("fig")).unwrap_err();
    match &err {
        PlotError::Io { path, .. } => assert_eq!(path, &blocker),
        other => panic!("unexpected error {other:?}"),
    }
    assert_eq!(dir_entries(dir.path()), vec!["fig.png"]);
}

#[test]
fn missing_directory_is_an_io_error() {
    let dir = tempfile::tempdir().unwrap();
    let (time, data) = sines(100, 5.0);
    let stem = dir.path().join("no-such-dir").join("fig");
    let err = write_figure(&figure(&time, &data), &stem).unwrap_err();
    assert!(matches!(err, PlotError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("no-such-dir"));
}

#[test]
fn large_series_are_decimated_and_svg_stays_small() {
    let dir = tempfile::tempdir().unwrap();
    let (time, data) = sines(100_000, 50.0);
    let fig = Figure {
        title: "4 × 100k".into(),
        x_label: "t".into(),
        time: &time,
        panels: vec![Panel {
            title: String::new(),
            y_label: String::new(),
            series: data
                .iter()
                .enumerate()
                .map(|(k, v)| Series {
                    label: format!("s{k}"),
                    values: v,
                })
                .collect(),
        }],
        width: 1200,
        height: 800,
    };
    let paths = write_figure(&fig, &dir.path().join("big")).unwrap();
    let svg_len = fs::metadata(&paths[1]).unwrap().len();
    assert!(svg_len < 1_000_000, "SVG is {svg_len} bytes");
}

#[test]
fn decimation_keeps_the_envelope() {
    let n = 100_000;
    let time: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
    let values: Vec<f64> = (0..n)
        .map(|i| {
            if i == 54_321 {
                7.0
            } else if i == 777 {
                -3.0
            } else {
                (i as f64 * 0.37).sin()
            }
        })
        .collect();
    let pts = decimate(&time, &values, time[0], time[n - 1], 1000);
    assert!(pts.len() <= 4000, "{} points", pts.len());
    assert!(pts.iter().any(|&(_, v)| v == 7.0));
    assert!(pts.iter().any(|&(_, v)| v == -3.0));
    assert!(pts.windows(2).all(|w| w[0].0 <= w[1].0), "time order kept");
    assert_eq!(pts[0], (time[0], values[0]));
    assert_eq!(pts[pts.len() - 1], (time[n - 1], values[n - 1]));
    // Few points are drawn as they are.
    assert_eq!(
        decimate(&time[..100], &values[..100], 0.0, 0.099, 1000).len(),
        100
    );
}

#[test]
fn ranges_pad_and_handle_constants() {
    let (a, b) = padded_range(0.0, 10.0);
    assert!((a + 0.5).abs() < 1e-12 && (b - 10.5).abs() < 1e-12);
    assert_eq!(padded_range(0.0, 0.0), (-1.0, 1.0));
    let (a, b) = padded_range(3.0, 3.0);
    assert!((a - 2.7).abs() < 1e-12 && (b - 3.3).abs() < 1e-12);
    assert_eq!(time_range(&[2.0]), (1.5, 2.5));
    assert_eq!(time_range(&[0.0, 1.0, 4.0]), (0.0, 4.0));
}

#[test]
fn constant_and_single_sample_figures_render() {
    let dir = tempfile::tempdir().unwrap();
    let time = [1.0];
    let zeros = [0.0];
    let fig = Figure {
        title: "one sample".into(),
        x_label: "t".into(),
        time: &time,
        panels: vec![Panel {
            title: "flat".into(),
            y_label: "y".into(),
            series: vec![Series {
                label: "zero".into(),
                values: &zeros,
            }],
        }],
        width: 600,
        height: 400,
    };
    write_figure(&fig, &dir.path().join("one")).unwrap();
}

#[test]
fn tick_labels_are_short() {
    assert_eq!(format_tick(0.5, 0.5, 2.0), "0.5");
    assert_eq!(format_tick(2.0, 0.5, 2.0), "2");
    assert_eq!(format_tick(-0.25, 0.05, 1.0), "\u{2212}0.25");
    assert_eq!(format_tick(1e-17, 0.2, 1.0), "0");
    assert_eq!(format_tick(15.0, 5.0, 20.0), "15");
    assert_eq!(format_tick(2.5e-5, 5e-6, 3e-5), "2.5e\u{2212}5");
    assert_eq!(format_tick(-2e-5, 1e-5, 3e-5), "\u{2212}2e\u{2212}5");
    assert_eq!(format_tick(300_000.0, 100_000.0, 5e5), "3e5");
}

#[test]
fn bundled_font_covers_paper_labels() {
    let font = bundled_font().expect("bundled font loads");
    for c in "x̃₁₂₃₄θ̂ẋξηλΓ−±·×→∞°ω".chars() {
        assert_ne!(
            font.glyph_id(c).0,
            0,
            "no glyph for {c:?} (U+{:04X})",
            c as u32
        );
    }
    // The combining tilde is centred over its base and above it.
    let (glyphs, _) = layout_glyphs(font, 40.0, "θ̃", 30.0);
    assert_eq!(glyphs.len(), 2);
    let (base, mark) = (glyphs[0].px_bounds(), glyphs[1].px_bounds());
    let centre = |r: ab_glyph::Rect| 0.5 * (r.min.x + r.max.x);
    assert!((centre(base) - centre(mark)).abs() <= 1.5);
    assert!(mark.max.y <= base.min.y);
}
