//! Finite-time least squares over the growing window: the state is `[Ω packed | b]`, the
//! estimate the solution of `Ω η = b` in the directions of the equilibrated `DΩD` whose
//! eigenvalue exceeds `δ λ_max`, `η0` in the others.

use super::common::{psi3, RegressionSim, ETA3};
use gpebo::estimation::{packed_index, Estimator, FiniteTime, FiniteTimeConfig, Weighting};
use nalgebra::{DMatrix, DVector, SymmetricEigen};

fn ft(p: usize, delta: f64, eta0: Vec<f64>) -> FiniteTime {
    FiniteTime::try_new(
        p,
        FiniteTimeConfig {
            delta,
            eta0,
            weighting: Weighting::None,
        },
    )
    .unwrap()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The shape of the state, its start, and the name.
#[test]
fn state_layout_init_and_name() {
    let est = ft(1, 1e-10, vec![0.5; 3]);
    assert_eq!(est.name(), "finite-time");
    // Ω packed (3·4/2 = 6) and b (3).
    assert_eq!(est.state_dim(), 9);
    assert_eq!(ft(2, 1e-10, vec![0.0; 5]).state_dim(), 15 + 5);
    let mut s = vec![7.0; 9];
    est.init(&mut s);
    assert_eq!(s, vec![0.0; 9]);
}

/// `d/dt [Ω | b] = [ψᵀψ | ψᵀY]` with three equations and a non-symmetric ψ, entry by entry
/// against the dense products; the state does not enter.
#[test]
fn derivative_is_psi_t_psi_and_psi_t_y_with_several_equations() {
    let (p, m) = (3, 2);
    let mut est = ft(p, 1e-10, vec![0.0; m]);
    let psi = [1.5, -0.25, 0.5, 2.0, -3.0, 0.75];
    let y = [0.3, -1.1, 2.4];
    let s = vec![9.0; est.state_dim()];
    let mut ds = vec![f64::NAN; est.state_dim()];
    est.derivative(&s, &y, &psi, &mut ds);
    let mut expected = vec![0.0; 3 + m];
    for i in 0..m {
        for j in i..m {
            expected[packed_index(m, i, j)] = (0..p).map(|r| psi[r * m + i] * psi[r * m + j]).sum();
        }
        expected[3 + i] = (0..p).map(|r| psi[r * m + i] * y[r]).sum();
    }
    // Worked by hand: Ω' = [11.5, -1.625, 4.625], b' = [-7.3, -0.475].
    assert_eq!(expected[..3], [11.5, -1.625, 4.625]);
    assert!(max_abs_diff(&expected[3..], &[-7.3, -0.475]) < 1e-14);
    assert!(
        max_abs_diff(&ds, &expected) < 1e-14,
        "{ds:?} vs {expected:?}"
    );
}

/// Before any data (`Ω = 0`) the estimate is `η0`; with exciting noise-free data it is `η`
/// to round-off whatever `η0` (`η0 + Ω⁻¹(b − Ω η0) = Ω⁻¹ b`).
#[test]
fn exact_once_excited_whatever_eta0() {
    for eta0 in [vec![0.0; 3], vec![3.0, 1.0, -4.0]] {
        let mut sim = RegressionSim::new(ft(1, 1e-10, eta0.clone()), &ETA3, 1, psi3);
        let s0 = sim.initial_state();
        assert_eq!(sim.estimate(&s0), eta0);
        let s = sim.run(1e-2, 5.0, 0.5, |_, _, _| {});
        let err = sim.error(&s);
        assert!(
            err < 1e-9,
            "eta0 {eta0:?}: error {err}, {:?}",
            sim.estimate(&s)
        );
    }
}

/// The equilibration makes the threshold independent of the units of the entries: entries
/// of size 1e4 and 1e-4 (the information matrix's diagonal 1e16 apart) are both excited and
/// estimated exactly; without the scaling the small one would fall under `δ λ_max`.
#[test]
fn entries_of_very_different_sizes_are_both_estimated() {
    let eta = [2.0e-4, -3.0e4];
    let mut sim = RegressionSim::new(ft(1, 1e-10, vec![0.0; 2]), &eta, 1, |t, psi| {
        psi[0] = 1e4 * t.sin();
        psi[1] = 1e-4 * (1.0 + t.cos());
    });
    let s = sim.run(1e-2, 6.0, 1.0, |_, _, _| {});
    let est = sim.estimate(&s);
    for k in 0..2 {
        assert!(
            ((est[k] - eta[k]) / eta[k]).abs() < 1e-8,
            "entry {k}: {} vs {}",
            est[k],
            eta[k]
        );
    }
}

/// A regressor entry that is identically zero carries no information: that entry stays at
/// `η0`, the others are exact.
#[test]
fn an_entry_never_excited_keeps_eta0() {
    let eta = [1.0, -2.0, 0.5];
    let mut sim = RegressionSim::new(ft(1, 1e-10, vec![0.25, 0.75, -1.0]), &eta, 1, |t, psi| {
        psi[0] = t.sin();
        psi[1] = 0.0;
        psi[2] = 1.0;
    });
    let s = sim.run(1e-2, 5.0, 1.0, |_, _, _| {});
    let est = sim.estimate(&s);
    assert!((est[0] - 1.0).abs() < 1e-9, "{est:?}");
    assert_eq!(est[1], 0.75);
    assert!((est[2] - 0.5).abs() < 1e-9, "{est:?}");
}

/// `Ω`, `b` of the state and the eigen-decomposition of `DΩD`, computed independently.
fn equilibrated(
    s: &[f64],
    m: usize,
) -> (
    DMatrix<f64>,
    DVector<f64>,
    SymmetricEigen<f64, nalgebra::Dyn>,
) {
    let om = DMatrix::from_fn(m, m, |i, j| s[packed_index(m, i.min(j), i.max(j))]);
    let b = DVector::from_fn(m, |i, _| s[m * (m + 1) / 2 + i]);
    let d = DMatrix::from_fn(
        m,
        m,
        |i, j| if i == j { 1.0 / om[(i, i)].sqrt() } else { 0.0 },
    );
    let e = SymmetricEigen::new(&d * &om * &d);
    (om, b, e)
}

/// The threshold is `δ · λ_max` of `DΩD`: on nearly collinear data (`ψ = [sin t, sin t +
/// 1e-3 cos t, 1]`), the weak direction of `DΩD` (eigenvalue `λ_w`, computed here with
/// nalgebra) counts as excited for `δ = 0.9 λ_w/λ_max`, and the estimate is exact; for
/// `δ = 1.1 λ_w/λ_max` it does not, and the estimate is the least-squares solution in the
/// other directions with `η0` along `D q_w`: `η̂ = η0 + D Σ_{j≠w} q_j q_jᵀ D (b − Ωη0)/λ_j`.
#[test]
fn the_threshold_is_delta_times_lambda_max_of_the_equilibrated_matrix() {
    let eta = [1.0, -2.0, 0.5];
    let eta0 = vec![0.5, 0.25, -0.75];
    let regressor = |t: f64, psi: &mut [f64]| {
        psi[0] = t.sin();
        psi[1] = t.sin() + 1e-3 * t.cos();
        psi[2] = 1.0;
    };
    // The state does not depend on δ: integrate once to learn λ_w / λ_max.
    let mut sim = RegressionSim::new(ft(1, 1e-10, eta0.clone()), &eta, 1, regressor);
    let s = sim.run(1e-2, 6.0, 1.0, |_, _, _| {});
    let m = 3;
    let (om, b, e) = equilibrated(&s, m);
    let (w, lw) = e
        .eigenvalues
        .iter()
        .copied()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    let lmax = e.eigenvalues.max();
    let ratio = lw / lmax;
    // The weak direction is weak but far above round-off, and λ_max is well above 1 (so
    // δ·λ_max and δ/λ_max differ).
    assert!(ratio > 1e-9 && ratio < 1e-5, "{ratio}");
    assert!(lmax > 1.5, "{lmax}");

    let mut excited = ft(1, 0.9 * ratio, eta0.clone());
    let mut got = vec![0.0; m];
    excited.estimate(&s, &mut got);
    assert!(max_abs_diff(&got, &eta) < 1e-6, "{got:?}");

    let mut not_excited = ft(1, 1.1 * ratio, eta0.clone());
    not_excited.estimate(&s, &mut got);
    let d = DVector::from_fn(m, |i, _| 1.0 / om[(i, i)].sqrt());
    let r = (&b - &om * DVector::from_vec(eta0.clone())).component_mul(&d);
    let mut expected = DVector::from_vec(eta0.clone());
    for j in (0..m).filter(|&j| j != w) {
        let q = e.eigenvectors.column(j);
        expected += (q.dot(&r) / e.eigenvalues[j]) * q.component_mul(&d);
    }
    let scale = expected.amax();
    for k in 0..m {
        assert!(
            (got[k] - expected[k]).abs() < 1e-9 * scale,
            "entry {k}: {} vs {}",
            got[k],
            expected[k]
        );
    }
    // And it is not the exact η: the weak direction was left at η0.
    assert!(max_abs_diff(&got, &eta) > 1e-2, "{got:?}");
}

/// The warm-started eigen basis is the memory a checkpoint keeps: after estimates it is
/// `[1, warm count, basis (m²)]`, restored exactly into a fresh estimator, which then
/// continues bit for bit.
#[test]
fn memory_is_the_eigen_basis_and_restores_bit_for_bit() {
    let mut sim = RegressionSim::new(ft(1, 1e-10, vec![0.0; 3]), &ETA3, 1, psi3);
    let mut states = Vec::new();
    sim.run(1e-2, 2.0, 0.1, |_, sim, s| {
        sim.estimate(s);
        states.push(s.to_vec());
    });
    // The estimator that ran has a basis; re-run its estimates up to the middle.
    let mut a = ft(1, 1e-10, vec![0.0; 3]);
    let mut eta = vec![0.0; 3];
    let mid = states.len() / 2;
    for s in &states[..mid] {
        a.estimate(s, &mut eta);
    }
    let mut mem = Vec::new();
    a.memory(&mut mem);
    assert_eq!(mem.len(), 2 + 9);
    assert_eq!(mem[0], 1.0);
    assert!(mem[2..].iter().any(|v| *v != 0.0 && *v != 1.0), "{mem:?}");
    let mut b = ft(1, 1e-10, vec![0.0; 3]);
    b.set_memory(&mem);
    let mut mem_b = Vec::new();
    b.memory(&mut mem_b);
    assert_eq!(mem_b, mem);
    let (mut ea, mut eb) = (vec![0.0; 3], vec![0.0; 3]);
    for s in &states[mid..] {
        a.estimate(s, &mut ea);
        b.estimate(s, &mut eb);
        assert_eq!(ea, eb);
    }
    assert!(max_abs_diff(&ea, &ETA3) < 1e-9, "{ea:?}");
}

fn ft_weighted(p: usize, weighting: Weighting) -> FiniteTime {
    FiniteTime::try_new(
        p,
        FiniteTimeConfig {
            delta: 1e-10,
            eta0: vec![0.0; 2],
            weighting,
        },
    )
    .unwrap()
}

/// Normalised weighting: the derivative is the unweighted one times `1/(1 + ‖ψ‖²)`
/// (Frobenius norm over all equations), and with noise-free data the estimate is exact as
/// without weighting (any positive weight keeps `Ω η = b`).
#[test]
fn normalized_weighting_scales_the_derivative_and_stays_exact_without_noise() {
    let psi = [1.5, -0.25, 0.5, 2.0, -3.0, 0.75];
    let y = [0.3, -1.1, 2.4];
    let mut plain = ft_weighted(3, Weighting::None);
    let mut norm = ft_weighted(3, Weighting::Normalized);
    let s = vec![0.0; plain.state_dim()];
    let (mut d0, mut d1) = (vec![0.0; 5], vec![0.0; 5]);
    plain.derivative(&s, &y, &psi, &mut d0);
    norm.derivative(&s, &y, &psi, &mut d1);
    let w = 1.0 / (1.0 + psi.iter().map(|v| v * v).sum::<f64>());
    assert_eq!(w, Weighting::Normalized.weight(&psi));
    assert_eq!(Weighting::None.weight(&psi), 1.0);
    for (a, b) in d0.iter().zip(&d1) {
        assert!((a * w - b).abs() < 1e-15, "{d0:?} {d1:?}");
    }
    // η = (2, −1), ψ(t) = [10 sin t, 1]: exact once excited, with either weighting.
    for weighting in Weighting::ALL {
        let mut est = ft_weighted(1, weighting);
        let mut s = vec![0.0; est.state_dim()];
        let mut ds = vec![0.0; est.state_dim()];
        for k in 0..2000 {
            let t = 1e-2 * k as f64;
            let psi = [10.0 * t.sin(), 1.0];
            est.derivative(&s, &[2.0 * psi[0] - psi[1]], &psi, &mut ds);
            s.iter_mut().zip(&ds).for_each(|(x, d)| *x += 1e-2 * d);
        }
        let mut eta = [0.0; 2];
        est.estimate(&s, &mut eta);
        assert!(
            (eta[0] - 2.0).abs() < 1e-10 && (eta[1] + 1.0).abs() < 1e-10,
            "{weighting:?}: {eta:?}"
        );
    }
    assert_eq!(Weighting::parse("normalized"), Some(Weighting::Normalized));
    assert_eq!(Weighting::parse("none"), Some(Weighting::None));
    assert_eq!(Weighting::parse("Normalized"), None);
}

/// Noise whose size grows with the regressor, `Y = ψη + e`, `e ~ σ √(1 + ‖ψ‖²) N(0, 1)`, is
/// what the normalisation is for: weighting each sample by the inverse of its error variance
/// (up to σ², which cancels) is the weighted least-squares estimate, which has the smaller
/// variance (Gauss–Markov / Aitken). Over 200 seeded draws of the noise, the normalised
/// estimate's mean squared error is well below the unweighted one's; and with noise of one
/// size everywhere (`e ~ σ N(0, 1)`), unweighted least squares is the better one, so the
/// test measures what the weighting does, not a coincidence of the data.
#[test]
fn normalized_weighting_has_the_smaller_error_when_noise_grows_with_the_regressor() {
    // A deterministic normal stream (xorshift + Box–Muller): no test depends on a crate's RNG.
    struct Normal(u64);
    impl Normal {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn next(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }
    let eta = [2.0, -1.0];
    let mse = |weighting: Weighting, grows: bool| -> f64 {
        let mut total = 0.0;
        for seed in 1..=200u64 {
            let mut rng = Normal(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
            let mut est = ft_weighted(1, weighting);
            let mut s = vec![0.0; est.state_dim()];
            let mut ds = vec![0.0; est.state_dim()];
            for k in 0..400 {
                let t = 0.05 * k as f64;
                // Bursts: the regressor is 20 times larger for a fifth of the time.
                let a = if (k / 20) % 5 == 0 { 20.0 } else { 1.0 };
                let psi = [a * t.sin(), 1.0];
                let size: f64 = if grows {
                    (1.0 + psi[0] * psi[0] + psi[1] * psi[1]).sqrt()
                } else {
                    1.0
                };
                let y = psi[0] * eta[0] + psi[1] * eta[1] + 0.1 * size * rng.next();
                est.derivative(&s, &[y], &psi, &mut ds);
                s.iter_mut().zip(&ds).for_each(|(x, d)| *x += 0.05 * d);
            }
            let mut e = [0.0; 2];
            est.estimate(&s, &mut e);
            total += (e[0] - eta[0]).powi(2) + (e[1] - eta[1]).powi(2);
        }
        total / 200.0
    };
    let (plain, norm) = (mse(Weighting::None, true), mse(Weighting::Normalized, true));
    assert!(
        norm < 0.5 * plain,
        "noise growing with ψ: normalised MSE {norm:.3e}, unweighted {plain:.3e}"
    );
    let (plain, norm) = (
        mse(Weighting::None, false),
        mse(Weighting::Normalized, false),
    );
    assert!(
        plain < norm,
        "noise of one size: unweighted MSE {plain:.3e}, normalised {norm:.3e}"
    );
}

/// `weighting` in a scenario: `"normalized"` reaches the estimator; anything else (here the
/// British spelling) is an error located at the value, with the accepted names.
#[test]
fn the_scenario_key_weighting_is_read_and_a_bad_value_is_located() {
    use gpebo::simulation::{Scenario, ScenarioFile, SetupError};
    use std::path::Path;
    use std::sync::Arc;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let base = std::fs::read_to_string(dir.join("prismatic_robot_compare.toml")).unwrap();
    let with = |w: &str| {
        base.replacen(
            "kind = \"finite-time\"",
            &format!("kind = \"finite-time\"\nweighting = \"{w}\""),
            1,
        )
    };
    let resolve = |text: &str| {
        let file =
            ScenarioFile::parse("robot.toml", Arc::new(text.to_string()), Some(&dir)).unwrap();
        Scenario::resolve(file)
    };
    let sc = resolve(&with("normalized")).unwrap();
    match &sc.estimator {
        gpebo::EstimatorConfig::FiniteTime(c) => assert_eq!(c.weighting, Weighting::Normalized),
        other => panic!("{other:?}"),
    }
    match &resolve(&base).unwrap().estimator {
        gpebo::EstimatorConfig::FiniteTime(c) => assert_eq!(c.weighting, Weighting::None),
        other => panic!("{other:?}"),
    }
    let text = with("normalised");
    let e = match resolve(&text) {
        Ok(_) => panic!("resolved"),
        Err(SetupError::Input(e)) => e,
        Err(e) => panic!("{e}"),
    };
    assert!(
        e.message.contains("unknown weighting `normalised`"),
        "{}",
        e.message
    );
    assert!(e.help.as_deref().unwrap_or("").contains("\"normalized\""));
    assert_eq!(e.path, "robot.toml");
    let line = text
        .lines()
        .position(|l| l.starts_with("weighting = "))
        .unwrap()
        + 1;
    assert_eq!((e.line, e.column), (line, 13));
}
