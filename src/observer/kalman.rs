//! What the Kalman filters ([`super::Ekf`], [`super::Ukf`]) share: their settings, the
//! checks of those settings, the model's `f` and `h` over the states, and a small Cholesky
//! factorisation that works in place (no allocation).

use super::ObserverError;
use crate::compile::{Registers, Tape};
use crate::expr::{Expr, SymId};
use crate::model::Model;

/// Settings of a Kalman filter: the initial estimate and the covariances (diagonals).
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct KalmanConfig {
    /// `x̂(0)`.
    pub x0_hat: Vec<f64>,
    /// Diagonal of `P(0)`.
    pub p0: Vec<f64>,
    /// Diagonal of the process noise intensity `Q` (continuous time: `Ṗ = … + Q`).
    pub q: Vec<f64>,
    /// Diagonal of the measurement noise covariance `R` (one per output).
    pub r: Vec<f64>,
}

impl KalmanConfig {
    /// From the initial estimate and the three diagonals.
    pub fn new(x0_hat: Vec<f64>, p0: Vec<f64>, q: Vec<f64>, r: Vec<f64>) -> Self {
        KalmanConfig { x0_hat, p0, q, r }
    }

    /// Checks the lengths (`n` states, `p` outputs) and values: finite, `P0` and `R`
    /// positive, `Q` non-negative.
    pub(crate) fn check(&self, n: usize, p: usize) -> Result<(), ObserverError> {
        check("x0_hat", &self.x0_hat, n, Sign::Any)?;
        check("P0", &self.p0, n, Sign::Positive)?;
        check("Q", &self.q, n, Sign::NonNegative)?;
        check("R", &self.r, p, Sign::Positive)
    }
}

/// What a setting must be.
#[derive(Clone, Copy, PartialEq)]
pub(crate) enum Sign {
    Any,
    NonNegative,
    Positive,
}

pub(crate) fn check(
    what: &'static str,
    v: &[f64],
    len: usize,
    sign: Sign,
) -> Result<(), ObserverError> {
    if v.len() != len {
        return Err(ObserverError::Length {
            what,
            got: v.len(),
            expected: len,
        });
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(ObserverError::NonFinite { what, value: *x });
    }
    let bad = |x: f64| match sign {
        Sign::Any => false,
        Sign::NonNegative => x < 0.0,
        Sign::Positive => x <= 0.0,
    };
    if let Some(x) = v.iter().find(|x| bad(**x)) {
        return Err(ObserverError::Sign {
            what,
            value: *x,
            need: if sign == Sign::Positive {
                "positive"
            } else {
                "non-negative"
            },
        });
    }
    Ok(())
}

/// The model's `f` and `h` over the states (outputs inside `f` replaced by their maps, as
/// the plant sees them), and the parameter values as tape constants.
pub(crate) fn model_functions(
    model: &Model,
    parameters: &[f64],
) -> (Vec<Expr>, Vec<Expr>, Vec<(SymId, f64)>) {
    let consts: Vec<(SymId, f64)> = model
        .parameters
        .iter()
        .map(|(s, _)| (*s, parameters.get(s.index()).copied().unwrap_or(f64::NAN)))
        .collect();
    let to_states = |e: &Expr| {
        crate::immersion::verify::outputs_to_states(model, e).unwrap_or_else(|_| e.clone())
    };
    let f = model.dynamics.iter().map(to_states).collect();
    let h = model.output_maps.iter().map(to_states).collect();
    (f, h, consts)
}

impl KalmanConfig {
    /// The filter's initial state: `x̂(0)`, then `P(0) = diag(P0)` row-major.
    pub(crate) fn initial_state(&self, s: &mut [f64]) {
        let n = self.x0_hat.len();
        s[..n].copy_from_slice(&self.x0_hat);
        s[n..].fill(0.0);
        for (i, p) in self.p0.iter().enumerate() {
            s[n + i * n + i] = *p;
        }
    }
}

/// Evaluates `$body` with the dimensions `$n` (states) and `$p` (outputs) rebound to
/// constants when they are those of a bundled model ((2, 1), (3, 1), (3, 2), (4, 1), (4, 2),
/// (6, 1)), else to their values. The kernels it calls are `#[inline(always)]`, so in each arm
/// their loops have fixed trip counts (unrolled, without bounds checks): at these sizes the
/// loops' overhead, not the arithmetic, is the cost. Every arm does the same arithmetic.
macro_rules! sized {
    ($n:ident, $p:ident, $body:expr) => {
        match ($n, $p) {
            (2, 1) => {
                let ($n, $p) = (2usize, 1usize);
                $body
            }
            (3, 1) => {
                let ($n, $p) = (3usize, 1usize);
                $body
            }
            (3, 2) => {
                let ($n, $p) = (3usize, 2usize);
                $body
            }
            (4, 1) => {
                let ($n, $p) = (4usize, 1usize);
                $body
            }
            (4, 2) => {
                let ($n, $p) = (4usize, 2usize);
                $body
            }
            (6, 1) => {
                let ($n, $p) = (6usize, 1usize);
                $body
            }
            _ => $body,
        }
    };
}
pub(crate) use sized;

/// [`sized!`] for a kernel of the state dimension `$n` alone (2, 3, 4, 6).
macro_rules! sized_n {
    ($n:ident, $body:expr) => {
        match $n {
            2 => {
                let $n = 2usize;
                $body
            }
            3 => {
                let $n = 3usize;
                $body
            }
            4 => {
                let $n = 4usize;
                $body
            }
            6 => {
                let $n = 6usize;
                $body
            }
            _ => $body,
        }
    };
}
pub(crate) use sized_n;

/// `dp = T + Tᵀ + diag(q)` (n × n): a covariance flow from its half `T`, exactly symmetric.
#[inline(always)]
pub(crate) fn symmetric_flow(t: &[f64], dp: &mut [f64], q: &[f64], n: usize) {
    let (t, dp) = (&t[..n * n], &mut dp[..n * n]);
    for i in 0..n {
        for j in i..n {
            let d = t[i * n + j] + t[j * n + i];
            dp[i * n + j] = d;
            dp[j * n + i] = d;
        }
        dp[i * n + i] += q[i];
    }
}

/// The covariance update in Joseph form, `P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ`, made exactly
/// symmetric, with its scratch (no allocation per update). The EKF passes its `H = ∂h/∂x` and
/// `R`; the UKF its statistical linearisation `H̃ = CᵀP⁻¹` and `R̃ = S − H̃C`.
///
/// Evaluated without forming `I − KH`: with `G = P Hᵀ` (which the gain is computed from),
/// `(I − KH) P = P − K Gᵀ =: T` and `T (I − KH)ᵀ + K R Kᵀ = T + (K R − T Hᵀ) Kᵀ`, the same
/// matrix for any `K` (so an error in `K` still only enters to second order), in
/// `3 n² p + n p²` multiply-adds instead of `2 n³ + 2 n² p + n p²`, and with `H` as sparse as
/// it is.
#[derive(Clone, Debug)]
pub(crate) struct Joseph {
    n: usize,
    p: usize,
    t: Vec<f64>,
    w: Vec<f64>,
}

impl Joseph {
    /// For `n` states and `p` outputs.
    pub(crate) fn new(n: usize, p: usize) -> Joseph {
        Joseph {
            n,
            p,
            t: vec![0.0; n * n],
            w: vec![0.0; n * p],
        }
    }

    /// `pm ← (I − K H) pm (I − K H)ᵀ + K R Kᵀ` with `K` (n × p), `Gᵀ = H pm` (p × n), `H`
    /// (p × n: the entries `h_vals` at `h_sp`'s places) and `R` (p × p, symmetric); `n`, `p`
    /// are the dimensions it was made for (constants inside [`sized!`]).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn update_sized(
        &mut self,
        n: usize,
        p: usize,
        pm: &mut [f64],
        k: &[f64],
        gt: &[f64],
        h_sp: &Sparse,
        h_vals: &[f64],
        r: &[f64],
    ) {
        debug_assert!(n == self.n && p == self.p);
        let (pm, k, gt, r) = (&mut pm[..n * n], &k[..n * p], &gt[..p * n], &r[..p * p]);
        // Every buffer cut to its size, so that inside `sized!` each loop's trip count is a
        // constant (unrolled, no bounds checks).
        let (t, w) = (&mut self.t[..n * n], &mut self.w[..n * p]);
        // Indexed loops over those buffers: with constant sizes they unroll and vectorise.
        // T = P − K Gᵀ, each entry's terms in the order of K's columns.
        for i in 0..n {
            for j in 0..n {
                let mut v = pm[i * n + j];
                for a in 0..p {
                    v -= k[i * p + a] * gt[a * n + j];
                }
                t[i * n + j] = v;
            }
        }
        // W = K R − T Hᵀ.
        h_sp.mul_bt(t, h_vals, w, n, p);
        for i in 0..n {
            for b in 0..p {
                let kr: f64 = (0..p).map(|a| k[i * p + a] * r[b * p + a]).sum();
                w[i * p + b] = kr - w[i * p + b];
            }
        }
        // P⁺ = T + W Kᵀ (into `t`), each entry's terms in the order of W's columns, then its
        // symmetric part.
        for i in 0..n {
            for j in 0..n {
                let mut v = t[i * n + j];
                for b in 0..p {
                    v += w[i * p + b] * k[j * p + b];
                }
                t[i * n + j] = v;
            }
        }
        let t = &*t;
        for i in 0..n {
            for j in i..n {
                let v = 0.5 * (t[i * n + j] + t[j * n + i]);
                pm[i * n + j] = v;
                pm[j * n + i] = v;
            }
        }
    }
}

/// Where the non-zero entries of a matrix are (row, column), in row-major order; their values
/// are a separate slice (a tape's outputs), in the same order.
#[derive(Clone, Debug)]
pub(crate) struct Sparse {
    at: Vec<(usize, usize)>,
}

impl Sparse {
    /// The entries at `at` (row-major order).
    pub(crate) fn new(at: Vec<(usize, usize)>) -> Sparse {
        Sparse { at }
    }

    /// Every entry of a dense `rows × cols` matrix.
    pub(crate) fn dense(rows: usize, cols: usize) -> Sparse {
        Sparse::new(
            (0..rows)
                .flat_map(|i| (0..cols).map(move |j| (i, j)))
                .collect(),
        )
    }

    #[inline(always)]
    /// `out (m × c) = A · b` with `A` this matrix (values `vals`, `m` rows) and `b` of
    /// `k × c`, row-major. The same sums as the dense product without its zero terms.
    pub(crate) fn mul(&self, vals: &[f64], b: &[f64], out: &mut [f64], c: usize) {
        out.fill(0.0);
        for (&(i, k), v) in self.at.iter().zip(vals) {
            let b_row = &b[k * c..(k + 1) * c];
            for (o, bv) in out[i * c..(i + 1) * c].iter_mut().zip(b_row) {
                *o += v * bv;
            }
        }
    }

    #[inline(always)]
    /// `out (m × c) = a (m × k) · Aᵀ` with `A` this matrix (values `vals`, `c × k`).
    pub(crate) fn mul_bt(&self, a: &[f64], vals: &[f64], out: &mut [f64], k: usize, c: usize) {
        out.fill(0.0);
        // Indexed: with `out`'s length and `c`, `k` constants (inside `sized!`) the row loop
        // unrolls.
        let rows = out.len() / c;
        for (&(r, kk), v) in self.at.iter().zip(vals) {
            for i in 0..rows {
                out[i * c + r] += a[i * k + kk] * v;
            }
        }
    }
}

/// Where a tape's inputs come from in a Kalman filter's flow: each load register takes an
/// entry of the state or of the input vector (written at each evaluation, straight into the
/// tape's [`Registers`]), or of the symbol values fixed at construction (written once).
#[derive(Clone, Debug)]
pub(crate) struct Loads {
    /// (load register, state entry).
    x: Vec<(usize, usize)>,
    /// (load register, input entry).
    u: Vec<(usize, usize)>,
}

impl Loads {
    /// For `tape` with registers `regs`: states and inputs by symbol index (`x_syms`,
    /// `u_syms`); any other input is `values[symbol]`, written into `regs` now.
    pub(crate) fn new(
        tape: &Tape,
        regs: &mut Registers,
        x_syms: &[usize],
        u_syms: &[usize],
        values: &[f64],
    ) -> Loads {
        let (mut x, mut u) = (Vec::new(), Vec::new());
        for (slot, &k) in tape.loads().iter().enumerate() {
            let k = k as usize;
            if let Some(i) = x_syms.iter().position(|&s| s == k) {
                x.push((slot, i));
            } else if let Some(j) = u_syms.iter().position(|&s| s == k) {
                u.push((slot, j));
            } else {
                regs.inputs_mut()[slot] = values[k];
            }
        }
        Loads { x, u }
    }

    /// Writes the state `x` and input `u` into `regs`' load registers.
    #[inline(always)]
    pub(crate) fn write(&self, regs: &mut Registers, x: &[f64], u: &[f64]) {
        let slots = regs.inputs_mut();
        for &(slot, i) in &self.x {
            slots[slot] = x[i];
        }
        for &(slot, j) in &self.u {
            slots[slot] = u[j];
        }
    }
}

/// Lower Cholesky factor of the symmetric `p × p` matrix `a` into `l`; `false` when `a` is
/// not (numerically) positive definite.
#[inline(always)]
pub(crate) fn cholesky(a: &[f64], p: usize, l: &mut [f64]) -> bool {
    l.fill(0.0);
    for i in 0..p {
        // Rows < i are done; row i is being written.
        let (done, rest) = l.split_at_mut(i * p);
        let row = &mut rest[..p];
        for j in 0..=i {
            let lj = if j < i {
                &done[j * p..j * p + j]
            } else {
                &row[..j]
            };
            // Subtracted term by term, in order (as the textbook loop).
            let v = row[..j]
                .iter()
                .zip(lj)
                .fold(a[i * p + j], |v, (x, y)| v - x * y);
            if i == j {
                if !(v > 0.0 && v.is_finite()) {
                    return false;
                }
                row[i] = v.sqrt();
            } else {
                row[j] = v / done[j * p + j];
            }
        }
    }
    true
}

/// Solves `L Lᵀ z = b` in place.
#[inline(always)]
pub(crate) fn chol_solve(l: &[f64], p: usize, b: &mut [f64]) {
    for i in 0..p {
        let mut v = b[i];
        for k in 0..i {
            v -= l[i * p + k] * b[k];
        }
        b[i] = v / l[i * p + i];
    }
    for i in (0..p).rev() {
        let mut v = b[i];
        for k in i + 1..p {
            v -= l[k * p + i] * b[k];
        }
        b[i] = v / l[i * p + i];
    }
}

/// The name of entry `k` of a Kalman filter's state: `x̂` (n), then `P` row-major.
pub(crate) fn entry_name(filter: &str, n: usize, k: usize) -> String {
    if k < n {
        format!("x{}_hat (the {filter}'s estimate)", k + 1)
    } else {
        let (i, j) = ((k - n) / n, (k - n) % n);
        format!(
            "P{}_{} (entry ({}, {}) of the {filter}'s covariance P)",
            i + 1,
            j + 1,
            i + 1,
            j + 1
        )
    }
}

#[cfg(test)]
mod tests {
    use super::{chol_solve, cholesky, Joseph, Sparse};
    use nalgebra::{DMatrix, DVector};

    /// A symmetric positive definite `p × p` matrix with every entry non-zero.
    fn spd(p: usize) -> DMatrix<f64> {
        let a = DMatrix::from_fn(p, p, |i, j| ((i * 5 + j * 3) % 7) as f64 * 0.3 - 0.8);
        &a * a.transpose() + DMatrix::from_diagonal_element(p, p, 0.5)
    }

    fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
        (0..m.nrows())
            .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
            .collect()
    }

    /// The in-place Cholesky factor is nalgebra's (lower, zeros above the diagonal), and
    /// `chol_solve` solves `A z = b` as nalgebra's LU does, at sizes 1 to 5.
    #[test]
    fn the_cholesky_factor_and_its_solve_are_the_textbook_ones() {
        for p in 1..=5 {
            let a = spd(p);
            let want = a.clone().cholesky().unwrap().l();
            let mut l = vec![f64::NAN; p * p];
            assert!(cholesky(&row_major(&a), p, &mut l));
            for i in 0..p {
                for j in 0..p {
                    let (g, e) = (l[i * p + j], want[(i, j)]);
                    assert!(
                        (g - e).abs() <= 1e-13 * (1.0 + e.abs()),
                        "p = {p}: L[{i}][{j}] = {g}, want {e}"
                    );
                }
            }
            let b = DVector::from_fn(p, |i, _| 1.0 - 0.7 * i as f64);
            let z = a.clone().lu().solve(&b).unwrap();
            let mut got: Vec<f64> = b.iter().copied().collect();
            chol_solve(&l, p, &mut got);
            for i in 0..p {
                assert!(
                    (got[i] - z[i]).abs() <= 1e-12 * (1.0 + z[i].abs()),
                    "p = {p}: z[{i}] = {}, want {}",
                    got[i],
                    z[i]
                );
            }
        }
    }

    /// A matrix that is not positive definite, or not finite, has no factor: a negative or
    /// zero pivot (singular, positive semi-definite), first or later, and an infinite one.
    #[test]
    fn a_matrix_that_is_not_positive_definite_has_no_cholesky_factor() {
        let mut l = vec![0.0; 4];
        // Pivots 4 and 1 − 1 = 0: positive semi-definite, singular.
        assert!(!cholesky(&[4.0, 2.0, 2.0, 1.0], 2, &mut l));
        // Pivots 4 and 1 − 4 < 0.
        assert!(!cholesky(&[4.0, 4.0, 4.0, 1.0], 2, &mut l));
        assert!(!cholesky(&[-1.0, 0.0, 0.0, 1.0], 2, &mut l));
        assert!(!cholesky(&[0.0, 0.0, 0.0, 1.0], 2, &mut l));
        assert!(!cholesky(&[f64::INFINITY, 0.0, 0.0, 1.0], 2, &mut l));
        assert!(!cholesky(&[1.0, 0.0, 0.0, f64::NAN], 2, &mut l));
        // Pivots 4 and 1 − 0.25 = 0.75.
        assert!(cholesky(&[4.0, 1.0, 1.0, 1.0], 2, &mut l));
        assert_eq!(&l[..3], &[2.0, 0.0, 0.5]);
        assert!((l[3] - 0.75f64.sqrt()).abs() < 1e-15);
    }

    /// `Sparse::mul` is the dense product `A B` (nalgebra) for `A` with zeros left out,
    /// `Sparse::dense` keeps every entry.
    #[test]
    fn the_sparse_product_is_the_dense_one() {
        for (m, k, c) in [(2usize, 3usize, 2usize), (3, 2, 4), (1, 4, 3)] {
            let a = DMatrix::from_fn(m, k, |i, j| {
                if (i + 2 * j) % 3 == 0 {
                    0.0
                } else {
                    1.0 + i as f64 - 0.5 * j as f64
                }
            });
            let b = DMatrix::from_fn(k, c, |i, j| 0.25 * i as f64 - 0.4 * j as f64 + 0.1);
            let want = &a * &b;
            let at: Vec<(usize, usize)> = (0..m)
                .flat_map(|i| (0..k).map(move |j| (i, j)))
                .filter(|&(i, j)| a[(i, j)] != 0.0)
                .collect();
            let vals: Vec<f64> = at.iter().map(|&(i, j)| a[(i, j)]).collect();
            let mut out = vec![f64::NAN; m * c];
            Sparse::new(at).mul(&vals, &row_major(&b), &mut out, c);
            let mut dense_out = vec![f64::NAN; m * c];
            Sparse::dense(m, k).mul(&row_major(&a), &row_major(&b), &mut dense_out, c);
            for i in 0..m {
                for j in 0..c {
                    let e = want[(i, j)];
                    assert!(
                        (out[i * c + j] - e).abs() < 1e-14,
                        "({m}, {k}, {c}) [{i}][{j}]"
                    );
                    assert!(
                        (dense_out[i * c + j] - e).abs() < 1e-14,
                        "dense ({m}, {k}, {c}) [{i}][{j}]"
                    );
                }
            }
        }
    }

    /// The Joseph form for a gain that is *not* the Kalman gain: then `W = K R − T Hᵀ` is
    /// not zero and every term of `P⁺ = T + W Kᵀ` counts. Compared with the textbook
    /// `(I − KH) P (I − KH)ᵀ + K R Kᵀ` computed densely by nalgebra, at a size of a `sized!`
    /// arm (4, 2) and at one of the generic fallback (5, 3), `H` dense and sparse.
    #[test]
    fn the_joseph_update_is_the_textbook_form_for_any_gain() {
        for (n, p) in [(4usize, 2usize), (5, 3)] {
            // A symmetric positive definite P, an R, an arbitrary K, an H with zeros.
            let a = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 5) as f64 * 0.1 + 0.05);
            let pm = &a * a.transpose() + DMatrix::identity(n, n);
            let r = DMatrix::from_fn(p, p, |i, j| if i == j { 0.3 + 0.1 * i as f64 } else { 0.0 });
            let k = DMatrix::from_fn(n, p, |i, j| 0.2 * (i as f64 + 1.0) - 0.15 * j as f64);
            for dense_h in [true, false] {
                let h = DMatrix::from_fn(p, n, |i, j| {
                    if dense_h || j % p == i {
                        1.0 + 0.5 * i as f64 - 0.25 * j as f64
                    } else {
                        0.0
                    }
                });
                let at: Vec<(usize, usize)> = (0..p)
                    .flat_map(|i| (0..n).map(move |j| (i, j)))
                    .filter(|&(i, j)| h[(i, j)] != 0.0)
                    .collect();
                let h_vals: Vec<f64> = at.iter().map(|&(i, j)| h[(i, j)]).collect();
                let h_sp = Sparse::new(at);
                let ikh = DMatrix::identity(n, n) - &k * &h;
                let expected = &ikh * &pm * ikh.transpose() + &k * &r * k.transpose();
                // Row-major inputs: P, K (n × p), Gᵀ = H P (p × n), R.
                let row_major = |m: &DMatrix<f64>| -> Vec<f64> {
                    (0..m.nrows())
                        .flat_map(|i| (0..m.ncols()).map(move |j| (i, j)))
                        .map(|(i, j)| m[(i, j)])
                        .collect()
                };
                let mut got = row_major(&pm);
                let gt = row_major(&(&h * &pm));
                let mut joseph = Joseph::new(n, p);
                joseph.update_sized(
                    n,
                    p,
                    &mut got,
                    &row_major(&k),
                    &gt,
                    &h_sp,
                    &h_vals,
                    &row_major(&r),
                );
                for i in 0..n {
                    for j in 0..n {
                        let (g, e) = (got[i * n + j], expected[(i, j)]);
                        assert!(
                            (g - e).abs() <= 1e-12 * (1.0 + e.abs()),
                            "n = {n}, p = {p}, dense H = {dense_h}: P⁺[{i}][{j}] = {g}, textbook {e}"
                        );
                    }
                }
            }
        }
    }
}
