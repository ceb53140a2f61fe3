//! Verification of an immersion: symbolically (the residual `ż − (Wz + L)` with
//! `y := h(x,u)` is canonically zero) and numerically at random points that respect
//! `y = h(x,u)`. Nothing is reported as an immersion before it passes here.

use crate::expr::{Expr, SymError};
use crate::model::Model;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Relative residual under which a numeric check passes.
pub const RELATIVE_TOLERANCE: f64 = 1e-9;

/// The verdict.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Verification {
    /// Rows whose symbolic residual is exactly zero.
    pub symbolic_rows: Vec<usize>,
    /// True when every row is proved symbolically.
    pub symbolic: bool,
    /// Largest absolute residual over rows and points.
    pub residual: f64,
    /// Largest residual relative to the size of the terms.
    pub relative_residual: f64,
    /// Points evaluated.
    pub points: usize,
    /// Rows that failed numerically (0-based).
    pub failed_rows: Vec<usize>,
    /// The overall verdict: every row passed numerically (and symbolically where provable).
    pub verified: bool,
}

/// Random points: a value for every symbol, with outputs computed as `y = h(x,u)`.
pub struct Sampler<'a> {
    model: &'a Model,
    rng: ChaCha8Rng,
    base: Vec<f64>,
}

impl<'a> Sampler<'a> {
    /// A sampler with a fixed seed (verification is reproducible).
    pub fn new(model: &'a Model, seed: u64) -> Self {
        Sampler {
            model,
            rng: ChaCha8Rng::seed_from_u64(seed),
            base: model.parameter_values(),
        }
    }

    /// A new point, into `values` (resized to the model's symbol count, extra symbols of a
    /// larger table are left as they are). States and inputs are drawn from ±[0.2, 1.5], away
    /// from 0 where models often divide.
    pub fn draw(&mut self, values: &mut Vec<f64>) {
        if values.len() < self.base.len() {
            values.resize(self.base.len(), f64::NAN);
        }
        values[..self.base.len()].copy_from_slice(&self.base);
        for s in self.model.states.iter().chain(&self.model.inputs) {
            let mag: f64 = self.rng.random_range(0.2..1.5);
            let sign = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
            values[s.index()] = sign * mag;
        }
        for (y, h) in self.model.outputs.iter().zip(&self.model.output_maps) {
            values[y.index()] = h.eval(values);
        }
    }

    /// Uniform number, for callers that draw their own extra quantities.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.rng.random_range(lo..hi)
    }
}

/// Replaces every output symbol by its map `h(x,u)`.
pub fn outputs_to_states(model: &Model, e: &Expr) -> Result<Expr, SymError> {
    e.substitute(&mut |s| {
        model
            .outputs
            .iter()
            .position(|y| *y == s)
            .map(|j| model.output_maps[j].clone())
    })
}

/// The derivative of `z_r` along the model's own (unrewritten) dynamics.
pub fn true_derivative(model: &Model, z_r: &Expr) -> Result<Expr, SymError> {
    z_r.lie_derivative(&model.states, &model.dynamics)
}

/// Per-row comparison of `lhs_r` with `Σ_c W_rc z_c + L_r` at random points.
pub struct RowCheck {
    /// Symbolic residual with `y := h` (zero when proved).
    pub symbolic_residual: Expr,
    /// Worst absolute residual.
    pub abs: f64,
    /// Worst relative residual.
    pub rel: f64,
    /// The point of the worst relative residual (values by symbol).
    pub worst_point: Vec<f64>,
    /// `lhs` and `rhs` at that point.
    pub worst_values: (f64, f64),
}

/// Checks every row; `lhs` are the true derivatives.
pub fn check_rows(
    model: &Model,
    z: &[Expr],
    w: &[Vec<Expr>],
    l: &[Expr],
    lhs: &[Expr],
    points: usize,
    seed: u64,
) -> Result<Vec<RowCheck>, SymError> {
    let nz = z.len();
    let mut rhs = Vec::with_capacity(nz);
    let mut out = Vec::with_capacity(nz);
    for r in 0..nz {
        let mut e = l[r].clone();
        for c in 0..nz {
            if !w[r][c].is_zero() {
                e = e.add(&w[r][c].mul(&z[c])?);
            }
        }
        let residual = outputs_to_states(model, &lhs[r].sub(&e))?;
        rhs.push(e);
        out.push(RowCheck {
            symbolic_residual: residual,
            abs: 0.0,
            rel: 0.0,
            worst_point: Vec::new(),
            worst_values: (0.0, 0.0),
        });
    }
    let mut sampler = Sampler::new(model, seed);
    let mut values = Vec::new();
    let mut accepted = 0;
    let mut attempts = 0;
    while accepted < points && attempts < points * 50 {
        attempts += 1;
        sampler.draw(&mut values);
        let zv: Vec<f64> = z.iter().map(|e| e.eval(&values)).collect();
        let lv: Vec<f64> = lhs.iter().map(|e| e.eval(&values)).collect();
        let rv: Vec<f64> = rhs.iter().map(|e| e.eval(&values)).collect();
        if zv
            .iter()
            .chain(&lv)
            .chain(&rv)
            .any(|v| !v.is_finite() || v.abs() > 1e12)
        {
            continue;
        }
        accepted += 1;
        for r in 0..nz {
            // Scale: the size of the terms being compared, so cancellation is not a failure.
            let mut scale = lv[r].abs() + l[r].eval(&values).abs();
            for c in 0..nz {
                if !w[r][c].is_zero() {
                    scale += (w[r][c].eval(&values) * zv[c]).abs();
                }
            }
            let abs = (lv[r] - rv[r]).abs();
            let rel = abs / scale.max(1e-300);
            let row = &mut out[r];
            row.abs = row.abs.max(abs);
            if rel > row.rel || row.worst_point.is_empty() {
                row.rel = row.rel.max(rel);
                row.worst_point = values.clone();
                row.worst_values = (lv[r], rv[r]);
            }
        }
    }
    if accepted == 0 {
        for row in &mut out {
            row.rel = f64::NAN;
            row.abs = f64::NAN;
        }
    }
    Ok(out)
}

/// Verifies `ż = W z + L` for `z` (expressions in the states).
pub fn verify_immersion(
    model: &Model,
    z: &[Expr],
    w: &[Vec<Expr>],
    l: &[Expr],
    points: usize,
    seed: u64,
) -> Result<Verification, SymError> {
    let lhs: Vec<Expr> = z
        .iter()
        .map(|zr| true_derivative(model, zr))
        .collect::<Result<_, _>>()?;
    let rows = check_rows(model, z, w, l, &lhs, points, seed)?;
    Ok(summarise(&rows, points))
}

/// Folds per-row checks into a verdict.
pub fn summarise(rows: &[RowCheck], points: usize) -> Verification {
    let symbolic_rows: Vec<usize> = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r.symbolic_residual.is_zero())
        .map(|(i, _)| i)
        .collect();
    let failed_rows: Vec<usize> = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r.rel.is_nan() || r.rel > RELATIVE_TOLERANCE)
        .map(|(i, _)| i)
        .collect();
    let residual = rows.iter().map(|r| r.abs).fold(0.0, f64::max);
    let relative_residual = rows.iter().map(|r| r.rel).fold(0.0, f64::max);
    Verification {
        symbolic: symbolic_rows.len() == rows.len(),
        symbolic_rows,
        residual,
        relative_residual,
        points,
        verified: failed_rows.is_empty(),
        failed_rows,
    }
}

impl std::fmt::Debug for Sampler<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sampler").finish_non_exhaustive()
    }
}

impl std::fmt::Debug for RowCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RowCheck").finish_non_exhaustive()
    }
}
