//! The tridiagonal reduction against nalgebra: `λ_max`, `det(I − cF)` and `adj(I − cF) w`
//! (cofactor expansion, an independent route), singular and clustered matrices, the warm
//! start, scales near the ends of the exponent range, and non-finite input.

use super::common::{random_orthogonal, random_symmetric, Lcg};
use gpebo::estimation::Tridiagonal;
use nalgebra::{DMatrix, SymmetricEigen};

/// `Q diag(lambda) Qᵀ` as a row-major vector.
fn with_spectrum(lambda: &[f64], rng: &mut Lcg) -> Vec<f64> {
    let m = lambda.len();
    let q = random_orthogonal(m, rng);
    let f = &q * DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(lambda)) * q.transpose();
    let mut out = vec![0.0; m * m];
    for i in 0..m {
        for j in 0..m {
            // Exactly symmetric: the reduction reads the upper triangle only anyway.
            out[i * m + j] = f[(i.min(j), i.max(j))];
        }
    }
    out
}

fn lambda_max_nalgebra(m: usize, f: &[f64]) -> f64 {
    let e = SymmetricEigen::new(DMatrix::from_row_slice(m, m, f));
    e.eigenvalues
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
}

fn norm_inf(m: usize, f: &[f64]) -> f64 {
    (0..m)
        .map(|i| (0..m).map(|j| f[i * m + j].abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// `adj(A)` by cofactors (each a determinant of a minor by nalgebra's LU), and `det A`.
fn adjugate_by_cofactors(m: usize, a: &[f64]) -> (DMatrix<f64>, f64) {
    let am = DMatrix::from_row_slice(m, m, a);
    let det = am.clone().determinant();
    if m == 1 {
        return (DMatrix::from_element(1, 1, 1.0), det);
    }
    let adj = DMatrix::from_fn(m, m, |i, j| {
        // adj_ij = (−1)^{i+j} det(A without row j, column i)
        let minor = am.clone().remove_row(j).remove_column(i);
        let s = if (i + j) % 2 == 0 { 1.0 } else { -1.0 };
        s * minor.determinant()
    });
    (adj, det)
}

/// `det(I − cF)` and `adj(I − cF) w` through the reduction.
fn through_reduction(tri: &mut Tridiagonal, m: usize, c: f64, w: &[f64]) -> (Vec<f64>, f64) {
    let mut x = w.to_vec();
    tri.apply_qt(&mut x);
    let mut y = vec![0.0; m];
    let det = tri.shifted_adjugate(c, &x, &mut y);
    tri.apply_q(&mut y);
    (y, det)
}

#[test]
fn largest_eigenvalue_matches_nalgebra_for_random_matrices() {
    let mut rng = Lcg(7);
    for m in 1..=12 {
        for _ in 0..40 {
            let f = random_symmetric(m, &mut rng);
            let mut tri = Tridiagonal::new(m);
            tri.reduce(&f);
            let got = tri.max_eigenvalue();
            let want = lambda_max_nalgebra(m, &f);
            let tol = 64.0 * f64::EPSILON * norm_inf(m, &f);
            assert!((got - want).abs() <= tol, "m = {m}: {got} vs {want}");
            assert!(tri.stats().laguerre_steps < 60, "{:?}", tri.stats());
        }
    }
}

#[test]
fn the_diagonal_and_off_diagonal_have_the_spectrum_of_the_input() {
    // T is similar to F: its eigenvalues (from nalgebra on the tridiagonal) are F's.
    let mut rng = Lcg(11);
    for m in [2, 3, 5, 8] {
        let f = random_symmetric(m, &mut rng);
        let mut tri = Tridiagonal::new(m);
        tri.reduce(&f);
        let (al, be) = (tri.diagonal(), tri.off_diagonal());
        assert_eq!(be.len(), m - 1);
        let t = DMatrix::from_fn(m, m, |i, j| {
            if i == j {
                al[i]
            } else if i + 1 == j {
                be[i]
            } else if j + 1 == i {
                be[j]
            } else {
                0.0
            }
        });
        let mut et: Vec<f64> = SymmetricEigen::new(t).eigenvalues.iter().copied().collect();
        let mut ef: Vec<f64> = SymmetricEigen::new(DMatrix::from_row_slice(m, m, &f))
            .eigenvalues
            .iter()
            .copied()
            .collect();
        et.sort_by(f64::total_cmp);
        ef.sort_by(f64::total_cmp);
        for (a, b) in et.iter().zip(&ef) {
            assert!((a - b).abs() < 1e-13 * norm_inf(m, &f), "{et:?} vs {ef:?}");
        }
    }
}

#[test]
fn repeated_and_clustered_top_eigenvalues_are_found() {
    let mut rng = Lcg(3);
    let spectra: &[&[f64]] = &[
        &[1.0, 1.0, 1.0, 0.5, 0.2, 0.1, 0.05, 1e-6],
        &[
            1.0,
            1.0 - 1e-13,
            1.0 - 1e-10,
            1.0 - 1e-7,
            1.0 - 1e-4,
            0.3,
            1e-9,
            1e-12,
        ],
        &[2.0; 6],
        &[1e3, 20.0, 1.3, 1e-2, 4.8e-4, 1.8e-6, 1.1e-7, 1.7e-12],
    ];
    for spec in spectra {
        let m = spec.len();
        let f = with_spectrum(spec, &mut rng);
        let mut tri = Tridiagonal::new(m);
        tri.reduce(&f);
        let got = tri.max_eigenvalue();
        let want = spec.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!(
            (got - want).abs() <= 64.0 * f64::EPSILON * want,
            "{spec:?}: {got} vs {want}"
        );
        assert!(
            tri.stats().laguerre_steps < 90,
            "{spec:?}: {:?}",
            tri.stats()
        );
    }
}

#[test]
fn determinant_and_adjugate_match_cofactors_also_when_singular() {
    let mut rng = Lcg(5);
    for m in 1..=7 {
        for case in 0..12 {
            // F with eigenvalues in (0, 1/c]; some exactly 1/c makes I − cF singular.
            let c = 0.5 + 0.25 * case as f64;
            let mut spec: Vec<f64> = (0..m).map(|_| (0.5 + 0.5 * rng.next()) / c).collect();
            if case % 3 == 1 {
                spec[0] = 1.0 / c;
            }
            if case % 3 == 2 && m >= 2 {
                spec[0] = 1.0 / c;
                spec[1] = 1.0 / c;
            }
            let f = with_spectrum(&spec, &mut rng);
            let a: Vec<f64> = (0..m * m)
                .map(|k| f64::from(u8::from(k / m == k % m)) - c * f[k])
                .collect();
            let (adj, det_ref) = adjugate_by_cofactors(m, &a);
            let w: Vec<f64> = (0..m).map(|_| rng.next()).collect();
            let want = &adj * nalgebra::DVector::from_row_slice(&w);
            let mut tri = Tridiagonal::new(m);
            tri.reduce(&f);
            let (got, det) = through_reduction(&mut tri, m, c, &w);
            assert!(
                (det - det_ref).abs() < 1e-13,
                "m {m} case {case}: det {det} vs {det_ref}"
            );
            for i in 0..m {
                assert!(
                    (got[i] - want[i]).abs() < 1e-13,
                    "m {m} case {case}: adj w [{i}] {} vs {}",
                    got[i],
                    want[i]
                );
            }
        }
    }
}

#[test]
fn the_zero_matrix_and_i_minus_i_give_zero_adjugate_and_determinant() {
    // DREM at t = 0: F = I/f0, c = f0, so I − cF = 0 exactly.
    for m in 1..=6 {
        let f0 = 10.0;
        let mut f = vec![0.0; m * m];
        for i in 0..m {
            f[i * m + i] = 1.0 / f0;
        }
        let mut tri = Tridiagonal::new(m);
        tri.reduce(&f);
        assert_eq!(tri.max_eigenvalue(), 0.1);
        let w = vec![1.0; m];
        let (y, det) = through_reduction(&mut tri, m, f0, &w);
        assert_eq!(det, 0.0);
        // adj(0) = 0 for m ≥ 2, and 1 for m = 1.
        let want = if m == 1 { 1.0 } else { 0.0 };
        assert!(y.iter().all(|&v| v == want), "{y:?}");
        let mut zero = Tridiagonal::new(m);
        zero.reduce(&vec![0.0; m * m]);
        assert_eq!(zero.max_eigenvalue(), 0.0);
    }
}

#[test]
fn scale_does_not_matter_near_the_ends_of_the_exponent_range() {
    let mut rng = Lcg(13);
    let base = random_symmetric(6, &mut rng);
    let want = lambda_max_nalgebra(6, &base);
    for scale in [1e-300, 1e-150, 1.0, 1e150, 1e300] {
        let f: Vec<f64> = base.iter().map(|v| v * scale).collect();
        let mut tri = Tridiagonal::new(6);
        tri.reduce(&f);
        let got = tri.max_eigenvalue() / scale;
        assert!(
            (got - want).abs() < 1e-13 * norm_inf(6, &base),
            "scale {scale:e}: {got} vs {want}"
        );
    }
}

#[test]
fn non_finite_input_gives_nan_and_a_cold_start_after() {
    let mut tri = Tridiagonal::new(3);
    let mut f = vec![1.0, 0.2, 0.0, 0.2, 2.0, 0.1, 0.0, 0.1, 3.0];
    tri.reduce(&f);
    let good = tri.max_eigenvalue();
    f[4] = f64::NAN;
    tri.reduce(&f);
    assert!(tri.max_eigenvalue().is_nan());
    f[4] = 2.0;
    tri.reduce(&f);
    let before = tri.stats().cold_starts;
    assert_eq!(tri.max_eigenvalue(), good);
    assert_eq!(tri.stats().cold_starts, before + 1);
    f[0] = f64::INFINITY;
    tri.reduce(&f);
    assert!(tri.max_eigenvalue().is_nan());
}

/// Along a slowly changing matrix the warm start needs few Laguerre steps, agrees with a
/// cold start to rounding, and its memory restores an identical continuation.
#[test]
fn warm_start_is_cheap_accurate_and_restorable() {
    let mut rng = Lcg(17);
    let m = 8;
    let q = random_orthogonal(m, &mut rng);
    let spectrum = |t: f64| -> Vec<f64> {
        (0..m)
            .map(|i| (1.0 + i as f64) * (1.0 + 0.3 * (t + i as f64).sin()))
            .collect()
    };
    let at = |t: f64| -> Vec<f64> {
        let d = nalgebra::DVector::from_vec(spectrum(t));
        let f = &q * DMatrix::from_diagonal(&d) * q.transpose();
        (0..m * m).map(|k| f[(k / m, k % m)]).collect()
    };
    let mut warm = Tridiagonal::new(m);
    let mut cold = Tridiagonal::new(m);
    cold.set_warm_start(false);
    let mut memory = Vec::new();
    let mut resumed = None;
    for k in 0..400 {
        let f = at(k as f64 * 1e-3);
        warm.reduce(&f);
        cold.reduce(&f);
        let (a, b) = (warm.max_eigenvalue(), cold.max_eigenvalue());
        assert!((a - b).abs() < 32.0 * f64::EPSILON * a, "{k}: {a} vs {b}");
        if k == 200 {
            warm.memory(&mut memory);
            let mut r = Tridiagonal::new(m);
            assert_eq!(r.set_memory(&memory), 2);
            resumed = Some(r);
        } else if let Some(r) = resumed.as_mut() {
            r.reduce(&f);
            assert_eq!(r.max_eigenvalue().to_bits(), a.to_bits(), "{k}");
        }
    }
    let (w, c) = (warm.stats(), cold.stats());
    let per = |s: gpebo::estimation::TridiagonalStats| {
        s.laguerre_steps as f64 / s.eigenvalue_calls as f64
    };
    assert!(per(w) < 3.5, "warm {w:?}");
    assert!(per(w) < per(c), "warm {w:?} vs cold {c:?}");
    assert_eq!(w.cold_starts, 1, "{w:?}");
}

/// A diagonal matrix is already tridiagonal (every Householder reflector is the identity):
/// the reduction returns its diagonal exactly and a zero off-diagonal, also with entries
/// 10³⁵⁰ apart (with the largest entry inside [2⁻⁴⁰⁰, 2⁴⁰⁰] nothing is scaled, and scaling
/// by it would flush `1e-250` to zero) and next to an infinite
/// entry (which must not trigger the scaling either: `0.1 · 2⁻¹⁰²³` is subnormal and loses
/// bits).
#[test]
fn a_diagonal_matrix_is_its_own_tridiagonal_form_exactly() {
    let cases: [&[f64]; 3] = [
        &[1e100, 1e-250, 1.0, -3.0e-200],
        &[f64::INFINITY, 0.1, 1.0],
        &[0.1, -0.7, f64::INFINITY, 0.3, 1.0 / 3.0],
    ];
    for d in cases {
        let m = d.len();
        let mut f = vec![0.0; m * m];
        for i in 0..m {
            f[i * m + i] = d[i];
        }
        let mut tri = Tridiagonal::new(m);
        tri.reduce(&f);
        assert_eq!(tri.diagonal(), d);
        assert!(tri.off_diagonal().iter().all(|&b| b == 0.0), "{d:?}");
    }
}

/// The reflector follows LAPACK's `dlarfg` sign convention, `H x = −sign(x0) μ e₁` with
/// `sign(0) = +1`, also when the entry `x0` next to the diagonal is exactly zero. By hand:
/// for `F = [[1, 0, 2], [0, 3, 0], [2, 0, 5]]`, `x = (0, 2)`, `μ = 2`, `v = (2, 2)`,
/// `τ = 1/4`, `H = [[0, −1], [−1, 0]]` swaps the trailing block `diag(3, 5)`: `T` has the
/// diagonal `(1, 5, 3)` and the off-diagonal `(−2, 0)`, every step exact in binary.
/// (The other sign would give an equally valid `T` with `+2`: it only fixes the convention.)
#[test]
fn the_reflector_sign_follows_dlarfg_when_the_leading_entry_is_zero() {
    let f = [1.0, 0.0, 2.0, 0.0, 3.0, 0.0, 2.0, 0.0, 5.0];
    let mut tri = Tridiagonal::new(3);
    tri.reduce(&f);
    assert_eq!(tri.diagonal(), &[1.0, 5.0, 3.0]);
    assert_eq!(tri.off_diagonal(), &[-2.0, 0.0]);
}

/// A 1 × 1 matrix and the zero matrix need no iteration: `λ_max` is the entry (0), exactly,
/// with no Laguerre step and no cold start counted, also on a second call.
#[test]
fn one_by_one_and_zero_matrices_need_no_laguerre_step() {
    for (m, f) in [(1, vec![0.3]), (1, vec![-2.5]), (4, vec![0.0; 16])] {
        let mut tri = Tridiagonal::new(m);
        tri.reduce(&f);
        let want = if m == 1 { f[0] } else { 0.0 };
        assert_eq!(tri.max_eigenvalue(), want);
        assert_eq!(tri.max_eigenvalue(), want);
        let st = tri.stats();
        assert_eq!(
            (st.eigenvalue_calls, st.laguerre_steps, st.cold_starts),
            (2, 0, 0),
            "m = {m}"
        );
    }
}

/// A warm start that lands exactly on the Gershgorin bound is the bound itself, not a start
/// to widen: `diag(0.75, 0.25)` leaves `λ_max = 0.75` and the smallest margin `16 ε`; then
/// for `diag(g, 0.25)` with `g = 0.75 + 24·2⁻⁵³` (no scaling: ‖T‖∞ = g < 1) the warm start
/// `0.75 + 16 ε g` rounds to `g`, the bound and the eigenvalue: one evaluation, no cold
/// start.
#[test]
fn a_warm_start_on_the_gershgorin_bound_is_not_widened() {
    let mut tri = Tridiagonal::new(2);
    tri.reduce(&[0.75, 0.0, 0.0, 0.25]);
    assert_eq!(tri.max_eigenvalue(), 0.75);
    let g = 0.75 + 24.0 * 2f64.powi(-53);
    assert_eq!(0.75 + 16.0 * f64::EPSILON * g, g);
    let before = tri.stats();
    tri.reduce(&[g, 0.0, 0.0, 0.25]);
    assert_eq!(tri.max_eigenvalue(), g);
    let st = tri.stats();
    assert_eq!(st.laguerre_steps - before.laguerre_steps, 1, "{st:?}");
    assert_eq!(st.cold_starts, before.cold_starts, "{st:?}");
}

/// A warm start far below the new largest eigenvalue (0.25 remembered, 1 now) is widened
/// until it reaches the Gershgorin bound, and that start counts as a cold one: the value is
/// exact and `cold_starts` goes from 1 (the first call) to 2.
#[test]
fn a_warm_start_widened_to_the_gershgorin_bound_counts_as_cold() {
    let mut tri = Tridiagonal::new(2);
    tri.reduce(&[0.25, 0.0, 0.0, 0.125]);
    assert_eq!(tri.max_eigenvalue(), 0.25);
    assert_eq!(tri.stats().cold_starts, 1);
    tri.reduce(&[1.0, 0.0, 0.0, 0.125]);
    assert_eq!(tri.max_eigenvalue(), 1.0);
    let st = tri.stats();
    assert_eq!(st.cold_starts, 2, "{st:?}");
    assert!(st.laguerre_steps > 10, "{st:?}");
}
