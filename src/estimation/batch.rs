//! Batch least squares for `Y(t) = ψ(t) η` over a whole log, in one pass and `O(m²)` memory.
//!
//! [`NormalEquations`] accumulates `A = Σ w ψᵀψ`, `b = Σ w ψᵀY` and `c = Σ w YᵀY` (packed
//! upper triangle, compensated sums), one sample at a time; [`NormalEquations::solve`] gives
//! a [`BatchFit`]: `η̂`, the residual, `σ̂²`, `cov(η̂)`, ±2σ half-widths, the condition number
//! and the directions of `η` that the data do not determine.
//!
//! # How it solves
//!
//! 1. **Equilibration**: `Ã = D A D`, `D = diag(1/√A_ii)`, so every parameter has unit
//!    information. Scaling a column of `ψ` (a parameter in other units) changes nothing
//!    that follows: no direction is called "unexcited" because its units are small.
//! 2. **Eigendecomposition** of `Ã` with the crate's [`JacobiEigen`] (relative threshold, so
//!    small eigenvalues keep their relative accuracy).
//! 3. Eigenvalues below `threshold · λ_max` ([`BatchOptions::threshold`], `1e-10`) span the
//!    **unexcited** subspace. The solution is the pseudo-inverse one in the excited subspace:
//!    `η̂ = D Ã⁺ D b`, with `Ã⁺` the inverse restricted to the excited eigenvectors; with
//!    full rank it is the least-squares solution `A⁻¹ b`. Each unexcited direction is
//!    reported in the original coordinates (`D q`, normalised), and every entry of `η` with
//!    a component above `1e-6` in one of them is listed in [`BatchFit::undetermined`]: the
//!    data say nothing about it (its half-width is infinite).
//!
//!    Steps 1–3 for `η̂` are one solver (`ExcitedSolver`), the one the finite-time estimator
//!    ([`super::FiniteTime`], `kind = "finite-time"`) runs at every step: batch and online
//!    least squares share their solve.
//! 4. `cov(η̂) = σ̂² (ψᵀψ)⁺` with `σ̂² = RSS / (N − rank)`, `N` the number of scalar
//!    equations with a positive weight.
//!
//! # The residual and cancellation
//!
//! In one pass the residual sum of squares is `RSS = c − 2 η̂ᵀb + η̂ᵀ A η̂`, a difference of
//! large numbers when the fit is good: its rounding error is of order `ε (c + …)`, which
//! can exceed the RSS of a nearly noise-free log. The sums are compensated (Neumaier), so
//! `A`, `b`, `c` themselves are accurate to a few ulps whatever the log's length, and
//! [`BatchFit::rss_rounding`] bounds the error of the one-pass RSS. When the RSS is not
//! well above that bound (or always, if a second read of the log is cheap), run the
//! **second pass**: [`BatchFit::residual_pass`] accumulates `Σ w |Y − ψ η̂|²` directly, and
//! [`BatchFit::with_residual`] puts it in ([`RssSource::SecondPass`]).
//!
//! # Example
//!
//! ```
//! use gpebo::estimation::NormalEquations;
//!
//! // Y = ψ η with ψ(t) = [sin t, 1] and η = (2, -1), sampled every 0.1.
//! let mut ne = NormalEquations::new(2);
//! for k in 0..100 {
//!     let t = 0.1 * k as f64;
//!     let psi = [t.sin(), 1.0];
//!     let y = [2.0 * psi[0] - 1.0];
//!     ne.add(&y, &psi, 1.0)?;
//! }
//! let fit = ne.solve()?;
//! assert!((fit.eta[0] - 2.0).abs() < 1e-12 && (fit.eta[1] + 1.0).abs() < 1e-12);
//! assert!(fit.unexcited.is_empty());
//!
//! // A second pass over the same data gives the residual without cancellation.
//! let mut pass = fit.residual_pass();
//! for k in 0..100 {
//!     let t = 0.1 * k as f64;
//!     let psi = [t.sin(), 1.0];
//!     pass.add(&[2.0 * psi[0] - 1.0], &psi, 1.0)?;
//! }
//! let fit = fit.with_residual(&pass)?;
//! assert!(fit.residual_rms < 1e-14);
//! # Ok::<(), gpebo::estimation::BatchError>(())
//! ```

use super::{packed_index, packed_len, JacobiEigen};

/// Why a batch fit failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BatchError {
    /// `ψ` does not have `p · m` entries for `p = y.len()`.
    #[error("ψ has {got} entries; with {p} equations and {m} parameters it needs {}", .p * .m)]
    Dimension {
        /// Equations in the sample (`y.len()`).
        p: usize,
        /// Parameters.
        m: usize,
        /// Entries of the given `ψ`.
        got: usize,
    },
    /// A value of a sample is NaN or infinite.
    #[error("{what}[{index}] of sample {sample} is not finite ({value})")]
    NonFinite {
        /// `"Y"` or `"ψ"`.
        what: &'static str,
        /// 0-based entry.
        index: usize,
        /// 0-based sample (counting the calls to `add`).
        sample: u64,
        /// The value.
        value: f64,
    },
    /// A weight is negative or not finite.
    #[error("the weight {0} is not a finite number >= 0")]
    Weight(f64),
    /// No equation with a positive weight was added, or `m = 0`.
    #[error("no data: no equation with a positive weight (or no parameter)")]
    NoData,
    /// The second pass did not see the equations of the first.
    #[error("the residual pass saw {got} equations, the fit {expected}: not the same data")]
    PassMismatch {
        /// Equations of the fit.
        expected: u64,
        /// Equations of the pass.
        got: u64,
    },
    /// A threshold option is out of range.
    #[error("the threshold {0} must be in [0, 1)")]
    Threshold(f64),
}

/// Options of [`NormalEquations::solve_with`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct BatchOptions {
    /// An eigenvalue of the equilibrated information matrix below `threshold · λ_max` is an
    /// unexcited direction. Default `1e-10` (a direction measured with 10⁵ times less
    /// "signal" than the best one, in standard deviations).
    pub threshold: f64,
}

impl Default for BatchOptions {
    fn default() -> Self {
        BatchOptions { threshold: 1e-10 }
    }
}

impl BatchOptions {
    /// Sets [`BatchOptions::threshold`].
    pub fn with_threshold(mut self, threshold: f64) -> Self {
        self.threshold = threshold;
        self
    }
}

/// Where [`BatchFit::rss`] comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RssSource {
    /// From the accumulated sums (one pass; see [`BatchFit::rss_rounding`]).
    Accumulated,
    /// From a second pass over the data ([`BatchFit::with_residual`]).
    SecondPass,
}

/// A direction of `η` the data do not determine.
#[derive(Debug, Clone, PartialEq)]
pub struct UnexcitedDirection {
    /// Unit vector in the coordinates of `η` (its largest entry positive): moving `η̂`
    /// along it changes `ψ η̂` by (almost) nothing.
    pub direction: Vec<f64>,
    /// Its eigenvalue of the equilibrated information matrix over the largest one.
    pub relative_eigenvalue: f64,
}

/// A batch least-squares fit ([`NormalEquations::solve`]).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct BatchFit {
    /// The estimate `η̂` (length `m`); in an unexcited direction the minimum-norm value in
    /// equilibrated coordinates.
    pub eta: Vec<f64>,
    /// The weighted residual sum of squares `Σ w |Y − ψ η̂|²` (clamped at 0).
    pub rss: f64,
    /// Where `rss` comes from.
    pub rss_source: RssSource,
    /// A bound on the rounding error of the one-pass `rss`; run a second pass when `rss`
    /// is not well above it.
    pub rss_rounding: f64,
    /// `√(rss / Σ w)` over the equations: the typical size of a residual.
    pub residual_rms: f64,
    /// Scalar equations with a positive weight (`Σ p`).
    pub equations: u64,
    /// Samples (calls to `add` with a positive weight).
    pub samples: u64,
    /// The dimension of the excited subspace.
    pub rank: usize,
    /// Degrees of freedom of `σ̂²`: `equations − rank`.
    pub dof: u64,
    /// `σ̂² = rss / dof`; `None` without a degree of freedom.
    pub sigma2: Option<f64>,
    /// `(ψᵀψ)⁺`, row-major `m × m` (the inverse with full rank): `cov(η̂) = σ̂² ·` this.
    pub information_inverse: Vec<f64>,
    /// `cov(η̂) = σ̂² (ψᵀψ)⁺`, row-major `m × m`; `None` when `sigma2` is.
    pub cov: Option<Vec<f64>>,
    /// `2 √cov_ii` for each entry (infinite for an undetermined entry); `None` when
    /// `sigma2` is.
    pub half_width: Option<Vec<f64>>,
    /// Condition number `λ_max / λ_min` of `ψᵀψ` itself (infinite when singular).
    pub condition: f64,
    /// The same for the equilibrated matrix `D ψᵀψ D` (what the solution's accuracy and the
    /// unexcited directions depend on).
    pub condition_equilibrated: f64,
    /// The unexcited directions (see [`BatchOptions::threshold`]).
    pub unexcited: Vec<UnexcitedDirection>,
    /// 0-based entries of `η` that take part in an unexcited direction: not determined by
    /// the data.
    pub undetermined: Vec<usize>,
}

/// The normal equations of `Y = ψ η`, accumulated one sample at a time (see the module
/// documentation). Memory: `O(m²)`, whatever the number of samples; [`NormalEquations::add`]
/// does not allocate.
#[derive(Debug, Clone)]
pub struct NormalEquations {
    m: usize,
    /// `Σ w ψᵀψ`, packed upper triangle, with its Neumaier compensation.
    a: Vec<f64>,
    a_c: Vec<f64>,
    /// `Σ w ψᵀY`.
    b: Vec<f64>,
    b_c: Vec<f64>,
    /// `Σ w YᵀY`.
    c: f64,
    c_c: f64,
    /// `Σ w` over the equations.
    w_sum: f64,
    equations: u64,
    samples: u64,
    calls: u64,
}

/// Neumaier's compensated addition: `s + c` carries the sum to a few ulps.
#[inline]
fn nadd(s: &mut f64, c: &mut f64, x: f64) {
    let t = *s + x;
    if s.abs() >= x.abs() {
        *c += (*s - t) + x;
    } else {
        *c += (x - t) + *s;
    }
    *s = t;
}

/// Checks one sample; the number of equations on success.
fn check(m: usize, y: &[f64], psi: &[f64], w: f64, sample: u64) -> Result<usize, BatchError> {
    let p = y.len();
    if psi.len() != p * m {
        return Err(BatchError::Dimension {
            p,
            m,
            got: psi.len(),
        });
    }
    if !w.is_finite() || w < 0.0 {
        return Err(BatchError::Weight(w));
    }
    for (what, v) in [("Y", y), ("ψ", psi)] {
        if let Some((index, &value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(BatchError::NonFinite {
                what,
                index,
                sample,
                value,
            });
        }
    }
    Ok(p)
}

impl NormalEquations {
    /// Empty normal equations for `m` parameters.
    pub fn new(m: usize) -> Self {
        let n = packed_len(m);
        NormalEquations {
            m,
            a: vec![0.0; n],
            a_c: vec![0.0; n],
            b: vec![0.0; m],
            b_c: vec![0.0; m],
            c: 0.0,
            c_c: 0.0,
            w_sum: 0.0,
            equations: 0,
            samples: 0,
            calls: 0,
        }
    }

    /// Number of parameters `m`.
    pub fn dim(&self) -> usize {
        self.m
    }

    /// Scalar equations added so far (with a positive weight).
    pub fn equations(&self) -> u64 {
        self.equations
    }

    /// Adds one sample `Y = ψ η` (`Y` of length `p`, `ψ` `p × m` row-major) with weight
    /// `weight ≥ 0` (e.g. the sample's time step, or `1/σ²`; `0` skips it). Allocation-free.
    ///
    /// # Errors
    ///
    /// A wrong length, a non-finite value or a bad weight; the sums are then unchanged.
    pub fn add(&mut self, y: &[f64], psi: &[f64], weight: f64) -> Result<(), BatchError> {
        let sample = self.calls;
        self.calls += 1;
        let p = check(self.m, y, psi, weight, sample)?;
        if weight == 0.0 || p == 0 {
            return Ok(());
        }
        let m = self.m;
        for (r, &yr) in y.iter().enumerate() {
            let row = &psi[r * m..(r + 1) * m];
            let mut k = 0;
            for i in 0..m {
                let wi = weight * row[i];
                for &pj in &row[i..] {
                    nadd(&mut self.a[k], &mut self.a_c[k], wi * pj);
                    k += 1;
                }
                nadd(&mut self.b[i], &mut self.b_c[i], wi * yr);
            }
            nadd(&mut self.c, &mut self.c_c, weight * yr * yr);
            self.w_sum += weight;
        }
        self.equations += p as u64;
        self.samples += 1;
        Ok(())
    }

    /// Adds the sums of `other` (e.g. accumulated over another part of the log).
    ///
    /// # Errors
    ///
    /// [`BatchError::Dimension`] if the numbers of parameters differ.
    pub fn merge(&mut self, other: &NormalEquations) -> Result<(), BatchError> {
        if other.m != self.m {
            return Err(BatchError::Dimension {
                p: 1,
                m: self.m,
                got: other.m,
            });
        }
        for k in 0..self.a.len() {
            nadd(&mut self.a[k], &mut self.a_c[k], other.a[k]);
            nadd(&mut self.a[k], &mut self.a_c[k], other.a_c[k]);
        }
        for i in 0..self.m {
            nadd(&mut self.b[i], &mut self.b_c[i], other.b[i]);
            nadd(&mut self.b[i], &mut self.b_c[i], other.b_c[i]);
        }
        nadd(&mut self.c, &mut self.c_c, other.c);
        nadd(&mut self.c, &mut self.c_c, other.c_c);
        self.w_sum += other.w_sum;
        self.equations += other.equations;
        self.samples += other.samples;
        self.calls += other.calls;
        Ok(())
    }

    /// Normal equations from their sums: `A = Σ w ψᵀψ` (row-major `m × m`, only the upper
    /// triangle is read), `b = Σ w ψᵀY`, `c = Σ w YᵀY`, over `equations` scalar equations
    /// in `samples` samples of total weight `weight_sum`. For a problem derived from another
    /// one's sums (the linearised problem of a Gauss–Newton step on `η = G(θ)`: `A' = JᵀAJ`,
    /// `b' = Jᵀ(b − A G)`, `c' = S(θ)`), so that [`NormalEquations::solve`] gives its step,
    /// covariance, rank and unexcited directions.
    ///
    /// # Panics
    ///
    /// If `a` is not `m × m` for `m = b.len()`.
    pub fn from_sums(
        a: &[f64],
        b: &[f64],
        c: f64,
        equations: u64,
        samples: u64,
        weight_sum: f64,
    ) -> NormalEquations {
        let m = b.len();
        assert_eq!(a.len(), m * m, "NormalEquations::from_sums: a is not m × m");
        let mut ne = NormalEquations::new(m);
        for i in 0..m {
            for j in i..m {
                ne.a[packed_index(m, i, j)] = a[i * m + j];
            }
        }
        ne.b.copy_from_slice(b);
        ne.c = c;
        ne.w_sum = weight_sum;
        ne.equations = equations;
        ne.samples = samples;
        ne.calls = samples;
        ne
    }

    /// `b = Σ w ψᵀY` (length `m`).
    pub fn rhs(&self) -> Vec<f64> {
        self.b.iter().zip(&self.b_c).map(|(s, c)| s + c).collect()
    }

    /// Samples added so far (with a positive weight).
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// `Σ w` over the equations.
    pub fn weight_sum(&self) -> f64 {
        self.w_sum
    }

    /// The information matrix `Σ w ψᵀψ`, row-major `m × m`, into `out`.
    ///
    /// # Panics
    ///
    /// If `out.len() != m²`.
    pub fn information(&self, out: &mut [f64]) {
        let m = self.m;
        assert_eq!(
            out.len(),
            m * m,
            "NormalEquations::information: out is not m × m"
        );
        for i in 0..m {
            for j in i..m {
                let k = packed_index(m, i, j);
                let v = self.a[k] + self.a_c[k];
                out[i * m + j] = v;
                out[j * m + i] = v;
            }
        }
    }

    /// Solves with the default [`BatchOptions`].
    pub fn solve(&self) -> Result<BatchFit, BatchError> {
        self.solve_with(&BatchOptions::default())
    }

    /// Solves the normal equations (see the module documentation).
    ///
    /// # Errors
    ///
    /// [`BatchError::NoData`] without an equation or a parameter;
    /// [`BatchError::Threshold`] for a threshold outside `[0, 1)`.
    pub fn solve_with(&self, opts: &BatchOptions) -> Result<BatchFit, BatchError> {
        let m = self.m;
        if self.equations == 0 || m == 0 {
            return Err(BatchError::NoData);
        }
        if !(0.0..1.0).contains(&opts.threshold) {
            return Err(BatchError::Threshold(opts.threshold));
        }
        let mut a = vec![0.0; m * m];
        self.information(&mut a);
        let b: Vec<f64> = self.b.iter().zip(&self.b_c).map(|(s, c)| s + c).collect();
        let yy = self.c + self.c_c;

        // η̂ from the solver the finite-time estimator uses too ([`ExcitedSolver`]); its
        // eigendecomposition of D A D gives the pseudo-inverse and the unexcited directions.
        let mut packed = vec![0.0; packed_len(m)];
        for i in 0..m {
            for j in i..m {
                packed[packed_index(m, i, j)] = a[i * m + j];
            }
        }
        let mut solver = ExcitedSolver::new(m);
        solver.eigen_mut().set_warm_start(false);
        let mut eta = vec![0.0; m];
        let lmax = solver
            .solve(&packed, &b, &vec![0.0; m], opts.threshold, &mut eta)
            .max(0.0);
        // A zero column of ψ (scale 0 in the solver) keeps scale 1 here, so its direction
        // is reported as the unit vector it is.
        let d: Vec<f64> = solver
            .scale()
            .iter()
            .map(|&s| if s > 0.0 { s } else { 1.0 })
            .collect();
        let lambda = solver.eigen().eigenvalues().to_vec();
        let q = solver.eigen().eigenvectors().to_vec();
        let excited: Vec<bool> = lambda
            .iter()
            .map(|&l| ExcitedSolver::excited(l, lmax, opts.threshold))
            .collect();
        let rank = excited.iter().filter(|&&e| e).count();

        // (ψᵀψ)⁺ = D Ã⁺ D over the excited eigenvectors.
        let mut pinv = vec![0.0; m * m];
        for (jj, &l) in lambda.iter().enumerate() {
            if !excited[jj] {
                continue;
            }
            for i in 0..m {
                let qi = d[i] * q[i * m + jj] / l;
                for k in 0..m {
                    pinv[i * m + k] += qi * d[k] * q[k * m + jj];
                }
            }
        }

        // The unexcited directions, back in the coordinates of η.
        let mut unexcited = Vec::new();
        let mut undetermined = vec![false; m];
        for (jj, &l) in lambda.iter().enumerate() {
            if excited[jj] {
                continue;
            }
            let mut v: Vec<f64> = (0..m).map(|i| d[i] * q[i * m + jj]).collect();
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            let big = v
                .iter()
                .copied()
                .fold(0.0f64, |acc, x| if x.abs() > acc.abs() { x } else { acc });
            let s = if big < 0.0 { -1.0 } else { 1.0 } / norm;
            v.iter_mut().for_each(|x| *x *= s);
            for (i, x) in v.iter().enumerate() {
                if x.abs() > UNDETERMINED {
                    undetermined[i] = true;
                }
            }
            unexcited.push(UnexcitedDirection {
                direction: v,
                relative_eigenvalue: if lmax > 0.0 { l.max(0.0) / lmax } else { 0.0 },
            });
        }
        unexcited.sort_by(|x, y| x.relative_eigenvalue.total_cmp(&y.relative_eigenvalue));
        let undetermined: Vec<usize> = (0..m).filter(|&i| undetermined[i]).collect();

        // One-pass RSS = c − 2 η̂ᵀb + η̂ᵀAη̂, and the bound on its rounding.
        let etb: f64 = eta.iter().zip(&b).map(|(e, b)| e * b).sum();
        let etb_abs: f64 = eta.iter().zip(&b).map(|(e, b)| (e * b).abs()).sum();
        let (mut eae, mut eae_abs) = (0.0, 0.0);
        for i in 0..m {
            for k in 0..m {
                let v = eta[i] * a[i * m + k] * eta[k];
                eae += v;
                eae_abs += v.abs();
            }
        }
        let rss = (yy - 2.0 * etb + eae).max(0.0);
        let rss_rounding = 4.0 * (m as f64 + 2.0) * f64::EPSILON * (yy + 2.0 * etb_abs + eae_abs);

        let (cond, cond_eq) = {
            let mut e2 = JacobiEigen::new(m);
            e2.set_warm_start(false);
            e2.decompose(&a);
            (ratio(e2.eigenvalues()), ratio(&lambda))
        };
        let mut fit = BatchFit {
            eta,
            rss,
            rss_source: RssSource::Accumulated,
            rss_rounding,
            residual_rms: 0.0,
            equations: self.equations,
            samples: self.samples,
            rank,
            dof: self.equations.saturating_sub(rank as u64),
            sigma2: None,
            information_inverse: pinv,
            cov: None,
            half_width: None,
            condition: cond,
            condition_equilibrated: cond_eq,
            unexcited,
            undetermined,
        };
        fit.set_rss(rss, self.w_sum);
        Ok(fit)
    }
}

/// The one solve of the normal equations `A η = b` (`A` symmetric positive semi-definite,
/// packed upper triangle) that [`NormalEquations::solve_with`] (`estimate --batch`) and the
/// finite-time estimator ([`super::FiniteTime`]) share:
///
/// ```text
/// D = diag(A)^(-1/2) (0 for a zero diagonal),  D A D = Σ λ_j q_j q_jᵀ
/// η̂ = η0 + D Σ_{λ_j > δ λmax, λ_j > 0} q_j (q_jᵀ D (b − A η0)) / λ_j
/// ```
///
/// i.e. the least-squares solution in the excited directions of the equilibrated matrix and
/// `η0` in the others (with full rank, `A⁻¹ b`). The eigendecomposition is the crate's
/// [`JacobiEigen`], warm-started by default (the finite-time estimator solves a slowly
/// changing `A` at every step); the batch fit turns the warm start off. Allocation-free after
/// [`ExcitedSolver::new`]. The generated code of the finite-time estimator
/// (`codegen::estimators`) unrolls exactly this arithmetic.
#[derive(Debug, Clone)]
pub(crate) struct ExcitedSolver {
    eig: JacobiEigen,
    resid: Vec<f64>,
    scale: Vec<f64>,
    scaled: Vec<f64>,
}

impl ExcitedSolver {
    /// A solver for `m` unknowns.
    pub(crate) fn new(m: usize) -> Self {
        ExcitedSolver {
            eig: JacobiEigen::new(m),
            resid: vec![0.0; m],
            scale: vec![0.0; m],
            scaled: vec![0.0; packed_len(m)],
        }
    }

    /// The eigendecomposition of the last solve's `D A D`.
    pub(crate) fn eigen(&self) -> &JacobiEigen {
        &self.eig
    }

    /// The same, to set it up (warm start) or save and restore its memory.
    pub(crate) fn eigen_mut(&mut self) -> &mut JacobiEigen {
        &mut self.eig
    }

    /// The last solve's `D` (its diagonal).
    pub(crate) fn scale(&self) -> &[f64] {
        &self.scale
    }

    /// Whether an eigenvalue `l` of `D A D` counts as excited for the threshold `delta`.
    pub(crate) fn excited(l: f64, lmax: f64, delta: f64) -> bool {
        lmax > 0.0 && l > delta * lmax && l > 0.0
    }

    /// Writes `η̂` (see the type) into `eta` and returns `λmax` of `D A D`; when it is NaN or
    /// `≤ 0` (no data yet), `η̂ = η0`. `a` has `packed_len(m)` entries, `b`, `eta0`, `eta`
    /// have `m`.
    pub(crate) fn solve(
        &mut self,
        a: &[f64],
        b: &[f64],
        eta0: &[f64],
        delta: f64,
        eta: &mut [f64],
    ) -> f64 {
        let m = self.resid.len();
        eta.copy_from_slice(eta0);
        // Equilibrate, A' = D A D with D = diag(A)^(-1/2): the entries of η may have
        // different units (θ, θ²), and the scaled matrix's small eigenvalues are the ones the
        // data determine; the threshold then does not depend on the units, and the solve
        // loses only the scaled condition number.
        for i in 0..m {
            let d = a[packed_index(m, i, i)];
            self.scale[i] = if d > 0.0 { 1.0 / d.sqrt() } else { 0.0 };
        }
        for i in 0..m {
            let mut acc = b[i];
            for j in 0..m {
                acc -= a[packed_index(m, i.min(j), i.max(j))] * eta0[j];
            }
            // r' = D (b − A η0)
            self.resid[i] = self.scale[i] * acc;
            for j in i..m {
                self.scaled[packed_index(m, i, j)] =
                    self.scale[i] * a[packed_index(m, i, j)] * self.scale[j];
            }
        }
        self.eig.decompose_packed(&self.scaled);
        let lmax = self.eig.max_eigenvalue();
        if lmax.is_nan() || lmax <= 0.0 {
            return lmax;
        }
        let (lam, q) = (self.eig.eigenvalues(), self.eig.eigenvectors());
        for (j, &l) in lam.iter().enumerate() {
            if Self::excited(l, lmax, delta) {
                let c: f64 = (0..m).map(|i| q[i * m + j] * self.resid[i]).sum::<f64>() / l;
                for (i, e) in eta.iter_mut().enumerate() {
                    *e += self.scale[i] * q[i * m + j] * c;
                }
            }
        }
        lmax
    }
}

/// A component above this in an unexcited direction makes an entry undetermined.
const UNDETERMINED: f64 = 1e-6;

/// `λ_max / λ_min` of a symmetric positive semi-definite matrix's eigenvalues.
fn ratio(lambda: &[f64]) -> f64 {
    let max = lambda.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = lambda.iter().copied().fold(f64::INFINITY, f64::min);
    if min > 0.0 {
        max / min
    } else {
        f64::INFINITY
    }
}

impl BatchFit {
    /// Sets the RSS and everything that follows from it.
    fn set_rss(&mut self, rss: f64, w_sum: f64) {
        let m = self.eta.len();
        self.rss = rss;
        self.residual_rms = if w_sum > 0.0 {
            (rss / w_sum).sqrt()
        } else {
            0.0
        };
        self.sigma2 = (self.dof > 0).then(|| rss / self.dof as f64);
        self.cov = self
            .sigma2
            .map(|s2| self.information_inverse.iter().map(|p| s2 * p).collect());
        self.half_width = self.cov.as_ref().map(|cov| {
            (0..m)
                .map(|i| {
                    if self.undetermined.contains(&i) {
                        f64::INFINITY
                    } else {
                        2.0 * cov[i * m + i].max(0.0).sqrt()
                    }
                })
                .collect()
        });
    }

    /// A second pass over the same samples to compute the RSS directly, without the
    /// cancellation of the one-pass formula: feed it every sample given to
    /// [`NormalEquations::add`], then [`BatchFit::with_residual`].
    pub fn residual_pass(&self) -> ResidualPass {
        ResidualPass {
            eta: self.eta.clone(),
            sum: 0.0,
            comp: 0.0,
            w_sum: 0.0,
            equations: 0,
            calls: 0,
            prev: Vec::new(),
            lag: 0.0,
            lag_comp: 0.0,
        }
    }

    /// This fit with the RSS of a second pass (and `σ̂²`, `cov`, half-widths from it).
    ///
    /// # Errors
    ///
    /// [`BatchError::PassMismatch`] if the pass did not see as many equations as the fit.
    pub fn with_residual(mut self, pass: &ResidualPass) -> Result<BatchFit, BatchError> {
        if pass.equations != self.equations {
            return Err(BatchError::PassMismatch {
                expected: self.equations,
                got: pass.equations,
            });
        }
        self.rss_source = RssSource::SecondPass;
        self.set_rss((pass.sum + pass.comp).max(0.0), pass.w_sum);
        Ok(self)
    }
}

/// The residual sum `Σ w |Y − ψ η̂|²` over a second pass ([`BatchFit::residual_pass`]).
/// Allocation-free per sample.
#[derive(Debug, Clone)]
pub struct ResidualPass {
    eta: Vec<f64>,
    sum: f64,
    comp: f64,
    w_sum: f64,
    equations: u64,
    calls: u64,
    /// The last sample's weighted residuals, one per equation (empty before the first).
    prev: Vec<f64>,
    /// `Σ ẽ_t ẽ_{t−1}` over consecutive samples, per equation (`ẽ = √w e`).
    lag: f64,
    lag_comp: f64,
}

/// The smallest lag-1 autocorrelation of the residuals that is reported as a failed
/// assumption of the ±2σ bands (they assume independent residuals), whatever the log's
/// length: below it an AR(1) model puts the bands' width off by under 2.6 %. A caller also
/// requires significance: above about `4/√N` for `N` samples, where independent noise gives
/// `±2/√N`.
pub const CORRELATED_RESIDUALS: f64 = 0.05;

impl ResidualPass {
    /// Adds one sample (as in [`NormalEquations::add`]).
    ///
    /// # Errors
    ///
    /// As [`NormalEquations::add`].
    pub fn add(&mut self, y: &[f64], psi: &[f64], weight: f64) -> Result<(), BatchError> {
        let m = self.eta.len();
        let sample = self.calls;
        self.calls += 1;
        let p = check(m, y, psi, weight, sample)?;
        if weight == 0.0 {
            return Ok(());
        }
        let consecutive = self.prev.len() == p;
        if !consecutive {
            self.prev.clear();
            self.prev.resize(p, f64::NAN);
        }
        for (r, &yr) in y.iter().enumerate() {
            let row = &psi[r * m..(r + 1) * m];
            let fit: f64 = row.iter().zip(&self.eta).map(|(a, e)| a * e).sum();
            let e = yr - fit;
            nadd(&mut self.sum, &mut self.comp, weight * e * e);
            self.w_sum += weight;
            let we = weight.sqrt() * e;
            if consecutive {
                nadd(&mut self.lag, &mut self.lag_comp, we * self.prev[r]);
            }
            self.prev[r] = we;
        }
        self.equations += p as u64;
        Ok(())
    }

    /// The lag-1 autocorrelation of the (weighted) residuals, `Σ ẽ_t ẽ_{t−1} / Σ ẽ_t²`
    /// over consecutive samples and each equation: near 0 (within about `±2/√N`) for
    /// independent noise, near 1 when the residuals drift slowly (a model error, a coarse
    /// hold of the inputs, or noise integrated into `ξ` and `Φ`). `None` before two samples
    /// or with a zero residual.
    pub fn lag1_autocorrelation(&self) -> Option<f64> {
        let rss = self.rss();
        (self.calls >= 2 && rss > 0.0).then(|| (self.lag + self.lag_comp) / rss)
    }

    /// How much too narrow a ±2σ band is when the residuals are an AR(1) process with this
    /// pass's lag-1 autocorrelation ρ and the regressor varies slowly: `√((1+ρ)/(1−ρ))`
    /// (1 for ρ ≤ 0; infinite for ρ ≥ 1). An approximation to say how far off the band
    /// is, not a corrected band.
    pub fn band_inflation(&self) -> Option<f64> {
        self.lag1_autocorrelation().map(|rho| {
            if rho >= 1.0 {
                f64::INFINITY
            } else {
                ((1.0 + rho.max(0.0)) / (1.0 - rho.max(0.0))).sqrt()
            }
        })
    }

    /// The residual sum so far.
    pub fn rss(&self) -> f64 {
        self.sum + self.comp
    }
}
