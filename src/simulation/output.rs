//! Files of a run: `simulation.csv`, `summary.json` and the figures `states`, `theta_error`,
//! `state_error` (PNG and SVG). Every file is written whole or not at all (a temporary file
//! in the same directory, then a rename); nothing is written over an existing result
//! without `force`; a failed run writes only `failure.json` and `failed-samples.csv`, and
//! removes the good-run files a previous run left.

use super::run::Recorder;
use super::summary::Summary;
use crate::plot::{write_figure, Figure, Panel, Series};
use std::io::Write;
use std::path::{Path, PathBuf};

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

/// Writing the outputs failed.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// An existing file would be overwritten.
    #[error("{} exists; pass --force to overwrite the results in {}", .0.display(), .1.display())]
    Exists(PathBuf, PathBuf),
    /// I/O.
    #[error("{}: {}", .0.display(), .1)]
    Io(PathBuf, std::io::Error),
    /// A figure.
    #[error("{0}")]
    Plot(#[from] crate::plot::PlotError),
}

/// Refuses to start when `dir` holds results and `force` is off.
pub fn check_dir(dir: &Path, force: bool) -> Result<(), OutputError> {
    if force {
        return Ok(());
    }
    for f in RESULT_FILES.iter().chain(&FAILURE_FILES) {
        let p = dir.join(f);
        if p.exists() {
            return Err(OutputError::Exists(p, dir.to_path_buf()));
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let io = |e| OutputError::Io(path.to_path_buf(), e);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

/// The samples as CSV text.
pub fn csv(columns: &[String], rec: &Recorder) -> String {
    let mut s = columns.join(",");
    s.push('\n');
    for row in rec.data.chunks(rec.width.max(1)) {
        let cells: Vec<String> = row.iter().map(|v| format!("{v}")).collect();
        s.push_str(&cells.join(","));
        s.push('\n');
    }
    s
}

fn subscript(s: &str) -> String {
    s.chars()
        .map(|c| match c {
            '0'..='9' => char::from_u32(0x2080 + c as u32 - '0' as u32).unwrap_or(c),
            _ => c,
        })
        .collect()
}

/// `x1` → `x₁`, with a combining mark (`x̃₁`, `x̂₁`) when given.
fn pretty(name: &str, mark: Option<char>) -> String {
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

/// Writes the result files of a successful run.
pub fn write_results(
    dir: &Path,
    columns: &[String],
    rec: &Recorder,
    summary: &Summary,
    n: usize,
    nz: usize,
    plots: bool,
) -> Result<Vec<PathBuf>, OutputError> {
    std::fs::create_dir_all(dir).map_err(|e| OutputError::Io(dir.to_path_buf(), e))?;
    let mut written = Vec::new();
    // Figures first: the CSV and the summary, which say "this run succeeded", come last.
    if plots {
        let t = rec.column(0);
        let cols: Vec<Vec<f64>> = (0..rec.width).map(|c| rec.column(c)).collect();
        let state = |i: usize| columns[1 + i].clone();
        let states: Vec<Panel> = (0..n)
            .map(|i| Panel {
                title: String::new(),
                y_label: pretty(&state(i), None),
                series: vec![
                    Series {
                        label: pretty(&state(i), None),
                        values: &cols[1 + i],
                    },
                    Series {
                        label: pretty(&state(i), Some('\u{302}')),
                        values: &cols[1 + n + i],
                    },
                ],
            })
            .collect();
        let fig = Figure {
            title: format!("{}: state x(t) and estimate x\u{302}(t)", summary.model),
            x_label: "t [s]".into(),
            time: &t,
            panels: states,
            width: 1200,
            height: 300 + 220 * n as u32,
        };
        written.extend(write_figure(&fig, &dir.join("states"))?);
        // One panel per error component: (label, column) pairs.
        let errors = |items: Vec<(String, usize)>| -> Vec<Panel> {
            items
                .into_iter()
                .map(|(name, c)| Panel {
                    title: String::new(),
                    y_label: pretty(&name, Some('\u{303}')),
                    series: vec![Series {
                        label: pretty(&name, Some('\u{303}')),
                        values: &cols[c],
                    }],
                })
                .collect()
        };
        let theta_panels = errors(
            summary
                .estimated_theta
                .iter()
                .map(|&j| (format!("θ{}", j + 1), 1 + 3 * n + nz + j))
                .collect(),
        );
        let state_panels = errors(
            summary
                .reconstructed_states
                .iter()
                .map(|&i| (state(i), 1 + 2 * n + i))
                .collect(),
        );
        let figures = [
            (
                theta_panels,
                "parameter estimation errors θ\u{303}(t) = θ\u{302}(t) − θ",
                "theta_error",
            ),
            (
                state_panels,
                "state estimation errors x\u{303}(t) = x\u{302}(t) − x(t)",
                "state_error",
            ),
        ];
        for (panels, what, stem) in figures {
            if panels.is_empty() {
                continue;
            }
            let height = 300 + 200 * panels.len() as u32;
            let fig = Figure {
                title: format!("{}: {what}", summary.model),
                x_label: "t [s]".into(),
                time: &t,
                panels,
                width: 1200,
                height,
            };
            written.extend(write_figure(&fig, &dir.join(stem))?);
        }
    }
    let csv_path = dir.join("simulation.csv");
    write_atomic(&csv_path, csv(columns, rec).as_bytes())?;
    written.push(csv_path);
    let sum_path = dir.join("summary.json");
    write_atomic(
        &sum_path,
        serde_json::to_string_pretty(summary)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    written.push(sum_path);
    for f in FAILURE_FILES {
        let _ = std::fs::remove_file(dir.join(f));
    }
    Ok(written)
}

/// Writes the files of a failed run and removes stale good-run files.
pub fn write_failure(
    dir: &Path,
    columns: &[String],
    rec: &Recorder,
    summary: &Summary,
) -> Result<Vec<PathBuf>, OutputError> {
    std::fs::create_dir_all(dir).map_err(|e| OutputError::Io(dir.to_path_buf(), e))?;
    for f in RESULT_FILES {
        let _ = std::fs::remove_file(dir.join(f));
    }
    let a = dir.join("failed-samples.csv");
    write_atomic(&a, csv(columns, rec).as_bytes())?;
    let b = dir.join("failure.json");
    write_atomic(
        &b,
        serde_json::to_string_pretty(summary)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    Ok(vec![a, b])
}
