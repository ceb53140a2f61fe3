//! Batch least squares from the normal equations (issue 10, §2 "Batch").

use gpebo::estimation::{BatchError, BatchOptions, NormalEquations, RssSource};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// ψ(t), p = 2, m = 3.
fn psi_2x3(t: f64, psi: &mut [f64]) {
    psi.copy_from_slice(&[
        t.sin(),
        (2.0 * t).cos(),
        1.0,
        0.5 * t.cos(),
        0.0,
        t.sin() * t.cos(),
    ]);
}

fn apply(psi: &[f64], eta: &[f64], y: &mut [f64]) {
    let m = eta.len();
    for (r, yr) in y.iter_mut().enumerate() {
        *yr = (0..m).map(|j| psi[r * m + j] * eta[j]).sum();
    }
}

#[test]
fn exact_recovery() {
    let eta = [1.5, -2.0, 0.25];
    let mut ne = NormalEquations::new(3);
    let (mut psi, mut y) = ([0.0; 6], [0.0; 2]);
    for k in 0..2000 {
        psi_2x3(0.01 * k as f64, &mut psi);
        apply(&psi, &eta, &mut y);
        ne.add(&y, &psi, 1.0).unwrap();
    }
    assert_eq!(ne.equations(), 4000);
    let fit = ne.solve().unwrap();
    for (a, b) in fit.eta.iter().zip(&eta) {
        assert!((a - b).abs() < 1e-12, "{:?}", fit.eta);
    }
    assert_eq!((fit.rank, fit.dof, fit.samples), (3, 3997, 2000));
    assert!(fit.unexcited.is_empty() && fit.undetermined.is_empty());
    assert!(
        fit.rss <= fit.rss_rounding,
        "one-pass rss {} above its rounding bound {}",
        fit.rss,
        fit.rss_rounding
    );
    assert!(fit.condition.is_finite() && fit.condition >= 1.0);
    let mut pass = fit.residual_pass();
    for k in 0..2000 {
        psi_2x3(0.01 * k as f64, &mut psi);
        apply(&psi, &eta, &mut y);
        pass.add(&y, &psi, 1.0).unwrap();
    }
    let fit = fit.with_residual(&pass).unwrap();
    assert_eq!(fit.rss_source, RssSource::SecondPass);
    assert!(fit.residual_rms < 1e-14, "{}", fit.residual_rms);
    assert!(fit.half_width.unwrap().iter().all(|h| *h < 1e-12));
}

#[test]
fn rank_deficient_gives_the_unexcited_direction() {
    // ψ = [sin t, 2 sin t]: only η1 + 2 η2 is seen; (2, −1)/√5 is not.
    let mut ne = NormalEquations::new(2);
    for k in 0..500 {
        let s = (0.02 * k as f64).sin();
        ne.add(&[3.0 * s], &[s, 2.0 * s], 1.0).unwrap();
    }
    let fit = ne.solve().unwrap();
    assert_eq!(fit.rank, 1);
    assert_eq!(fit.unexcited.len(), 1);
    let v = &fit.unexcited[0].direction;
    let r5 = 5f64.sqrt();
    assert!(
        (v[0] - 2.0 / r5).abs() < 1e-10 && (v[1] + 1.0 / r5).abs() < 1e-10,
        "{v:?}"
    );
    assert!(fit.unexcited[0].relative_eigenvalue < 1e-10);
    assert_eq!(fit.undetermined, [0, 1]);
    // The fit itself is exact (the seen combination is right) and finite.
    assert!(
        (fit.eta[0] + 2.0 * fit.eta[1] - 3.0).abs() < 1e-12,
        "{:?}",
        fit.eta
    );
    assert!(fit.condition.is_infinite() || fit.condition > 1e14);
    assert!(fit.half_width.unwrap().iter().all(|h| h.is_infinite()));
}

#[test]
fn a_partly_unexcited_problem_still_determines_the_rest() {
    // ψ = [sin t, 2 sin t, cos t, 0]: η3 determined, η1, η2 and η4 not.
    let eta = [1.0, 1.0, -0.7, 4.0];
    let mut ne = NormalEquations::new(4);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let noise = Normal::new(0.0, 1e-3).unwrap();
    for k in 0..1000 {
        let t = 0.01 * k as f64;
        let psi = [t.sin(), 2.0 * t.sin(), t.cos(), 0.0];
        let y = psi.iter().zip(&eta).map(|(a, b)| a * b).sum::<f64>() + noise.sample(&mut rng);
        ne.add(&[y], &psi, 1.0).unwrap();
    }
    let fit = ne.solve().unwrap();
    assert_eq!(fit.rank, 2);
    assert_eq!(fit.undetermined, [0, 1, 3]);
    let hw = fit.half_width.unwrap();
    assert!(hw[2].is_finite() && (fit.eta[2] - eta[2]).abs() < hw[2]);
    assert!(hw[0].is_infinite() && hw[1].is_infinite() && hw[3].is_infinite());
    // The unused column is reported on its own: e4.
    assert!(fit
        .unexcited
        .iter()
        .any(|d| (d.direction[3] - 1.0).abs() < 1e-12));
}

#[test]
fn equilibration_keeps_badly_scaled_parameters() {
    // Columns 10¹² apart in scale: cond(ψᵀψ) ~ 10²⁴, but nothing is unexcited.
    let eta = [3e-6, 7e6];
    let mut ne = NormalEquations::new(2);
    for k in 0..400 {
        let t = 0.05 * k as f64;
        let psi = [1e6 * t.sin(), 1e-6 * t.cos()];
        ne.add(&[psi[0] * eta[0] + psi[1] * eta[1]], &psi, 1.0)
            .unwrap();
    }
    let fit = ne.solve().unwrap();
    assert_eq!(fit.rank, 2, "{:?}", fit.unexcited);
    assert!(fit.condition > 1e20, "{}", fit.condition);
    assert!(
        fit.condition_equilibrated < 10.0,
        "{}",
        fit.condition_equilibrated
    );
    for (a, b) in fit.eta.iter().zip(&eta) {
        assert!(((a - b) / b).abs() < 1e-10, "{:?}", fit.eta);
    }
}

/// The dense reference: stacked Ψ (N × m), Y (N), weights.
struct Dense {
    psi: Vec<f64>,
    y: Vec<f64>,
    w: Vec<f64>,
    m: usize,
}

impl Dense {
    fn solve(&self) -> (DVector<f64>, f64, DMatrix<f64>, DMatrix<f64>) {
        let n = self.y.len();
        let sw: Vec<f64> = self.w.iter().map(|w| w.sqrt()).collect();
        let a = DMatrix::from_fn(n, self.m, |i, j| sw[i] * self.psi[i * self.m + j]);
        let y = DVector::from_fn(n, |i, _| sw[i] * self.y[i]);
        let ata = a.transpose() * &a;
        let inv = ata.clone().try_inverse().unwrap();
        let eta = a.clone().svd(true, true).solve(&y, 1e-300).unwrap();
        let r = &y - &a * &eta;
        let s2 = r.dot(&r) / (n - self.m) as f64;
        (eta, s2, inv * s2, ata)
    }
}

#[test]
fn covariance_matches_a_dense_computation() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let noise = Normal::new(0.0, 0.05).unwrap();
    let eta = [1.5, -2.0, 0.25];
    let mut ne = NormalEquations::new(3);
    let mut dense = Dense {
        psi: Vec::new(),
        y: Vec::new(),
        w: Vec::new(),
        m: 3,
    };
    let (mut psi, mut y) = ([0.0; 6], [0.0; 2]);
    for k in 0..300 {
        let t = 0.037 * k as f64;
        psi_2x3(t, &mut psi);
        apply(&psi, &eta, &mut y);
        y.iter_mut().for_each(|v| *v += noise.sample(&mut rng));
        let w = 1.0 + 0.5 * t.sin();
        ne.add(&y, &psi, w).unwrap();
        dense.psi.extend_from_slice(&psi);
        dense.y.extend_from_slice(&y);
        dense.w.extend([w, w]);
    }
    let fit = ne.solve().unwrap();
    let (eta_d, s2_d, cov_d, ata) = dense.solve();
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-300);
    for i in 0..3 {
        assert!(
            rel(fit.eta[i], eta_d[i]) < 1e-10,
            "{:?} vs {eta_d}",
            fit.eta
        );
    }
    assert!(
        rel(fit.sigma2.unwrap(), s2_d) < 1e-9,
        "{:?} vs {s2_d}",
        fit.sigma2
    );
    let cov = fit.cov.as_ref().unwrap();
    for i in 0..3 {
        for j in 0..3 {
            assert!(
                rel(cov[i * 3 + j], cov_d[(i, j)]) < 1e-9,
                "cov[{i},{j}] {} vs {}",
                cov[i * 3 + j],
                cov_d[(i, j)]
            );
        }
        assert!(
            rel(
                fit.half_width.as_ref().unwrap()[i],
                2.0 * cov_d[(i, i)].sqrt()
            ) < 1e-9
        );
    }
    // The condition number of ψᵀψ (weighted) against nalgebra's eigenvalues.
    let ev = ata.symmetric_eigenvalues();
    let cond_d = ev.max() / ev.min();
    assert!(
        rel(fit.condition, cond_d) < 1e-8,
        "{} vs {cond_d}",
        fit.condition
    );
    let mut info = vec![0.0; 9];
    ne.information(&mut info);
    for i in 0..3 {
        for j in 0..3 {
            assert!(rel(info[i * 3 + j], ata[(i, j)]) < 1e-12);
        }
    }
}

#[test]
fn coverage_of_the_two_sigma_band() {
    // 200 noisy problems: the true η lies inside η̂ ± 2σ̂ in about 95 % of the cases.
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let eta = [1.0, -0.5, 2.0];
    let sigma = 0.2;
    let noise = Normal::new(0.0, sigma).unwrap();
    let (mut inside, mut total) = (0, 0);
    let mut s2_mean = 0.0;
    for _ in 0..200 {
        let mut ne = NormalEquations::new(3);
        for k in 0..60 {
            let t = 0.1 * k as f64;
            let psi = [t.sin(), (0.7 * t).cos(), 1.0];
            let y = psi.iter().zip(&eta).map(|(a, b)| a * b).sum::<f64>() + noise.sample(&mut rng);
            ne.add(&[y], &psi, 1.0).unwrap();
        }
        let fit = ne.solve().unwrap();
        s2_mean += fit.sigma2.unwrap() / 200.0;
        let hw = fit.half_width.unwrap();
        for i in 0..3 {
            total += 1;
            if (fit.eta[i] - eta[i]).abs() <= hw[i] {
                inside += 1;
            }
        }
    }
    let frac = inside as f64 / total as f64;
    assert!((0.92..=0.98).contains(&frac), "coverage {frac}");
    assert!(
        (s2_mean / (sigma * sigma) - 1.0).abs() < 0.05,
        "σ̂² unbiased: {s2_mean}"
    );
}

#[test]
fn second_pass_fixes_the_cancellation() {
    // A large offset and a tiny noise: the one-pass RSS is lost in rounding; the second
    // pass gets it, and the reported rounding bound covers the one-pass error.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noise = Normal::new(0.0, 1e-9).unwrap();
    let eta = [1e6, 3.0];
    let mut ne = NormalEquations::new(2);
    let mut data = Vec::new();
    for k in 0..5000 {
        let t = 0.001 * k as f64;
        let psi = [1.0, t.sin()];
        let y = eta[0] + eta[1] * psi[1] + noise.sample(&mut rng);
        ne.add(&[y], &psi, 1.0).unwrap();
        data.push((y, psi));
    }
    let fit = ne.solve().unwrap();
    let mut pass = fit.residual_pass();
    for (y, psi) in &data {
        pass.add(&[*y], psi, 1.0).unwrap();
    }
    let one = fit.rss;
    let fit2 = fit.clone().with_residual(&pass).unwrap();
    let exact = fit2.rss;
    let rms = fit2.residual_rms;
    assert!((0.5e-9..2e-9).contains(&rms), "second-pass rms {rms}");
    assert!(
        (one - exact).abs() <= fit.rss_rounding,
        "{one} vs {exact}, bound {}",
        fit.rss_rounding
    );
    assert!(
        fit.rss_rounding > exact,
        "this case is cancellation-limited in one pass"
    );
    // A pass over other data is refused.
    let mut short = fit.residual_pass();
    short.add(&[1.0], &[1.0, 0.0], 1.0).unwrap();
    assert!(matches!(
        fit.with_residual(&short),
        Err(BatchError::PassMismatch { .. })
    ));
}

#[test]
fn merge_equals_one_accumulation() {
    let eta = [0.3, -1.0, 2.0];
    let (mut all, mut first, mut second) = (
        NormalEquations::new(3),
        NormalEquations::new(3),
        NormalEquations::new(3),
    );
    let (mut psi, mut y) = ([0.0; 6], [0.0; 2]);
    for k in 0..100 {
        psi_2x3(0.1 * k as f64, &mut psi);
        apply(&psi, &eta, &mut y);
        all.add(&y, &psi, 1.0).unwrap();
        if k < 40 { &mut first } else { &mut second }
            .add(&y, &psi, 1.0)
            .unwrap();
    }
    first.merge(&second).unwrap();
    let (a, b) = (all.solve().unwrap(), first.solve().unwrap());
    for i in 0..3 {
        assert!((a.eta[i] - b.eta[i]).abs() < 1e-13);
    }
    assert_eq!(a.equations, b.equations);
    assert!(first.merge(&NormalEquations::new(2)).is_err());
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let mut ne = NormalEquations::new(2);
    assert_eq!(
        ne.add(&[1.0], &[1.0], 1.0),
        Err(BatchError::Dimension { p: 1, m: 2, got: 1 })
    );
    assert!(matches!(
        ne.add(&[f64::NAN], &[1.0, 2.0], 1.0),
        Err(BatchError::NonFinite {
            what: "Y",
            index: 0,
            ..
        })
    ));
    assert!(matches!(
        ne.add(&[1.0], &[1.0, f64::INFINITY], 1.0),
        Err(BatchError::NonFinite {
            what: "ψ",
            index: 1,
            sample: 2,
            ..
        })
    ));
    assert_eq!(
        ne.add(&[1.0], &[1.0, 2.0], -1.0),
        Err(BatchError::Weight(-1.0))
    );
    assert_eq!(
        ne.solve(),
        Err(BatchError::NoData),
        "nothing was accumulated by the bad samples"
    );
    ne.add(&[1.0], &[1.0, 2.0], 0.0).unwrap();
    assert_eq!(
        ne.solve(),
        Err(BatchError::NoData),
        "a zero weight skips the sample"
    );
    ne.add(&[1.0], &[1.0, 0.0], 1.0).unwrap();
    let fit = ne.solve().unwrap();
    assert_eq!(fit.dof, 0);
    assert!(fit.sigma2.is_none() && fit.cov.is_none() && fit.half_width.is_none());
    assert_eq!(fit.undetermined, [1]);
    assert!(matches!(
        ne.solve_with(&BatchOptions::default().with_threshold(1.5)),
        Err(BatchError::Threshold(_))
    ));
    assert_eq!(NormalEquations::new(0).solve(), Err(BatchError::NoData));
    // Everything zero: rank 0, every entry undetermined.
    let mut z = NormalEquations::new(2);
    z.add(&[0.0], &[0.0, 0.0], 1.0).unwrap();
    let fit = z.solve().unwrap();
    assert_eq!((fit.rank, fit.undetermined.clone()), (0, vec![0, 1]));
    assert_eq!(fit.eta, [0.0, 0.0]);
}
