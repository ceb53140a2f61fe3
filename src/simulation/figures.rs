//! The figures of a run (the `plot` feature): states and estimates, error norms.

use super::output::{pretty, OutputError, Written, MAX_PANELS};
use super::run::Recorder;
use super::summary::Summary;
use super::Columns;
use crate::files::{FileError, OutputSet};
use crate::plot::{write_figure, Figure, Panel, PlotError, Series};

/// Draws one figure into the set, or notes why it is skipped.
pub(crate) fn figure(
    set: &OutputSet,
    fig: &Figure,
    stem: &str,
    written: &mut Written,
) -> Result<(), OutputError> {
    if fig.panels.len() > MAX_PANELS {
        written.notes.push(format!(
            "figure {stem} skipped: {} panels, more than the {MAX_PANELS} one figure holds; the data is in the CSV",
            fig.panels.len()
        ));
        return Ok(());
    }
    let drawn = write_figure(fig, &set.staging().join(stem));
    record(set, stem, drawn, written)
}

/// What drawing a figure into the set gave: its files recorded under their final names, an
/// I/O error passed on (a full disk is not a skipped figure), any other reason noted.
pub(crate) fn record(
    set: &OutputSet,
    stem: &str,
    drawn: Result<Vec<std::path::PathBuf>, PlotError>,
    written: &mut Written,
) -> Result<(), OutputError> {
    match drawn {
        Ok(files) => {
            for f in files {
                let name = f.file_name().map(|n| n.to_string_lossy().into_owned());
                written
                    .files
                    .push(set.final_path(&name.unwrap_or_default()));
            }
            Ok(())
        }
        Err(PlotError::Io { path, source }) => Err(FileError { path, source }.into()),
        Err(e) => {
            written.notes.push(format!("figure {stem} skipped: {e}"));
            Ok(())
        }
    }
}

pub(super) fn figures(
    set: &OutputSet,
    columns: &Columns,
    rec: &Recorder,
    summary: &Summary,
    written: &mut Written,
) -> Result<(), OutputError> {
    let n = summary.states.len();
    {
        let t = rec.column(0);
        let cols: Vec<Vec<f64>> = (0..rec.width).map(|c| rec.column(c)).collect();
        let state = |i: usize| columns.names()[columns.x(i)].clone();
        let states: Vec<Panel> = (0..n)
            .map(|i| Panel {
                title: String::new(),
                y_label: pretty(&state(i), None),
                series: vec![
                    Series {
                        label: pretty(&state(i), None),
                        values: &cols[columns.x(i)],
                    },
                    Series {
                        label: pretty(&state(i), Some('\u{302}')),
                        values: &cols[columns.x_hat(i)],
                    },
                ],
            })
            .collect();
        let fig = Figure {
            title: format!(
                "{}: state x(t) and estimate x\u{302}(t)",
                crate::escape::shorten(&summary.model, 60)
            ),
            x_label: "t [s]".into(),
            time: &t,
            panels: states,
            width: 1200,
            height: 300 + 220 * n as u32,
        };
        figure(set, &fig, "states", written)?;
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
                .map(|&j| (format!("θ{}", j + 1), columns.theta_err(j)))
                .collect(),
        );
        let state_panels = errors(
            summary
                .reconstructed_states
                .iter()
                .map(|&i| (state(i), columns.x_err(i)))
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
                title: format!("{}: {what}", crate::escape::shorten(&summary.model, 40)),
                x_label: "t [s]".into(),
                time: &t,
                panels,
                width: 1200,
                height,
            };
            figure(set, &fig, stem, written)?;
        }
    }
    Ok(())
}
