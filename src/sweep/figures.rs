//! The figures of a sweep or a comparison (the `plot` feature), one line per observer: the
//! empirical distribution of the times to 1 %, and, when a size has levels, the success rate
//! and the median final error against the level.

use super::{RunOutcome, Vary};
use crate::files::OutputSet;
use crate::plot::{Figure, Panel, Series};
use crate::simulation::figures::figure;
use crate::simulation::output::{OutputError, Written};
use crate::simulation::ObserverKind;

/// Draws the figures of `results` (one entry per observer, the same draws) into `set`; a
/// figure that has nothing to show is skipped with a note.
///
/// # Errors
///
/// Writing a file failed.
pub fn figures(
    set: &OutputSet,
    results: &[(ObserverKind, &[RunOutcome])],
    vary: &[Vary],
    written: &mut Written,
) -> Result<(), OutputError> {
    // The fraction of all runs converged by time t, on the union of the observed times.
    let mut grid: Vec<f64> = results
        .iter()
        .flat_map(|(_, r)| r.iter().filter_map(|o| o.t_1pct))
        .collect();
    grid.push(0.0);
    grid.sort_by(f64::total_cmp);
    grid.dedup();
    if grid.len() < 2 {
        written
            .notes
            .push("figure convergence_ecdf skipped: no run reached 1 % after t = 0".into());
    } else {
        let ecdf: Vec<Vec<f64>> = results
            .iter()
            .map(|(_, runs)| {
                let mut t: Vec<f64> = runs.iter().filter_map(|o| o.t_1pct).collect();
                t.sort_by(f64::total_cmp);
                let total = runs.len().max(1) as f64;
                let mut i = 0;
                grid.iter()
                    .map(|g| {
                        while i < t.len() && t[i] <= *g {
                            i += 1;
                        }
                        i as f64 / total
                    })
                    .collect()
            })
            .collect();
        let fig = lines(
            "runs whose ‖x̃‖ stays below 1 % of its initial value by time t",
            "t [s]".into(),
            &grid,
            "fraction of runs",
            results,
            &ecdf,
        );
        figure(set, &fig, "convergence_ecdf", written)?;
    }
    let Some((i, v)) = vary
        .iter()
        .enumerate()
        .find(|(_, v)| v.distribution.levels() > 1)
    else {
        return Ok(());
    };
    let levels = v.distribution.levels();
    let mut order: Vec<usize> = (0..levels).collect();
    order.sort_by(|a, b| {
        v.distribution
            .level_size(*a)
            .total_cmp(&v.distribution.level_size(*b))
    });
    let sizes: Vec<f64> = order
        .iter()
        .map(|&l| v.distribution.level_size(l))
        .collect();
    let log = sizes.iter().all(|s| *s > 0.0);
    let x: Vec<f64> = if log {
        sizes.iter().map(|s| s.log10()).collect()
    } else {
        sizes.clone()
    };
    if x.windows(2).any(|w| w[1] <= w[0]) {
        written.notes.push(format!(
            "figures success_rate, final_error skipped: the levels of {} are not distinct",
            v.text
        ));
        return Ok(());
    }
    let x_label = if log {
        format!("log10 of the level of {}", v.text)
    } else {
        format!("level of {}", v.text)
    };
    let per_level = |f: &dyn Fn(&[&RunOutcome]) -> f64| -> Vec<Vec<f64>> {
        results
            .iter()
            .map(|(_, runs)| {
                order
                    .iter()
                    .map(|&l| {
                        let of: Vec<&RunOutcome> =
                            runs.iter().filter(|r| r.draw.levels[i] == l).collect();
                        f(&of)
                    })
                    .collect()
            })
            .collect()
    };
    let success =
        per_level(&|of| of.iter().filter(|r| r.converged).count() as f64 / of.len().max(1) as f64);
    let median_final = per_level(&|of| {
        let mut e: Vec<f64> = of
            .iter()
            .filter(|r| r.failure.is_none() && r.final_error > 0.0)
            .map(|r| r.final_error.log10())
            .collect();
        e.sort_by(f64::total_cmp);
        e.get(e.len() / 2).copied().unwrap_or(f64::NAN)
    });
    for (stem, title, y_label, data) in [
        (
            "success_rate",
            "fraction of runs converged (1 %) against the initial error",
            "fraction converged",
            &success,
        ),
        (
            "final_error",
            "median final ‖x̃‖ against the initial error",
            "log10 median final ‖x̃‖",
            &median_final,
        ),
    ] {
        if data.iter().flatten().any(|v| !v.is_finite()) {
            written.notes.push(format!(
                "figure {stem} skipped: a level has no run that reached the end"
            ));
            continue;
        }
        let fig = lines(title, x_label.clone(), &x, y_label, results, data);
        figure(set, &fig, stem, written)?;
    }
    Ok(())
}

/// One panel, one line per observer over the shared axis `x`.
fn lines<'a>(
    title: &str,
    x_label: String,
    x: &'a [f64],
    y_label: &str,
    results: &[(ObserverKind, &[RunOutcome])],
    data: &'a [Vec<f64>],
) -> Figure<'a> {
    Figure {
        title: title.into(),
        x_label,
        time: x,
        panels: vec![Panel {
            title: String::new(),
            y_label: y_label.into(),
            series: results
                .iter()
                .zip(data)
                .map(|((k, _), v)| Series {
                    label: k.display().into(),
                    values: v,
                })
                .collect(),
        }],
        width: 1200,
        height: 600,
    }
}
