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
