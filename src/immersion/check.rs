//! `gpebo check`: verifies an immersion printed elsewhere (the model's `[proposed]` block)
//! and, for each wrong row, gives a counterexample and the correct row.

use super::closure::{immerse, ImmersionError, Options};
use super::verify::{check_rows, true_derivative};
use super::Immersion;
use crate::expr::Expr;
use crate::model::Model;

/// One row of the proposed `ż = W z + L` that does not hold.
#[derive(Clone, Debug)]
pub struct WrongRow {
    /// 0-based row of `z`.
    pub row: usize,
    /// The proposed row of W and entry of L, as printed.
    pub proposed_w: Vec<Expr>,
    /// The proposed L entry.
    pub proposed_l: Expr,
    /// The derived correct row of W (in the proposed coordinates), when the proposed
    /// coordinates close.
    pub correct_w: Option<Vec<Expr>>,
    /// The derived correct L entry.
    pub correct_l: Option<Expr>,
    /// The true `ż_r` as an expression in the states.
    pub true_derivative: Expr,
    /// A point (symbol name ↦ value) where the row fails.
    pub point: Vec<(String, f64)>,
    /// `ż_r` and `(Wz + L)_r` there.
    pub values: (f64, f64),
}

/// The outcome of `check`.
#[derive(Clone, Debug)]
pub struct CheckReport {
    /// `z` of the proposal.
    pub z: Vec<Expr>,
    /// Wrong rows (empty when the proposal is right).
    pub wrong: Vec<WrongRow>,
    /// Rows proved symbolically.
    pub proved_rows: Vec<usize>,
    /// Worst relative residual over the correct rows.
    pub relative_residual: f64,
    /// The immersion gpebo derives in the proposed coordinates (W and L given nothing).
    pub derived: Option<Immersion>,
    /// Why gpebo could not derive one in those coordinates, if it could not.
    pub derive_error: Option<String>,
}

/// Checks the model's `[proposed]` immersion. With only `phi` given, reports the derived
/// W and L in those coordinates.
pub fn check_proposed(model: &Model, opts: &Options) -> Result<CheckReport, ImmersionError> {
    let proposed = model.proposed.clone().unwrap_or_default();
    let derived = immerse(
        model,
        &Options {
            use_proposed: true,
            ..opts.clone()
        },
    );
    let (derived, derive_error) = match derived {
        Ok(d) => (Some(d), None),
        Err(ImmersionError::NotClosed(nc)) => (None, Some(nc.reason)),
        Err(e) => return Err(e),
    };
    let mut z: Vec<Expr> = model.states.iter().map(|x| Expr::sym(*x)).collect();
    z.extend(proposed.phi.iter().cloned());
    let (Some(w), Some(l)) = (&proposed.w, &proposed.l) else {
        return Ok(CheckReport {
            z,
            wrong: Vec::new(),
            proved_rows: derived
                .as_ref()
                .map(|d| d.verification.symbolic_rows.clone())
                .unwrap_or_default(),
            relative_residual: derived
                .as_ref()
                .map_or(f64::NAN, |d| d.verification.relative_residual),
            derived,
            derive_error,
        });
    };
    let lhs: Vec<Expr> = z
        .iter()
        .map(|zr| true_derivative(model, zr))
        .collect::<Result<_, _>>()?;
    let rows = check_rows(model, &z, w, l, &lhs, opts.points, opts.seed)?;
    let nz = z.len();
    // The same question answered without the derivative code: finite differences along
    // the flow. A row on which the two disagree is not reported either way.
    let flow = crate::verify::verify_along_flow(model, &z, w, l, opts.points, opts.seed);
    for (r, rc) in rows.iter().enumerate() {
        let symbolic_ok =
            rc.symbolic_residual.is_zero() || rc.rel <= super::verify::RELATIVE_TOLERANCE;
        let flow_ok = flow.error.is_none() && flow.points > 0 && !flow.failed_rows.contains(&r);
        if symbolic_ok != flow_ok {
            let names = |k: usize| {
                z.get(k)
                    .map_or_else(String::new, |e| e.to_text(&model.symbols))
            };
            return Err(ImmersionError::VerifiersDisagree {
                what: "proposed immersion",
                symbolic: format!(
                    "row {} symbolically {}",
                    r + 1,
                    if symbolic_ok { "correct" } else { "WRONG" }
                ),
                independent: flow.summary(&names),
            });
        }
    }
    // The derived immersion has the proposed coordinates first, so its rows line up with
    // the proposal's when it needed no extra coordinates.
    let same_coords = derived.as_ref().is_some_and(|d| d.nz() == nz);
    let mut wrong = Vec::new();
    let mut proved = Vec::new();
    let mut worst: f64 = 0.0;
    for (r, rc) in rows.iter().enumerate() {
        let ok = rc.symbolic_residual.is_zero() || rc.rel <= super::verify::RELATIVE_TOLERANCE;
        if rc.symbolic_residual.is_zero() {
            proved.push(r);
        }
        if ok {
            worst = worst.max(rc.rel);
            continue;
        }
        let point = model
            .states
            .iter()
            .chain(&model.inputs)
            .chain(&model.outputs)
            .map(|s| {
                (
                    model.name_of(*s).to_string(),
                    rc.worst_point.get(s.index()).copied().unwrap_or(f64::NAN),
                )
            })
            .collect();
        wrong.push(WrongRow {
            row: r,
            proposed_w: w[r].clone(),
            proposed_l: l[r].clone(),
            correct_w: same_coords
                .then(|| derived.as_ref().map(|d| d.w[r].clone()))
                .flatten(),
            correct_l: same_coords
                .then(|| derived.as_ref().map(|d| d.l[r].clone()))
                .flatten(),
            true_derivative: lhs[r].clone(),
            point,
            values: rc.worst_values,
        });
    }
    Ok(CheckReport {
        z,
        wrong,
        proved_rows: proved,
        relative_residual: worst,
        derived,
        derive_error,
    })
}
