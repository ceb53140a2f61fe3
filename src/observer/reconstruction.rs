//! How each state is delivered: a reconstruction map chosen by the design, or a plain reason
//! why the observer cannot deliver it.
//!
//! The GPEBO estimates `z = ξ − Φθ` row by row: the coordinate `ẑ_k = ξ_k − Σ_j Φ_kj θ̂_j`
//! is an estimate exactly when every `θ_j` that row needs (`Φ_kj ≢ 0`) is in the regression.
//! A state is then reconstructed, in this order of preference,
//! 1. **measured**: an output determines it (`x2 := y`), so `x̂2` is the measurement;
//! 2. **theta**: `x̂_i = ẑ_i`, when row `i` is estimated;
//! 3. **coordinate**: algebraically from estimated coordinates, output rules and states
//!    already reconstructed: `atan2(ẑ_sin, ẑ_cos)/α` for `sin(α x)`, `cos(α x)`, `ln(ẑ)/α` for
//!    `exp(α x)`, `ẑ_k / r(x̂)` for a coordinate `x·r(x)`, the replacement of an output rule
//!    (PMSM: `cos(n_p x3) → (L y1 − x1)/λ_m`);
//! 4. **none**, with the reason in words.

use crate::expr::{Atom, Expr, Func, Monomial, SymError, SymId};
use crate::immersion::rewrite::Kinds;
use crate::immersion::Immersion;
use crate::model::Model;
use crate::observer::Structure;
use crate::regression::Regression;
use std::collections::BTreeMap;

/// How a state is delivered.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Via {
    /// An output determines it: its estimate is the measurement.
    Measured,
    /// `x̂_i = ξ_i − Σ_j Φ_ij θ̂_j`.
    Theta,
    /// Algebraically from estimated coordinates, outputs and other reconstructed states.
    Coordinate,
    /// Not delivered.
    None,
}

impl Via {
    /// The name used in reports and JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Via::Measured => "measured",
            Via::Theta => "theta",
            Via::Coordinate => "coordinate",
            Via::None => "none",
        }
    }
}

/// The reconstruction of one state.
#[derive(Clone, Debug)]
pub struct StateMap {
    /// The route.
    pub via: Via,
    /// `x_i` in measured signals, parameters, coordinate symbols `z_k` (standing for the
    /// estimates `ẑ_k`) and other states (standing for their reconstructions). `None` when
    /// not delivered.
    pub expr: Option<Expr>,
    /// For an angle from `atan2`: the factor `α` of `sin(α x)`; the value is kept continuous
    /// in time and is determined modulo `2π/|α|`.
    pub angle_factor: Option<Expr>,
    /// In words: where the value comes from, or why there is none.
    pub note: String,
}

/// The reconstruction of every state, with the order to evaluate them in.
#[derive(Clone, Debug)]
pub struct Reconstruction {
    /// One per state.
    pub states: Vec<StateMap>,
    /// Order of evaluation (a state may read others reconstructed before it).
    pub order: Vec<usize>,
    /// Coordinates `z_k` whose estimate is available (every θ entry their row needs is
    /// estimated).
    pub estimated_coordinates: Vec<usize>,
    /// Coordinates the reconstructions read.
    pub coordinates_read: Vec<usize>,
    /// θ entries the reconstructions need.
    pub theta_needed: Vec<usize>,
    /// Rows of `Φ` to integrate for the coordinates the reconstructions read.
    pub rows: Vec<usize>,
}

impl Reconstruction {
    /// The states that are delivered (not `none`).
    pub fn delivered(&self) -> Vec<usize> {
        (0..self.states.len())
            .filter(|&i| self.states[i].via != Via::None)
            .collect()
    }

    /// The states that are not delivered.
    pub fn not_delivered(&self) -> Vec<usize> {
        (0..self.states.len())
            .filter(|&i| self.states[i].via == Via::None)
            .collect()
    }
}

/// A value known to the observer: a monomial in unmeasured atoms and what it equals.
struct Known {
    value: Expr,
    via: Via,
    what: String,
}

/// Chooses a reconstruction for every state.
pub fn reconstruct(
    model: &Model,
    im: &Immersion,
    structure: &Structure,
    reg: &Regression,
) -> Result<Reconstruction, SymError> {
    let n = model.n();
    let nz = im.nz();
    let syms = &reg.symbols;
    let kinds = Kinds::new(syms);
    let estimated: Vec<bool> = reg.theta_estimated();
    let row_known = |k: usize| (0..nz).all(|j| structure.phi_zero[k][j] || estimated[j]);
    let estimated_coordinates: Vec<usize> = (0..nz).filter(|&k| row_known(k)).collect();
    let text = |e: &Expr| e.to_text(syms);
    // Only what the measurements can inform: a coordinate of states that no output depends
    // on satisfies every equation it is in for any initial value, whatever the regression.
    let influencing = influencing_states(model, &kinds);
    let informed =
        |e: &Expr| !e.any_symbol(&mut |s| kinds.state_index(s).is_some_and(|i| !influencing[i]));
    let estimated_coordinates: Vec<usize> = estimated_coordinates
        .into_iter()
        .filter(|&k| informed(&im.z[k]))
        .collect();

    // Every value the observer knows, keyed by the monomial it equals.
    let mut known: BTreeMap<Monomial, Vec<Known>> = BTreeMap::new();
    let state_mono = |i: usize| Monomial::atom(Atom::Sym(model.states[i]), 1);
    for s in &im.rewriter.substitutions {
        if let Some(i) = kinds.state_index(s.state) {
            known.entry(state_mono(i)).or_default().push(Known {
                value: s.value.clone(),
                via: Via::Measured,
                what: format!(
                    "measured: output {} gives {} := {}",
                    model.name_of(model.outputs[s.output]),
                    model.name_of(s.state),
                    text(&s.value)
                ),
            });
        }
    }
    for &k in &estimated_coordinates {
        let z = Expr::sym(reg.z[k]);
        if k < n {
            known.entry(state_mono(k)).or_default().push(Known {
                value: z,
                via: Via::Theta,
                what: format!(
                    "z{} = xi{} - Phi{}_* theta_hat: every theta entry row {} needs is in the regression",
                    k + 1,
                    k + 1,
                    k + 1,
                    k + 1
                ),
            });
        } else {
            let c = &im.phi[k - n];
            known.entry(c.monomial.clone()).or_default().push(Known {
                value: z.div(&c.scale)?,
                via: Via::Coordinate,
                what: format!("z{} = {} is in the regression", k + 1, text(&c.expr)),
            });
        }
    }
    for r in &im.rewriter.rules {
        known.entry(r.lead.clone()).or_default().push(Known {
            value: r.replacement.clone(),
            via: Via::Coordinate,
            what: format!(
                "output {} gives {} = {}",
                model.name_of(model.outputs[r.output]),
                text(&r.lead.to_expr()),
                text(&r.replacement)
            ),
        });
    }

    let mut states: Vec<Option<StateMap>> = vec![None; n];
    let mut order = Vec::new();
    // Preference: measured without other states, then theta, then everything else as the
    // states it reads become available.
    for pass in 0..3 {
        loop {
            let mut progress = false;
            for i in 0..n {
                if states[i].is_some() {
                    continue;
                }
                let resolved: Vec<bool> = states.iter().map(Option::is_some).collect();
                let ready = |e: &Expr| {
                    !e.any_symbol(&mut |s| {
                        kinds.state_index(s).is_some_and(|j| j == i || !resolved[j])
                    })
                };
                let found = match pass {
                    0 => direct(&known, &state_mono(i), &ready, |v| v == Via::Measured),
                    1 => direct(&known, &state_mono(i), &ready, |v| v == Via::Theta),
                    _ => direct(&known, &state_mono(i), &ready, |_| true).or(algebraic(
                        &known,
                        model.states[i],
                        &kinds,
                        &ready,
                        &resolved,
                    )?),
                };
                if let Some(m) = found {
                    states[i] = Some(m);
                    order.push(i);
                    progress = true;
                }
            }
            if !progress || pass < 2 {
                break;
            }
        }
    }

    let mut out = Vec::with_capacity(n);
    for (i, s) in states.into_iter().enumerate() {
        out.push(match s {
            Some(m) => m,
            None => StateMap {
                via: Via::None,
                expr: None,
                angle_factor: None,
                note: why_not(model, structure, reg, i, &influencing),
            },
        });
    }
    let mut coordinates_read = Vec::new();
    for m in &out {
        if let Some(e) = &m.expr {
            e.visit_symbols(&mut |s| {
                if let Some(k) = reg.z.iter().position(|z| *z == s) {
                    coordinates_read.push(k);
                }
            });
        }
    }
    coordinates_read.sort_unstable();
    coordinates_read.dedup();
    let mut theta_needed: Vec<usize> = coordinates_read
        .iter()
        .flat_map(|&k| (0..nz).filter(move |&j| !structure.phi_zero[k][j]))
        .collect();
    theta_needed.sort_unstable();
    theta_needed.dedup();
    let rows = structure.rows_to_integrate(&coordinates_read);
    Ok(Reconstruction {
        states: out,
        order,
        estimated_coordinates,
        coordinates_read,
        theta_needed,
        rows,
    })
}

/// `x_i` itself is known.
fn direct(
    known: &BTreeMap<Monomial, Vec<Known>>,
    mono: &Monomial,
    ready: &dyn Fn(&Expr) -> bool,
    accept: impl Fn(Via) -> bool,
) -> Option<StateMap> {
    known
        .get(mono)?
        .iter()
        .find(|k| accept(k.via) && ready(&k.value))
        .map(|k| StateMap {
            via: k.via,
            expr: Some(k.value.clone()),
            angle_factor: None,
            note: k.what.clone(),
        })
}

/// An algebraic route for state `x`: an angle from a sine and a cosine, a logarithm of an
/// exponential, or a quotient of a known product by states already reconstructed.
fn algebraic(
    known: &BTreeMap<Monomial, Vec<Known>>,
    x: SymId,
    kinds: &Kinds,
    ready: &dyn Fn(&Expr) -> bool,
    resolved: &[bool],
) -> Result<Option<StateMap>, SymError> {
    let usable = |m: &Monomial| {
        known
            .get(m)
            .and_then(|v| v.iter().find(|k| ready(&k.value)))
    };
    let func_of_x = |m: &Monomial, f: Func| -> Option<(Expr, Expr)> {
        match m.factors() {
            [(Atom::Func(g, args), 1)] if *g == f && args.len() == 1 => {
                crate::immersion::rewrite::direct_scale(&args[0], x, kinds)
                    .map(|a| (args[0].clone(), a))
            }
            _ => None,
        }
    };
    for (m, _) in known.iter() {
        let Some((arg, alpha)) = func_of_x(m, Func::Sin) else {
            continue;
        };
        let cos = Monomial::atom(Atom::Func(Func::Cos, vec![arg.clone()]), 1);
        if let (Some(ks), Some(kc)) = (usable(m), usable(&cos)) {
            let angle = Expr::func(Func::Atan2, vec![ks.value.clone(), kc.value.clone()])?;
            return Ok(Some(StateMap {
                via: Via::Coordinate,
                expr: Some(angle.div(&alpha)?),
                angle_factor: Some(alpha),
                note: format!("angle from sine and cosine: {}; {}", ks.what, kc.what),
            }));
        }
    }
    for (m, _) in known.iter() {
        let Some((_, alpha)) = func_of_x(m, Func::Exp) else {
            continue;
        };
        if let Some(k) = usable(m) {
            let v = Expr::func(Func::Ln, vec![k.value.clone()])?;
            return Ok(Some(StateMap {
                via: Via::Coordinate,
                expr: Some(v.div(&alpha)?),
                angle_factor: None,
                note: format!("logarithm of an exponential: {}", k.what),
            }));
        }
    }
    // x·r(x) with r a product of states already reconstructed (and constants).
    let x_mono = Monomial::atom(Atom::Sym(x), 1);
    for (m, _) in known.iter() {
        let Some(r) = m.divide(&x_mono) else { continue };
        if r.is_one() {
            continue;
        }
        let only_resolved = r.factors().iter().all(|(a, e)| match a {
            Atom::Sym(s) => *e != 0 && kinds.state_index(*s).is_some_and(|j| resolved[j]),
            _ => false,
        });
        if !only_resolved {
            continue;
        }
        if let Some(k) = usable(m) {
            return Ok(Some(StateMap {
                via: Via::Coordinate,
                expr: Some(k.value.div(&r.to_expr())?),
                angle_factor: None,
                note: format!("quotient by states already reconstructed: {}", k.what),
            }));
        }
    }
    Ok(None)
}

/// States that can influence a measurement: those that appear in an output map or in a
/// relation with a measured signal, and, transitively, those that appear in the dynamics of an
/// influencing state. (A relation among unmeasured states alone is an identity: it carries no
/// information about the trajectory.)
pub fn influencing_states(model: &Model, kinds: &Kinds) -> Vec<bool> {
    let n = model.n();
    let mut inf = vec![false; n];
    let mark = |e: &Expr, inf: &mut Vec<bool>| {
        e.visit_symbols(&mut |s| {
            if let Some(i) = kinds.state_index(s) {
                inf[i] = true;
            }
        })
    };
    for h in &model.output_maps {
        mark(h, &mut inf);
    }
    for r in model.relations.iter().filter(|r| kinds.has_signal(&r.expr)) {
        mark(&r.expr, &mut inf);
    }
    loop {
        let before = inf.clone();
        for (f, _) in model.dynamics.iter().zip(&before).filter(|(_, b)| **b) {
            mark(f, &mut inf);
        }
        if inf == before {
            return inf;
        }
    }
}

fn why_not(
    model: &Model,
    structure: &Structure,
    reg: &Regression,
    i: usize,
    influencing: &[bool],
) -> String {
    let name = model.name_of(model.states[i]);
    if !influencing[i] {
        return format!(
            "{name} is not observable from the outputs: no output (or relation with a measured \
             signal) depends on it, directly or through the dynamics of the states they depend on"
        );
    }
    let estimated = reg.theta_estimated();
    let missing: Vec<String> = (0..structure.nz)
        .filter(|&j| !structure.phi_zero[i][j] && !estimated[j])
        .map(|j| format!("theta{}", j + 1))
        .collect();
    format!(
        "x = D(xi - Phi theta) needs {} for {name}, which the regression does not determine, \
         and no estimated coordinate or output gives {name} algebraically",
        missing.join(", ")
    )
}
