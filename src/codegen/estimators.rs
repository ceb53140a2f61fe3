//! The estimators' code: the runtime's [`crate::estimation`] members, unrolled for the sizes
//! of a design, in the runtime's order of operations (sums left to right as its loops add).
//!
//! Supported: `ls+drem` (spectral or Frobenius norm), `ls`, `gradient`, `finite-time`,
//! `kreisselmeier+drem`. The spectral norm and DREM's determinant and adjugate come from the
//! runtime's [`crate::estimation::Tridiagonal`] (`super::tridiagonal`: the Householder
//! reduction, the warm-started Laguerre iteration with its memory in the generated state, the
//! continuants). The Gramian-based estimators use the runtime's
//! [`crate::estimation::JacobiEigen`] with the relative threshold: warm-started from the last
//! call's eigenvectors (kept in the generated state), round-robin pivot order,
//! re-orthonormalised every 64 warm starts, at most 60 sweeps.

// The runtime's own pivot order, so the generated sweeps rotate exactly as the runtime's.
use super::emit::{Em, V};
use super::tridiagonal::Tri;
use super::CodegenError;
use crate::estimation::jacobi::round_robin_pairs;
use crate::estimation::{packed_index, packed_len, EstimatorConfig, Gain, MatrixNorm, Weighting};

/// Sweeps at most (the runtime's `MAX_SWEEPS`).
const MAX_SWEEPS: u32 = 60;
/// Warm starts between re-orthonormalisations (the runtime's `REORTHO_EVERY`).
const REORTHO_EVERY: u32 = 64;

/// Least-squares settings, resolved as [`crate::estimation::LeastSquares::try_new`] does.
#[derive(Clone, Debug)]
pub(crate) struct Ls {
    pub m: usize,
    pub gamma: f64,
    pub chi0: f64,
    pub f0: f64,
    pub k: f64,
    pub eta0: Vec<f64>,
    pub norm: MatrixNorm,
}

/// A supported estimator.
#[derive(Clone, Debug)]
pub(crate) enum Est {
    Gradient {
        gamma: Vec<f64>,
        eta0: Vec<f64>,
    },
    Ls(Ls),
    Drem {
        ls: Ls,
        idx: Vec<usize>,
        gammas: Vec<f64>,
    },
    /// Least squares over the growing window (the runtime's `FiniteTime`).
    FiniteTime {
        delta: f64,
        eta0: Vec<f64>,
        /// Each sample weighted by `1/(1 + ‖ψ‖²)` (the runtime's `Weighting::Normalized`).
        normalized: bool,
    },
    /// Kreisselmeier regressor extension + DREM (the runtime's `KreisselmeierDrem`).
    Kreisselmeier {
        a: f64,
        idx: Vec<usize>,
        gammas: Vec<f64>,
        eta0: Vec<f64>,
    },
}

/// What the runtime's constructor requires of a gain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Check {
    /// Finite and > 0.
    Positive,
    /// Finite and ≥ 0.
    NonNegative,
    /// Finite.
    Finite,
    /// Finite, > 0 and ≥ `c / other` (the LS norm bound `k ≥ ‖I/f0‖`).
    AtLeastOver(f64, &'static str),
}

/// An estimator gain of the generated `gains` struct.
#[derive(Clone, Debug)]
pub(crate) struct GainField {
    pub name: &'static str,
    /// The configured values (the defaults of the generated struct).
    pub values: Vec<f64>,
    /// One value, not an array.
    pub scalar: bool,
    pub check: Check,
}

fn ls_of(c: &crate::estimation::LeastSquaresConfig) -> Ls {
    let m = c.eta0.len();
    let min_k = match c.norm {
        MatrixNorm::Spectral => 1.0 / c.f0,
        MatrixNorm::Frobenius => (m as f64).sqrt() / c.f0,
    };
    Ls {
        m,
        gamma: c.gamma,
        chi0: c.chi0,
        f0: c.f0,
        k: c.k.unwrap_or(min_k),
        eta0: c.eta0.clone(),
        norm: c.norm,
    }
}

impl Est {
    /// The estimator of a validated configuration (DREM's indices filled in).
    pub(crate) fn of(cfg: &EstimatorConfig) -> Result<Est, CodegenError> {
        match cfg {
            EstimatorConfig::Gradient { gamma, eta0 } => Ok(Est::Gradient {
                gamma: gamma.expand("gamma", eta0.len()).map_err(observer_err)?,
                eta0: eta0.clone(),
            }),
            EstimatorConfig::LeastSquares(c) => Ok(Est::Ls(ls_of(c))),
            EstimatorConfig::LsDrem(c, d) => {
                let ls = ls_of(c);
                let idx = d
                    .indices
                    .clone()
                    .unwrap_or_else(|| (0..ls.m).collect::<Vec<_>>());
                let gammas = match &d.gamma {
                    Gain::Scalar(g) => vec![*g; idx.len()],
                    Gain::PerEntry(v) => v.clone(),
                };
                Ok(Est::Drem { ls, idx, gammas })
            }
            EstimatorConfig::FiniteTime(c) => Ok(Est::FiniteTime {
                delta: c.delta,
                eta0: c.eta0.clone(),
                normalized: c.weighting == Weighting::Normalized,
            }),
            EstimatorConfig::KreisselmeierDrem(c) => {
                let m = c.eta0.len();
                let idx = c.indices.clone().unwrap_or_else(|| (0..m).collect());
                let gammas = c
                    .gamma
                    .expand("drem gamma", idx.len())
                    .map_err(observer_err)?;
                Ok(Est::Kreisselmeier {
                    a: c.a,
                    idx,
                    gammas,
                    eta0: c.eta0.clone(),
                })
            }
            other => Err(CodegenError::Unsupported(format!(
                "the estimator \"{}\" (code generation supports \"ls+drem\", \"ls\", \"gradient\", \"finite-time\" and \"kreisselmeier+drem\")",
                other.kind().name()
            ))),
        }
    }

    /// A short description for the header.
    pub(crate) fn describe(&self) -> String {
        let ls_text = |ls: &Ls| {
            format!(
                "gamma = {}, chi0 = {}, f0 = {}, k = {}, norm = {}, eta0 = {:?}",
                ls.gamma,
                ls.chi0,
                ls.f0,
                ls.k,
                match ls.norm {
                    MatrixNorm::Spectral => "spectral",
                    MatrixNorm::Frobenius => "frobenius",
                },
                ls.eta0
            )
        };
        match self {
            Est::Gradient { gamma, eta0 } => {
                format!("gradient: gamma = {gamma:?}, eta0 = {eta0:?}")
            }
            Est::Ls(ls) => format!("ls: {}", ls_text(ls)),
            Est::Drem { ls, idx, gammas } => format!(
                "ls+drem: {}; DREM indices {:?} (0-based entries of G), gamma_i = {:?}",
                ls_text(ls),
                idx,
                gammas
            ),
            Est::FiniteTime {
                delta,
                eta0,
                normalized,
            } => format!(
                "finite-time: delta = {delta}, eta0 = {eta0:?}, weighting = {}",
                if *normalized { "normalized" } else { "none" }
            ),
            Est::Kreisselmeier {
                a,
                idx,
                gammas,
                eta0,
            } => format!(
                "kreisselmeier+drem: a = {a}, eta0 = {eta0:?}; DREM indices {idx:?} (0-based entries of G), gamma_i = {gammas:?}"
            ),
        }
    }

    /// Entries of the estimator's state.
    pub(crate) fn state_dim(&self) -> usize {
        match self {
            Est::Gradient { eta0, .. } => eta0.len(),
            Est::Ls(ls) => ls.m + packed_len(ls.m) + 1,
            Est::Drem { ls, idx, .. } => ls.m + packed_len(ls.m) + 1 + idx.len(),
            Est::FiniteTime { eta0, .. } => packed_len(eta0.len()) + eta0.len(),
            Est::Kreisselmeier { idx, eta0, .. } => packed_len(eta0.len()) + eta0.len() + idx.len(),
        }
    }

    /// Size of the Jacobi solver's matrix, if it has one.
    pub(crate) fn jacobi_dim(&self) -> Option<usize> {
        match self {
            Est::FiniteTime { eta0, .. } | Est::Kreisselmeier { eta0, .. } => Some(eta0.len()),
            _ => None,
        }
    }

    /// Whether the estimator computes `λ_max` with the tridiagonal reduction (its warm start
    /// is state).
    pub(crate) fn has_max_eigenvalue(&self) -> bool {
        match self {
            Est::Ls(ls) | Est::Drem { ls, .. } => ls.norm == MatrixNorm::Spectral,
            _ => false,
        }
    }

    /// Whether the estimator reduces `F` to tridiagonal form.
    pub(crate) fn reduces(&self) -> bool {
        self.has_max_eigenvalue() || matches!(self, Est::Drem { .. })
    }

    /// The initial state, entry by entry.
    pub(crate) fn init_values(&self) -> Vec<f64> {
        let ls_init = |ls: &Ls| {
            let m = ls.m;
            let np = packed_len(m);
            let mut s = ls.eta0.clone();
            s.extend(std::iter::repeat(0.0).take(np));
            for i in 0..m {
                s[m + packed_index(m, i, i)] = 1.0 / ls.f0;
            }
            s.push(1.0);
            s
        };
        match self {
            Est::Gradient { eta0, .. } => eta0.clone(),
            Est::Ls(ls) => ls_init(ls),
            Est::Drem { ls, idx, .. } => {
                let mut s = ls_init(ls);
                s.extend(idx.iter().map(|&i| ls.eta0[i]));
                s
            }
            Est::FiniteTime { eta0, .. } => vec![0.0; packed_len(eta0.len()) + eta0.len()],
            Est::Kreisselmeier { idx, eta0, .. } => {
                let m = eta0.len();
                let mut s = vec![0.0; packed_len(m) + m];
                s.extend(idx.iter().map(|&i| eta0[i]));
                s
            }
        }
    }

    /// The initial state as expressions: literals, or read from the gains `st.g` (the same
    /// operations as the runtime's `init`: `1/f0`, copies of `η0`).
    pub(crate) fn init_exprs(&self, em: &Em) -> Vec<String> {
        let mut out: Vec<String> = self.init_values().iter().map(|v| em.lit(*v)).collect();
        if em.fold_gains {
            return out;
        }
        let eta0 = |j: usize| em.v(&em.gain(&format!("eta0[{j}]"), 0.0));
        let ls_init = |out: &mut Vec<String>, m: usize| {
            for (j, o) in out.iter_mut().enumerate().take(m) {
                *o = eta0(j);
            }
            for i in 0..m {
                out[m + packed_index(m, i, i)] =
                    format!("{} / {}", em.lit(1.0), em.v(&em.gain("f0", 0.0)));
            }
        };
        match self {
            Est::Gradient { eta0: e, .. } => {
                for (j, o) in out.iter_mut().enumerate().take(e.len()) {
                    *o = eta0(j);
                }
            }
            Est::Ls(ls) => ls_init(&mut out, ls.m),
            Est::Drem { ls, idx, .. } => {
                ls_init(&mut out, ls.m);
                let n = ls.m + packed_len(ls.m) + 1;
                for (k, &i) in idx.iter().enumerate() {
                    out[n + k] = eta0(i);
                }
            }
            Est::FiniteTime { .. } => {}
            Est::Kreisselmeier { idx, eta0: e, .. } => {
                let n = packed_len(e.len()) + e.len();
                for (k, &i) in idx.iter().enumerate() {
                    out[n + k] = eta0(i);
                }
            }
        }
        out
    }

    /// The gains as run-time fields: name, values (one = a scalar), and the runtime's check.
    pub(crate) fn gain_fields(&self) -> Vec<GainField> {
        let f = |name: &'static str, values: Vec<f64>, scalar: bool, check: Check| GainField {
            name,
            values,
            scalar,
            check,
        };
        let ls_fields = |ls: &Ls| {
            let min_k = match ls.norm {
                MatrixNorm::Spectral => 1.0,
                MatrixNorm::Frobenius => (ls.m as f64).sqrt(),
            };
            vec![
                f("gamma", vec![ls.gamma], true, Check::Positive),
                f("chi0", vec![ls.chi0], true, Check::NonNegative),
                f("f0", vec![ls.f0], true, Check::Positive),
                f("k", vec![ls.k], true, Check::AtLeastOver(min_k, "f0")),
                f("eta0", ls.eta0.clone(), false, Check::Finite),
            ]
        };
        match self {
            Est::Gradient { gamma, eta0 } => vec![
                f("gamma", gamma.clone(), false, Check::Positive),
                f("eta0", eta0.clone(), false, Check::Finite),
            ],
            Est::Ls(ls) => ls_fields(ls),
            Est::Drem { ls, gammas, .. } => {
                let mut v = ls_fields(ls);
                v.push(f("gamma_i", gammas.clone(), false, Check::Positive));
                v
            }
            Est::FiniteTime { delta, eta0, .. } => vec![
                f("delta", vec![*delta], true, Check::Positive),
                f("eta0", eta0.clone(), false, Check::Finite),
            ],
            Est::Kreisselmeier {
                a, gammas, eta0, ..
            } => vec![
                f("a", vec![*a], true, Check::Positive),
                f("gamma_i", gammas.clone(), false, Check::Positive),
                f("eta0", eta0.clone(), false, Check::Finite),
            ],
        }
    }

    /// `η̂` from the state: `eta(j)` is the place to write entry `j`.
    pub(crate) fn estimate(
        &self,
        em: &mut Em,
        s: &dyn Fn(usize) -> String,
        eta: &dyn Fn(usize) -> String,
    ) {
        match self {
            Est::Gradient { eta0, .. } => {
                for j in 0..eta0.len() {
                    em.set(&eta(j), &s(j));
                }
            }
            Est::Ls(ls) => {
                for j in 0..ls.m {
                    em.set(&eta(j), &s(j));
                }
            }
            Est::Drem { ls, idx, .. } => {
                let n = ls.m + packed_len(ls.m) + 1;
                for j in 0..ls.m {
                    match idx.iter().position(|&i| i == j) {
                        Some(k) => em.set(&eta(j), &s(n + k)),
                        None => em.set(&eta(j), &s(j)),
                    }
                }
            }
            Est::FiniteTime { delta, eta0, .. } => finite_time_estimate(em, *delta, eta0, s, eta),
            Est::Kreisselmeier { idx, eta0, .. } => {
                let m = eta0.len();
                let n = packed_len(m) + m;
                for (j, e0) in eta0.iter().enumerate() {
                    match idx.iter().position(|&i| i == j) {
                        Some(k) => em.set(&eta(j), &s(n + k)),
                        None => {
                            let v = em.v(&em.gain(&format!("eta0[{j}]"), *e0));
                            em.set(&eta(j), &v)
                        }
                    }
                }
            }
        }
    }

    /// The derivative of the estimator's state from `Y` (p) and `ψ` (p × m, row-major).
    pub(crate) fn derivative(
        &self,
        em: &mut Em,
        s: &dyn Fn(usize) -> String,
        y: &[V],
        psi: &[V],
        ds: &dyn Fn(usize) -> String,
    ) {
        match self {
            Est::Gradient { gamma, .. } => {
                let m = gamma.len();
                let p = y.len();
                let err = errors(em, "gr_e", y, psi, m, &|k| V::n(s(k)));
                for (j, g) in gamma.iter().enumerate() {
                    let terms: Vec<Option<V>> =
                        (0..p).map(|r| em.mul(&psi[r * m + j], &err[r])).collect();
                    let acc = em.sum(&terms);
                    let g = em.gain(&format!("gamma[{j}]"), *g);
                    let d = em.mul(&g, &acc).unwrap_or(V::Lit(0.0));
                    let d = em.v(&d);
                    em.set(&ds(j), &d);
                }
            }
            Est::Ls(ls) => {
                ls_core(em, ls, s, y, psi, ds, false);
            }
            Est::Drem { ls, idx, gammas } => {
                let tri = ls_core(em, ls, s, y, psi, ds, true).expect("DREM reduces F");
                drem(em, ls, idx, gammas, s, ds, &tri);
            }
            Est::FiniteTime {
                eta0, normalized, ..
            } => {
                gramian(em, eta0.len(), None, *normalized, s, y, psi, ds);
            }
            Est::Kreisselmeier {
                a,
                idx,
                gammas,
                eta0,
            } => {
                let m = eta0.len();
                let np = packed_len(m);
                gramian(em, m, Some(*a), false, s, y, psi, ds);
                let eig = jacobi(em, m, &|i, j| V::n(s(packed_index(m, i, j))));
                let lam: Vec<V> = eig.lambda.iter().map(|l| V::n(l.clone())).collect();
                let q: Vec<V> = (0..m).map(|i| V::n(s(np + i))).collect();
                drem_tail(em, &lam, &q, &eig, idx, gammas, s, ds, np + m);
            }
        }
    }
}

fn observer_err(e: crate::estimation::EstimatorConfigError) -> CodegenError {
    CodegenError::Observer(crate::observer::ObserverError::Estimator(e))
}

/// `e_r = Y_r − Σ_k ψ_rk x_k` as locals.
fn errors(em: &mut Em, stem: &str, y: &[V], psi: &[V], m: usize, x: &dyn Fn(usize) -> V) -> Vec<V> {
    let mut out = Vec::new();
    for (r, yr) in y.iter().enumerate() {
        let terms: Vec<Option<V>> = (0..m).map(|k| em.mul(&psi[r * m + k], &x(k))).collect();
        let sum = em.sum(&terms);
        let e = match sum {
            V::Lit(0.0) => yr.clone(),
            _ => V::N(format!("{} - {}", em.atom(yr), em.atom(&sum))),
        };
        let name = format!("{stem}{r}");
        let text = em.v(&e);
        em.decl(&name, &text);
        out.push(V::N(name));
    }
    out
}

/// The eigendecomposition the Jacobi code leaves: eigenvalues and `Q` (column j belongs to
/// eigenvalue j), as names.
pub(crate) struct Eigen {
    lambda: Vec<String>,
    /// `q[i][j]`.
    q: Vec<Vec<String>>,
}

/// The least-squares derivative (the runtime's `LeastSquares::derivative_core`); returns the
/// tridiagonal reduction of `F` when it was computed.
fn ls_core(
    em: &mut Em,
    ls: &Ls,
    s: &dyn Fn(usize) -> String,
    y: &[V],
    psi: &[V],
    ds: &dyn Fn(usize) -> String,
    need_reduction: bool,
) -> Option<Tri> {
    let m = ls.m;
    let p = y.len();
    let np = packed_len(m);
    let f = |i: usize, j: usize| V::n(s(m + packed_index(m, i, j)));
    let z = s(m + np);
    // e = Y − ψ η̂
    let err = errors(em, "ls_e", y, psi, m, &|k| V::n(s(k)));
    // B = ψ F
    let mut b = vec![V::Lit(0.0); p * m];
    for r in 0..p {
        for j in 0..m {
            let terms: Vec<Option<V>> = (0..m).map(|k| em.mul(&psi[r * m + k], &f(k, j))).collect();
            let v = em.sum(&terms);
            b[r * m + j] = match v {
                V::Lit(_) => v,
                V::N(text) => {
                    let name = format!("ls_b{r}_{j}");
                    em.decl(&name, &text);
                    V::N(name)
                }
            };
        }
    }
    // η̂' = γ Bᵀ e
    for j in 0..m {
        let terms: Vec<Option<V>> = (0..p).map(|r| em.mul(&b[r * m + j], &err[r])).collect();
        let acc = em.sum(&terms);
        let d = em
            .mul(&em.gain("gamma", ls.gamma), &acc)
            .unwrap_or(V::Lit(0.0));
        let d = em.v(&d);
        em.set(&ds(j), &d);
    }
    let tri = if need_reduction || ls.norm == MatrixNorm::Spectral {
        Some(super::tridiagonal::reduce(em, m, &f))
    } else {
        None
    };
    let norm = match ls.norm {
        MatrixNorm::Spectral => {
            super::tridiagonal::max_eigenvalue(em, tri.as_ref().expect("reduced"))
        }
        MatrixNorm::Frobenius => {
            let mut terms = Vec::new();
            for i in 0..m {
                for j in 0..m {
                    terms.push(em.mul(&f(i, j), &f(i, j)));
                }
            }
            let sum = em.sum(&terms);
            em.call("sqrt", &[&em.v(&sum)])
        }
    };
    em.decl("ls_norm", &norm);
    let chi = format!(
        "{} * ({} - ls_norm / {})",
        em.atom(&em.gain("chi0", ls.chi0)),
        em.lit(1.0),
        em.atom(&em.gain("k", ls.k))
    );
    em.decl("ls_chi", &chi);
    // F' = −γ Bᵀ B + χ F, upper triangle.
    for i in 0..m {
        for j in i..m {
            let terms: Vec<Option<V>> = (0..p)
                .map(|r| em.mul(&b[r * m + i], &b[r * m + j]))
                .collect();
            let acc = em.sum(&terms);
            let chif = format!("ls_chi * {}", em.atom(&f(i, j)));
            let rhs = match em.mul(&em.neg_gain("gamma", ls.gamma), &acc) {
                None => chif,
                Some(g) => format!("{} + {chif}", em.v(&g)),
            };
            em.set(&ds(m + packed_index(m, i, j)), &rhs);
        }
    }
    em.set(&ds(m + np), &format!("-ls_chi * {z}"));
    tri
}

/// DREM on the LS state (the runtime's `Drem::regression_from_reduction` and derivative).
fn drem(
    em: &mut Em,
    ls: &Ls,
    idx: &[usize],
    gammas: &[f64],
    s: &dyn Fn(usize) -> String,
    ds: &dyn Fn(usize) -> String,
    tri: &Tri,
) {
    let m = ls.m;
    let np = packed_len(m);
    let n = m + np + 1;
    let f = |i: usize, j: usize| V::n(s(m + packed_index(m, i, j)));
    em.decl(
        "dr_zf0",
        &format!("{} * {}", s(m + np), em.atom(&em.gain("f0", ls.f0))),
    );
    let zf0 = V::n("dr_zf0");
    // v = η̂ − z f0 F η0, then w = Qᵀ v (in place).
    let mut v = Vec::new();
    for i in 0..m {
        let terms: Vec<Option<V>> = (0..m)
            .map(|j| em.mul(&f(i, j), &em.gain(&format!("eta0[{j}]"), ls.eta0[j])))
            .collect();
        let fe = em.sum(&terms);
        let name = format!("dr_v{i}");
        let rhs = match em.mul(&zf0, &fe) {
            None => s(i),
            Some(p) => format!("{} - {}", s(i), em.atom(&p)),
        };
        em.decl_mut(&name, &rhs);
        v.push(name);
    }
    super::tridiagonal::apply(em, tri, &v, false);
    // 𝐘 = Q adj(I − z f0 T) w, Δ = det(I − z f0 T).
    let ycal: Vec<String> = (0..m).map(|i| format!("dr_y{i}")).collect();
    let delta = super::tridiagonal::shifted_adjugate(em, tri, "dr_zf0", &v, &ycal);
    super::tridiagonal::apply(em, tri, &ycal, true);
    for (k, (&i, g)) in idx.iter().zip(gammas).enumerate() {
        let rhs = format!(
            "{} * {delta} * ({} - {delta} * {})",
            em.atom(&em.gain(&format!("gamma_i[{k}]"), *g)),
            ycal[i],
            s(n + k)
        );
        em.set(&ds(n + k), &rhs);
    }
    let unused: Vec<&str> = (0..m)
        .filter(|i| !idx.contains(i))
        .map(|i| ycal[i].as_str())
        .collect();
    em.unused(&unused);
}

/// DREM's extended regression and scalar estimators from the factors `a_j` of the
/// determinant (`A = Q diag(a) Qᵀ`) and the vector `v` the adjugate is applied to (the
/// runtime's `eigen_cofactors`, `adjugate_apply` and `θ̂_i' = γ_i Δ (𝐘_i − Δ θ̂_i)`); the
/// scalar estimators' states start at `s(n)`.
#[allow(clippy::too_many_arguments)]
fn drem_tail(
    em: &mut Em,
    a: &[V],
    v: &[V],
    eig: &Eigen,
    idx: &[usize],
    gammas: &[f64],
    s: &dyn Fn(usize) -> String,
    ds: &dyn Fn(usize) -> String,
    n: usize,
) {
    let m = a.len();
    // Cofactor weights by prefix and suffix products (the runtime's eigen_cofactors).
    let mut pre = vec![V::Lit(1.0)];
    for j in 0..m {
        let v = em.mul(&pre[j], &a[j]).expect("non-zero");
        let v = match v {
            V::N(t) if t.contains(' ') => {
                let name = format!("dr_pre{}", j + 1);
                em.decl(&name, &t);
                V::N(name)
            }
            v => v,
        };
        pre.push(v);
    }
    let delta = pre[m].clone();
    let mut suf = V::Lit(1.0);
    let mut cof = vec![V::Lit(0.0); m];
    for j in (0..m).rev() {
        let c = em.mul(&pre[j], &suf).expect("non-zero");
        cof[j] = match c {
            V::N(t) if t.contains(' ') => {
                let name = format!("dr_cof{j}");
                em.decl(&name, &t);
                V::N(name)
            }
            v => v,
        };
        if j > 0 {
            let sv = em.mul(&suf, &a[j]).expect("non-zero");
            suf = match sv {
                V::N(t) if t.contains(' ') => {
                    let name = format!("dr_suf{j}");
                    em.decl(&name, &t);
                    V::N(name)
                }
                v => v,
            };
        }
    }
    // 𝐘 = Q diag(cof) Qᵀ v
    let mut w = Vec::new();
    for (k, ck) in cof.iter().enumerate() {
        let terms: Vec<Option<V>> = (0..m)
            .map(|i| em.mul(&V::n(eig.q[i][k].clone()), &v[i]))
            .collect();
        let sum = em.sum(&terms);
        let name = format!("dr_w{k}");
        let rhs = em.mul(&sum, ck).unwrap_or(V::Lit(0.0));
        let rhs = em.v(&rhs);
        em.decl(&name, &rhs);
        w.push(V::N(name));
    }
    let delta_t = em.atom(&delta);
    for (k, (&i, g)) in idx.iter().zip(gammas).enumerate() {
        let terms: Vec<Option<V>> = (0..m)
            .map(|kk| em.mul(&V::n(eig.q[i][kk].clone()), &w[kk]))
            .collect();
        let ycal = em.sum(&terms);
        let name = format!("dr_y{i}");
        let t = em.v(&ycal);
        em.decl(&name, &t);
        let rhs = format!(
            "{} * {delta_t} * ({name} - {delta_t} * {})",
            em.atom(&em.gain(&format!("gamma_i[{k}]"), *g)),
            s(n + k)
        );
        em.set(&ds(n + k), &rhs);
    }
}

/// The warm-started Jacobi decomposition of the symmetric `f` (the runtime's
/// `JacobiEigen::decompose` with the relative threshold), on locals `ja_i_j` (upper triangle
/// of the working matrix) and `jv_i_j` (rows of `V = Qᵀ`), with the basis kept in
/// `st.jv`, `st.jhave`, `st.jwarm`.
fn jacobi(em: &mut Em, m: usize, f: &dyn Fn(usize, usize) -> V) -> Eigen {
    let a = |i: usize, j: usize| format!("ja_{}_{}", i.min(j), i.max(j));
    let v = |i: usize, j: usize| format!("jv_{i}_{j}");
    let full = |em: &Em, i: usize, j: usize| em.atom(&f(i.min(j), i.max(j)));
    for i in 0..m {
        for j in i..m {
            let t = full(em, i, j);
            em.decl_mut(&a(i, j), &t);
        }
    }
    for i in 0..m {
        for j in 0..m {
            let t = em.st(&format!("jv[{}]", i * m + j));
            em.decl_mut(&v(i, j), &t);
        }
    }
    let have = em.st("jhave");
    let warm = em.st("jwarm");
    if em.c() {
        em.if_(&format!("{have} != 0"));
    } else {
        em.if_(&have);
    }
    em.set(&warm, &format!("{warm} + 1"));
    em.if_(&format!("{warm} >= {REORTHO_EVERY}"));
    em.set(&warm, "0");
    // Modified Gram–Schmidt on the rows of V.
    for j in 0..m {
        for i in 0..j {
            em.open("");
            let terms: Vec<Option<V>> = (0..m)
                .map(|k| em.mul(&V::n(v(i, k)), &V::n(v(j, k))))
                .collect();
            let d = em.sum(&terms);
            let d = em.v(&d);
            em.decl("jd", &d);
            for k in 0..m {
                em.set(&v(j, k), &format!("{} - jd * {}", v(j, k), v(i, k)));
            }
            em.close();
        }
        em.open("");
        let terms: Vec<Option<V>> = (0..m)
            .map(|k| em.mul(&V::n(v(j, k)), &V::n(v(j, k))))
            .collect();
        let sq = em.sum(&terms);
        let nrm = em.call("sqrt", &[&em.v(&sq)]);
        em.decl("jn", &nrm);
        em.if_(&format!("jn > {}", em.lit(0.0)));
        for k in 0..m {
            em.set(&v(j, k), &format!("{} / jn", v(j, k)));
        }
        em.close();
        em.close();
    }
    em.close();
    // a ← V a Vᵀ (upper triangle): T = V A, then (T Vᵀ)_ij.
    for i in 0..m {
        for j in 0..m {
            let terms: Vec<Option<V>> = (0..m)
                .map(|k| em.mul(&V::n(v(i, k)), &V::n(full(em, k, j))))
                .collect();
            let t = em.sum(&terms);
            let t = em.v(&t);
            em.decl(&format!("jt_{i}_{j}"), &t);
        }
    }
    for i in 0..m {
        for j in i..m {
            let terms: Vec<Option<V>> = (0..m)
                .map(|k| em.mul(&V::n(format!("jt_{i}_{k}")), &V::n(v(j, k))))
                .collect();
            let t = em.sum(&terms);
            let t = em.v(&t);
            em.set(&a(i, j), &t);
        }
    }
    em.else_();
    for i in 0..m {
        for j in 0..m {
            let one = em.lit(if i == j { 1.0 } else { 0.0 });
            em.set(&v(i, j), &one);
        }
    }
    em.close();
    // Sweeps.
    let (int, uint) = if em.c() {
        ("int", "int")
    } else {
        ("u32", "u32")
    };
    if em.c() {
        em.line(format!("{int} j_sweeps = 0;"));
    } else {
        em.line(format!("let mut j_sweeps: {uint} = 0;"));
    }
    em.open(if em.c() {
        format!("while (j_sweeps < {MAX_SWEEPS})")
    } else {
        format!("while j_sweeps < {MAX_SWEEPS}")
    });
    let eps = em.eps();
    if em.c() {
        em.line(format!("{int} j_rot = 0;"));
    } else {
        em.line(format!("let mut j_rot: {uint} = 0;"));
    }
    let one = em.lit(1.0);
    let two = em.lit(2.0);
    let four = em.lit(4.0);
    for (p, r) in round_robin_pairs(m) {
        {
            // The runtime's `needs_rotation`: |a_pr| > ε sqrt(|a_pp a_rr|), tested on squares,
            // without squaring where a_pr² underflows; NaN never rotates.
            em.open("");
            let (apr, app, arr) = (a(p, r), a(p, p), a(r, r));
            em.decl("jl", &format!("{apr} * {apr}"));
            em.decl("jprod", &em.call("fabs", &[&format!("{app} * {arr}")]));
            let min_pos = match em.float {
                super::Float::F64 => em.lit(f64::MIN_POSITIVE),
                super::Float::F32 => em.lit(f32::MIN_POSITIVE as f64),
            };
            let big = format!("jl > {eps} * {eps} * jprod");
            let small = format!(
                "{apr} != {} && {} > {eps} * {}",
                em.lit(0.0),
                em.call("fabs", &[&apr]),
                em.call("sqrt", &["jprod"])
            );
            if em.c() {
                em.line(format!(
                    "const int jneed = (jl >= {min_pos}) ? ({big}) : ({small});"
                ));
                em.if_("jneed");
            } else {
                em.line(format!(
                    "let jneed: bool = if jl >= {min_pos} {{ {big} }} else {{ {small} }};"
                ));
                em.if_("jneed");
            }
        }
        em.decl("apr", &a(p, r));
        em.decl("app", &a(p, p));
        em.decl("arr", &a(r, r));
        em.decl("jdd", "arr - app");
        let tiny = format!("jdd * jdd * {eps} > {four} * apr * apr");
        let sign = em.call("copysign", &[&one, "th"]);
        let big_t = format!(
            "{sign} / ({} + {})",
            em.call("fabs", &["th"]),
            em.call("sqrt", &[&format!("th * th + {one}")])
        );
        let big_c = format!(
            "{one} / {}",
            em.call("sqrt", &[&format!("tt * tt + {one}")])
        );
        if em.c() {
            let ty = em.ty();
            em.line(format!("{ty} jt, jc, js;"));
            em.if_(&tiny);
            em.set("jt", "apr / jdd");
            em.set("jc", &one);
            em.set("js", "jt");
            em.else_();
            em.decl("th", &format!("jdd / ({two} * apr)"));
            em.decl("tt", &big_t);
            em.set("jt", "tt");
            em.set("jc", &big_c);
            em.set("js", "jt * jc");
            em.close();
        } else {
            let ty = em.ty();
            em.line(format!(
                "let (jt, jc, js): ({ty}, {ty}, {ty}) = if {tiny} {{"
            ));
            em.line(format!("    let tt: {ty} = apr / jdd;"));
            em.line(format!("    (tt, {one}, tt)"));
            em.line("} else {");
            em.line(format!("    let th: {ty} = jdd / ({two} * apr);"));
            em.line(format!("    let tt: {ty} = {big_t};"));
            em.line(format!("    let cc: {ty} = {big_c};"));
            em.line("    (tt, cc, tt * cc)");
            em.line("};");
        }
        em.set(&a(p, p), "app - jt * apr");
        em.set(&a(r, r), "arr + jt * apr");
        em.set(&a(p, r), &em.lit(0.0));
        let rot = |em: &mut Em, x: String, y: String| {
            em.open("");
            em.decl("akp", &x);
            em.decl("akr", &y);
            em.set(&x, "jc * akp - js * akr");
            em.set(&y, "js * akp + jc * akr");
            em.close();
        };
        for k in 0..p {
            rot(em, a(k, p), a(k, r));
        }
        for k in p + 1..r {
            rot(em, a(p, k), a(k, r));
        }
        for k in r + 1..m {
            rot(em, a(p, k), a(r, k));
        }
        for k in 0..m {
            rot(em, v(p, k), v(r, k));
        }
        em.set("j_rot", "j_rot + 1");
        em.close();
        em.close();
    }
    em.if_("j_rot == 0");
    em.line("break;");
    em.close();
    em.set("j_sweeps", "j_sweeps + 1");
    em.close();
    for i in 0..m {
        for j in 0..m {
            let lhs = em.st(&format!("jv[{}]", i * m + j));
            em.set(&lhs, &v(i, j));
        }
    }
    let fin: Vec<String> = (0..m).map(|i| em.isfinite(&a(i, i))).collect();
    let all = fin.join(" && ");
    let have_rhs = if em.c() {
        format!("({all}) ? 1 : 0")
    } else {
        all
    };
    em.set(&have, &have_rhs);
    let _ = uint;
    Eigen {
        lambda: (0..m).map(|i| a(i, i)).collect(),
        q: (0..m).map(|i| (0..m).map(|j| v(j, i)).collect()).collect(),
    }
}

/// The Gramian-type filters' derivatives: `Ω' = [−a Ω +] ψᵀψ` (packed upper triangle, at
/// `s(0..)`) and `b' = [−a b +] ψᵀY` (at `s(np..)`), as the runtime's `FiniteTime` (no
/// filter) and `KreisselmeierDrem` (filter pole `a`) write them; with `normalized` each
/// accumulated product is multiplied by `w = 1/(1 + ‖ψ‖²)` (the finite-time estimator's
/// `Weighting::Normalized`, no filter).
#[allow(clippy::too_many_arguments)]
fn gramian(
    em: &mut Em,
    m: usize,
    pole: Option<f64>,
    normalized: bool,
    s: &dyn Fn(usize) -> String,
    y: &[V],
    psi: &[V],
    ds: &dyn Fn(usize) -> String,
) {
    let p = y.len();
    let np = packed_len(m);
    if normalized {
        let squares: Vec<Option<V>> = psi.iter().map(|v| em.mul(v, v)).collect();
        let norm2 = em.sum(&squares);
        let one = em.lit(1.0);
        em.decl("ft_w", &format!("{one} / ({one} + {})", em.atom(&norm2)));
    }
    let filtered = |em: &Em, k: usize, acc: V| -> String {
        match pole {
            None if normalized => format!("ft_w * {}", em.atom(&acc)),
            None => em.v(&acc),
            Some(a) => {
                let decay = format!("{} * {}", em.atom(&em.neg_gain("a", a)), s(k));
                match acc {
                    V::Lit(0.0) => decay,
                    acc => format!("{decay} + {}", em.atom(&acc)),
                }
            }
        }
    };
    for i in 0..m {
        for j in i..m {
            let terms: Vec<Option<V>> = (0..p)
                .map(|r| em.mul(&psi[r * m + i], &psi[r * m + j]))
                .collect();
            let acc = em.sum(&terms);
            let k = packed_index(m, i, j);
            let rhs = filtered(em, k, acc);
            em.set(&ds(k), &rhs);
        }
    }
    for j in 0..m {
        let terms: Vec<Option<V>> = (0..p).map(|r| em.mul(&psi[r * m + j], &y[r])).collect();
        let acc = em.sum(&terms);
        let rhs = filtered(em, np + j, acc);
        em.set(&ds(np + j), &rhs);
    }
}

/// The finite-time estimate (the runtime's `FiniteTime::estimate`): equilibrate `Ω` by
/// `D = diag(Ω)^(-1/2)`, decompose `DΩD` (warm-started Jacobi, relative threshold), and add
/// the excited directions' least-squares solution to `η0`.
fn finite_time_estimate(
    em: &mut Em,
    delta: f64,
    eta0: &[f64],
    s: &dyn Fn(usize) -> String,
    eta: &dyn Fn(usize) -> String,
) {
    let m = eta0.len();
    let np = packed_len(m);
    let om = |i: usize, j: usize| s(packed_index(m, i, j));
    em.open("");
    for (j, e) in eta0.iter().enumerate() {
        let v = em.v(&em.gain(&format!("eta0[{j}]"), *e));
        em.set(&eta(j), &v);
    }
    let zero = em.lit(0.0);
    let one = em.lit(1.0);
    for i in 0..m {
        let d = om(i, i);
        let rhs = if em.c() {
            format!(
                "({d} > {zero}) ? {one} / {} : {zero}",
                em.call("sqrt", &[&d])
            )
        } else {
            format!(
                "if {d} > {zero} {{ {one} / {} }} else {{ {zero} }}",
                em.call("sqrt", &[&d])
            )
        };
        em.decl(&format!("ft_d{i}"), &rhs);
    }
    for i in 0..m {
        // r' = D (b − Ω η0), the products with η0's zeros left out (they add exact zeros).
        let terms: Vec<Option<V>> = (0..m)
            .map(|j| em.mul(&V::n(om(i, j)), &em.gain(&format!("eta0[{j}]"), eta0[j])))
            .collect();
        let acc = em.minus(&V::n(s(np + i)), &terms);
        let rhs = format!("ft_d{i} * {}", em.atom(&acc));
        em.decl(&format!("ft_r{i}"), &rhs);
        for j in i..m {
            em.decl(
                &format!("ft_a_{i}_{j}"),
                &format!("ft_d{i} * {} * ft_d{j}", om(i, j)),
            );
        }
    }
    let eig = jacobi(em, m, &|i, j| {
        V::n(format!("ft_a_{}_{}", i.min(j), i.max(j)))
    });
    let mut lmax = em.lit(f64::NEG_INFINITY);
    for l in &eig.lambda {
        lmax = em.call("fmax", &[&lmax, l]);
    }
    em.decl("ft_lmax", &lmax);
    // The runtime returns η0 when λmax is NaN or ≤ 0, i.e. goes on when λmax > 0.
    em.if_(&format!("ft_lmax > {zero}"));
    em.decl(
        "ft_thr",
        &format!("{} * ft_lmax", em.atom(&em.gain("delta", delta))),
    );
    for (j, l) in eig.lambda.iter().enumerate() {
        em.if_(&format!("{l} > ft_thr && {l} > {zero}"));
        let terms: Vec<Option<V>> = (0..m)
            .map(|i| em.mul(&V::n(eig.q[i][j].clone()), &V::n(format!("ft_r{i}"))))
            .collect();
        let sum = em.sum(&terms);
        em.decl("ft_c", &format!("{} / {l}", em.atom(&sum)));
        for i in 0..m {
            let e = eta(i);
            em.set(&e, &format!("{e} + ft_d{i} * {} * ft_c", eig.q[i][j]));
        }
        em.close();
    }
    em.close();
    em.close();
}
