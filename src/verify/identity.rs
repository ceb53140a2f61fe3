//! The regression identity checked by direct evaluation.
//!
//! Each regression equation was derived from an equation `E(x, y, u) = 0` (an output
//! `h_j(x,u) − y_j`, or a relation) by substituting `x = D(ξ − Φθ)` and expanding in `θ`,
//! perhaps times a constant that clears denominators. So for **every** `x, y, u, θ` and every
//! `Φ` the GPEBO can reach, with `ξ := z(x) + Φθ`,
//! `Y − ψ G(θ) = c · E(D(ξ − Φθ), y, u)` for one constant `c ≠ 0` per equation.
//!
//! This module checks that identity with `Φ` obtained by integrating `Φ̇ = W Φ`, `Φ(0) = I`
//! over random `W(y,u)` held over each step and stepped exactly ([`integrate_phi`]; dense, all
//! `n_z²` entries: it does not use the structure the regression took its zeros, ones and
//! rotations from), `y` drawn both on `y = h(x,u)` and off it,
//! `E` evaluated from the model's own output maps and relations at the numerically formed
//! `D(ξ − Φθ)`, and `Y`, `ψ`, `G` evaluated from their printed form. No expansion, no
//! substitution, no derivative: only [`Expr::eval`].

use super::printed::{reparse, reparse_all};
use crate::expr::{Expr, SymbolTable};
use crate::immersion::verify::Sampler;
use crate::immersion::Immersion;
use crate::model::Model;
use crate::regression::Regression;

/// Relative residual under which the identity holds.
pub const IDENTITY_TOLERANCE: f64 = 1e-8;

/// The worst disagreement of one equation.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EquationResidual {
    /// Index of the equation.
    pub equation: usize,
    /// Its source (`output y`, `relation r`).
    pub source: String,
    /// `Y − ψ G(θ)` at the worst point.
    pub regression: f64,
    /// `c · E(D(ξ − Φθ), y, u)` evaluated directly there.
    pub direct: f64,
    /// Relative residual there.
    pub relative: f64,
}

/// The verdict of the identity check.
#[derive(Clone, Debug, serde::Serialize)]
pub struct IdentityVerification {
    /// Points evaluated.
    pub points: usize,
    /// Largest relative residual.
    pub relative_residual: f64,
    /// Largest relative error of `x = D(ξ − Φθ)` as printed (`state_in_theta`).
    pub state_residual: f64,
    /// Equations that fail, with their worst point.
    pub failures: Vec<EquationResidual>,
    /// Relations that do not hold at some point with `y = h(x,u)` (evaluated directly).
    pub false_relations: Vec<String>,
    /// Why the check could not run, if it could not.
    pub error: Option<String>,
    /// The verdict.
    pub verified: bool,
}

impl IdentityVerification {
    /// One line for a report.
    pub fn summary(&self) -> String {
        if let Some(e) = &self.error {
            return format!("NO ({e})");
        }
        if self.points == 0 {
            return "NO (no point where every quantity is finite)".into();
        }
        if self.verified {
            return format!(
                "yes (direct evaluation of the outputs and relations at D(xi - Phi theta), integrated Phi: max relative residual {:.1e} at {} points)",
                self.relative_residual, self.points
            );
        }
        if !self.false_relations.is_empty() {
            return format!(
                "NO (relations that do not hold where y = h(x,u): {})",
                self.false_relations.join(", ")
            );
        }
        if let Some(f) = self.failures.first() {
            return format!(
                "NO (from {}: Y - psi G = {:.6e} but the equation itself gives {:.6e})",
                f.source, f.regression, f.direct
            );
        }
        format!(
            "NO (x = D(xi - Phi theta) as printed is off by {:.1e})",
            self.state_residual
        )
    }
}

/// The equation a regression row came from, as the model states it.
enum Direct<'a> {
    /// `h_j(x,u) − y_j`.
    Output(crate::expr::SymId, &'a Expr),
    /// `R(x, y, u)`.
    Relation(&'a Expr),
}

impl Direct<'_> {
    /// `E` evaluated directly.
    fn eval(&self, v: &[f64]) -> f64 {
        match self {
            Direct::Output(y, h) => h.eval(v) - v[y.index()],
            Direct::Relation(r) => r.eval(v),
        }
    }
}

/// `E(x, y, u)` for the equation named `source`, or `None` when the source is not one of
/// the model's outputs or relations.
fn direct_equation<'a>(model: &'a Model, source: &str) -> Option<Direct<'a>> {
    if let Some(name) = source.strip_prefix("output ") {
        let j = model
            .outputs
            .iter()
            .position(|y| model.name_of(*y) == name)?;
        return Some(Direct::Output(model.outputs[j], &model.output_maps[j]));
    }
    if let Some(name) = source.strip_prefix("relation ") {
        let r = model.relations.iter().find(|r| r.name == name)?;
        return Some(Direct::Relation(&r.expr));
    }
    None
}

/// `Φ(T)` of `Φ̇ = W(y(t), u(t)) Φ`, `Φ(0) = I`, with `W` drawn afresh for each of six steps
/// and held over it: the exact flow of that piecewise-constant `W`, `Φ ← exp(hW) Φ`, the
/// series summed until its terms fall below rounding (`‖hW‖∞ ≤ 1/2`).
///
/// Exact, not merely accurate: every algebraic identity that the flow of `W` keeps (a
/// rotation block's `Φ_aa² + Φ_ab² = 1`) holds to rounding. A truncated step does not keep
/// it (RK4, the Taylor polynomial of degree 4, shrinks a rotation: `Φ_aa² + Φ_ab² = 0.99874`
/// after six steps of `h = 0.5`), and a regression that uses the identity would be rejected
/// for the integrator's error rather than its own.
pub fn integrate_phi(
    w: &[Vec<Expr>],
    sampler: &mut Sampler,
    values: &mut Vec<f64>,
) -> Option<Vec<Vec<f64>>> {
    let nz = w.len();
    let mut phi: Vec<Vec<f64>> = (0..nz)
        .map(|i| (0..nz).map(|j| f64::from(u8::from(i == j))).collect())
        .collect();
    // A·B over the non-zero entries of A: W is sparse, and a dense product would make this
    // check O(n_z³) per step (seconds for a 200-state chain).
    let mul = |a: &[Vec<f64>], b: &[Vec<f64>]| -> Vec<Vec<f64>> {
        (0..nz)
            .map(|i| {
                let mut row = vec![0.0; nz];
                for (k, &aik) in a[i].iter().enumerate() {
                    if aik != 0.0 {
                        for (r, bkj) in row.iter_mut().zip(&b[k]) {
                            *r += aik * bkj;
                        }
                    }
                }
                row
            })
            .collect()
    };
    for _ in 0..6 {
        sampler.draw(values);
        let a: Vec<Vec<f64>> = w
            .iter()
            .map(|row| {
                row.iter()
                    .map(|e| if e.is_zero() { 0.0 } else { e.eval(values) })
                    .collect()
            })
            .collect();
        let norm = a
            .iter()
            .map(|r| r.iter().map(|x| x.abs()).sum::<f64>())
            .fold(0.0, f64::max);
        if !norm.is_finite() {
            return None;
        }
        let h = 0.5 / norm.max(1.0);
        // Φ ← Σ_k (hA)^k/k! Φ: the term k is (hA/k)·(term k−1), at most 2^−k k!^−1 of ‖Φ‖∞;
        // summed until it no longer changes the sum (k ≤ 24 at ‖hA‖∞ = 1/2).
        let mut term = phi.clone();
        let mut next = phi.clone();
        for k in 1..=40 {
            let hk = h / k as f64;
            let ha: Vec<Vec<f64>> = a
                .iter()
                .map(|r| r.iter().map(|x| hk * x).collect())
                .collect();
            term = mul(&ha, &term);
            let size = |m: &[Vec<f64>]| {
                m.iter()
                    .flat_map(|r| r.iter())
                    .fold(0.0f64, |s, x| s.max(x.abs()))
            };
            for i in 0..nz {
                for j in 0..nz {
                    next[i][j] += term[i][j];
                }
            }
            if size(&term) <= 1e-3 * f64::EPSILON * size(&next) {
                break;
            }
        }
        phi = next;
    }
    Some(phi)
}

/// Checks the regression of a design by direct evaluation (see the module documentation).
pub fn verify_identity(
    model: &Model,
    im: &Immersion,
    reg: &Regression,
    points: usize,
    seed: u64,
) -> IdentityVerification {
    let mut out = IdentityVerification {
        points: 0,
        relative_residual: 0.0,
        state_residual: 0.0,
        failures: Vec::new(),
        false_relations: Vec::new(),
        error: None,
        verified: false,
    };
    let syms: &SymbolTable = &reg.symbols;
    let read = || -> Result<_, String> {
        let mut eqs = Vec::new();
        for e in &reg.equations {
            eqs.push((reparse(&e.y, syms)?, reparse_all(&e.psi, syms)?));
        }
        let g = reparse_all(&reg.g, syms)?;
        let x = reparse_all(&reg.state_in_theta, syms)?;
        let z = reparse_all(&im.z, &model.symbols)?;
        let w =
            im.w.iter()
                .map(|r| reparse_all(r, &model.symbols))
                .collect::<Result<Vec<_>, _>>()?;
        Ok((eqs, g, x, z, w))
    };
    let (eqs, g, x_of_theta, z, w) = match read() {
        Ok(t) => t,
        Err(e) => {
            out.error = Some(e);
            return out;
        }
    };
    let nz = z.len();
    let n = model.n();
    let direct: Vec<_> = reg
        .equations
        .iter()
        .map(|e| direct_equation(model, &e.source))
        .collect();
    // Per equation: (regression side, direct side, scale) at every point.
    let mut samples: Vec<Vec<(f64, f64, f64)>> = vec![Vec::new(); eqs.len()];
    let mut sampler = Sampler::new(model, seed ^ 0x1de7);
    let mut w_sampler = Sampler::new(model, seed ^ 0x0f1);
    let mut values = vec![f64::NAN; syms.len()];
    let mut w_values = Vec::new();
    let mut attempts = 0;
    'points: while out.points < points && attempts < points * 50 {
        attempts += 1;
        sampler.draw(&mut values);
        let zv: Vec<f64> = z.iter().map(|e| e.eval(&values)).collect();
        if zv.iter().any(|a| !a.is_finite()) {
            continue;
        }
        let Some(phi) = integrate_phi(&w, &mut w_sampler, &mut w_values) else {
            continue;
        };
        let theta: Vec<f64> = (0..nz).map(|_| sampler.uniform(-1.0, 1.0)).collect();
        let mut xi = vec![0.0; nz];
        for i in 0..nz {
            xi[i] = zv[i] + (0..nz).map(|j| phi[i][j] * theta[j]).sum::<f64>();
            values[reg.xi[i].index()] = xi[i];
            for j in 0..nz {
                values[reg.phi[i][j].index()] = phi[i][j];
            }
        }
        for (j, t) in reg.theta.iter().enumerate() {
            values[t.index()] = theta[j];
        }
        // Rows written in their initial values: ξ_S = Φ_SS ξ_S(0) along every trajectory.
        if !reg.set_initial_values(&phi, &xi, &theta, &mut values) {
            continue;
        }
        // x as the observer forms it: D(ξ − Φθ), numerically.
        let mut at_x = values.clone();
        for (i, s) in model.states.iter().enumerate() {
            at_x[s.index()] = xi[i] - (0..nz).map(|j| phi[i][j] * theta[j]).sum::<f64>();
        }
        for (i, e) in x_of_theta.iter().enumerate().take(n) {
            let v = e.eval(&values);
            let truth = at_x[model.states[i].index()];
            let err = (v - truth).abs() / (1.0 + truth.abs());
            out.state_residual =
                out.state_residual
                    .max(if err.is_nan() { f64::INFINITY } else { err });
        }
        // On the manifold y = h(x,u) every relation must hold.
        for r in &model.relations {
            let v = r.expr.eval(&at_x);
            let size = 1.0 + zv.iter().fold(0.0f64, |m, a| m.max(a.abs()));
            if v.is_finite() && v.abs() > 1e-8 * size && !out.false_relations.contains(&r.name) {
                out.false_relations.push(r.name.clone());
            }
        }
        // Every other point is off the manifold y = h(x,u): the identity holds for any y.
        let off = out.points % 2 == 1;
        if off {
            for y in &model.outputs {
                let d = sampler.uniform(-0.5, 0.5) * (1.0 + values[y.index()].abs());
                values[y.index()] += d;
                at_x[y.index()] = values[y.index()];
            }
        }
        let mut row = Vec::with_capacity(eqs.len());
        for (k, (y, psi)) in eqs.iter().enumerate() {
            let mut lhs = y.eval(&values);
            let mut scale = lhs.abs();
            for (p, gm) in psi.iter().zip(&g) {
                let t = p.eval(&values) * gm.eval(&values);
                lhs -= t;
                scale += t.abs();
            }
            let e = match &direct[k] {
                Some(f) => f.eval(&at_x),
                None if off => continue,
                None => 0.0,
            };
            if !lhs.is_finite() || !e.is_finite() {
                continue 'points;
            }
            row.push((k, lhs, e, scale));
        }
        out.points += 1;
        for (k, lhs, e, scale) in row {
            samples[k].push((lhs, e, scale));
        }
    }
    for (k, s) in samples.iter().enumerate() {
        // The constant that clears denominators, by least squares over the points.
        let (num, den) = s
            .iter()
            .fold((0.0, 0.0), |(a, b), (l, e, _)| (a + l * e, b + e * e));
        let e_max = s.iter().map(|t| t.1.abs()).fold(0.0, f64::max);
        let c = if den > 0.0 && e_max > 1e-12 {
            num / den
        } else {
            0.0
        };
        let mut worst: Option<EquationResidual> = None;
        for &(lhs, e, scale) in s {
            let d = c * e;
            let rel = (lhs - d).abs() / (scale + d.abs()).max(1e-300);
            out.relative_residual = out.relative_residual.max(rel);
            if rel > IDENTITY_TOLERANCE && worst.as_ref().map_or(true, |w| rel > w.relative) {
                worst = Some(EquationResidual {
                    equation: k,
                    source: reg.equations[k].source.clone(),
                    regression: lhs,
                    direct: d,
                    relative: rel,
                });
            }
        }
        if e_max > 1e-12 && c == 0.0 {
            worst.get_or_insert(EquationResidual {
                equation: k,
                source: reg.equations[k].source.clone(),
                regression: 0.0,
                direct: e_max,
                relative: 1.0,
            });
        }
        out.failures.extend(worst);
    }
    out.verified = out.points > 0
        && out.failures.is_empty()
        && out.false_relations.is_empty()
        && out.state_residual <= IDENTITY_TOLERANCE;
    out
}
