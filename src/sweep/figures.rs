//! The figures of a sweep or a comparison (the `plot` feature), one line per observer: the
//! empirical distribution of the times to 1 %, the final error against the initial error of
//! every run (a log–log scatter, one colour per observer), and, when a size has levels, the
//! success rate and the median final error against the level.

use super::{RunOutcome, Vary};
use crate::files::OutputSet;
use crate::plot::{write_scatter, Figure, Guide, Marker, Panel, PointGroup, Scatter, Series};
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
    match scatter_data(results) {
        Ok(data) => scatter_figure(set, &data, written)?,
        Err(why) => written
            .notes
            .push(format!("figure final_vs_initial skipped: {why}")),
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

/// A group of points of the scatter: label, points, marker, colour (the observer's index).
pub(crate) type ScatterGroup = (String, Vec<(f64, f64)>, Marker, usize);

/// The final-against-initial error scatter in numbers.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ScatterData {
    /// Per observer (its colour is its index): the runs that reached the end (circles), those
    /// whose final error is exactly 0 (triangles on the bottom line), those that stopped early
    /// (crosses on its line above the data); empty groups are left out.
    pub groups: Vec<ScatterGroup>,
    /// What the markers mean and what was moved or left out.
    pub caption: Vec<String>,
    /// The height of the bottom line (a final error of 0).
    pub floor: f64,
    /// The height of each observer's line of runs stopped early: the first half a decade
    /// above the largest final error, the next ones 0.15 decade lower each (still above every
    /// final error), so crosses at the same initial error do not hide each other.
    pub tops: Vec<f64>,
}

/// Places every run of `results` on log–log axes: `x = ‖x̃(0)‖`, `y = ‖x̃‖` at the last
/// sample. A log axis has no place for 0, so a run with an initial error of 0 is left out
/// (and counted in the caption); a final error of exactly 0 is drawn half a decade below the
/// lowest positive one; a run that stopped early (or whose final error is not finite) has no
/// final error and is drawn on its observer's line above the highest one ([`ScatterData::tops`]).
/// The lines are named in the caption with their counts per observer.
///
/// # Errors
///
/// No run has a positive initial error (nothing to draw), as a note.
pub(crate) fn scatter_data(
    results: &[(ObserverKind, &[RunOutcome])],
) -> Result<ScatterData, String> {
    let usable = |x: f64| x.is_finite() && x > 0.0;
    let mut no_x = 0usize;
    let mut y_lo = f64::INFINITY;
    let mut y_hi = f64::NEG_INFINITY;
    // (reached, zero, failed) per observer, before the lines' heights are known.
    type Sorted = (Vec<(f64, f64)>, Vec<f64>, Vec<f64>);
    let mut per: Vec<Sorted> = Vec::new();
    for (_, runs) in results {
        let (mut reached, mut zero, mut failed) = (Vec::new(), Vec::new(), Vec::new());
        for r in runs.iter() {
            let x = r.initial_error;
            if !usable(x) {
                no_x += 1;
                continue;
            }
            let y = r.final_error;
            if r.failure.is_some() || !y.is_finite() {
                failed.push(x);
            } else if y > 0.0 {
                y_lo = y_lo.min(y);
                y_hi = y_hi.max(y);
                reached.push((x, y));
            } else {
                zero.push(x);
            }
        }
        per.push((reached, zero, failed));
    }
    if per
        .iter()
        .all(|(a, b, c)| a.is_empty() && b.is_empty() && c.is_empty())
    {
        return Err(if no_x > 0 {
            format!(
                "no run has a positive initial error ({no_x} of 0, which a log axis cannot show)"
            )
        } else {
            "no run".into()
        });
    }
    if !y_lo.is_finite() {
        // No positive final error: the lines around 1.
        (y_lo, y_hi) = (1.0, 1.0);
    }
    let floor = 10f64.powf((y_lo.log10() + 1e-9).floor() - 0.5);
    let ceiling = (y_hi.log10() - 1e-9).ceil();
    let tops: Vec<f64> = (0..results.len())
        .map(|k| 10f64.powf(ceiling + 0.5 - 0.15 * k.min(3) as f64))
        .collect();
    let name = |k: usize| results[k].0.display();
    let mut groups = Vec::new();
    for (k, (reached, zero, failed)) in per.into_iter().enumerate() {
        if !reached.is_empty() {
            groups.push((
                format!("{}: reached the end ({})", name(k), reached.len()),
                reached,
                Marker::Circle,
                k,
            ));
        }
        if !zero.is_empty() {
            groups.push((
                format!("{}: final error 0 ({})", name(k), zero.len()),
                zero.into_iter().map(|x| (x, floor)).collect(),
                Marker::Triangle,
                k,
            ));
        }
        if !failed.is_empty() {
            groups.push((
                format!("{}: stopped early ({})", name(k), failed.len()),
                failed.into_iter().map(|x| (x, tops[k])).collect(),
                Marker::Cross,
                k,
            ));
        }
    }
    let count = |marker: Marker| -> String {
        results
            .iter()
            .enumerate()
            .map(|(k, (kind, _))| {
                let n: usize = groups
                    .iter()
                    .filter(|g| g.3 == k && g.2 == marker)
                    .map(|g| g.1.len())
                    .sum();
                format!("{} {n}", kind.display())
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let tick = crate::plot::scatter_tick;
    let mut caption = vec![if groups.iter().any(|g| g.2 == Marker::Cross) {
        format!(
            "× above the data (from {}, one line per observer): runs stopped early, no final error — {}",
            tick(tops[0]),
            count(Marker::Cross)
        )
    } else {
        format!("no run stopped early — {}", count(Marker::Cross))
    }];
    if groups.iter().any(|g| g.2 == Marker::Triangle) {
        caption.push(format!(
            "▲ on the bottom line ({}): final error exactly 0, which a log axis cannot show — {}",
            tick(floor),
            count(Marker::Triangle)
        ));
    }
    if no_x > 0 {
        caption.push(format!(
            "left out: {no_x} run(s) with an initial error of 0 (no place on a log axis)"
        ));
    }
    Ok(ScatterData {
        groups,
        caption,
        floor,
        tops,
    })
}

fn scatter_figure(
    set: &OutputSet,
    data: &ScatterData,
    written: &mut Written,
) -> Result<(), OutputError> {
    let stem = "final_vs_initial";
    let sc = Scatter {
        title: "final ‖x̃‖ against the initial ‖x̃‖, one point per run".into(),
        caption: data.caption.clone(),
        x_label: "initial ‖x̃(0)‖".into(),
        y_label: "final ‖x̃‖".into(),
        groups: data
            .groups
            .iter()
            .map(|(label, points, marker, color)| PointGroup {
                label: label.clone(),
                points,
                marker: *marker,
                color: *color,
            })
            .collect(),
        guides: vec![Guide {
            label: "1 % of the initial error".into(),
            slope: 0.01,
        }],
        width: 1200,
        height: 800,
    };
    let drawn = write_scatter(&sc, &set.staging().join(stem));
    crate::simulation::figures::record(set, stem, drawn, written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::Draw;

    fn run(initial: f64, last: f64, failure: Option<&str>) -> RunOutcome {
        RunOutcome {
            draw: Draw {
                run: 0,
                levels: vec![],
                x0_hat: vec![],
                parameters: vec![],
                noise_seed: 0,
            },
            initial_error: initial,
            converged: false,
            t_1pct: None,
            t_01pct: None,
            final_error: last,
            max_abs_u: 0.0,
            failure: failure.map(String::from),
            failure_time: failure.map(|_| 1.0),
            steps: 1,
            wall_time: 0.0,
            trajectory: None,
        }
    }

    #[test]
    fn scatter_places_failures_on_top_zeros_at_the_bottom_and_leaves_out_zero_initial_errors() {
        let gpebo = [
            run(1.0, 1e-3, None),
            run(10.0, 2e-5, None),
            run(5.0, f64::NAN, Some("blow-up")),
            run(2.0, 0.0, None),
            run(0.0, 1e-4, None),
        ];
        let ekf = [
            run(3.0, 40.0, None),
            run(4.0, 1e6, Some("P not positive definite")),
        ];
        let d = scatter_data(&[(ObserverKind::Gpebo, &gpebo), (ObserverKind::Ekf, &ekf)]).unwrap();
        // Final errors lie in [2e-5, 40]: the bottom line half a decade under 1e-5, the top
        // line half a decade over 100.
        assert!((d.floor.log10() + 5.5).abs() < 1e-12, "{}", d.floor);
        assert!((d.tops[0].log10() - 2.5).abs() < 1e-12, "{:?}", d.tops);
        assert!((d.tops[1].log10() - 2.35).abs() < 1e-12, "{:?}", d.tops);
        let g = |label: &str| d.groups.iter().find(|g| g.0 == label).unwrap();
        assert_eq!(
            g("GPEBO: reached the end (2)").1,
            vec![(1.0, 1e-3), (10.0, 2e-5)]
        );
        assert_eq!(g("GPEBO: reached the end (2)").2, Marker::Circle);
        assert_eq!(g("GPEBO: final error 0 (1)").1, vec![(2.0, d.floor)]);
        assert_eq!(g("GPEBO: final error 0 (1)").2, Marker::Triangle);
        assert_eq!(g("GPEBO: stopped early (1)").1, vec![(5.0, d.tops[0])]);
        assert_eq!(g("GPEBO: stopped early (1)").2, Marker::Cross);
        // The EKF keeps its colour; its failure (with a finite last error) is on the top line.
        assert_eq!(g("EKF: reached the end (1)").3, 1);
        assert_eq!(g("EKF: stopped early (1)").1, vec![(4.0, d.tops[1])]);
        assert_eq!(d.groups.len(), 5);
        // Every point can go on a log axis; the failures are above, the zeros below, all else.
        for (_, pts, m, _) in &d.groups {
            for (x, y) in pts {
                assert!(x.is_finite() && *x > 0.0 && y.is_finite() && *y > 0.0);
                match m {
                    Marker::Cross => assert!(*y > 40.0),
                    Marker::Triangle => assert!(*y < 2e-5),
                    Marker::Circle => {}
                }
            }
        }
        assert_eq!(d.caption.len(), 3, "{:?}", d.caption);
        assert!(d.caption[0].contains("GPEBO 1, EKF 1"), "{}", d.caption[0]);
        assert!(d.caption[1].contains("GPEBO 1, EKF 0"), "{}", d.caption[1]);
        assert!(d.caption[2].contains("1 run(s) with an initial error of 0"));
        // Nothing drawable: a note, not a figure.
        let zero = [run(0.0, 1.0, None)];
        assert!(scatter_data(&[(ObserverKind::Gpebo, &zero)])
            .unwrap_err()
            .contains("no run has a positive initial error"));
        // No positive final error at all: the lines sit around 1.
        let none = [run(1.0, 0.0, None), run(2.0, f64::NAN, Some("x"))];
        let d = scatter_data(&[(ObserverKind::Gpebo, &none)]).unwrap();
        assert!(d.floor < 1.0 && d.tops[0] > 1.0);
    }

    #[test]
    fn the_scatter_figure_is_written_whole() {
        let dir = tempfile::tempdir().unwrap();
        let set =
            OutputSet::begin(&dir.path().join("out"), crate::sweep::SWEEP_SET, false).unwrap();
        let runs = [
            run(1.0, 1e-3, None),
            run(10.0, 2e-5, None),
            run(5.0, f64::NAN, Some("blow-up")),
            run(2.0, 0.0, None),
        ];
        let d = scatter_data(&[(ObserverKind::Gpebo, &runs)]).unwrap();
        let mut written = Written::default();
        scatter_figure(&set, &d, &mut written).unwrap();
        assert!(written.notes.is_empty(), "{:?}", written.notes);
        assert_eq!(written.files.len(), 2);
        let png = std::fs::read(set.staging().join("final_vs_initial.png")).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(&png[png.len() - 8..png.len() - 4], b"IEND");
        let svg = std::fs::read_to_string(set.staging().join("final_vs_initial.svg")).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        for text in [
            "GPEBO: reached the end (2)",
            "GPEBO: stopped early (1)",
            "GPEBO: final error 0 (1)",
            "1 % of the initial error",
            "initial ‖x̃(0)‖",
        ] {
            assert!(svg.contains(text), "SVG lacks {text:?}");
        }
    }
}
