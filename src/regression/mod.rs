//! The regression equation (steps S2–S3, D2–D3): `x = D(ξ − Φθ)` substituted into the
//! output maps and relations, expanded in `θ`.
//!
//! Every equation `E(x, y, u) = 0` (an output `h_j(x,u) − y_j`, or a relation) gives
//! `Y := E(Dξ, y, u)` (the `θ`-free part) and `Y = ψ G(θ)` with `ψ_m := −(coefficient of
//! the θ-monomial G_m)`; for a linear `h = Cx` this is `Y = Cξ − y`, `ψ = CΦ` (D2 with the
//! sign corrected, NOTES erratum 2). Entries of `Φ` that the structure of `W` keeps at 0 or 1
//! are substituted first, so entries of `ψ` that vanish identically never appear; columns of
//! `ψ` that are constant multiples of each other are merged (PMSM: `θ1² + θ2²`).
//! Transcendental dependence on unmeasured states makes an equation non-separable: it is
//! reported and left out when other equations remain.

pub mod coordinates;

pub use coordinates::ImpliedRelation;

use crate::expr::{Atom, Expr, Monomial, Rat, SymError, SymId, SymbolKind, SymbolTable};
use crate::immersion::rewrite::Kinds;
use crate::immersion::verify::Sampler;
use crate::immersion::Immersion;
use crate::model::Model;
use crate::observer::Structure;
use num_bigint::BigInt;
use num_integer::Integer;
use num_traits::One;
use std::collections::{BTreeMap, BTreeSet};

/// The form of the regression.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// `Y = ψθ`.
    Linear,
    /// `Y = ψ G(θ)` with `G` polynomial (over-parameterised).
    Separable,
    /// `Y = φ(t, θ)`, transcendental in `θ`.
    NonSeparable,
    /// No outputs and no relations: nothing to regress on.
    None,
}

impl Kind {
    /// The JSON name.
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Linear => "linear",
            Kind::Separable => "separable",
            Kind::NonSeparable => "non_separable",
            Kind::None => "none",
        }
    }
}

/// One scalar equation `Y = Σ_m ψ_m G_m(θ)`.
#[derive(Clone, Debug)]
pub struct Equation {
    /// Where it comes from (`output y`, `relation circle`, `implied sin(x1)^2 + cos(x1)^2 = 1`).
    pub source: String,
    /// The equation `0 = E(z, y, u)` in the coordinates of `z` (symbols `z1`, …), before
    /// `z = ξ − Φθ` is substituted.
    pub z_form: Expr,
    /// `Y`.
    pub y: Expr,
    /// `ψ`, one entry per entry of `G`.
    pub psi: Vec<Expr>,
}

/// An equation that could not be used, with the reason.
#[derive(Clone, Debug)]
pub struct Rejected {
    /// Where it comes from.
    pub source: String,
    /// Why.
    pub reason: String,
    /// `0 = E(D(ξ − Φθ), y, u)` as an expression.
    pub equation: Expr,
}

/// How an entry `θ_j` that is not itself an entry of `G` follows from those that are: each
/// listed entry `G_m = θ_j q_m + r_m`, with `q_m`, `r_m` in entries of `θ` that are in `G`,
/// so `θ_j = Σ q_m (G_m − r_m) / Σ q_m²` (least squares over the listed entries).
#[derive(Clone, Debug)]
pub struct Recovery {
    /// `j`.
    pub theta: usize,
    /// `(m, q_m, r_m)`.
    pub entries: Vec<(usize, Expr, Expr)>,
}

/// Numeric check of `Y = ψ G(θ)`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RegressionVerification {
    /// Largest absolute residual.
    pub residual: f64,
    /// Largest relative residual.
    pub relative_residual: f64,
    /// Points evaluated.
    pub points: usize,
    /// Relations that fail at some point (they must hold wherever `y = h(x,u)`).
    pub false_relations: Vec<String>,
    /// Verdict.
    pub verified: bool,
}

/// The regression equation of a design.
#[derive(Clone, Debug)]
pub struct Regression {
    /// Linear, separable or non-separable.
    pub kind: Kind,
    /// The model's symbols plus `ξ_i`, `Φ_ij`, `θ_j`.
    pub symbols: SymbolTable,
    /// `ξ_i` symbols.
    pub xi: Vec<SymId>,
    /// `Φ_ij` symbols.
    pub phi: Vec<Vec<SymId>>,
    /// `θ_j` symbols.
    pub theta: Vec<SymId>,
    /// `z_i` symbols (equations written in the coordinates of `z`).
    pub z: Vec<SymId>,
    /// `ξ_i(0)` symbols: constants of a run (homogeneous rows of nonlinear equations).
    pub xi0: Vec<SymId>,
    /// Entries of `θ` that are not an entry of `G` but follow from entries that are.
    pub recovery: Vec<Recovery>,
    /// For a homogeneous row `k` written in its initial value: the symbol `z_k(0)`, which
    /// stands for `ξ_k(0) − θ_k`.
    pub initial: Vec<Option<SymId>>,
    /// The entry of `G` that is exactly `z_k(0)`, if any.
    pub initial_in_g: Vec<Option<usize>>,
    /// The relations the coordinates imply by themselves (used unless turned off).
    pub implied: Vec<ImpliedRelation>,
    /// Implied relations not added, with the reason (a model relation says the same, or
    /// the other equations already determine what it would).
    pub implied_left_out: Vec<(String, String)>,
    /// The equations used.
    pub equations: Vec<Equation>,
    /// `G(θ)`.
    pub g: Vec<Expr>,
    /// For each `θ_j`, the index of the entry of `G` that is exactly `θ_j`.
    pub theta_in_g: Vec<Option<usize>>,
    /// Entries of `G` of the regression without structure that vanish identically.
    pub dropped: Vec<Expr>,
    /// Length of `G` without using the structure of `Φ` (the paper's count).
    pub unstructured_len: usize,
    /// Equations left out.
    pub rejected: Vec<Rejected>,
    /// Rows of `Φ` that must be integrated to evaluate `ψ`.
    pub rows_for_regression: Vec<usize>,
    /// `x = D(ξ − Φθ)`, one expression per state, with the structure of `Φ` substituted.
    pub state_in_theta: Vec<Expr>,
    /// The numeric check.
    pub verification: RegressionVerification,
}

/// Derives the regression of a design.
pub fn derive(
    model: &Model,
    im: &Immersion,
    structure: &Structure,
    opts: &crate::immersion::Options,
) -> Result<Regression, SymError> {
    let (points, seed) = (opts.points, opts.seed);
    let nz = im.nz();
    let mut symbols = model.symbols.clone();
    let xi: Vec<SymId> = (0..nz)
        .map(|i| symbols.add_fresh(&format!("xi{}", i + 1), SymbolKind::Xi(i)))
        .collect();
    let phi: Vec<Vec<SymId>> = (0..nz)
        .map(|i| {
            (0..nz)
                .map(|j| {
                    let id = symbols
                        .add_fresh(&format!("Phi{}_{}", i + 1, j + 1), SymbolKind::Phi(i, j));
                    symbols.set_latex(id, format!("\\Phi_{{{},{}}}", i + 1, j + 1));
                    id
                })
                .collect()
        })
        .collect();
    let theta: Vec<SymId> = (0..nz)
        .map(|j| symbols.add_fresh(&format!("theta{}", j + 1), SymbolKind::Theta(j)))
        .collect();
    // In LaTeX the coordinates appear only in the reconstruction maps, where they stand for
    // their estimates.
    let z: Vec<SymId> = (0..nz)
        .map(|i| {
            let id = symbols.add_fresh(&format!("z{}", i + 1), SymbolKind::Coord(i));
            symbols.set_latex(id, format!("\\hat{{z}}_{{{}}}", i + 1));
            id
        })
        .collect();
    let xi0: Vec<SymId> = (0..nz)
        .map(|i| {
            let id = symbols.add_fresh(&format!("xi{}_0", i + 1), SymbolKind::XiInitial(i));
            symbols.set_latex(id, format!("\\xi_{{{}}}(0)", i + 1));
            id
        })
        .collect();
    // Homogeneous rows of Φ: where a nonlinear equation involves them, every equation is
    // written in their initial values z_k(0) = ξ_k(0) − θ_k (one unknown each) instead of
    // ξ_k − Φθ, so that ξ(0) and θ cannot enter as two columns of ψ equal along every
    // trajectory.
    let c_mode = opts.structured_regression
        && !structure.homogeneous.is_empty()
        && model
            .output_maps
            .iter()
            .chain(model.relations.iter().map(|r| &r.expr))
            .any(|e| !e.terms().iter().all(|t| t.mono.degree() <= 1) || e.depth() > 1);
    let initial: Vec<Option<SymId>> = (0..nz)
        .map(|k| {
            (c_mode && structure.homogeneous.contains(&k)).then(|| {
                let id = symbols.add_fresh(&format!("z{}_0", k + 1), SymbolKind::InitialZ(k));
                symbols.set_latex(id, format!("z_{{{}}}(0)", k + 1));
                id
            })
        })
        .collect();
    let kinds = Kinds::new(&symbols);
    let cx = Cx {
        symbols: &symbols,
        kinds: &kinds,
        xi: &xi,
        phi: &phi,
        theta: &theta,
        z: &z,
        xi0: &xi0,
        initial: &initial,
        values: Default::default(),
    };

    // Every equation is written in the coordinates of z first, so that an output polynomial
    // in z (`Eq·sin δ` with `sin δ` a coordinate) becomes a separable equation.
    let coords = coordinates::Coordinates::new(im, &kinds, &z);
    let mut sources: Vec<(String, Expr)> = Vec::new();
    for (y, h) in model.outputs.iter().zip(&model.output_maps) {
        sources.push((
            format!("output {}", model.name_of(*y)),
            coords.to_z(&h.sub(&Expr::sym(*y)))?,
        ));
    }
    for r in &model.relations {
        sources.push((format!("relation {}", r.name), coords.to_z(&r.expr)?));
    }
    // An implied relation is added when it determines an entry of θ that the model's own
    // equations do not; the others are listed, so a linear regression stays linear.
    let implied = coords.implied_relations(&|e: &Expr| e.to_text(&symbols))?;
    let st = opts.structured_regression.then_some(structure);
    let linear_thetas = |expansions: &[(String, Expansion)]| -> BTreeSet<SymId> {
        expansions
            .iter()
            .filter_map(|(_, r)| r.as_ref().ok())
            .flat_map(|p| p.keys())
            .filter_map(|m| match m.factors() {
                [(Atom::Sym(s), 1)] => Some(*s),
                _ => None,
            })
            .collect()
    };
    let mut determined = linear_thetas(&cx.expand_all(&sources, st)?);
    let mut implied_left_out = Vec::new();
    let influencing = crate::observer::reconstruction::influencing_states(model, &kinds);
    let uninformed = |e: &Expr| {
        e.any_symbol(&mut |s| {
            z.iter().position(|zz| *zz == s).is_some_and(|k| {
                im.z[k].any_symbol(&mut |x| kinds.state_index(x).is_some_and(|i| !influencing[i]))
            })
        })
    };
    if opts.implied_relations {
        for r in &implied {
            if uninformed(&r.z_form) {
                implied_left_out.push((
                    r.origin.clone(),
                    "its coordinates depend on states that no measurement depends on".to_string(),
                ));
                continue;
            }
            if sources
                .iter()
                .any(|(_, e)| coordinates::same_equation(e, &r.z_form))
            {
                implied_left_out.push((
                    r.origin.clone(),
                    "a relation of the model says the same".to_string(),
                ));
                continue;
            }
            let source = (format!("implied {}", r.origin), r.z_form.clone());
            let new: Vec<SymId> = linear_thetas(&cx.expand_all(std::slice::from_ref(&source), st)?)
                .difference(&determined)
                .copied()
                .collect();
            if new.is_empty() {
                implied_left_out.push((
                    r.origin.clone(),
                    "not needed: the other equations already contain every entry of theta it would determine".to_string(),
                ));
            } else {
                determined.extend(new);
                sources.push(source);
            }
        }
    }

    let structured = cx.expand_all(&sources, st)?;
    let unstructured = cx.expand_all(&sources, None)?;
    let mut rejected = Vec::new();
    let mut rows: Vec<(String, Expr, BTreeMap<Monomial, Expr>)> = Vec::new();
    for ((source, res), (_, z_form)) in structured.into_iter().zip(&sources) {
        match res {
            Ok(poly) => rows.push((source, z_form.clone(), poly)),
            Err((reason, equation)) => rejected.push(Rejected {
                source,
                reason,
                equation,
            }),
        }
    }
    let full_monomials: Vec<Monomial> = unstructured
        .iter()
        .filter_map(|(_, r)| r.as_ref().ok())
        .flat_map(|p| p.keys().filter(|m| !m.is_one()).cloned())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();

    let kind;
    let mut equations = Vec::new();
    let mut g: Vec<Expr> = Vec::new();
    if sources.is_empty() {
        kind = Kind::None;
    } else if rows.is_empty() {
        kind = Kind::NonSeparable;
    } else {
        let mut monos: Vec<Monomial> = rows
            .iter()
            .flat_map(|(_, _, p)| p.keys().filter(|m| !m.is_one()).cloned())
            .collect();
        monos.sort_by_key(|m| cx.g_order(m));
        monos.dedup();
        kind = if monos.iter().all(|m| m.degree() == 1) {
            Kind::Linear
        } else {
            Kind::Separable
        };
        g = monos.iter().map(Monomial::to_expr).collect();
        for (source, z_form, poly) in &rows {
            let y = poly
                .get(&Monomial::one())
                .cloned()
                .unwrap_or_else(Expr::zero);
            let psi = monos
                .iter()
                .map(|m| poly.get(m).map_or_else(Expr::zero, Expr::neg))
                .collect();
            equations.push(Equation {
                source: source.clone(),
                z_form: z_form.clone(),
                y,
                psi,
            });
        }
        merge_proportional_columns(&mut equations, &mut g, &kinds)?;
    }
    let present: Vec<Monomial> = rows
        .iter()
        .flat_map(|(_, _, p)| p.keys().cloned())
        .collect();
    let dropped: Vec<Expr> = full_monomials
        .iter()
        .filter(|m| !present.contains(m))
        .map(Monomial::to_expr)
        .collect();
    let theta_in_g: Vec<Option<usize>> = theta
        .iter()
        .map(|t| g.iter().position(|e| e.as_symbol() == Some(*t)))
        .collect();
    let initial_in_g: Vec<Option<usize>> = initial
        .iter()
        .map(|c| c.and_then(|c| g.iter().position(|e| e.as_symbol() == Some(c))))
        .collect();
    let recovery = recover_theta(&g, &theta, &theta_in_g, &initial, &initial_in_g)?;
    let mut used_rows = Vec::new();
    for e in &equations {
        for x in std::iter::once(&e.y).chain(&e.psi) {
            x.visit_symbols(&mut |s| {
                if let SymbolKind::Phi(i, _) = symbols.kind(s) {
                    used_rows.push(i);
                }
            });
        }
    }
    used_rows.sort();
    used_rows.dedup();
    let rows_for_regression = structure.rows_to_integrate(&used_rows);
    let state_in_theta: Vec<Expr> = (0..model.n())
        .map(|i| cx.state_value(i, Some(structure)))
        .collect();
    let mut reg = Regression {
        kind,
        symbols,
        xi,
        phi,
        theta,
        z,
        xi0,
        recovery,
        initial,
        initial_in_g,
        implied,
        implied_left_out,
        equations,
        g,
        theta_in_g,
        dropped,
        unstructured_len: full_monomials.len(),
        rejected,
        rows_for_regression,
        state_in_theta,
        verification: RegressionVerification {
            residual: 0.0,
            relative_residual: 0.0,
            points: 0,
            false_relations: Vec::new(),
            verified: false,
        },
    };
    reg.verification = verify(model, im, structure, &reg, points, seed);
    Ok(reg)
}

type Expansion = Result<BTreeMap<Monomial, Expr>, (String, Expr)>;

struct Cx<'a> {
    symbols: &'a SymbolTable,
    kinds: &'a Kinds,
    xi: &'a [SymId],
    phi: &'a [Vec<SymId>],
    theta: &'a [SymId],
    z: &'a [SymId],
    xi0: &'a [SymId],
    initial: &'a [Option<SymId>],
    /// `z_i = ξ_i − Φ_i θ` without and with the structure of Φ.
    values: [std::cell::OnceCell<Vec<Expr>>; 2],
}

impl Cx<'_> {
    /// The unknowns: `θ_j` and `z_k(0)`.
    fn is_theta(&self, s: SymId) -> bool {
        matches!(
            self.symbols.kind(s),
            SymbolKind::Theta(_) | SymbolKind::InitialZ(_)
        )
    }

    /// `x_i = ξ_i − Σ_j Φ_ij θ_j`, with structurally constant entries of `Φ` substituted.
    /// `Φ_ij` with what the structure knows: `None` when it is identically 0, a constant, or
    /// in a rotation block `(a, b)`, `Φ_bb = Φ_aa` and `Φ_ba = −Φ_ab`.
    fn phi_entry(&self, i: usize, j: usize, structure: Option<&Structure>) -> Option<Expr> {
        let rotation = structure.and_then(|s| s.rotation_of(i));
        Some(
            match (structure.and_then(|s| s.phi_constant(i, j)), rotation) {
                (Some(0.0), _) => return None,
                (Some(_), _) => Expr::one(),
                (None, Some((a, b))) if i == b && j == b => Expr::sym(self.phi[a][a]),
                (None, Some((a, b))) if i == b && j == a => Expr::sym(self.phi[a][b]).neg(),
                (None, _) => Expr::sym(self.phi[i][j]),
            },
        )
    }

    /// `z_i = ξ_i − Σ_j Φ_ij θ_j`, with what the structure knows of `Φ` substituted. A
    /// homogeneous row written in its initial value has `ξ_k − Φ_kθ = Σ_l Φ_kl z_l(0)`, and
    /// elsewhere `θ_k = ξ_k(0) − z_k(0)`.
    fn state_value(&self, i: usize, structure: Option<&Structure>) -> Expr {
        let unknown = |j: usize| Monomial::atom(Atom::Sym(self.theta[j]), 1);
        let known_xi0 = |k: usize| Monomial::atom(Atom::Sym(self.xi0[k]), 1);
        let structure_used = structure.is_some();
        let c = |k: usize| {
            if structure_used {
                self.initial[k]
            } else {
                None
            }
        };
        if let Some(ck) = c(i) {
            let _ = ck;
            let mut e = Expr::zero();
            for j in 0..self.xi.len() {
                if let (Some(p), Some(cj)) = (self.phi_entry(i, j, structure), c(j)) {
                    e = e.add(&p.mul_term(&Rat::one(), &Monomial::atom(Atom::Sym(cj), 1)));
                }
            }
            return e;
        }
        // Collected and added once: adding term by term would be quadratic in n_z.
        let mut parts = vec![Expr::sym(self.xi[i])];
        for j in 0..self.xi.len() {
            let Some(phi_ij) = self.phi_entry(i, j, structure) else {
                continue;
            };
            match c(j) {
                // −Φ_ij θ_j = −Φ_ij ξ_j(0) + Φ_ij z_j(0)
                Some(cj) => {
                    parts.push(phi_ij.mul_term(&Rat::int(-1), &known_xi0(j)));
                    parts.push(phi_ij.mul_term(&Rat::one(), &Monomial::atom(Atom::Sym(cj), 1)));
                }
                None => parts.push(phi_ij.mul_term(&Rat::int(-1), &unknown(j))),
            }
        }
        Expr::from_terms(
            parts
                .iter()
                .flat_map(|p| p.terms().iter().cloned())
                .collect(),
        )
    }

    fn expand_all(
        &self,
        sources: &[(String, Expr)],
        structure: Option<&Structure>,
    ) -> Result<Vec<(String, Expansion)>, SymError> {
        // The values depend only on whether the structure is used: computed once each.
        let values = self.values[usize::from(structure.is_some())].get_or_init(|| {
            (0..self.xi.len())
                .map(|i| self.state_value(i, structure))
                .collect()
        });
        let mut out = Vec::new();
        // z_i := ξ_i − Σ_j Φ_ij θ_j; states left in x (inside functions, negative powers)
        // get the same value, and make the equation non-separable.
        let rotations: Vec<(SymId, SymId)> = structure
            .map(|s| {
                s.rotations
                    .iter()
                    .map(|&(a, b)| (self.phi[a][a], self.phi[a][b]))
                    .collect()
            })
            .unwrap_or_default();
        for (name, e) in sources {
            let sub = e.substitute(&mut |s| {
                self.kinds
                    .state_index(s)
                    .or_else(|| self.z.iter().position(|z| *z == s))
                    .map(|i| values[i].clone())
            })?;
            let sub = reduce_rotations(&sub, &rotations)?;
            out.push((name.clone(), self.split(e, sub)));
        }
        Ok(out)
    }

    /// Groups an expanded equation by θ-monomial, or explains why it is not separable.
    fn split(&self, original: &Expr, e: Expr) -> Expansion {
        for t in e.terms() {
            for (a, p) in t.mono.factors() {
                let inside = match a {
                    Atom::Sym(s) => self.is_theta(*s) && *p < 0,
                    _ => a.any_symbol(&mut |s| self.is_theta(s)),
                };
                if inside {
                    return Err((self.why_not_separable(original), e));
                }
            }
        }
        let e = clear_denominators(&e, self.symbols);
        let mut groups: BTreeMap<Monomial, Vec<crate::expr::Term>> = BTreeMap::new();
        for t in e.terms() {
            let (th, rest) = t
                .mono
                .split(|a| matches!(a, Atom::Sym(s) if self.is_theta(*s)));
            groups.entry(th).or_default().push(crate::expr::Term {
                mono: rest,
                coeff: t.coeff.clone(),
            });
        }
        Ok(groups
            .into_iter()
            .map(|(m, ts)| (m, Expr::from_terms(ts)))
            .collect())
    }

    fn why_not_separable(&self, original: &Expr) -> String {
        let syms = self.symbols;
        for t in original.terms() {
            for (a, p) in t.mono.factors() {
                if !self.kinds.atom_has_state(a) {
                    continue;
                }
                let text = Monomial::atom(a.clone(), 1).to_expr().to_text(syms);
                match a {
                    Atom::Func(..) => return format!("`{text}` is transcendental in unmeasured states, so θ enters non-polynomially; a relation free of it (e.g. from cos² + sin² = 1) gives a separable equation"),
                    Atom::Sum(_) => return format!("`{text}` divides by unmeasured states; multiply the equation out or add a polynomial relation"),
                    Atom::Sym(_) if *p < 0 => return format!("`{text}` appears with a negative power; multiply the equation out or add a polynomial relation"),
                    _ => {}
                }
            }
        }
        "θ enters non-polynomially".into()
    }

    /// The paper's order of `G`: by degree, pure powers first, then lexicographic in the
    /// indices (`θ1, …, θ4, θ1², …, θ4², θ1θ2, θ1θ3, …`).
    fn g_order(&self, m: &Monomial) -> (u32, usize, Vec<usize>) {
        let mut idx = Vec::new();
        for (a, p) in m.factors() {
            if let Atom::Sym(s) = a {
                if let SymbolKind::Theta(j) | SymbolKind::InitialZ(j) = self.symbols.kind(*s) {
                    for _ in 0..*p {
                        idx.push(j);
                    }
                }
            }
        }
        (m.degree(), m.factors().len(), idx)
    }
}

/// Entries of `θ` that are not entries of `G` but enter an entry of degree 1 with the
/// other `θ`s in it estimated directly (SMIB: `θ3` only in `θ3θ4`, `θ3θ5`).
fn recover_theta(
    g: &[Expr],
    theta: &[SymId],
    theta_in_g: &[Option<usize>],
    initial: &[Option<SymId>],
    initial_in_g: &[Option<usize>],
) -> Result<Vec<Recovery>, SymError> {
    let direct = |s: SymId| {
        theta
            .iter()
            .position(|t| *t == s)
            .is_some_and(|j| theta_in_g[j].is_some())
            || initial
                .iter()
                .position(|c| *c == Some(s))
                .is_some_and(|k| initial_in_g[k].is_some())
    };
    let unknown = |s: &SymId| theta.contains(s) || initial.contains(&Some(*s));
    let mut out = Vec::new();
    for (j, &tj) in theta.iter().enumerate() {
        if theta_in_g[j].is_some() || initial[j].is_some() {
            continue;
        }
        let mut entries = Vec::new();
        'entries: for (m, gm) in g.iter().enumerate() {
            let (mut q, mut r) = (Expr::zero(), Expr::zero());
            for t in gm.terms() {
                let mut power = 0;
                for (a, p) in t.mono.factors() {
                    match a {
                        Atom::Sym(s) if *s == tj => power = *p,
                        Atom::Sym(s) if unknown(s) && !direct(*s) => continue 'entries,
                        _ => {}
                    }
                }
                match power {
                    0 => r = r.add(&Expr::term(t.coeff.clone(), t.mono.clone())),
                    1 => {
                        let rest = t
                            .mono
                            .divide(&Monomial::atom(Atom::Sym(tj), 1))
                            .unwrap_or_else(Monomial::one);
                        q = q.add(&Expr::term(t.coeff.clone(), rest));
                    }
                    _ => continue 'entries,
                }
            }
            if !q.is_zero() {
                entries.push((m, q, r));
            }
        }
        if !entries.is_empty() {
            out.push(Recovery { theta: j, entries });
        }
    }
    Ok(out)
}

impl Regression {
    /// At a point `(Φ, ξ, θ)` of a check: sets `ξ_k(0)` and `z_k(0) = ξ_k(0) − θ_k` of the rows
    /// written in their initial values, from `ξ_S = Φ_SS ξ_S(0)` (which holds along every
    /// trajectory). `false` when `Φ_SS` is singular there (the point is skipped).
    pub(crate) fn set_initial_values(
        &self,
        phi: &[Vec<f64>],
        xi: &[f64],
        theta: &[f64],
        values: &mut [f64],
    ) -> bool {
        let hs: Vec<usize> = (0..self.initial.len())
            .filter(|&k| self.initial[k].is_some())
            .collect();
        if hs.is_empty() {
            return true;
        }
        let a = hs
            .iter()
            .map(|&i| hs.iter().map(|&k| phi[i][k]).collect())
            .collect();
        let Some(x0) = solve(a, hs.iter().map(|&i| xi[i]).collect()) else {
            return false;
        };
        for (&k, v) in hs.iter().zip(x0) {
            values[self.xi0[k].index()] = v;
            if let Some(c) = self.initial[k] {
                values[c.index()] = v - theta[k];
            }
        }
        true
    }

    /// Entries of `θ` the regression determines: entries of `G`, or recovered from them.
    pub fn theta_estimated(&self) -> Vec<bool> {
        (0..self.theta.len())
            .map(|j| {
                self.theta_in_g[j].is_some()
                    || self.initial_in_g[j].is_some()
                    || self.recovery.iter().any(|r| r.theta == j)
            })
            .collect()
    }
}

/// Solves `a x = b` by Gaussian elimination with partial pivoting; `None` when singular.
fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-12 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        let (top, bottom) = a.split_at_mut(c + 1);
        let pivot = &top[c];
        for (r, row) in bottom.iter_mut().enumerate() {
            let f = row[c] / pivot[c];
            for (x, p) in row[c..].iter_mut().zip(&pivot[c..]) {
                *x -= f * p;
            }
            b[c + 1 + r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    Some(x)
}

/// Reduces `S² → 1 − C²` for every rotation block `(C, S)` of `Φ`, until no term holds `S`
/// to a power above 1 (a normal form, so equal columns of `ψ` compare equal).
fn reduce_rotations(e: &Expr, rotations: &[(SymId, SymId)]) -> Result<Expr, SymError> {
    let mut e = e.clone();
    for &(c, s) in rotations {
        let one_minus_c2 = Expr::one().sub(&Expr::sym(c).pow(2)?);
        loop {
            let mut out = Expr::zero();
            let mut changed = false;
            for t in e.terms() {
                let p = t
                    .mono
                    .factors()
                    .iter()
                    .find(|(a, _)| *a == Atom::Sym(s))
                    .map_or(0, |f| f.1);
                if p >= 2 {
                    let rest = t
                        .mono
                        .divide(&Monomial::atom(Atom::Sym(s), 2))
                        .unwrap_or_else(Monomial::one);
                    out = out.add(&one_minus_c2.mul_term(&t.coeff, &rest));
                    changed = true;
                } else {
                    out = out.add(&Expr::term(t.coeff.clone(), t.mono.clone()));
                }
            }
            e = out;
            if !changed {
                break;
            }
        }
    }
    Ok(e)
}

/// Multiplies an equation by the parameter powers and the integer that clear its
/// denominators (maglev: `× k`), so the printed equation looks like one written by hand.
fn clear_denominators(e: &Expr, symbols: &SymbolTable) -> Expr {
    let mut min_exp: BTreeMap<SymId, i32> = BTreeMap::new();
    let mut lcm = BigInt::one();
    for t in e.terms() {
        lcm = lcm.lcm(&t.coeff.denom());
    }
    let mut params = std::collections::BTreeSet::new();
    for t in e.terms() {
        for (a, _) in t.mono.factors() {
            if let Atom::Sym(s) = a {
                if matches!(symbols.kind(*s), SymbolKind::Parameter(_)) {
                    params.insert(*s);
                }
            }
        }
    }
    for s in &params {
        let m = e
            .terms()
            .iter()
            .map(|t| {
                t.mono
                    .factors()
                    .iter()
                    .find(|(a, _)| *a == Atom::Sym(*s))
                    .map_or(0, |f| f.1)
            })
            .min()
            .unwrap_or(0);
        if m < 0 {
            min_exp.insert(*s, m);
        }
    }
    let factors: Vec<(Atom, i32)> = min_exp
        .into_iter()
        .map(|(s, m)| (Atom::Sym(s), -m))
        .collect();
    e.mul_term(&Rat::from_integer(lcm), &Monomial::from_factors(factors))
}

/// Merges columns of `ψ` that are constant multiples of an earlier column.
fn merge_proportional_columns(
    eqs: &mut [Equation],
    g: &mut Vec<Expr>,
    kinds: &Kinds,
) -> Result<(), SymError> {
    let mut a = 0;
    while a < g.len() {
        let mut b = a + 1;
        while b < g.len() {
            if let Some(k) = proportional(eqs, a, b, kinds)? {
                g[a] = g[a].add(&g[b].mul(&k)?);
                g.remove(b);
                for e in eqs.iter_mut() {
                    e.psi.remove(b);
                }
            } else {
                b += 1;
            }
        }
        a += 1;
    }
    Ok(())
}

/// `Some(κ)` when column `b` = κ · column `a` for a constant κ in every equation.
fn proportional(
    eqs: &[Equation],
    a: usize,
    b: usize,
    kinds: &Kinds,
) -> Result<Option<Expr>, SymError> {
    let mut ratio: Option<Expr> = None;
    for e in eqs {
        let (pa, pb) = (&e.psi[a], &e.psi[b]);
        if pa.is_zero() != pb.is_zero() {
            return Ok(None);
        }
        if pa.is_zero() {
            continue;
        }
        let k = match &ratio {
            Some(k) => k.clone(),
            None => {
                // Only single-term columns give a reliable ratio without polynomial division.
                let ([ta], [tb]) = (pa.terms(), pb.terms()) else {
                    if pa == pb {
                        ratio = Some(Expr::one());
                        continue;
                    }
                    return Ok(None);
                };
                let k = Expr::term(&tb.coeff / &ta.coeff, tb.mono.mul(&ta.mono.inverse()));
                if kinds.has_signal(&k) || kinds.has_state(&k) {
                    return Ok(None);
                }
                ratio = Some(k.clone());
                k
            }
        };
        if &pa.mul(&k)? != pb {
            return Ok(None);
        }
    }
    Ok(ratio.filter(|k| !k.is_zero()))
}

/// Checks `Y = ψ G(θ)` at random points: random `x, u` with `y = h(x,u)`, random `θ` and
/// `Φ` (with its structural zeros and ones), and `ξ := z + Φθ`.
fn verify(
    model: &Model,
    im: &Immersion,
    structure: &Structure,
    reg: &Regression,
    points: usize,
    seed: u64,
) -> RegressionVerification {
    let nz = im.nz();
    let mut sampler = Sampler::new(model, seed ^ 0x5eed);
    let mut values = vec![f64::NAN; reg.symbols.len()];
    let (mut residual, mut relative, mut accepted, mut attempts) = (0.0f64, 0.0f64, 0usize, 0usize);
    let mut false_relations = Vec::new();
    while accepted < points && attempts < points * 50 {
        attempts += 1;
        sampler.draw(&mut values);
        let z: Vec<f64> = im.z.iter().map(|e| e.eval(&values)).collect();
        if z.iter().any(|v| !v.is_finite()) {
            continue;
        }
        let mut theta = vec![0.0; nz];
        for (j, t) in reg.theta.iter().enumerate() {
            theta[j] = sampler.uniform(-1.0, 1.0);
            values[t.index()] = theta[j];
        }
        let mut phi = vec![vec![0.0; nz]; nz];
        for (i, row) in phi.iter_mut().enumerate() {
            for (j, p) in row.iter_mut().enumerate() {
                *p = structure
                    .phi_constant(i, j)
                    .unwrap_or_else(|| sampler.uniform(-1.0, 1.0));
            }
        }
        // A rotation block of Φ is a rotation along every trajectory.
        for &(a, b) in &structure.rotations {
            let angle = sampler.uniform(-3.0, 3.0);
            phi[a][a] = angle.cos();
            phi[a][b] = angle.sin();
            phi[b][a] = -angle.sin();
            phi[b][b] = angle.cos();
        }
        let mut xi = vec![0.0; nz];
        for i in 0..nz {
            xi[i] = z[i];
            for j in 0..nz {
                values[reg.phi[i][j].index()] = phi[i][j];
                xi[i] += phi[i][j] * theta[j];
            }
            values[reg.xi[i].index()] = xi[i];
        }
        if !reg.set_initial_values(&phi, &xi, &theta, &mut values) {
            continue;
        }
        for r in &model.relations {
            let v = r.expr.eval(&values);
            if v.is_finite()
                && v.abs() > 1e-8 * (1.0 + z.iter().map(|x| x.abs()).fold(0.0, f64::max))
                && !false_relations.contains(&r.name)
            {
                false_relations.push(r.name.clone());
            }
        }
        let mut ok = true;
        let mut worst = (0.0f64, 0.0f64);
        for e in &reg.equations {
            let y = e.y.eval(&values);
            let mut rhs = 0.0;
            let mut scale = y.abs();
            for (p, gm) in e.psi.iter().zip(&reg.g) {
                let v = p.eval(&values) * gm.eval(&values);
                rhs += v;
                scale += v.abs();
            }
            if !y.is_finite() || !rhs.is_finite() {
                ok = false;
                break;
            }
            let abs = (y - rhs).abs();
            worst = (worst.0.max(abs), worst.1.max(abs / scale.max(1e-300)));
        }
        if !ok {
            continue;
        }
        accepted += 1;
        residual = residual.max(worst.0);
        relative = relative.max(worst.1);
    }
    let verified = accepted > 0 && relative <= 1e-9 && false_relations.is_empty();
    RegressionVerification {
        residual,
        relative_residual: relative,
        points: accepted,
        false_relations,
        verified,
    }
}
