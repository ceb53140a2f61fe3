//! The excitation analysis on regressors whose Gramians are known, and on the unstructured
//! maglev regression (NOTES erratum 8) along a run that reaches its end.

use gpebo::excitation::Excitation;
use std::f64::consts::PI;

/// Feeds `ψ(t)` (one equation) sampled every `dt` over `[0, t_end]`.
fn analyse(
    g: &[&str],
    psi: impl Fn(f64) -> Vec<f64>,
    dt: f64,
    t_end: f64,
    delta: f64,
) -> gpebo::excitation::Report {
    let mut e = Excitation::new(
        g.iter().map(|s| s.to_string()).collect(),
        1,
        dt,
        1.0,
        delta,
        Vec::new(),
    );
    let steps = (t_end / dt).round() as usize;
    for k in 0..=steps {
        let t = k as f64 * dt;
        e.push(t, &psi(t), &[1.0]);
    }
    e.report()
}

/// `ψ = [sin t, cos t]` over two periods: `∫ψᵀψ = diag(2π, 2π)` (rectangle rule), full rank,
/// interval exciting once `λ_min` passes δ (about `t = 2δ` for small δ).
#[test]
fn sin_cos_is_full_rank_with_the_known_gramian() {
    let dt = 1e-3;
    let r = analyse(
        &["theta1", "theta2"],
        |t| vec![t.sin(), t.cos()],
        dt,
        4.0 * PI,
        0.5,
    );
    assert_eq!(r.rank, 2);
    assert_eq!(r.final_rank, 2);
    assert!((r.lambda_min - 2.0 * PI).abs() < 1e-2, "{}", r.lambda_min);
    assert!((r.lambda_max - 2.0 * PI).abs() < 1e-2, "{}", r.lambda_max);
    assert!(r.unexcited.is_empty());
    // λ_min(∫_0^t ψᵀψ) = (t − |sin t|)/2 exactly: it passes δ = 0.5 at the root of
    // t − sin t = 1, t = 1.93456.
    let t_ie = r.ie_time.expect("interval exciting");
    assert!((t_ie - 1.93456).abs() < 2e-3, "{t_ie}");
    assert!(r.full_rank_time.unwrap() < 0.01);
}

/// `ψ = [sin t, 2 sin t]`: rank 1, never interval exciting, and the unexcited direction is
/// `(2, −1)/√5` (up to sign) with eigenvalue 0.
#[test]
fn sin_2sin_is_rank_one_with_the_null_direction() {
    let r = analyse(
        &["theta1", "theta2"],
        |t| vec![t.sin(), 2.0 * t.sin()],
        1e-3,
        4.0 * PI,
        1e-3,
    );
    assert_eq!(r.rank, 1);
    assert_eq!(r.final_rank, 1);
    assert!(r.ie_time.is_none());
    assert!(
        (r.lambda_max - 5.0 * 2.0 * PI).abs() < 5e-2,
        "{}",
        r.lambda_max
    );
    assert_eq!(r.unexcited.len(), 1);
    let d = &r.unexcited[0];
    assert!(d.eigenvalue.abs() < 1e-9 * r.lambda_max, "{}", d.eigenvalue);
    let c: Vec<f64> = d.components.iter().map(|(_, v)| *v).collect();
    assert_eq!(d.components[0].0, "theta1");
    assert_eq!(d.components[1].0, "theta2");
    let s = c[0].signum();
    assert!((s * c[0] - 2.0 / 5f64.sqrt()).abs() < 1e-9, "{c:?}");
    assert!((s * c[1] + 1.0 / 5f64.sqrt()).abs() < 1e-9, "{c:?}");
}

/// Growth of Φ (D5) is reported.
#[test]
fn growing_phi_is_warned_about() {
    let mut e = Excitation::new(vec!["theta1".into()], 1, 0.1, 1.0, 1e-3, vec![0]);
    e.push(0.0, &[1.0], &[1.0]);
    e.push(0.1, &[1.0], &[50.0]);
    let r = e.report();
    assert!(r.phi_warning.unwrap().contains("Phi grows"));
}

/// The Gramian over the sliding window: for `ψ = [sin t, cos t]` and a window `w`, the
/// eigenvalues of `∫_{t−w}^t ψᵀψ` are `(w ± |sin w|)/2` wherever the window sits, so once it
/// is full `λ_min` of the window stays at `(1 − sin 1)/2 = 0.0793` (w = 1 s) while that of the
/// Gramian from 0 grows; before, the two are the same.
#[test]
fn the_sliding_window_forgets_what_left_it() {
    let dt = 1e-3;
    let r = analyse(
        &["theta1", "theta2"],
        |t| vec![t.sin(), t.cos()],
        dt,
        4.0 * PI,
        0.5,
    );
    assert_eq!(r.time.len(), r.lambda_min_window.len());
    assert_eq!(r.time.len(), r.lambda_min_cumulative.len());
    let expected = (1.0 - 1f64.sin()) / 2.0;
    for k in (1100..r.time.len()).step_by(97) {
        let w = r.lambda_min_window[k];
        assert!((w - expected).abs() < 2e-3, "t = {}: {w}", r.time[k]);
        let c = r.lambda_min_cumulative[k];
        let t = r.time[k];
        assert!((c - (t - t.sin().abs()) / 2.0).abs() < 5e-3, "t = {t}: {c}");
    }
    for k in 0..900 {
        let (w, c) = (r.lambda_min_window[k], r.lambda_min_cumulative[k]);
        assert!((w - c).abs() <= 1e-9 * c.abs() + 1e-300, "{k}: {w} vs {c}");
    }
    // The first sample has ψ = [0, 1]: rank 1; the second is full rank.
    assert_eq!(r.full_rank_time, Some(dt));
}

/// The rank counts eigenvalues above 1e-9 of the largest, and is the largest the Gramian
/// from 0 reached: `ψ = [1e5 sin t, 1 for t < 0.05, then 0]` is full rank early, but at the
/// end the second direction (∫ = 0.05) is 1e-12 of `λ_max` (≈ 6e10): rank 2, final rank 1.
/// Two equations (p = 2) are stacked.
#[test]
fn rank_is_the_largest_reached_and_relative_to_lambda_max() {
    let dt = 1e-3;
    let mut e = Excitation::new(
        vec!["theta1".into(), "theta2".into()],
        2,
        dt,
        1.0,
        1e-3,
        Vec::new(),
    );
    let steps = (4.0 * PI / dt).round() as usize;
    for k in 0..=steps {
        let t = k as f64 * dt;
        // Equation 1 carries the sine, equation 2 the step.
        let step = if t < 0.05 { 1.0 } else { 0.0 };
        e.push(t, &[1e5 * t.sin(), 0.0, 0.0, step], &[1.0]);
    }
    let r = e.report();
    assert_eq!(r.rank, 2);
    assert_eq!(r.final_rank, 1);
    assert!(
        (r.lambda_max - 1e10 * 2.0 * PI).abs() < 1e-3 * r.lambda_max,
        "{}",
        r.lambda_max
    );
    // ∫ over the 51 samples t < 0.05 of 1² dt, and ψ1 ⟂ ψ2 in the Gramian (different
    // equations, different entries).
    assert!((r.lambda_min - 0.050).abs() < 1.5e-3, "{}", r.lambda_min);
    assert!(r.full_rank_time.unwrap() <= 2.0 * dt);

    // A tiny but well-conditioned regression keeps its full rank: the threshold is relative.
    let r = analyse(
        &["theta1", "theta2"],
        |t| vec![1e-6 * t.sin(), 1e-6 * t.cos()],
        1e-3,
        4.0 * PI,
        1e-20,
    );
    assert_eq!((r.rank, r.final_rank), (2, 2));
    assert!(
        (r.lambda_min - 1e-12 * 2.0 * PI).abs() < 2e-14,
        "{}",
        r.lambda_min
    );

    // Entries 1e6 apart in size: the small direction (1e-12 of λ_max) is not counted, neither
    // during the run nor at the end.
    let r = analyse(
        &["theta1", "theta2"],
        |t| vec![1e3 * (t + 1.0).sin(), 1e-3 * (t + 1.0).cos()],
        1e-3,
        4.0 * PI,
        1e-20,
    );
    assert_eq!((r.rank, r.final_rank), (1, 1));
    assert!(r.full_rank_time.is_none());
}

/// Three entries, `ψ = [sin t, 2 sin t, 3 sin t]`: rank 1 and two unexcited directions, each
/// a unit vector orthogonal to `(1, 2, 3)` and to each other, sorted by eigenvalue.
#[test]
fn two_unexcited_directions_span_the_null_space() {
    let r = analyse(
        &["theta1", "theta2", "theta3"],
        |t| vec![t.sin(), 2.0 * t.sin(), 3.0 * t.sin()],
        1e-3,
        4.0 * PI,
        1e-3,
    );
    assert_eq!((r.rank, r.final_rank), (1, 1));
    assert!(
        (r.lambda_max - 14.0 * 2.0 * PI).abs() < 0.1,
        "{}",
        r.lambda_max
    );
    assert_eq!(r.unexcited.len(), 2);
    assert!(r.unexcited[0].eigenvalue <= r.unexcited[1].eigenvalue);
    let full = |d: &gpebo::excitation::Direction| {
        let mut v = [0.0; 3];
        for (name, c) in &d.components {
            let i: usize = name["theta".len()..].parse::<usize>().unwrap() - 1;
            v[i] = *c;
        }
        v
    };
    let (a, b) = (full(&r.unexcited[0]), full(&r.unexcited[1]));
    let dot = |x: &[f64; 3], y: &[f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let n = [1.0, 2.0, 3.0];
    // Components below 1e-3 are omitted from the report: allow for them.
    for v in [&a, &b] {
        assert!((dot(v, v) - 1.0).abs() < 3e-6, "{v:?}");
        assert!(dot(v, &n).abs() < 1e-2, "{v:?}");
        assert!(r.unexcited[0].eigenvalue.abs() < 1e-9 * r.lambda_max);
    }
    assert!(dot(&a, &b).abs() < 1e-2, "{a:?} {b:?}");
}

/// Only the rows of `Φ` the regression uses count for the growth warning, and the warning is
/// for `|Φ_ij| > 10` (10 itself does not warn); with no such rows, every entry counts.
#[test]
fn growth_of_phi_counts_the_rows_the_regression_uses() {
    let warn = |rows: Vec<usize>, phi: &[f64]| {
        let mut e = Excitation::new(vec!["theta1".into()], 1, 0.1, 1.0, 1e-3, rows);
        e.push(0.0, &[1.0], phi);
        let r = e.report();
        (r.phi_max, r.phi_warning)
    };
    // Φ = [[50, 0], [0, 1]]: row 1 (0-based) is small, row 0 grows.
    let (max, w) = warn(vec![1], &[50.0, 0.0, 0.0, 1.0]);
    assert_eq!(max, 1.0);
    assert!(w.is_none());
    let (max, w) = warn(vec![0], &[50.0, 0.0, 0.0, 1.0]);
    assert_eq!(max, 50.0);
    assert!(w
        .unwrap()
        .contains("max |Phi_ij| = 5.000e1 at the end, rows the regression uses"));
    let (max, w) = warn(vec![1], &[1.0, 0.0, -30.0, 2.0]);
    assert_eq!(max, 30.0);
    assert!(w.is_some());
    let (max, w) = warn(Vec::new(), &[1.0, 0.0, -30.0, 2.0]);
    assert_eq!(max, 30.0);
    assert!(w.unwrap().contains("the regression uses no row of Phi"));
    let (max, w) = warn(vec![0, 1], &[10.0, -10.0, 0.0, 1.0]);
    assert_eq!(max, 10.0);
    assert!(w.is_none());
}

/// The terminal text of a report, line by line.
#[test]
fn report_text_lists_every_number() {
    let r = analyse(
        &["theta1", "theta2"],
        |t| vec![t.sin(), 2.0 * t.sin()],
        1e-3,
        4.0 * PI,
        1e-3,
    );
    let text = r.text();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5, "{text}");
    assert_eq!(lines[0], "regression with 2 entries: G = [theta1, theta2]");
    assert_eq!(
        lines[1],
        "interval excitation with delta = 1e-3: not within the horizon"
    );
    assert_eq!(
        lines[2],
        "stacked regressors: rank 1 of 2 (full rank not within the horizon; numerical rank of \
         the final Gramian 1, counting eigenvalues above 1e-9 of the largest)"
    );
    assert!(
        lines[3].starts_with("final Gramian int_0^T psi^T psi: lambda_min = ")
            && lines[3].contains(&format!("lambda_max = {:.4e}", r.lambda_max)),
        "{}",
        lines[3]
    );
    assert!(
        lines[4].starts_with("  not excited (eigenvalue ")
            && (lines[4].ends_with("+0.894*theta1 -0.447*theta2")
                || lines[4].ends_with("-0.894*theta1 +0.447*theta2")),
        "{}",
        lines[4]
    );
    let r = analyse(&["theta1"], |t| vec![1.0 + t], 1e-2, 1.0, 0.5);
    assert!(
        r.text()
            .contains("interval excitation with delta = 5e-1: t = "),
        "{}",
        r.text()
    );
}

/// In a closed loop the analysis reads the observer's regression at every sample: on the
/// bundled levine_marino scenario every sample is recorded, the regression is full rank and
/// interval exciting.
#[test]
fn the_monitor_reads_the_closed_loop_regression() {
    use gpebo::simulation::{run, Monitor, Scenario, ScenarioFile};
    let sc = Scenario::resolve(
        ScenarioFile::read(std::path::Path::new("scenarios/levine_marino.toml")).unwrap(),
    )
    .unwrap();
    let reg = &sc.design.regression;
    let g: Vec<String> = reg.g.iter().map(|e| e.to_text(&reg.symbols)).collect();
    let m = g.len();
    let mut exc = Excitation::new(
        g,
        reg.equations.len(),
        sc.sample,
        1.0,
        1e-6,
        reg.rows_for_regression.clone(),
    );
    let (_, result) = run(&sc, &mut [&mut exc as &mut dyn Monitor]);
    assert!(result.is_ok(), "{result:?}");
    let r = exc.report();
    let samples = (sc.t_end / sc.sample).round() as usize + 1;
    assert_eq!(r.time.len(), samples);
    assert_eq!(*r.time.last().unwrap(), sc.t_end);
    assert_eq!((r.rank, r.final_rank), (m, m));
    assert!(
        r.ie_time.is_some() && r.lambda_min > 1e-6,
        "{}",
        r.lambda_min
    );
    assert!(r.unexcited.is_empty());
}

/// An entry whose regressor column is identically zero is the unexcited direction `e_k`, and
/// the report names that entry alone: the components below 1e-3 of each direction are left
/// out, the others kept with their value.
#[test]
fn an_entry_never_excited_is_named_alone() {
    let r = analyse(
        &["theta1", "theta2", "theta3"],
        |t| vec![0.0, t.sin(), t.cos()],
        1e-3,
        4.0 * PI,
        1e-3,
    );
    assert_eq!((r.rank, r.final_rank), (2, 2));
    assert_eq!(r.unexcited.len(), 1);
    let d = &r.unexcited[0];
    assert_eq!(d.eigenvalue, 0.0);
    assert_eq!(d.components.len(), 1, "{:?}", d.components);
    assert_eq!(d.components[0].0, "theta1");
    assert_eq!(d.components[0].1.abs(), 1.0);
}
