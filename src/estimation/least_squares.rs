//! Least-squares estimator with bounded-gain forgetting (the paper's Appendix A).

use super::jacobi::{packed_index, packed_len, unpack_symmetric};
use super::tridiagonal::Tridiagonal;
use super::{
    check_dim, check_finite_vec, check_non_negative, check_positive, Estimator,
    EstimatorConfigError, MatrixNorm,
};

/// Settings of [`LeastSquares`].
#[derive(Debug, Clone, PartialEq)]
pub struct LeastSquaresConfig {
    /// Adaptation gain γ > 0, used in both the estimate and the `F` equation
    /// (one gain is what makes the DREM identity exact, see [`super::Drem`]).
    pub gamma: f64,
    /// Forgetting rate χ0 ≥ 0 (0: pure LS, `F` only shrinks).
    pub chi0: f64,
    /// Initial gain scale f0 > 0: `F(0) = I/f0`.
    pub f0: f64,
    /// Norm bound k of `F`; `None` = `‖I/f0‖` (= 1/f0 for the spectral norm).
    pub k: Option<f64>,
    /// Initial estimate η0 (length m).
    pub eta0: Vec<f64>,
    /// Norm used in the forgetting factor.
    pub norm: MatrixNorm,
}

impl LeastSquaresConfig {
    /// Config with the given γ, χ0, f0, η0, default `k` and the spectral norm.
    pub fn new(gamma: f64, chi0: f64, f0: f64, eta0: Vec<f64>) -> Self {
        Self {
            gamma,
            chi0,
            f0,
            k: None,
            eta0,
            norm: MatrixNorm::Spectral,
        }
    }
}

/// Continuous-time least squares with forgetting and a norm-bounded gain:
///
/// ```text
/// η̂' = γ F ψᵀ (Y − ψ η̂),          η̂(0) = η0
/// F'  = −γ F ψᵀ ψ F + χ F,        F(0) = I/f0
/// z'  = −χ z,                     z(0) = 1
/// χ   = χ0 (1 − ‖F‖/k)
/// ```
///
/// State layout (length `m + m(m+1)/2 + 1`): `[η̂ (m) | F packed upper
/// triangle | z]`; the accessors [`LeastSquares::eta_hat`],
/// [`LeastSquares::f_packed`] and [`LeastSquares::z`] decode it. Storing the
/// upper triangle keeps `F` exactly symmetric whatever the integrator does.
///
/// With [`MatrixNorm::Spectral`], `‖F‖ = max eig F` comes from the
/// tridiagonal form of `F` ([`Tridiagonal`], warm-started Newton steps), the same
/// reduction DREM reuses for its determinant and adjugate.
#[derive(Debug, Clone)]
pub struct LeastSquares {
    p: usize,
    m: usize,
    gamma: f64,
    chi0: f64,
    f0: f64,
    k: f64,
    eta0: Vec<f64>,
    norm: MatrixNorm,
    /// Full `F` of the last `derivative` call (row-major).
    pub(super) f_full: Vec<f64>,
    /// Prediction error `Y − ψ η̂` (length p).
    err: Vec<f64>,
    /// `B = ψ F` (p × m).
    b: Vec<f64>,
    pub(super) tri: Tridiagonal,
    last_chi: f64,
}

impl LeastSquares {
    /// Validated constructor for `p` equations; `m` is `cfg.eta0.len()`.
    ///
    /// # Errors
    ///
    /// [`EstimatorConfigError`] if `p` or `m` is zero, `gamma` or `f0` is
    /// not finite and > 0, `chi0` is negative or not finite, `eta0` has a
    /// non-finite entry, or `k < ‖I/f0‖`.
    pub fn try_new(p: usize, cfg: LeastSquaresConfig) -> Result<Self, EstimatorConfigError> {
        let m = cfg.eta0.len();
        check_dim("p", p)?;
        check_dim("m", m)?;
        check_positive("gamma", cfg.gamma)?;
        check_non_negative("chi0", cfg.chi0)?;
        check_positive("f0", cfg.f0)?;
        check_finite_vec("eta0", &cfg.eta0, m)?;
        // ‖F(0)‖ = ‖I/f0‖: the forgetting factor must not start negative.
        let min_k = match cfg.norm {
            MatrixNorm::Spectral => 1.0 / cfg.f0,
            MatrixNorm::Frobenius => (m as f64).sqrt() / cfg.f0,
        };
        let k = match cfg.k {
            None => min_k,
            Some(k) => {
                check_positive("k", k)?;
                if k < min_k {
                    return Err(EstimatorConfigError::NormBoundTooSmall { k, min: min_k });
                }
                k
            }
        };
        Ok(Self {
            p,
            m,
            gamma: cfg.gamma,
            chi0: cfg.chi0,
            f0: cfg.f0,
            k,
            eta0: cfg.eta0,
            norm: cfg.norm,
            f_full: vec![0.0; m * m],
            err: vec![0.0; p],
            b: vec![0.0; p * m],
            tri: Tridiagonal::new(m),
            last_chi: 0.0,
        })
    }

    /// As [`LeastSquares::try_new`].
    ///
    /// # Panics
    ///
    /// If the configuration is invalid.
    pub fn new(p: usize, cfg: LeastSquaresConfig) -> Self {
        match Self::try_new(p, cfg) {
            Ok(s) => s,
            Err(e) => panic!("invalid least-squares configuration: {e}"),
        }
    }

    /// Number of equations p.
    pub fn p(&self) -> usize {
        self.p
    }

    /// Number of parameters m.
    pub fn m(&self) -> usize {
        self.m
    }

    /// The gain γ.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// The initial gain scale f0.
    pub fn f0(&self) -> f64 {
        self.f0
    }

    /// The norm bound k actually used.
    pub fn k(&self) -> f64 {
        self.k
    }

    /// The initial estimate η0.
    pub fn eta0(&self) -> &[f64] {
        &self.eta0
    }

    /// The forgetting factor χ computed by the last `derivative` call.
    pub fn last_chi(&self) -> f64 {
        self.last_chi
    }

    /// The `η̂` part of an LS state.
    pub fn eta_hat<'a>(&self, s: &'a [f64]) -> &'a [f64] {
        &s[..self.m]
    }

    /// The packed `F` part of an LS state.
    pub fn f_packed<'a>(&self, s: &'a [f64]) -> &'a [f64] {
        &s[self.m..self.m + packed_len(self.m)]
    }

    /// The `z` entry of an LS state.
    pub fn z(&self, s: &[f64]) -> f64 {
        s[self.m + packed_len(self.m)]
    }

    /// The tridiagonal reduction of `F` (its stats show Newton steps per call).
    pub fn tridiagonal(&self) -> &Tridiagonal {
        &self.tri
    }

    /// Mutable access to the reduction, e.g. to forget its warm start.
    pub fn tridiagonal_mut(&mut self) -> &mut Tridiagonal {
        &mut self.tri
    }

    /// The LS derivative. When `need_reduction` (or with the spectral norm),
    /// leaves the tridiagonal form of the current `F` in `self.tri` and
    /// `F` itself in `self.f_full`, for DREM to reuse.
    pub(super) fn derivative_core(
        &mut self,
        s: &[f64],
        y: &[f64],
        psi: &[f64],
        ds: &mut [f64],
        need_reduction: bool,
    ) {
        // One copy per common size (constant loop bounds, no bounds checks); the same
        // operations in the same order in every copy.
        match self.m {
            3 => self.core_sized(3, s, y, psi, ds, need_reduction),
            4 => self.core_sized(4, s, y, psi, ds, need_reduction),
            5 => self.core_sized(5, s, y, psi, ds, need_reduction),
            6 => self.core_sized(6, s, y, psi, ds, need_reduction),
            8 => self.core_sized(8, s, y, psi, ds, need_reduction),
            m => self.core_sized(m, s, y, psi, ds, need_reduction),
        }
    }

    #[inline(always)]
    fn core_sized(
        &mut self,
        m: usize,
        s: &[f64],
        y: &[f64],
        psi: &[f64],
        ds: &mut [f64],
        need_reduction: bool,
    ) {
        let p = self.p;
        let np = packed_len(m);
        let n = m + np + 1;
        debug_assert!(s.len() >= n && ds.len() >= n);
        debug_assert_eq!(y.len(), p);
        debug_assert_eq!(psi.len(), p * m);
        let eta = &s[..m];
        let fp = &s[m..m + np];
        let z = s[m + np];
        let f = &mut self.f_full[..m * m];
        unpack_symmetric(m, fp, f);
        let psi = &psi[..p * m];
        let b = &mut self.b[..p * m];

        // e = Y − ψ η̂
        for (r, row) in psi.chunks_exact(m).enumerate() {
            let mut acc = 0.0;
            for (a, e) in row.iter().zip(eta) {
                acc += a * e;
            }
            self.err[r] = y[r] - acc;
        }
        // B = ψ F, so that F ψᵀ e = Bᵀ e and F ψᵀ ψ F = Bᵀ B (F symmetric).
        for (row, brow) in psi.chunks_exact(m).zip(b.chunks_exact_mut(m)) {
            for (j, bj) in brow.iter_mut().enumerate() {
                let mut acc = 0.0;
                for (k, &pk) in row.iter().enumerate() {
                    acc += pk * f[k * m + j];
                }
                *bj = acc;
            }
        }
        // η̂' = γ Bᵀ e
        for (j, d) in ds[..m].iter_mut().enumerate() {
            let mut acc = 0.0;
            for (brow, &e) in b.chunks_exact(m).zip(&self.err) {
                acc += brow[j] * e;
            }
            *d = self.gamma * acc;
        }

        if need_reduction || self.norm == MatrixNorm::Spectral {
            self.tri.reduce(f);
        }
        let norm = match self.norm {
            MatrixNorm::Spectral => self.tri.max_eigenvalue(),
            MatrixNorm::Frobenius => f.iter().map(|v| v * v).sum::<f64>().sqrt(),
        };
        let chi = self.chi0 * (1.0 - norm / self.k);
        self.last_chi = chi;

        // F' = −γ Bᵀ B + χ F, upper triangle only, in packed order.
        let dfp = &mut ds[m..m + np];
        let mut k = 0;
        for i in 0..m {
            for j in i..m {
                let mut acc = 0.0;
                for brow in b.chunks_exact(m) {
                    acc += brow[i] * brow[j];
                }
                dfp[k] = -self.gamma * acc + chi * f[i * m + j];
                k += 1;
            }
        }
        ds[m + np] = -chi * z;
    }
}

impl Estimator for LeastSquares {
    fn memory(&self, out: &mut Vec<f64>) {
        self.tri.memory(out);
    }

    fn set_memory(&mut self, m: &[f64]) {
        self.tri.set_memory(m);
    }

    fn state_dim(&self) -> usize {
        self.m + packed_len(self.m) + 1
    }

    fn init(&self, s: &mut [f64]) {
        let m = self.m;
        s[..m].copy_from_slice(&self.eta0);
        let np = packed_len(m);
        s[m..m + np].fill(0.0);
        for i in 0..m {
            s[m + packed_index(m, i, i)] = 1.0 / self.f0;
        }
        s[m + np] = 1.0;
    }

    fn derivative(&mut self, s: &[f64], y: &[f64], psi: &[f64], ds: &mut [f64]) {
        self.derivative_core(s, y, psi, ds, false);
    }

    fn estimate(&mut self, s: &[f64], eta: &mut [f64]) {
        eta.copy_from_slice(&s[..self.m]);
    }

    fn name(&self) -> &'static str {
        "ls"
    }

    fn entry_name(&self, k: usize) -> String {
        let (m, np) = (self.m, packed_len(self.m));
        if k < m {
            format!("η̂{} (the estimate of entry {} of G(θ))", k + 1, k + 1)
        } else if k < m + np {
            let (i, j) = super::packed_pair(m, k - m);
            format!("F[{i},{j}] (an entry of the least-squares gain F)")
        } else {
            "z (the forgetting state of the least-squares gain)".to_string()
        }
    }
}
