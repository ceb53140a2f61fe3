//! Kreisselmeier regressor extension + DREM.

use super::jacobi::{adjugate_apply, eigen_cofactors, packed_len, JacobiEigen};
use super::{
    check_dim, check_finite_vec, check_indices, check_positive, Estimator, EstimatorConfigError,
    Gain,
};

/// Settings of [`KreisselmeierDrem`].
#[derive(Debug, Clone, PartialEq)]
pub struct KreisselmeierDremConfig {
    /// Filter pole a > 0 of the regressor extension.
    pub a: f64,
    /// Gains γ_i > 0 of the scalar estimators: one value, or one per index.
    pub gamma: Gain,
    /// The index set I ⊂ {0..m}; `None` = all m.
    pub indices: Option<Vec<usize>>,
    /// Initial estimate η0 (length m).
    pub eta0: Vec<f64>,
}

/// Kreisselmeier regressor extension + DREM ("kreisselmeier+drem").
///
/// ```text
/// Ω' = −a Ω + ψᵀψ,   Ω(0) = 0          (m × m, symmetric PSD)
/// q' = −a q + ψᵀY,   q(0) = 0          (so Ω η = q for all t)
/// Δ = det Ω,  𝐘 = adj(Ω) q = Δ η
/// θ̂_i' = γ_i Δ (𝐘_i − Δ θ̂_i),  θ̂_i(0) = η0_i,   i ∈ I
/// ```
///
/// `det` and `adj` come from a warm-started [`JacobiEigen`] decomposition of
/// `Ω` (division-free, so `Ω(0) = 0` is fine). Entries of η outside I get no
/// estimator here and are reported as their η0 value.
///
/// State layout: `[Ω packed upper triangle | q (m) | θ̂ (|I|)]`.
#[derive(Debug, Clone)]
pub struct KreisselmeierDrem {
    p: usize,
    m: usize,
    a: f64,
    idx: Vec<usize>,
    gammas: Vec<f64>,
    eta0: Vec<f64>,
    eig: JacobiEigen,
    cof: Vec<f64>,
    work: Vec<f64>,
    ycal: Vec<f64>,
}

impl KreisselmeierDrem {
    /// Validated constructor for `p` equations; `m` is `cfg.eta0.len()`.
    ///
    /// # Errors
    ///
    /// [`EstimatorConfigError`] for zero dimensions, a non-positive or
    /// non-finite `a` or γ_i, a non-finite `eta0` entry or a bad index set.
    pub fn try_new(p: usize, cfg: KreisselmeierDremConfig) -> Result<Self, EstimatorConfigError> {
        let m = cfg.eta0.len();
        check_dim("p", p)?;
        check_dim("m", m)?;
        check_positive("a", cfg.a)?;
        check_finite_vec("eta0", &cfg.eta0, m)?;
        let idx = check_indices(cfg.indices.as_deref(), m)?;
        let gammas = cfg.gamma.expand("drem gamma", idx.len())?;
        Ok(Self {
            p,
            m,
            a: cfg.a,
            idx,
            gammas,
            eta0: cfg.eta0,
            eig: JacobiEigen::new(m),
            cof: vec![0.0; m],
            work: vec![0.0; m],
            ycal: vec![0.0; m],
        })
    }

    /// As [`KreisselmeierDrem::try_new`].
    ///
    /// # Panics
    ///
    /// If the configuration is invalid.
    pub fn new(p: usize, cfg: KreisselmeierDremConfig) -> Self {
        match Self::try_new(p, cfg) {
            Ok(s) => s,
            Err(e) => panic!("invalid Kreisselmeier+DREM configuration: {e}"),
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

    /// The DREM index set I, in state order.
    pub fn indices(&self) -> &[usize] {
        &self.idx
    }

    /// The Jacobi solver (its stats show sweeps per call).
    pub fn jacobi(&self) -> &JacobiEigen {
        &self.eig
    }

    /// Mutable access to the Jacobi solver, e.g. to toggle warm start.
    pub fn jacobi_mut(&mut self) -> &mut JacobiEigen {
        &mut self.eig
    }

    /// The extended regression at state `s`: returns Δ = det Ω and writes
    /// 𝐘 = adj(Ω) q (all m entries) into `ycal`.
    pub fn extended_regression(&mut self, s: &[f64], ycal: &mut [f64]) -> f64 {
        let delta = self.regression(s);
        ycal.copy_from_slice(&self.ycal);
        delta
    }

    /// Δ, with `self.ycal = 𝐘`.
    fn regression(&mut self, s: &[f64]) -> f64 {
        let (m, np) = (self.m, packed_len(self.m));
        self.eig.decompose_packed(&s[..np]);
        let delta = eigen_cofactors(self.eig.eigenvalues(), &mut self.cof);
        adjugate_apply(
            m,
            self.eig.eigenvectors(),
            &self.cof,
            &s[np..np + m],
            &mut self.work,
            &mut self.ycal,
        );
        delta
    }
}

impl Estimator for KreisselmeierDrem {
    fn state_dim(&self) -> usize {
        packed_len(self.m) + self.m + self.idx.len()
    }

    fn init(&self, s: &mut [f64]) {
        let n = packed_len(self.m) + self.m;
        s[..n].fill(0.0);
        for (t, &i) in s[n..].iter_mut().zip(&self.idx) {
            *t = self.eta0[i];
        }
    }

    fn derivative(&mut self, s: &[f64], y: &[f64], psi: &[f64], ds: &mut [f64]) {
        let (p, m, np) = (self.p, self.m, packed_len(self.m));
        debug_assert_eq!(s.len(), self.state_dim());
        debug_assert_eq!(ds.len(), self.state_dim());
        debug_assert_eq!(y.len(), p);
        debug_assert_eq!(psi.len(), p * m);
        // Ω' = −a Ω + ψᵀψ (upper triangle, same packing order as the state).
        let mut k = 0;
        for i in 0..m {
            for j in i..m {
                let mut acc = 0.0;
                for r in 0..p {
                    acc += psi[r * m + i] * psi[r * m + j];
                }
                ds[k] = -self.a * s[k] + acc;
                k += 1;
            }
        }
        // q' = −a q + ψᵀY
        for j in 0..m {
            let mut acc = 0.0;
            for r in 0..p {
                acc += psi[r * m + j] * y[r];
            }
            ds[np + j] = -self.a * s[np + j] + acc;
        }
        let delta = self.regression(s);
        let n = np + m;
        for (k, &i) in self.idx.iter().enumerate() {
            ds[n + k] = self.gammas[k] * delta * (self.ycal[i] - delta * s[n + k]);
        }
    }

    fn estimate(&mut self, s: &[f64], eta: &mut [f64]) {
        eta.copy_from_slice(&self.eta0);
        let n = packed_len(self.m) + self.m;
        for (k, &i) in self.idx.iter().enumerate() {
            eta[i] = s[n + k];
        }
    }

    fn name(&self) -> &'static str {
        "kreisselmeier+drem"
    }

    fn entry_name(&self, k: usize) -> String {
        let np = packed_len(self.m);
        if k < np {
            let (i, j) = super::packed_pair(self.m, k);
            format!("Ω[{i},{j}] (an entry of the filtered Gramian Ω)")
        } else if k < np + self.m {
            format!("q{} (an entry of the filtered ψᵀY)", k - np + 1)
        } else {
            let i = self.idx.get(k - np - self.m).map_or(0, |i| i + 1);
            format!("θ̂{i} (the DREM estimate of θ{i})")
        }
    }
}
