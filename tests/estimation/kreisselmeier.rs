//! Kreisselmeier regressor extension + DREM.

use super::common::{psi3, RegressionSim, ETA3};
use gpebo::estimation::{Estimator, KreisselmeierDrem, KreisselmeierDremConfig};

fn kd(indices: Option<Vec<usize>>) -> KreisselmeierDrem {
    KreisselmeierDrem::try_new(
        1,
        KreisselmeierDremConfig {
            a: 1.0,
            gamma: 1e4.into(),
            indices,
            eta0: vec![0.0; 3],
        },
    )
    .unwrap()
}

#[test]
fn identity_and_convergence() {
    let mut sim = RegressionSim::new(kd(None), &ETA3, 1, psi3);
    assert_eq!(sim.est.name(), "kreisselmeier+drem");
    let s = sim.run(1e-2, 40.0, 0.5, |t, sim, s| {
        let mut ycal = [0.0; 3];
        let delta = sim.est.extended_regression(s, &mut ycal);
        for i in 0..3 {
            let lhs = delta * ETA3[i];
            let scale = ycal[i].abs().max(lhs.abs()).max(1e-12);
            assert!((lhs - ycal[i]).abs() <= 1e-8 * scale, "t = {t} i = {i}");
        }
    });
    let err = sim.error(&s);
    assert!(err < 1e-4, "error {err}, estimate {:?}", sim.estimate(&s));
}

#[test]
fn entries_outside_index_set_report_eta0() {
    let mut sim = RegressionSim::new(kd(Some(vec![1])), &ETA3, 1, psi3);
    let s = sim.run(1e-2, 1.0, 1.0, |_, _, _| {});
    let eta = sim.estimate(&s);
    assert_eq!(eta[0], 0.0);
    assert_eq!(eta[2], 0.0);
    assert_eq!(sim.est.state_dim(), 6 + 3 + 1);
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The whole derivative with three equations, two entries, `a ≠ 1`, one gain per index and
/// the index set in reverse order, at a state with non-zero `Ω`, `q`, `θ̂`, against the
/// formulas with a dense `Ω`, `det` and `adj = det · Ω⁻¹` from nalgebra:
/// `Ω' = −aΩ + ψᵀψ`, `q' = −aq + ψᵀY`, `θ̂_k' = γ_k Δ (𝐘_{i_k} − Δ θ̂_k)`, `𝐘 = adj(Ω) q`.
#[test]
fn derivative_matches_the_formulas_with_several_equations() {
    let (p, m, a) = (3, 2, 0.7);
    let gammas = [2.0, 0.5];
    let idx = vec![1, 0];
    let mut est = KreisselmeierDrem::try_new(
        p,
        KreisselmeierDremConfig {
            a,
            gamma: gammas.to_vec().into(),
            indices: Some(idx.clone()),
            eta0: vec![0.25, -1.5],
        },
    )
    .unwrap();
    assert_eq!((est.p(), est.m(), est.state_dim()), (3, 2, 3 + 2 + 2));
    assert_eq!(est.indices(), [1, 0]);
    // Ω = [[2, 0.5], [0.5, 1.5]] packed, q, θ̂ (for entries 2 and 1).
    let s = [2.0, 0.5, 1.5, 0.3, -0.8, 0.9, -0.4];
    let psi = [1.5, -0.25, 0.5, 2.0, -3.0, 0.75];
    let y = [0.3, -1.1, 2.4];
    let mut ds = vec![f64::NAN; 7];
    est.derivative(&s, &y, &psi, &mut ds);

    let om = nalgebra::Matrix2::new(2.0, 0.5, 0.5, 1.5);
    let q = nalgebra::Vector2::new(0.3, -0.8);
    let det = om.determinant();
    let ycal = om.try_inverse().unwrap() * q * det;
    let mut expected = [0.0; 7];
    let packed = [(0, 0), (0, 1), (1, 1)];
    for (k, &(i, j)) in packed.iter().enumerate() {
        let g: f64 = (0..p).map(|r| psi[r * m + i] * psi[r * m + j]).sum();
        expected[k] = -a * s[k] + g;
    }
    for j in 0..m {
        let g: f64 = (0..p).map(|r| psi[r * m + j] * y[r]).sum();
        expected[3 + j] = -a * s[3 + j] + g;
    }
    for (k, &i) in idx.iter().enumerate() {
        expected[5 + k] = gammas[k] * det * (ycal[i] - det * s[5 + k]);
    }
    assert!(
        max_abs_diff(&ds, &expected) < 1e-12,
        "{ds:?} vs {expected:?}"
    );
    // Worked by hand: Ω' = −0.7 Ω + [11.5, −1.625, 4.625], Δ = 2.75.
    assert!((ds[0] - (-1.4 + 11.5)).abs() < 1e-12 && (ds[1] - (-0.35 - 1.625)).abs() < 1e-12);
    assert!((det - 2.75).abs() < 1e-15);

    let mut yc = [0.0; 2];
    let delta = est.extended_regression(&s, &mut yc);
    assert!((delta - det).abs() < 1e-12, "{delta}");
    assert!(max_abs_diff(&yc, ycal.as_slice()) < 1e-12, "{yc:?}");
}

/// The state starts at `[0 | 0 | η0 of the indices]`; the estimate is `θ̂` at the indices
/// and `η0` elsewhere; each state entry is named.
#[test]
fn init_estimate_and_entry_names_follow_the_index_set() {
    let est_cfg = |indices| KreisselmeierDremConfig {
        a: 1.0,
        gamma: 1.0.into(),
        indices,
        eta0: vec![0.25, -1.5, 3.0],
    };
    let mut est = KreisselmeierDrem::try_new(1, est_cfg(Some(vec![2, 0]))).unwrap();
    assert_eq!(est.state_dim(), 6 + 3 + 2);
    let mut s = vec![7.0; 11];
    est.init(&mut s);
    assert_eq!(s, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.25]);
    s[9] = 11.0;
    s[10] = -13.0;
    let mut eta = vec![0.0; 3];
    est.estimate(&s, &mut eta);
    assert_eq!(eta, [-13.0, -1.5, 11.0]);
    let names: Vec<String> = (0..11).map(|k| est.entry_name(k)).collect();
    assert_eq!(
        names,
        [
            "Ω[1,1] (an entry of the filtered Gramian Ω)",
            "Ω[1,2] (an entry of the filtered Gramian Ω)",
            "Ω[1,3] (an entry of the filtered Gramian Ω)",
            "Ω[2,2] (an entry of the filtered Gramian Ω)",
            "Ω[2,3] (an entry of the filtered Gramian Ω)",
            "Ω[3,3] (an entry of the filtered Gramian Ω)",
            "q1 (an entry of the filtered ψᵀY)",
            "q2 (an entry of the filtered ψᵀY)",
            "q3 (an entry of the filtered ψᵀY)",
            "θ̂3 (the DREM estimate of θ3)",
            "θ̂1 (the DREM estimate of θ1)",
        ]
    );
    // Every index: the whole estimate is the DREM state.
    let mut all = KreisselmeierDrem::try_new(1, est_cfg(None)).unwrap();
    assert_eq!(all.indices(), [0, 1, 2]);
    assert_eq!(all.state_dim(), 12);
    let s: Vec<f64> = (0..12).map(|k| k as f64).collect();
    all.estimate(&s, &mut eta);
    assert_eq!(eta, [9.0, 10.0, 11.0]);
}
