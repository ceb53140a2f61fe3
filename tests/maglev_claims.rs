//! Every claim of `docs/maglev.md`, each on the variant of the scenario the page describes,
//! and the excitation of the paper's unstructured 14-entry regression (NOTES erratum 8)
//! along a run that reaches its end.

use gpebo::excitation::Excitation;
use gpebo::simulation::{run, Recorder, RunError, Scenario, ScenarioFile, Summary};
use std::path::Path;
use std::sync::Arc;

/// `scenarios/<base>` with textual edits, resolved from `scenarios/`.
fn variant(base: &str, edits: &[(&str, &str)]) -> Scenario {
    let mut text = std::fs::read_to_string(format!("scenarios/{base}")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{base} has no `{from}`");
        text = text.replacen(from, to, 1);
    }
    let file = ScenarioFile::parse(base, Arc::new(text), Some(Path::new("scenarios"))).unwrap();
    Scenario::resolve(file).unwrap_or_else(|e| panic!("{base}: {e}"))
}

fn simulate(sc: &Scenario) -> (Summary, Result<(), RunError>) {
    let mut rec = Recorder::default();
    let (stats, result) = run(sc, &mut [&mut rec]);
    (Summary::new(sc, &rec, stats, &result), result)
}

/// The controller reading the true state (the page's "exact state feedback").
const TRUE_STATE: (&str, &str) = (
    "u = 'R*y - Kp*((x1_hat - x1s)/alpha + (x2_hat - x2s)) - (alpha/m + Kp)*x3_hat'",
    "u = 'R*y - Kp*((x1 - x1s)/alpha + (x2 - x2s)) - (alpha/m + Kp)*x3'",
);

/// "The paper exactly as printed": the loop leaves any sensible range within 0.3 ms. The RK4
/// resolution check stops it at 0.23 ms (an estimate jumps and two half steps disagree),
/// before x1 becomes NaN at 0.28 ms.
#[test]
fn the_paper_as_printed_fails_at_0_28_ms() {
    let sc =
        Scenario::resolve(ScenarioFile::read(Path::new("scenarios/maglev_paper.toml")).unwrap())
            .unwrap();
    let (_, result) = simulate(&sc);
    match result {
        Err(RunError::NonFinite { signal, t, .. }) => {
            assert_eq!(signal, "x1");
            assert!((t - 0.000280).abs() < 1e-6, "{t}");
        }
        Err(RunError::Unresolved { t, .. }) => assert!(t < 0.3e-3, "{t}"),
        other => panic!("{other:?}"),
    }
}

/// Change 1: with the printed `(R/k)·y` even exact state feedback is unstable (the ball
/// hits the magnet at 0.3 ms); with `R·y` exact state feedback levitates the ball.
#[test]
fn feed_forward_r_over_k_is_unstable_even_with_the_true_state() {
    let (from, to) = TRUE_STATE;
    let printed = to.replacen("R*y", "(R/k)*y", 1);
    let sc = variant(
        "maglev.toml",
        &[(from, &printed), ("t_end = 2.0", "t_end = 0.01")],
    );
    let (s, result) = simulate(&sc);
    assert!(s.uses_true_state);
    // The ball reaches the magnet, or the loop leaves what RK4 resolves first.
    match result {
        Err(RunError::Limit { signal, t, .. }) => {
            assert_eq!(signal, "x2");
            assert!(t < 0.5e-3, "{t}");
        }
        Err(RunError::Unresolved { t, .. }) => assert!(t < 0.5e-3, "{t}"),
        other => panic!("{other:?}"),
    }
    let sc = variant("maglev.toml", &[TRUE_STATE]);
    let (s, result) = simulate(&sc);
    assert!(result.is_ok(), "{result:?}");
    assert!(s.success);
}

/// Change 2/3: the 14-entry regression with LS+DREM: Δ ≡ 0, θ̃ does not move, the ball
/// falls at 1.8 s.
#[test]
fn unstructured_regression_with_drem_never_moves_and_the_ball_falls() {
    let sc = variant(
        "maglev.toml",
        &[(
            "structured_regression = true",
            "structured_regression = false",
        )],
    );
    assert_eq!(sc.design.regression.g.len(), 14);
    let (s, result) = simulate(&sc);
    match result {
        Err(RunError::Limit { signal, t, .. }) => {
            assert_eq!(signal, "x2");
            assert!((t - 1.8).abs() < 0.05, "{t}");
        }
        other => panic!("{other:?}"),
    }
    // θ̂ stays at θ̂(0) = 0 (Δ is zero up to round-off, θ̂ moves by 1e-117): ‖θ̃‖ is ‖θ‖
    // from start to end.
    let size = s.theta.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    assert!(
        s.theta_hat.iter().all(|t| t.abs() < 1e-12 * size),
        "{:?}",
        s.theta_hat
    );
    assert!(
        (s.theta_error.as_ref().unwrap().last - s.theta_error.as_ref().unwrap().initial).abs()
            < 1e-12 * size
    );
}

/// Change 3: LS only with the scenario's gains reaches 1 % at 1.75 s and not 0.1 % in 2 s.
#[test]
fn ls_only_reaches_1_percent_at_1_75_s() {
    let sc = variant(
        "maglev.toml",
        &[
            ("kind = \"ls+drem\"", "kind = \"ls\""),
            ("gamma_i = 1e4\n", ""),
        ],
    );
    let (s, result) = simulate(&sc);
    assert!(result.is_ok(), "{result:?}");
    let t1 = s.theta_error.as_ref().unwrap().t_1pct.expect("1 % reached");
    assert!((t1 - 1.75).abs() < 0.03, "{t1}");
    assert!(s.theta_error.as_ref().unwrap().t_01pct.is_none());
}

/// Erratum 8 along a run that reaches its end (LS only, 2 s): the paper's 14-entry
/// regressor has exactly six directions that are never excited, the six monomials the
/// structure of Φ drops, each with eigenvalue exactly 0; the other 8 are excited.
#[test]
fn unstructured_maglev_regression_has_the_six_dropped_monomials_as_null_directions() {
    let sc = variant(
        "maglev.toml",
        &[
            (
                "structured_regression = true",
                "structured_regression = false",
            ),
            ("kind = \"ls+drem\"", "kind = \"ls\""),
            ("gamma_i = 1e4\n", ""),
        ],
    );
    let reg = &sc.design.regression;
    let g: Vec<String> = reg.g.iter().map(|e| e.to_text(&reg.symbols)).collect();
    assert_eq!(g.len(), 14);
    let structured = variant("maglev.toml", &[]);
    let sr = &structured.design.regression;
    let dropped: Vec<String> = sr.dropped.iter().map(|e| e.to_text(&sr.symbols)).collect();
    assert_eq!(dropped.len(), 6);
    let mut exc = Excitation::new(
        g.clone(),
        reg.equations.len(),
        sc.sample,
        0.1,
        1e-3,
        reg.rows_for_regression.clone(),
    );
    let (_, result) = run(&sc, &mut [&mut exc as &mut dyn gpebo::simulation::Monitor]);
    assert!(result.is_ok(), "the run must reach its end: {result:?}");
    let rep = exc.report();
    assert_eq!(*rep.time.last().unwrap(), sc.t_end);
    let zero: Vec<&gpebo::excitation::Direction> = rep
        .unexcited
        .iter()
        .filter(|d| d.eigenvalue == 0.0)
        .collect();
    assert_eq!(zero.len(), 6, "{:?}", rep.unexcited);
    let mut null: Vec<String> = zero
        .iter()
        .map(|d| {
            assert_eq!(d.components.len(), 1, "{d:?}");
            assert!((d.components[0].1.abs() - 1.0).abs() < 1e-12);
            d.components[0].0.clone()
        })
        .collect();
    null.sort();
    let mut expect = dropped.clone();
    expect.sort();
    assert_eq!(null, expect);
    // Every other direction is excited (eigenvalue > 0). The reported numerical rank uses a
    // threshold of 1e-9 λ_max, under which the weakest of the 8 (about 2e-10 λ_max on this
    // run) falls: 7 or 8, never more than 8.
    assert!(rep.unexcited.iter().filter(|d| d.eigenvalue > 0.0).count() <= 8);
    assert!(rep.rank == 7 || rep.rank == 8, "{}", rep.rank);
}
