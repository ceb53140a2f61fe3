//! What the Kalman filters ([`super::Ekf`], [`super::Ukf`]) share: their settings, the
//! checks of those settings, the model's `f` and `h` over the states, and a small Cholesky
//! factorisation that works in place (no allocation).

use super::ObserverError;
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

/// The covariance update in Joseph form, `P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ`, made exactly
/// symmetric, with its scratch (no allocation per update). The EKF passes its `H = ∂h/∂x` and
/// `R`; the UKF its statistical linearisation `H̃ = CᵀP⁻¹` and `R̃ = S − H̃C`.
#[derive(Clone, Debug)]
pub(crate) struct Joseph {
    n: usize,
    p: usize,
    ikh: Vec<f64>,
    tmp: Vec<f64>,
    p_new: Vec<f64>,
    kr: Vec<f64>,
}

impl Joseph {
    /// For `n` states and `p` outputs.
    pub(crate) fn new(n: usize, p: usize) -> Joseph {
        Joseph {
            n,
            p,
            ikh: vec![0.0; n * n],
            tmp: vec![0.0; n * n],
            p_new: vec![0.0; n * n],
            kr: vec![0.0; n * p],
        }
    }

    /// `pm ← (I − K H) pm (I − K H)ᵀ + K R Kᵀ` with `K` (n × p), `H` (p × n), `R` (p × p).
    pub(crate) fn update(&mut self, pm: &mut [f64], k: &[f64], h: &[f64], r: &[f64]) {
        let (n, p) = (self.n, self.p);
        mul(k, h, &mut self.ikh, p, n);
        for (i, row) in self.ikh.chunks_exact_mut(n).enumerate() {
            for v in row.iter_mut() {
                *v = -*v;
            }
            row[i] += 1.0;
        }
        mul(&self.ikh, pm, &mut self.tmp, n, n);
        mul_bt(&self.tmp, &self.ikh, &mut self.p_new, n, n);
        mul(k, r, &mut self.kr, p, p);
        mul_bt(&self.kr, k, &mut self.tmp, p, n);
        for (o, v) in self.p_new.iter_mut().zip(&self.tmp) {
            *o += v;
        }
        for i in 0..n {
            for j in 0..n {
                pm[i * n + j] = 0.5 * (self.p_new[i * n + j] + self.p_new[j * n + i]);
            }
        }
    }
}

/// `out (m × c) = a (m × k) · b (k × c)`, row-major. The inner loops run over rows as slices
/// (`i-k-j` order), so they have no bounds checks and vectorise.
pub(crate) fn mul(a: &[f64], b: &[f64], out: &mut [f64], k: usize, c: usize) {
    for (out_row, a_row) in out.chunks_exact_mut(c).zip(a.chunks_exact(k)) {
        out_row.fill(0.0);
        for (aik, b_row) in a_row.iter().zip(b.chunks_exact(c)) {
            for (o, bv) in out_row.iter_mut().zip(b_row) {
                *o += aik * bv;
            }
        }
    }
}

/// `out (m × c) = a (m × k) · bᵀ` with `b` of `c × k`, row-major: dot products of rows.
pub(crate) fn mul_bt(a: &[f64], b: &[f64], out: &mut [f64], k: usize, c: usize) {
    for (out_row, a_row) in out.chunks_exact_mut(c).zip(a.chunks_exact(k)) {
        for (o, b_row) in out_row.iter_mut().zip(b.chunks_exact(k)) {
            *o = a_row.iter().zip(b_row).map(|(x, y)| x * y).sum();
        }
    }
}

/// Lower Cholesky factor of the symmetric `p × p` matrix `a` into `l`; `false` when `a` is
/// not (numerically) positive definite.
pub(crate) fn cholesky(a: &[f64], p: usize, l: &mut [f64]) -> bool {
    l.fill(0.0);
    for i in 0..p {
        for j in 0..=i {
            let mut v = a[i * p + j];
            for k in 0..j {
                v -= l[i * p + k] * l[j * p + k];
            }
            if i == j {
                if !(v > 0.0 && v.is_finite()) {
                    return false;
                }
                l[i * p + i] = v.sqrt();
            } else {
                l[i * p + j] = v / l[j * p + j];
            }
        }
    }
    true
}

/// Solves `L Lᵀ z = b` in place.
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
