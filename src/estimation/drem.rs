//! LS + DREM: dynamic regressor extension and mixing on top of least squares.

use super::jacobi::packed_len;
use super::least_squares::{LeastSquares, LeastSquaresConfig};
use super::{check_indices, Estimator, EstimatorConfigError, Gain};

/// DREM settings on top of a [`LeastSquaresConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct DremConfig {
    /// Gains γ_i > 0 of the scalar estimators: one value, or one per index in
    /// `indices` (in that order).
    pub gamma: Gain,
    /// The index set I ⊂ {0..m} estimated by DREM; `None` = all m.
    pub indices: Option<Vec<usize>>,
}

/// LS + DREM ("ls+drem").
///
/// With one LS gain, `F⁻¹(η̂ − η) = z f0 (η0 − η)` holds along every
/// solution, i.e. `(I − z f0 F) η = η̂ − z f0 F η0`. Multiplying by the
/// adjugate gives m decoupled scalar regressions
///
/// ```text
/// Δ = det(I − z f0 F),  𝐘 = adj(I − z f0 F)(η̂ − z f0 F η0),  𝐘_i = Δ η_i
/// θ̂_i' = γ_i Δ (𝐘_i − Δ θ̂_i),  θ̂_i(0) = η0_i,   i ∈ I
/// ```
///
/// At t = 0, `I − z f0 F = 0`, so no inverse exists: `Δ` and the adjugate come from the
/// tridiagonal form `F = Q T Qᵀ` (shared with the LS spectral norm) as
/// `Δ = det(I − z f0 T)`, `𝐘 = Q adj(I − z f0 T) Qᵀ v` by continuants
/// ([`super::Tridiagonal::shifted_adjugate`]), with no division anywhere.
///
/// State layout: the LS state (see [`LeastSquares`]) followed by θ̂ for the
/// indices in I, in the order of [`Drem::indices`].
#[derive(Debug, Clone)]
pub struct Drem {
    ls: LeastSquares,
    idx: Vec<usize>,
    gammas: Vec<f64>,
    ls_dim: usize,
    /// v = η̂ − z f0 F η0
    v: Vec<f64>,
    ycal: Vec<f64>,
}

impl Drem {
    /// Validated constructor for `p` equations.
    ///
    /// # Errors
    ///
    /// Any error of [`LeastSquares::try_new`], plus bad DREM gains or an
    /// invalid (empty, duplicate, out-of-range) index set.
    pub fn try_new(
        p: usize,
        ls: LeastSquaresConfig,
        drem: DremConfig,
    ) -> Result<Self, EstimatorConfigError> {
        let ls = LeastSquares::try_new(p, ls)?;
        let m = ls.m();
        let idx = check_indices(drem.indices.as_deref(), m)?;
        let gammas = drem.gamma.expand("drem gamma", idx.len())?;
        let ls_dim = ls.state_dim();
        Ok(Self {
            ls,
            idx,
            gammas,
            ls_dim,
            v: vec![0.0; m],
            ycal: vec![0.0; m],
        })
    }

    /// As [`Drem::try_new`].
    ///
    /// # Panics
    ///
    /// If the configuration is invalid.
    pub fn new(p: usize, ls: LeastSquaresConfig, drem: DremConfig) -> Self {
        match Self::try_new(p, ls, drem) {
            Ok(s) => s,
            Err(e) => panic!("invalid LS+DREM configuration: {e}"),
        }
    }

    /// The underlying LS estimator (its state is the prefix of ours).
    pub fn least_squares(&self) -> &LeastSquares {
        &self.ls
    }

    /// Mutable access to the LS part, e.g. to forget the warm start via
    /// [`LeastSquares::tridiagonal_mut`].
    pub fn least_squares_mut(&mut self) -> &mut LeastSquares {
        &mut self.ls
    }

    /// The DREM index set I, in state order.
    pub fn indices(&self) -> &[usize] {
        &self.idx
    }

    /// The θ̂ part of a state.
    pub fn theta<'a>(&self, s: &'a [f64]) -> &'a [f64] {
        &s[self.ls_dim..self.ls_dim + self.idx.len()]
    }

    /// The extended scalar regression at state `s`: returns Δ and writes
    /// 𝐘 (all m entries) into `ycal`. Costs one tridiagonal reduction.
    pub fn extended_regression(&mut self, s: &[f64], ycal: &mut [f64]) -> f64 {
        let m = self.ls.m();
        super::jacobi::unpack_symmetric(m, self.ls.f_packed(s), &mut self.ls.f_full);
        self.ls.tri.reduce(&self.ls.f_full);
        let delta = self.regression_from_reduction(s);
        ycal.copy_from_slice(&self.ycal);
        delta
    }

    /// Δ and `self.ycal = 𝐘`, assuming `ls.f_full` and `ls.tri` describe the
    /// `F` of state `s`.
    fn regression_from_reduction(&mut self, s: &[f64]) -> f64 {
        let m = self.ls.m();
        let zf0 = self.ls.z(s) * self.ls.f0();
        // v = η̂ − z f0 F η0
        let eta = &s[..m];
        let eta0 = self.ls.eta0();
        let f = &self.ls.f_full;
        for i in 0..m {
            let row = &f[i * m..(i + 1) * m];
            let fe: f64 = row.iter().zip(eta0).map(|(a, b)| a * b).sum();
            self.v[i] = eta[i] - zf0 * fe;
        }
        // 𝐘 = Q adj(I − z f0 T) Qᵀ v
        self.ls.tri.apply_qt(&mut self.v);
        let delta = self.ls.tri.shifted_adjugate(zf0, &self.v, &mut self.ycal);
        self.ls.tri.apply_q(&mut self.ycal);
        delta
    }
}

impl Estimator for Drem {
    fn memory(&self, out: &mut Vec<f64>) {
        self.ls.memory(out);
    }

    fn set_memory(&mut self, m: &[f64]) {
        self.ls.set_memory(m);
    }

    fn state_dim(&self) -> usize {
        self.ls_dim + self.idx.len()
    }

    fn init(&self, s: &mut [f64]) {
        self.ls.init(&mut s[..self.ls_dim]);
        let eta0 = self.ls.eta0();
        for (t, &i) in s[self.ls_dim..].iter_mut().zip(&self.idx) {
            *t = eta0[i];
        }
    }

    fn derivative(&mut self, s: &[f64], y: &[f64], psi: &[f64], ds: &mut [f64]) {
        let n = self.ls_dim;
        debug_assert_eq!(s.len(), n + self.idx.len());
        debug_assert_eq!(ds.len(), n + self.idx.len());
        debug_assert_eq!(n, self.ls.m() + packed_len(self.ls.m()) + 1);
        // One reduction serves both the spectral norm and the adjugate.
        self.ls.derivative_core(&s[..n], y, psi, &mut ds[..n], true);
        let delta = self.regression_from_reduction(s);
        for (k, &i) in self.idx.iter().enumerate() {
            let theta = s[n + k];
            ds[n + k] = self.gammas[k] * delta * (self.ycal[i] - delta * theta);
        }
    }

    fn estimate(&mut self, s: &[f64], eta: &mut [f64]) {
        let m = self.ls.m();
        eta.copy_from_slice(&s[..m]);
        for (k, &i) in self.idx.iter().enumerate() {
            eta[i] = s[self.ls_dim + k];
        }
    }

    fn name(&self) -> &'static str {
        "ls+drem"
    }

    fn entry_name(&self, k: usize) -> String {
        if k < self.ls_dim {
            self.ls.entry_name(k)
        } else {
            let i = self.idx.get(k - self.ls_dim).map_or(0, |i| i + 1);
            format!("θ̂{i} (the DREM estimate of θ{i})")
        }
    }
}
