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
fn spectral_norm_uses_warm_started_laguerre_steps() {
    let mut sim = RegressionSim::new(ls(MatrixNorm::Spectral), &ETA3, 1, psi3);
    sim.run(1e-2, 5.0, 5.0, |_, _, _| {});
    let st = sim.est.tridiagonal().stats();
    assert_eq!(st.eigenvalue_calls, 4 * 500);
    assert_eq!(st.reductions, 4 * 500);
    // Warm start: a few Laguerre steps per call, and almost never a cold start.
    assert!(
        (st.laguerre_steps as f64) / (st.eigenvalue_calls as f64) < 5.0,
        "{st:?}"
    );
    assert!(st.cold_starts < 10, "{st:?}");
}

/// One derivative against the textbook formulas on full matrices, with more equations than
/// parameters (p = 3, m = 2), a non-diagonal `F`, `z ≠ 1` and `‖F‖ < k` (χ > 0):
/// `η̂' = γ F ψᵀ (Y − ψ η̂)`, `F' = −γ F ψᵀ ψ F + χ F`, `z' = −χ z`, `χ = χ0 (1 − ‖F‖/k)`.
#[test]
fn derivative_matches_the_formulas_with_several_equations() {
    let (p, m) = (3, 2);
    let psi = [0.7, -1.3, 2.1, 0.4, -0.6, 1.9];
    let y = [0.3, -1.1, 2.5];
    let eta = [0.8, -0.45];
    let f = [[0.9, 0.35], [0.35, 0.6]];
    let z = 0.7;
    let (gamma, chi0, f0, k) = (2.5, 1.5, 0.5, 4.0);
    for norm in [MatrixNorm::Spectral, MatrixNorm::Frobenius] {
        let mut est = LeastSquares::try_new(
            p,
            LeastSquaresConfig {
                norm,
                k: Some(k),
                ..LeastSquaresConfig::new(gamma, chi0, f0, eta.to_vec())
            },
        )
        .unwrap();
        let mut s = vec![0.0; est.state_dim()];
        s[..m].copy_from_slice(&eta);
        for i in 0..m {
            for j in i..m {
                s[m + packed_index(m, i, j)] = f[i][j];
            }
        }
        s[m + 3] = z;
        let mut ds = vec![f64::NAN; s.len()];
        est.derivative(&s, &y, &psi, &mut ds);

        let norm_f = match norm {
            MatrixNorm::Spectral => {
                let (a, b, c) = (f[0][0], f[0][1], f[1][1]);
                (a + c) / 2.0 + (((a - c) / 2.0).powi(2) + b * b).sqrt()
            }
            MatrixNorm::Frobenius => f.iter().flatten().map(|v| v * v).sum::<f64>().sqrt(),
        };
        let chi = chi0 * (1.0 - norm_f / k);
        assert!((est.last_chi() - chi).abs() < 1e-14, "{norm:?}");
        let err: Vec<f64> = (0..p)
            .map(|r| y[r] - (0..m).map(|j| psi[r * m + j] * eta[j]).sum::<f64>())
            .collect();
        // ψᵀ e and ψᵀ ψ.
        let pte: Vec<f64> = (0..m)
            .map(|j| (0..p).map(|r| psi[r * m + j] * err[r]).sum())
            .collect();
        let ptp = |i: usize, j: usize| (0..p).map(|r| psi[r * m + i] * psi[r * m + j]).sum::<f64>();
        for i in 0..m {
            let want: f64 = gamma * (0..m).map(|j| f[i][j] * pte[j]).sum::<f64>();
            assert!(
                (ds[i] - want).abs() < 1e-12,
                "{norm:?} eta {i}: {} vs {want}",
                ds[i]
            );
        }
        for i in 0..m {
            for j in i..m {
                let mut fpf = 0.0;
                for a in 0..m {
                    for b in 0..m {
                        fpf += f[i][a] * ptp(a, b) * f[b][j];
                    }
                }
                let want = -gamma * fpf + chi * f[i][j];
                let got = ds[m + packed_index(m, i, j)];
                assert!(
                    (got - want).abs() < 1e-12,
                    "{norm:?} F[{i},{j}]: {got} vs {want}"
                );
            }
        }
        assert!((ds[m + 3] + chi * z).abs() < 1e-14, "{norm:?} z");
    }
}

/// The accessors return the configuration and decode the state layout
/// `[η̂ (m) | F packed (m(m+1)/2) | z]`, the entries are named after it, and the warm-start
/// memory of the spectral norm goes through the estimator (p = 2, m = 3, f0 = 0.5 so that
/// `F(0) = 2 I`, whose largest eigenvalue is exactly 2).
#[test]
fn accessors_layout_entry_names_and_memory() {
    let eta0 = vec![0.1, -0.2, 0.3];
    let mut est =
        LeastSquares::try_new(2, LeastSquaresConfig::new(2.5, 1.5, 0.5, eta0.clone())).unwrap();
    assert_eq!((est.p(), est.m()), (2, 3));
    assert_eq!((est.gamma(), est.f0(), est.k()), (2.5, 0.5, 2.0));
    assert_eq!(est.eta0(), &eta0[..]);

    // A state with distinct entries: 0, 1, …, 9.
    let s: Vec<f64> = (0..10).map(f64::from).collect();
    assert_eq!(est.state_dim(), 10);
    assert_eq!(est.eta_hat(&s), &[0.0, 1.0, 2.0]);
    assert_eq!(est.f_packed(&s), &[3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
    assert_eq!(est.z(&s), 9.0);

    let names: Vec<String> = (0..10).map(|k| est.entry_name(k)).collect();
    assert_eq!(names[0], "η̂1 (the estimate of entry 1 of G(θ))");
    assert_eq!(names[2], "η̂3 (the estimate of entry 3 of G(θ))");
    assert_eq!(names[3], "F[1,1] (an entry of the least-squares gain F)");
    assert_eq!(names[4], "F[1,2] (an entry of the least-squares gain F)");
    assert_eq!(names[6], "F[2,2] (an entry of the least-squares gain F)");
    assert_eq!(names[8], "F[3,3] (an entry of the least-squares gain F)");
    assert_eq!(
        names[9],
        "z (the forgetting state of the least-squares gain)"
    );

    // Before any derivative: no warm start (NaN) and the smallest margin.
    let mut mem = Vec::new();
    est.memory(&mut mem);
    assert_eq!(mem.len(), 2);
    assert!(mem[0].is_nan());
    // One derivative at F(0) = 2 I: λ_max = 2 is remembered.
    let mut s0 = vec![0.0; 10];
    est.init(&mut s0);
    let mut ds = vec![0.0; 10];
    est.derivative(&s0, &[0.0, 0.0], &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0], &mut ds);
    let mut mem = Vec::new();
    est.memory(&mut mem);
    assert_eq!(mem.len(), 2);
    assert_eq!(mem[0], 2.0);
    // Restored into a fresh estimator, the memory is the reduction's.
    let mut other =
        LeastSquares::try_new(2, LeastSquaresConfig::new(2.5, 1.5, 0.5, eta0.clone())).unwrap();
    other.set_memory(&[1.25, 0.125]);
    let mut back = Vec::new();
    other.tridiagonal().memory(&mut back);
    assert_eq!(back, [1.25, 0.125]);
    // Forgetting through the mutable access clears it again.
    other.tridiagonal_mut().forget();
    let mut back = Vec::new();
    other.memory(&mut back);
    assert!(back[0].is_nan());
}

/// A derivative buffer one entry short of `m + m(m+1)/2 + 1` is refused by the size check
/// before anything is computed (in builds with debug assertions; without them the write of
/// `z'` is out of bounds).
#[cfg(debug_assertions)]
#[test]
#[should_panic(expected = "s.len() >= n && ds.len() >= n")]
fn a_derivative_buffer_one_entry_short_is_refused() {
    let mut est = ls(MatrixNorm::Spectral);
    let mut s = vec![0.0; est.state_dim()];
    est.init(&mut s);
    let mut ds = vec![0.0; est.state_dim() - 1];
    est.derivative(&s, &[1.0], &[1.0, 0.5, -0.5], &mut ds);
}
