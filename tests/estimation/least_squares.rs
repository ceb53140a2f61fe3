//! Least squares with bounded-gain forgetting.

use super::common::{psi3, RegressionSim, ETA3};
use gpebo::estimation::{packed_index, Estimator, LeastSquares, LeastSquaresConfig, MatrixNorm};

fn ls(norm: MatrixNorm) -> LeastSquares {
    LeastSquares::try_new(
        1,
        LeastSquaresConfig {
            norm,
            ..LeastSquaresConfig::new(5.0, 1.0, 1.0, vec![0.0; 3])
        },
    )
    .unwrap()
}

#[test]
fn initial_state_layout() {
    let est = ls(MatrixNorm::Spectral);
    assert_eq!(est.state_dim(), 3 + 6 + 1);
    let mut s = vec![f64::NAN; est.state_dim()];
    est.init(&mut s);
    assert_eq!(est.eta_hat(&s), &[0.0; 3]);
    for i in 0..3 {
        for j in 0..3 {
            let v = est.f_packed(&s)[packed_index(3, i, j)];
            assert_eq!(v, if i == j { 1.0 } else { 0.0 });
        }
    }
    assert_eq!(est.z(&s), 1.0);
    assert_eq!(est.name(), "ls");
}

#[test]
fn converges_and_keeps_gain_bounded() {
    for norm in [MatrixNorm::Spectral, MatrixNorm::Frobenius] {
        let mut sim = RegressionSim::new(ls(norm), &ETA3, 1, psi3);
        let k = sim.est.k();
        let mut max_chi_violation: f64 = 0.0;
        let s = sim.run(1e-2, 40.0, 0.5, |_, sim, s| {
            // ‖F‖ ≤ k keeps χ ≥ 0 (up to integration error), and z ∈ (0, 1].
            max_chi_violation = max_chi_violation.max(-sim.est.last_chi());
            let z = sim.est.z(s);
            assert!(z > 0.0 && z <= 1.0 + 1e-12, "z = {z}");
        });
        let err = sim.error(&s);
        assert!(err < 1e-6, "{norm:?}: error {err}");
        assert!(
            max_chi_violation < 1e-6,
            "{norm:?}: χ went to {}",
            -max_chi_violation
        );
        if norm == MatrixNorm::Frobenius {
            assert!((k - 3f64.sqrt()).abs() < 1e-15);
        } else {
            assert_eq!(k, 1.0);
        }
    }
}

#[test]
fn spectral_norm_uses_warm_started_jacobi() {
    let mut sim = RegressionSim::new(ls(MatrixNorm::Spectral), &ETA3, 1, psi3);
    sim.run(1e-2, 5.0, 5.0, |_, _, _| {});
    let st = sim.est.jacobi().stats();
    assert_eq!(st.calls, 4 * 500);
    // Warm start: on average at most ~1–2 sweeps per call.
    assert!((st.sweeps as f64) / (st.calls as f64) < 2.0, "{st:?}");
}
