//! Least squares over the growing window: the data determine a constant η as soon as the
//! regressor is excited, so solve the normal equations of the whole window instead of
//! following a gradient.

use super::jacobi::{packed_index, packed_len, JacobiEigen};
use super::{check_dim, check_finite_vec, check_positive, Estimator, EstimatorConfigError};

/// Settings of [`FiniteTime`].
#[derive(Debug, Clone, PartialEq)]
pub struct FiniteTimeConfig {
    /// Relative threshold: a direction of the equilibrated information matrix
    /// `DΩD`, `Ω(t) = ∫₀ᵗ ψᵀψ`, `D = diag(Ω)^(-1/2)`, counts as excited once its eigenvalue
    /// exceeds `delta · λ_max` (and is positive). The scenario default is `1e-10`: an estimate
    /// in a direction is then exact to about `ε/δ` of its size when it switches in, and better
    /// as data accumulate.
    pub delta: f64,
    /// The estimate in directions not yet excited (length m).
    pub eta0: Vec<f64>,
}

/// Finite-convergence-time least squares ("finite-time").
///
/// ```text
/// Ω' = ψᵀψ,  b' = ψᵀY,  Ω(0) = 0, b(0) = 0        (so Ω η = b for all t)
/// D = diag(Ω)^(-1/2),  D Ω D = Σ λ_j q_j q_jᵀ
/// η̂ = η0 + D Σ_{λ_j > δ λmax} q_j (q_jᵀ D (b − Ω η0)) / λ_j
/// ```
///
/// with the eigen-decomposition of the equilibrated `DΩD` from a warm-started
/// [`JacobiEigen`] (the scaling makes the threshold independent of the units of the entries of
/// `G`). This is the least-squares
/// solution over `[0, t]`, i.e. "pure" least squares in its integral (batch) form (Ioannou and
/// Sun, *Robust Adaptive Control*, ch. 4), restricted to the excited directions and keeping
/// `η0` in the others, so it is defined before the regressor is interval exciting. With
/// noise-free data the estimate is exact in a direction as soon as that direction is excited;
/// there is no gain to tune, only the threshold.
///
/// State layout: `[Ω packed upper triangle | b (m)]`.
#[derive(Debug, Clone)]
pub struct FiniteTime {
    p: usize,
    m: usize,
    delta: f64,
    eta0: Vec<f64>,
    eig: JacobiEigen,
    resid: Vec<f64>,
    scale: Vec<f64>,
    scaled: Vec<f64>,
}

impl FiniteTime {
    /// Validated constructor for `p` equations; `m` is `cfg.eta0.len()`.
    ///
    /// # Errors
    ///
    /// [`EstimatorConfigError`] for zero dimensions, a non-positive or non-finite `delta`
    /// or a non-finite `eta0` entry.
    pub fn try_new(p: usize, cfg: FiniteTimeConfig) -> Result<Self, EstimatorConfigError> {
        let m = cfg.eta0.len();
        check_dim("p", p)?;
        check_dim("m", m)?;
        check_positive("delta", cfg.delta)?;
        check_finite_vec("eta0", &cfg.eta0, m)?;
        Ok(FiniteTime {
            p,
            m,
            delta: cfg.delta,
            eta0: cfg.eta0,
            eig: JacobiEigen::new(m),
            resid: vec![0.0; m],
            scale: vec![0.0; m],
            scaled: vec![0.0; packed_len(m)],
        })
    }
}

impl Estimator for FiniteTime {
    fn memory(&self, out: &mut Vec<f64>) {
        self.eig.memory(out);
    }

    fn set_memory(&mut self, m: &[f64]) {
        self.eig.set_memory(m);
    }

    fn state_dim(&self) -> usize {
        packed_len(self.m) + self.m
    }

    fn init(&self, s: &mut [f64]) {
        s.fill(0.0);
    }

    fn derivative(&mut self, _s: &[f64], y: &[f64], psi: &[f64], ds: &mut [f64]) {
        let (m, p) = (self.m, self.p);
        debug_assert_eq!(psi.len(), p * m);
        let (dom, db) = ds.split_at_mut(packed_len(m));
        dom.fill(0.0);
        db.fill(0.0);
        for r in 0..p {
            let row = &psi[r * m..(r + 1) * m];
            for i in 0..m {
                db[i] += row[i] * y[r];
                for j in i..m {
                    dom[packed_index(m, i, j)] += row[i] * row[j];
                }
            }
        }
    }

    fn estimate(&mut self, s: &[f64], eta: &mut [f64]) {
        let m = self.m;
        let (om, b) = s.split_at(packed_len(m));
        eta.copy_from_slice(&self.eta0);
        // Equilibrate, Ω' = D Ω D with D = diag(Ω)^(-1/2): the entries of G have different
        // units (θ, θ²), and the scaled matrix's small eigenvalues are the ones the data
        // determine; the threshold then does not depend on the units, and the solve loses
        // only the scaled condition number.
        for i in 0..m {
            let d = om[packed_index(m, i, i)];
            self.scale[i] = if d > 0.0 { 1.0 / d.sqrt() } else { 0.0 };
        }
        for i in 0..m {
            let mut acc = b[i];
            for j in 0..m {
                acc -= om[packed_index(m, i.min(j), i.max(j))] * self.eta0[j];
            }
            // r' = D (b − Ω η0)
            self.resid[i] = self.scale[i] * acc;
            for j in i..m {
                self.scaled[packed_index(m, i, j)] =
                    self.scale[i] * om[packed_index(m, i, j)] * self.scale[j];
            }
        }
        self.eig.decompose_packed(&self.scaled);
        let lmax = self.eig.max_eigenvalue();
        if lmax.is_nan() || lmax <= 0.0 {
            return;
        }
        let (lam, q) = (self.eig.eigenvalues(), self.eig.eigenvectors());
        for (j, &l) in lam.iter().enumerate() {
            if l > self.delta * lmax && l > 0.0 {
                let c: f64 = (0..m).map(|i| q[i * m + j] * self.resid[i]).sum::<f64>() / l;
                for (i, e) in eta.iter_mut().enumerate() {
                    *e += self.scale[i] * q[i * m + j] * c;
                }
            }
        }
    }

    fn name(&self) -> &'static str {
        "finite-time"
    }
}
