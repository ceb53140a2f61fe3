//! Jacobi eigen-solver vs nalgebra, and division-free adjugates vs cofactor
//! expansion, including singular matrices.

use super::common::{random_orthogonal, random_symmetric, Lcg};
use gpebo::estimation::{
    adjugate_apply, eigen_cofactors, pack_upper, packed_index, packed_len, unpack_symmetric,
    JacobiEigen,
};
use nalgebra::{DMatrix, SymmetricEigen};
use proptest::prelude::*;

/// det by Laplace expansion along the first row (reference, tiny m only).
fn det_laplace(m: usize, a: &[f64]) -> f64 {
    if m == 1 {
        return a[0];
    }
    let mut det = 0.0;
    for c in 0..m {
        let minor = minor(m, a, 0, c);
        let sign = if c % 2 == 0 { 1.0 } else { -1.0 };
        det += sign * a[c] * det_laplace(m - 1, &minor);
    }
    det
}

fn minor(m: usize, a: &[f64], r: usize, c: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity((m - 1) * (m - 1));
    for i in (0..m).filter(|&i| i != r) {
        for j in (0..m).filter(|&j| j != c) {
            out.push(a[i * m + j]);
        }
    }
    out
}

/// adj(A)_ij = (−1)^{i+j} M_ji (cofactor expansion; adj of a 1×1 matrix is [1]).
fn adj_cofactor(m: usize, a: &[f64]) -> Vec<f64> {
    if m == 1 {
        return vec![1.0];
    }
    let mut adj = vec![0.0; m * m];
    for i in 0..m {
        for j in 0..m {
            let sign = if (i + j) % 2 == 0 { 1.0 } else { -1.0 };
            adj[i * m + j] = sign * det_laplace(m - 1, &minor(m, a, j, i));
        }
    }
    adj
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn sorted(v: &[f64]) -> Vec<f64> {
    let mut v = v.to_vec();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v
}

fn check_against_nalgebra(m: usize, a: &[f64], jac: &mut JacobiEigen) {
    jac.decompose(a);
    let na = SymmetricEigen::new(DMatrix::from_row_slice(m, m, a));
    let scale = a.iter().map(|v| v.abs()).fold(1e-300, f64::max);
    let ours = sorted(jac.eigenvalues());
    let theirs = sorted(na.eigenvalues.as_slice());
    assert!(
        max_abs_diff(&ours, &theirs) <= 1e-13 * scale * m as f64,
        "{ours:?} vs {theirs:?}"
    );
    // A = Q Λ Qᵀ and QᵀQ = I.
    let q = jac.eigenvectors();
    let l = jac.eigenvalues();
    for i in 0..m {
        for j in 0..m {
            let rec: f64 = (0..m).map(|k| q[i * m + k] * l[k] * q[j * m + k]).sum();
            assert!((rec - a[i * m + j]).abs() <= 1e-13 * scale * m as f64);
            let qtq: f64 = (0..m).map(|k| q[k * m + i] * q[k * m + j]).sum();
            let id = if i == j { 1.0 } else { 0.0 };
            assert!((qtq - id).abs() <= 1e-13 * m as f64);
        }
    }
    assert_eq!(jac.max_eigenvalue(), *ours.last().unwrap());
}

#[test]
fn matches_nalgebra_on_random_matrices() {
    let mut rng = Lcg(7);
    for m in 1..=16 {
        let mut jac = JacobiEigen::new(m);
        for _ in 0..5 {
            let a = random_symmetric(m, &mut rng);
            check_against_nalgebra(m, &a, &mut jac);
        }
    }
}

#[test]
fn matches_nalgebra_on_spd_with_clustered_and_tiny_eigenvalues() {
    let mut rng = Lcg(11);
    let m = 6;
    let q = random_orthogonal(m, &mut rng);
    let d = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
        1.0,
        1.0,
        1.0 + 1e-12,
        1e-3,
        1e-9,
        5.0,
    ]));
    let a = &q * d * q.transpose();
    let a: Vec<f64> = (0..m * m).map(|k| a[(k / m, k % m)]).collect();
    check_against_nalgebra(m, &a, &mut JacobiEigen::new(m));
}

#[test]
fn warm_start_needs_fewer_sweeps_and_gives_same_result() {
    let m = 8;
    let mut rng = Lcg(3);
    let q0 = random_orthogonal(m, &mut rng);
    let mut warm = JacobiEigen::new(m);
    let mut cold = JacobiEigen::new(m);
    cold.set_warm_start(false);
    // A slowly varying SPD family A(t) = R(t) D(t) R(t)ᵀ.
    for k in 0..200 {
        // Steps of 1e-4 mimic successive right-hand-side calls of an ODE solver.
        let t = k as f64 * 1e-4;
        let d: Vec<f64> = (0..m)
            .map(|i| 1.0 + i as f64 + (t * (i + 1) as f64).sin())
            .collect();
        let rot = nalgebra::Rotation3::from_euler_angles(t, 2.0 * t, -t);
        let mut r = q0.clone();
        let sub = rot.matrix() * r.view((0, 0), (3, m));
        r.view_mut((0, 0), (3, m)).copy_from(&sub);
        let a = &r * DMatrix::from_diagonal(&nalgebra::DVector::from_vec(d)) * r.transpose();
        let a: Vec<f64> = (0..m * m).map(|k| a[(k / m, k % m)]).collect();
        warm.decompose(&a);
        cold.decompose(&a);
        let dw = sorted(warm.eigenvalues());
        let dc = sorted(cold.eigenvalues());
        assert!(max_abs_diff(&dw, &dc) < 1e-12, "{dw:?} vs {dc:?}");
    }
    let (w, c) = (warm.stats(), cold.stats());
    assert_eq!(w.calls, 200);
    let (ws, cs) = (w.sweeps as f64 / 200.0, c.sweeps as f64 / 200.0);
    eprintln!(
        "sweeps/call: warm {ws}, cold {cs}; rotations/call: warm {}, cold {}",
        w.rotations as f64 / 200.0,
        c.rotations as f64 / 200.0
    );
    assert!(ws <= 0.6 * cs, "warm {ws} vs cold {cs}");
}

#[test]
fn adjugate_of_singular_matrices_matches_cofactor_expansion() {
    let mut rng = Lcg(5);
    let mut cases: Vec<(usize, Vec<f64>)> = Vec::new();
    for m in 1..=5 {
        // zero matrix
        cases.push((m, vec![0.0; m * m]));
        // rank 1: v vᵀ
        let v: Vec<f64> = (0..m).map(|_| rng.next()).collect();
        cases.push((m, (0..m * m).map(|k| v[k / m] * v[k % m]).collect()));
        // rank m − 1 (adjugate is rank 1 and non-zero)
        let q = random_orthogonal(m, &mut rng);
        let d: Vec<f64> = (0..m).map(|i| i as f64).collect();
        let a = &q * DMatrix::from_diagonal(&nalgebra::DVector::from_vec(d)) * q.transpose();
        cases.push((m, (0..m * m).map(|k| a[(k / m, k % m)]).collect()));
        // generic (non-singular) symmetric
        cases.push((m, random_symmetric(m, &mut rng)));
    }
    for (m, a) in cases {
        let mut jac = JacobiEigen::new(m);
        let mut adj = vec![0.0; m * m];
        let det = jac.det_adjugate(&a, &mut adj);
        let reference = adj_cofactor(m, &a);
        assert!(
            max_abs_diff(&adj, &reference) < 1e-12,
            "m = {m}, A = {a:?}\n{adj:?}\nvs {reference:?}"
        );
        assert!((det - det_laplace(m, &a)).abs() < 1e-12, "m = {m}");
        assert!(adj.iter().all(|v| v.is_finite()));
        // adj(A) A = det(A) I
        for i in 0..m {
            for j in 0..m {
                let s: f64 = (0..m).map(|k| adj[i * m + k] * a[k * m + j]).sum();
                let id = if i == j { det } else { 0.0 };
                assert!((s - id).abs() < 1e-12);
            }
        }
        // adjugate_apply agrees with the explicit adjugate.
        let v: Vec<f64> = (0..m).map(|_| rng.next()).collect();
        let mut cof = vec![0.0; m];
        let mut work = vec![0.0; m];
        let mut out = vec![0.0; m];
        eigen_cofactors(jac.eigenvalues(), &mut cof);
        adjugate_apply(m, jac.eigenvectors(), &cof, &v, &mut work, &mut out);
        let expect: Vec<f64> = (0..m)
            .map(|i| (0..m).map(|k| adj[i * m + k] * v[k]).sum())
            .collect();
        assert!(max_abs_diff(&out, &expect) < 1e-12);
    }
}

#[test]
fn adjugate_of_zero_is_exactly_zero() {
    let mut jac = JacobiEigen::new(4);
    let mut adj = vec![f64::NAN; 16];
    assert_eq!(jac.det_adjugate(&[0.0; 16], &mut adj), 0.0);
    assert!(adj.iter().all(|&v| v == 0.0));
}

#[test]
fn packed_storage_roundtrip() {
    for m in 1..=7 {
        let n = packed_len(m);
        let mut seen = vec![false; n];
        for i in 0..m {
            for j in 0..m {
                let k = packed_index(m, i, j);
                assert_eq!(k, packed_index(m, j, i));
                if i <= j {
                    assert!(!seen[k]);
                    seen[k] = true;
                }
            }
        }
        assert!(seen.iter().all(|&s| s));
        let mut rng = Lcg(m as u64);
        let a = random_symmetric(m, &mut rng);
        let mut p = vec![0.0; n];
        pack_upper(m, &a, &mut p);
        let mut b = vec![0.0; m * m];
        unpack_symmetric(m, &p, &mut b);
        assert_eq!(a, b);
        let mut jac = JacobiEigen::new(m);
        jac.decompose_packed(&p);
        let l1 = jac.eigenvalues().to_vec();
        jac.forget_basis();
        jac.decompose(&a);
        assert!(max_abs_diff(&sorted(&l1), &sorted(jac.eigenvalues())) < 1e-13);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn prop_matches_nalgebra(m in 1usize..=10, entries in prop::collection::vec(-1e3f64..1e3, 100)) {
        let mut a = vec![0.0; m * m];
        for i in 0..m {
            for j in i..m {
                a[i * m + j] = entries[i * 10 + j];
                a[j * m + i] = entries[i * 10 + j];
            }
        }
        check_against_nalgebra(m, &a, &mut JacobiEigen::new(m));
    }
}

#[test]
fn sweep_visits_every_pair_once() {
    // Indirect check of the pair schedule: a matrix with a single non-zero
    // off-diagonal pair (i, j) is diagonalised in exactly one rotation, for
    // every (i, j), so every pair is visited.
    for m in 2..=9 {
        for i in 0..m {
            for j in (i + 1)..m {
                let mut a = vec![0.0; m * m];
                for k in 0..m {
                    a[k * m + k] = k as f64;
                }
                a[i * m + j] = 0.5;
                a[j * m + i] = 0.5;
                let mut jac = JacobiEigen::new(m);
                jac.decompose(&a);
                assert_eq!(jac.stats().rotations, 1, "m = {m}, pair ({i}, {j})");
            }
        }
    }
}
