//! Least squares over the growing window: the data determine a constant η as soon as the
//! regressor is excited, so solve the normal equations of the whole window instead of
//! following a gradient.

use super::batch::ExcitedSolver;
use super::jacobi::{packed_index, packed_len};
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
    /// How each sample's equations are weighted in `Ω` and `b` (scenario key `weighting`,
    /// default [`Weighting::None`]).
    pub weighting: Weighting,
}

/// The weight of a sample's equations in the finite-time estimator's `Ω = ∫ w ψᵀψ`,
/// `b = ∫ w ψᵀY` (scenario key `weighting`).
///
/// With noise-free data every positive weight gives the same, exact `η̂` (`Ω η = b` holds for
/// any `w > 0`); the choice matters with noise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Weighting {
    /// `w = 1` (`"none"`, the default): ordinary least squares over the window.
    #[default]
    None,
    /// `w = 1 / (1 + ‖ψ‖²)`, `‖ψ‖` the Frobenius norm (`"normalized"`): normalised least
    /// squares, the normalisation `m² = 1 + ψᵀψ` of Ioannou and Sun, *Robust Adaptive
    /// Control* (1996), §4.3 and §8.5. In the GPEBO's regression `Y` and `ψ` are filtered
    /// from the measured output, so measurement noise of variance `σ²` enters the equation
    /// error `Y − ψη` through both, and its variance grows like `σ²(1 + c‖ψ‖²)`: the weight
    /// is that variance's inverse up to the constant `σ²`, which cancels in the solve (the
    /// weighted, Aitken least-squares choice for errors of that structure). It also bounds
    /// each sample's contribution to `Ω` by 1, so a burst of a large regressor does not
    /// swamp the window.
    Normalized,
}

impl Weighting {
    /// Every weighting, with its scenario name.
    pub const ALL: [Weighting; 2] = [Weighting::None, Weighting::Normalized];

    /// Its name in a scenario file (`"none"`, `"normalized"`).
    pub fn name(self) -> &'static str {
        match self {
            Weighting::None => "none",
            Weighting::Normalized => "normalized",
        }
    }

    /// The weighting of a name.
    pub fn parse(name: &str) -> Option<Weighting> {
        Self::ALL.into_iter().find(|w| w.name() == name)
    }

    /// The weight of a sample with regressor `psi` (any shape; its Frobenius norm counts).
    pub fn weight(self, psi: &[f64]) -> f64 {
        match self {
            Weighting::None => 1.0,
            Weighting::Normalized => 1.0 / (1.0 + psi.iter().map(|v| v * v).sum::<f64>()),
        }
    }
}

/// Finite-convergence-time least squares ("finite-time").
///
/// ```text
/// Ω' = w ψᵀψ,  b' = w ψᵀY,  Ω(0) = 0, b(0) = 0    (so Ω η = b for all t)
/// D = diag(Ω)^(-1/2),  D Ω D = Σ λ_j q_j q_jᵀ
/// η̂ = η0 + D Σ_{λ_j > δ λmax} q_j (q_jᵀ D (b − Ω η0)) / λ_j
/// ```
///
/// with the eigen-decomposition of the equilibrated `DΩD` from a warm-started
/// [`JacobiEigen`](super::JacobiEigen) (the scaling makes the threshold independent of the
/// units of the entries of `G`). This is the least-squares solution over `[0, t]`, i.e.
/// "pure" least squares in its integral (batch) form (Ioannou and Sun, *Robust Adaptive
/// Control*, ch. 4), restricted to the excited directions and keeping
/// `η0` in the others, so it is defined before the regressor is interval exciting. With
/// noise-free data the estimate is exact in a direction as soon as that direction is excited;
/// there is no gain to tune, only the threshold. The weight `w` of each sample is the
/// [`Weighting`] (1 by default; `1/(1 + ‖ψ‖²)` for normalised least squares). The solve is
/// the one [`NormalEquations::solve`](super::NormalEquations::solve) (`estimate --batch`)
/// uses too, allocation-free and warm-started here.
///
/// State layout: `[Ω packed upper triangle | b (m)]`.
#[derive(Debug, Clone)]
pub struct FiniteTime {
    p: usize,
    m: usize,
    delta: f64,
    eta0: Vec<f64>,
    weighting: Weighting,
    solver: ExcitedSolver,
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
            weighting: cfg.weighting,
            solver: ExcitedSolver::new(m),
        })
    }
}

impl Estimator for FiniteTime {
    fn memory(&self, out: &mut Vec<f64>) {
        self.solver.eigen().memory(out);
    }

    fn set_memory(&mut self, m: &[f64]) {
        self.solver.eigen_mut().set_memory(m);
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
        if self.weighting != Weighting::None {
            let w = self.weighting.weight(psi);
            dom.iter_mut().chain(db.iter_mut()).for_each(|v| *v *= w);
        }
    }

    fn estimate(&mut self, s: &[f64], eta: &mut [f64]) {
        let (om, b) = s.split_at(packed_len(self.m));
        self.solver.solve(om, b, &self.eta0, self.delta, eta);
    }

    fn name(&self) -> &'static str {
        "finite-time"
    }

    fn entry_name(&self, k: usize) -> String {
        let np = packed_len(self.m);
        if k < np {
            let (i, j) = super::packed_pair(self.m, k);
            format!("Ω[{i},{j}] (an entry of the Gramian ∫ψᵀψ over the window)")
        } else {
            format!("b{} (an entry of ∫ψᵀY over the window)", k - np + 1)
        }
    }
}
