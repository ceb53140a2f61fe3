//! Gradient estimator.

use super::common::{psi3, RegressionSim, ETA3};
use gpebo::estimation::{Estimator, Gradient};

#[test]
fn converges_on_exciting_regression() {
    // A moderate gain: with p = 1 a large gain only chases the projection
    // onto the current ψ(t) and converges more slowly (γ = 20 fails here).
    let est = Gradient::try_new(1, 1.0, vec![0.0; 3]).unwrap();
    assert_eq!(est.name(), "gradient");
    let mut sim = RegressionSim::new(est, &ETA3, 1, psi3);
    let s = sim.run(1e-2, 60.0, 1.0, |_, _, _| {});
    let err = sim.error(&s);
    assert!(err < 1e-5, "error {err}");
}

#[test]
fn per_entry_gain() {
    let est = Gradient::try_new(1, vec![1.0, 1.0, 0.5], vec![0.0; 3]).unwrap();
    let mut sim = RegressionSim::new(est, &ETA3, 1, psi3);
    let s = sim.run(1e-2, 80.0, 1.0, |_, _, _| {});
    assert!(sim.error(&s) < 1e-3);
}

/// `η̂' = Γ ψᵀ (Y − ψ η̂)` with three equations, two entries and one gain per entry, entry
/// by entry against the dense formula; the accessors, the state (η̂ itself, starting at
/// `η0`) and the name of a state entry.
#[test]
fn derivative_matches_the_formula_with_several_equations() {
    let (p, m) = (3, 2);
    let mut est = Gradient::try_new(p, vec![2.0, 0.5], vec![0.25, -1.5]).unwrap();
    assert_eq!((est.p(), est.m(), est.state_dim()), (3, 2, 2));
    let mut s = vec![7.0; 2];
    est.init(&mut s);
    assert_eq!(s, [0.25, -1.5]);
    let mut eta = vec![0.0; 2];
    est.estimate(&[0.125, 4.0], &mut eta);
    assert_eq!(eta, [0.125, 4.0]);
    assert_eq!(est.entry_name(1), "η̂2 (the estimate of entry 2 of G(θ))");

    let psi = [1.5, -0.25, 0.5, 2.0, -3.0, 0.75];
    let y = [0.3, -1.1, 2.4];
    let s = [0.4, -0.9];
    let mut ds = vec![f64::NAN; 2];
    est.derivative(&s, &y, &psi, &mut ds);
    let err: Vec<f64> = (0..p)
        .map(|r| y[r] - (0..m).map(|j| psi[r * m + j] * s[j]).sum::<f64>())
        .collect();
    let gamma = [2.0, 0.5];
    for j in 0..m {
        let expected = gamma[j] * (0..p).map(|r| psi[r * m + j] * err[r]).sum::<f64>();
        assert!(
            (ds[j] - expected).abs() < 1e-14,
            "{j}: {} vs {expected}",
            ds[j]
        );
    }
    // The numbers, worked by hand: e = [0.3 − 0.825, −1.1 + 1.6, 2.4 + 1.875].
    assert!((ds[0] - 2.0 * (1.5 * -0.525 + 0.5 * 0.5 - 3.0 * 4.275)).abs() < 1e-12);
}
