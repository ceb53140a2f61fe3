//! The immersion checked along the flow, by numbers only.
//!
//! At random points with `y = h(x,u)`, the derivative of `z` along the model's flow,
//! `d/ds z(x + s·f(x,u))` at `s = 0`, is estimated by central differences with Richardson
//! extrapolation (Ridders' tableau), and compared with `W(y,u) z + L(y,u)` evaluated from
//! the printed `W`, `L` and `z` read back by the parser. Nothing here differentiates a
//! symbol or expands an expression: the model's `f` and `h` and the result's printed
//! entries are evaluated by [`Expr::eval`] (a sum of products of atoms) and nothing else, so
//! a wrong derivative rule, a wrong closure step or a wrong printer is caught even though
//! the symbolic verification shares the derivative code with the search.

use super::printed::reparse_all;
use crate::expr::Expr;
use crate::immersion::verify::Sampler;
use crate::model::Model;

/// First steps tried at most per point and group of states (each `STEP_SHRINK` times the
/// last), while some row's error estimate is above its share of the tolerance.
pub const STEP_TRIES: usize = 4;
/// See [`STEP_TRIES`].
pub const STEP_SHRINK: f64 = 16.0;
/// Ratio between successive steps of the tableau.
const CON: f64 = 1.4;
/// Columns of the tableau (steps `h0, h0/1.4, …`).
const NTAB: usize = 10;
/// Stop when the diagonal grows by more than this over the error estimate.
const SAFE: f64 = 2.0;
/// Relative floor of the tolerance: below this a difference is round-off in the terms.
pub const RELATIVE_FLOOR: f64 = 1e-7;
/// The tolerance is this many times Ridders' error estimate (plus the floor).
pub const ERROR_FACTOR: f64 = 16.0;

/// The worst disagreement of one row.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RowResidual {
    /// Row of `z` (0-based).
    pub row: usize,
    /// Finite-difference derivative of `z_row` along the flow.
    pub along_flow: f64,
    /// `(W z + L)_row` from the printed entries.
    pub affine: f64,
    /// The tolerance at that point (step error estimate and magnitudes).
    pub tolerance: f64,
    /// `(symbol name, value)` of the states, inputs and outputs at that point.
    pub point: Vec<(String, f64)>,
}

/// The verdict of the check along the flow.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FlowVerification {
    /// Points evaluated (where every quantity was finite).
    pub points: usize,
    /// Largest `|difference| / tolerance` over rows and points (≤ 1 passes).
    pub worst_ratio: f64,
    /// Largest `|difference|` relative to the size of the terms.
    pub relative_residual: f64,
    /// Rows that failed (0-based), in order.
    pub failed_rows: Vec<usize>,
    /// The worst point of each failed row.
    pub failures: Vec<RowResidual>,
    /// Why the check could not run, if it could not (a printed entry that does not parse).
    pub error: Option<String>,
    /// The verdict: at least one point, and every row within its tolerance at every point.
    pub verified: bool,
}

impl FlowVerification {
    /// One line for a report: the verdict and the worst row.
    pub fn summary(&self, names: &dyn Fn(usize) -> String) -> String {
        if let Some(e) = &self.error {
            return format!("NO ({e})");
        }
        if self.points == 0 {
            return "NO (no point where every quantity is finite)".into();
        }
        if self.verified {
            return format!(
                "yes (finite differences along the flow: max relative residual {:.1e} at {} points)",
                self.relative_residual, self.points
            );
        }
        let f = &self.failures[0];
        format!(
            "NO (row {} ({}): d/dt z = {:.6e} along the flow, W z + L = {:.6e}, tolerance {:.1e}; failed rows: {})",
            f.row + 1,
            names(f.row),
            f.along_flow,
            f.affine,
            f.tolerance,
            self.failed_rows
                .iter()
                .map(|r| (r + 1).to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

/// Derivative at 0 of a function known at `±h_i`, `h_i = h0 / CON^i`: Ridders' tableau of
/// central differences extrapolated in `h²`. Returns the estimate and its error estimate.
///
/// `plus[i] = g(h_i)`, `minus[i] = g(−h_i)`.
pub fn ridders(h0: f64, plus: &[f64], minus: &[f64]) -> (f64, f64) {
    let n = plus.len().min(minus.len());
    let con2 = CON * CON;
    let mut a = vec![vec![0.0f64; n]; n];
    let mut h = h0;
    a[0][0] = (plus[0] - minus[0]) / (2.0 * h);
    let mut best = a[0][0];
    let mut err = f64::INFINITY;
    for i in 1..n {
        h /= CON;
        a[0][i] = (plus[i] - minus[i]) / (2.0 * h);
        let mut fac = con2;
        for j in 1..=i {
            a[j][i] = (a[j - 1][i] * fac - a[j - 1][i - 1]) / (fac - 1.0);
            fac *= con2;
            let errt = (a[j][i] - a[j - 1][i])
                .abs()
                .max((a[j][i] - a[j - 1][i - 1]).abs());
            if errt <= err {
                err = errt;
                best = a[j][i];
            }
        }
        if (a[i][i] - a[i - 1][i - 1]).abs() >= SAFE * err {
            break;
        }
    }
    (best, err)
}

/// States whose speeds `|f_i|` lie within this factor of their group's fastest share one
/// step (the slowest then moves by ≥ 0.05/`SPEED_SPREAD`, far above its rounding).
pub const SPEED_SPREAD: f64 = 1e3;

/// The flow `v` split into groups of states of similar speed: for each group, its first step
/// `h0 = 0.05 / (its largest |v_i|)` (no state moves by more than 0.05, and states are
/// drawn at least 0.2 from 0) and `v` restricted to it (zeros elsewhere). Every state with
/// `v_i ≠ 0` is in exactly one group; when all speeds lie within [`SPEED_SPREAD`] of each
/// other there is one group, `v` itself; when the flow is zero, one group with `h0 = 1`.
pub fn speed_groups(v: &[f64]) -> Vec<(f64, Vec<f64>)> {
    let mut left: Vec<usize> = (0..v.len()).filter(|&i| v[i] != 0.0).collect();
    if left.is_empty() {
        return vec![(1.0, v.to_vec())];
    }
    let mut groups = Vec::new();
    while !left.is_empty() {
        let top = left.iter().fold(0.0f64, |m, &i| m.max(v[i].abs()));
        let (here, rest): (Vec<usize>, Vec<usize>) = left
            .iter()
            .partition(|&&i| v[i].abs() * SPEED_SPREAD >= top);
        let mut dir = vec![0.0; v.len()];
        for &i in &here {
            dir[i] = v[i];
        }
        groups.push((0.05 / top, dir));
        left = rest;
    }
    groups
}

/// Sets the states to `x + s·v` and the outputs to `h(x + s·v, u)`.
fn shift(model: &Model, base: &[f64], v: &[f64], s: f64, out: &mut [f64]) {
    out.copy_from_slice(base);
    for (i, x) in model.states.iter().enumerate() {
        out[x.index()] = base[x.index()] + s * v[i];
    }
    for (y, h) in model.outputs.iter().zip(&model.output_maps) {
        out[y.index()] = h.eval(out);
    }
}

/// Checks `ż = W z + L` along the flow of `model` at `points` random points.
///
/// `z`, `w` and `l` are the result's expressions; they are printed and parsed back before
/// being evaluated.
pub fn verify_along_flow(
    model: &Model,
    z: &[Expr],
    w: &[Vec<Expr>],
    l: &[Expr],
    points: usize,
    seed: u64,
) -> FlowVerification {
    let mut out = FlowVerification {
        points: 0,
        worst_ratio: 0.0,
        relative_residual: 0.0,
        failed_rows: Vec::new(),
        failures: Vec::new(),
        error: None,
        verified: false,
    };
    let syms = &model.symbols;
    let read = || -> Result<_, String> {
        let z = reparse_all(z, syms)?;
        let l = reparse_all(l, syms)?;
        let w = w
            .iter()
            .map(|row| reparse_all(row, syms))
            .collect::<Result<Vec<_>, _>>()?;
        Ok((z, w, l))
    };
    let (z, w, l) = match read() {
        Ok(t) => t,
        Err(e) => {
            out.error = Some(e);
            return out;
        }
    };
    let nz = z.len();
    let names: Vec<(String, usize)> = model
        .states
        .iter()
        .chain(&model.inputs)
        .chain(&model.outputs)
        .map(|s| (model.name_of(*s).to_string(), s.index()))
        .collect();
    let mut worst: Vec<Option<RowResidual>> = vec![None; nz];
    let mut worst_ratio = vec![0.0f64; nz];
    let mut sampler = Sampler::new(model, seed ^ 0xf10f);
    let mut base = Vec::new();
    let mut shifted = Vec::new();
    let mut attempts = 0;
    'points: while out.points < points && attempts < points * 50 {
        attempts += 1;
        sampler.draw(&mut base);
        shifted.resize(base.len(), f64::NAN);
        let v: Vec<f64> = model.dynamics.iter().map(|f| f.eval(&base)).collect();
        let zv: Vec<f64> = z.iter().map(|e| e.eval(&base)).collect();
        if v.iter().chain(&zv).any(|a| !a.is_finite()) {
            continue;
        }
        // Along each group of states of similar speed separately (the derivative along `f`
        // is the sum of those along its parts): one step for all would be too small for
        // the slow states to move by more than their rounding when one state is 10⁶ times
        // faster, and their share of the derivative would be lost to it.
        let mut along = vec![(0.0, 0.0); nz];
        for (h0, dir) in speed_groups(&v) {
            // Per row, the tableau with the smallest error estimate over up to STEP_TRIES
            // first steps: a coordinate that changes by a large factor over the first
            // step (`exp(200 x1)` moved by 0.05) needs a smaller one.
            let mut best = vec![(f64::NAN, f64::INFINITY); nz];
            let mut h0 = h0;
            for _ in 0..STEP_TRIES {
                let mut plus = vec![vec![0.0; NTAB]; nz];
                let mut minus = vec![vec![0.0; NTAB]; nz];
                let mut h = h0;
                for i in 0..NTAB {
                    for (sign, table) in [(1.0, &mut plus), (-1.0, &mut minus)] {
                        shift(model, &base, &dir, sign * h, &mut shifted);
                        for r in 0..nz {
                            let g = z[r].eval(&shifted);
                            if !g.is_finite() {
                                continue 'points;
                            }
                            table[r][i] = g;
                        }
                    }
                    h /= CON;
                }
                for (r, b) in best.iter_mut().enumerate() {
                    let (d, err) = ridders(h0, &plus[r], &minus[r]);
                    if err < b.1 {
                        *b = (d, err);
                    }
                }
                if best
                    .iter()
                    .all(|&(d, err)| ERROR_FACTOR * err <= RELATIVE_FLOOR * d.abs())
                {
                    break;
                }
                h0 /= STEP_SHRINK;
            }
            for (a, b) in along.iter_mut().zip(&best) {
                *a = (a.0 + b.0, a.1 + b.1);
            }
        }
        let mut rows = Vec::with_capacity(nz);
        for (r, &(d, err)) in along.iter().enumerate() {
            let mut affine = l[r].eval(&base);
            let mut scale = affine.abs() + d.abs();
            for c in 0..nz {
                if !w[r][c].is_zero() {
                    let t = w[r][c].eval(&base) * zv[c];
                    affine += t;
                    scale += t.abs();
                }
            }
            if !d.is_finite() || !affine.is_finite() || !err.is_finite() {
                continue 'points;
            }
            rows.push((d, err, affine, scale));
        }
        out.points += 1;
        for (r, (d, err, affine, scale)) in rows.into_iter().enumerate() {
            let diff = (d - affine).abs();
            let tolerance = ERROR_FACTOR * err + RELATIVE_FLOOR * scale + f64::MIN_POSITIVE;
            let ratio = diff / tolerance;
            out.relative_residual = out.relative_residual.max(diff / scale.max(1e-300));
            if ratio > worst_ratio[r] || worst[r].is_none() {
                worst_ratio[r] = worst_ratio[r].max(ratio);
                worst[r] = Some(RowResidual {
                    row: r,
                    along_flow: d,
                    affine,
                    tolerance,
                    point: names.iter().map(|(n, i)| (n.clone(), base[*i])).collect(),
                });
            }
        }
    }
    for r in 0..nz {
        if worst_ratio[r] > 1.0 {
            out.failed_rows.push(r);
            if let Some(w) = worst[r].take() {
                out.failures.push(w);
            }
        }
    }
    out.worst_ratio = worst_ratio.iter().copied().fold(0.0, f64::max);
    out.verified = out.points > 0 && out.failed_rows.is_empty();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tabulate(g: impl Fn(f64) -> f64, h0: f64) -> (Vec<f64>, Vec<f64>) {
        let mut h = h0;
        let (mut p, mut m) = (Vec::new(), Vec::new());
        for _ in 0..NTAB {
            p.push(g(h));
            m.push(g(-h));
            h /= CON;
        }
        (p, m)
    }

    #[test]
    fn ridders_is_accurate_and_honest() {
        for (g, d, x) in [
            (f64::sin as fn(f64) -> f64, f64::cos as fn(f64) -> f64, 0.7),
            (f64::exp, f64::exp, -0.3),
            (f64::tan, |x: f64| 1.0 + x.tan().powi(2), 1.2),
        ] {
            let (p, m) = tabulate(|s| g(x + s), 0.05);
            let (est, err) = ridders(0.05, &p, &m);
            let truth = d(x);
            assert!(
                (est - truth).abs() < 1e-10 * truth.abs().max(1.0),
                "{est} vs {truth}"
            );
            assert!((est - truth).abs() <= ERROR_FACTOR * err + 1e-12, "{err}");
        }
    }

    #[test]
    fn speed_groups_split_states_of_different_speeds() {
        // Within the spread: one group, the flow itself, h0 = 0.05 / max|v|.
        assert_eq!(
            speed_groups(&[1.0, -2.0, 0.0]),
            [(0.025, vec![1.0, -2.0, 0.0])]
        );
        assert_eq!(speed_groups(&[1.0, -1e3]), [(0.05 / 1e3, vec![1.0, -1e3])]);
        // Beyond it: the fast state alone first, then the slow ones; zeros in no group.
        assert_eq!(
            speed_groups(&[1.0, 1e6, 0.0, -2.0]),
            [
                (0.05 / 1e6, vec![0.0, 1e6, 0.0, 0.0]),
                (0.025, vec![1.0, 0.0, 0.0, -2.0]),
            ]
        );
        assert_eq!(
            speed_groups(&[1.0, -1e3 * (1.0 + 1e-12)]),
            [
                (
                    0.05 / (1e3 * (1.0 + 1e-12)),
                    vec![0.0, -1e3 * (1.0 + 1e-12)]
                ),
                (0.05, vec![1.0, 0.0]),
            ]
        );
        // No flow: one group with the unit step.
        assert_eq!(speed_groups(&[0.0, 0.0]), [(1.0, vec![0.0, 0.0])]);
    }

    #[test]
    fn ridders_of_a_line_is_its_slope() {
        let (p, m) = tabulate(|s| 3.0 - 2.0 * s, 0.1);
        let (est, _) = ridders(0.1, &p, &m);
        assert!((est + 2.0).abs() < 1e-13);
    }
}
