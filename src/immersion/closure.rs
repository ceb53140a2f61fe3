//! The closure algorithm: coordinates are added for every nonlinear monomial until the
//! derivative of each is affine in the coordinates with measured coefficients.

use super::rewrite::{Kinds, Rewriter};
use super::verify::{verify_immersion, Verification};
use super::{Coordinate, Immersion, Origin};
use crate::expr::{Atom, Expr, Monomial, SymError};
use crate::model::Model;
use crate::verify::{verify_along_flow, FlowVerification};
use std::collections::BTreeMap;

/// Bounds of the search.
#[derive(Clone, Debug)]
pub struct Options {
    /// Most extra coordinates `ℓ`.
    pub max_extra: usize,
    /// Highest total degree of a coordinate's monomial.
    pub max_degree: u32,
    /// Use the model's `[proposed] phi` as the first coordinates.
    pub use_proposed: bool,
    /// Random points for the numeric verification.
    pub points: usize,
    /// Seed of the random points.
    pub seed: u64,
    /// Use the structure of Φ in the regression (drop identically zero entries). Off, the
    /// regression is the paper's unstructured one (maglev: 14 entries).
    pub structured_regression: bool,
    /// Add the relations the coordinates imply by themselves (`sin² + cos² = 1`, ...) to the
    /// regression.
    pub implied_relations: bool,
    /// Most terms one expression may have while designing (default
    /// [`crate::expr::limits::DEFAULT_MAX_TERMS`]).
    pub max_terms: usize,
    /// Move the linear terms `c·y` of a state measured directly (`y = a·x_i`) from `L` into
    /// `W` as `(c/a)·x_i`, as the paper writes them (Remark 4), the default. Off, they stay in
    /// `L`: an output injection, `W − K C` and `L + K y` with `C z = y`, which changes `W`
    /// (for a constant `W`, its eigenvalues) and keeps `ż = W z + L` exact on `y = h(x)`.
    pub measured_in_w: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            max_extra: 16,
            max_degree: 8,
            use_proposed: true,
            points: 64,
            seed: 1,
            structured_regression: true,
            implied_relations: true,
            max_terms: crate::expr::limits::DEFAULT_MAX_TERMS,
            measured_in_w: true,
        }
    }
}

/// Why no immersion was found within the bounds.
#[derive(Clone, Debug)]
pub struct NotClosed {
    /// One sentence for a person.
    pub reason: String,
    /// What to try.
    pub help: String,
    /// The chain of terms that led there, first to last, each with where it appeared.
    pub chain: Vec<(String, String)>,
}

/// Failure of [`immerse`].
#[derive(Clone, Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImmersionError {
    /// No closure within the bounds.
    #[error("no immersion found: {}", .0.reason)]
    NotClosed(NotClosed),
    /// The symbolic core hit a limit.
    #[error("{0}")]
    Symbolic(#[from] SymError),
    /// The symbolic verification and the independent check along the flow disagree: one
    /// of them (or the code they share with the search) is wrong, and the result is not
    /// trusted either way.
    #[error(
        "the two verifications of the {what} disagree: {symbolic}; independently: {independent}"
    )]
    VerifiersDisagree {
        /// What was verified (`immersion`, `regression`).
        what: &'static str,
        /// The symbolic verdict, in words.
        symbolic: String,
        /// The independent verdict, in words (with the worst row).
        independent: String,
    },
    /// The `[proposed]` coordinates are unusable.
    #[error("proposed coordinate phi{index}: {message}")]
    BadProposed {
        /// 1-based index in `phi`.
        index: usize,
        /// What is wrong.
        message: String,
    },
}

struct Search<'a> {
    model: &'a Model,
    kinds: &'a Kinds,
    opts: &'a Options,
    coords: Vec<Coordinate>,
    /// Sparse rows of W: column ↦ entry.
    w: Vec<BTreeMap<usize, Expr>>,
    l: Vec<Expr>,
}

/// Finds and verifies an immersion of `model`.
pub fn immerse(model: &Model, opts: &Options) -> Result<Immersion, ImmersionError> {
    let rewriter = Rewriter::from_outputs(&model.symbols, &model.outputs, &model.output_maps)?;
    let kinds = &rewriter.kinds;
    let n = model.n();
    let mut field = Vec::with_capacity(n);
    for f in &model.dynamics {
        field.push(rewriter.rewrite(f)?);
    }
    let mut s = Search {
        model,
        kinds,
        opts,
        coords: Vec::new(),
        w: vec![BTreeMap::new(); n],
        l: vec![Expr::zero(); n],
    };
    if opts.use_proposed {
        if let Some(p) = &model.proposed {
            for (k, phi) in p.phi.iter().enumerate() {
                s.add_proposed(k, phi)?;
            }
        }
    }
    for (row, f) in field.iter().enumerate() {
        s.place(row, f)?;
    }
    // Coordinates may be appended while processing; iterate by index.
    let mut k = 0;
    while k < s.coords.len() {
        let row = n + k;
        let c = &s.coords[k];
        let d = c.monomial.to_expr().lie_derivative(&model.states, &field)?;
        let d = rewriter.rewrite(&d.mul(&c.scale)?)?;
        while s.w.len() <= row {
            s.w.push(BTreeMap::new());
            s.l.push(Expr::zero());
        }
        s.place(row, &d)?;
        k += 1;
    }
    let nz = n + s.coords.len();
    if opts.measured_in_w {
        prefer_measured_states(&rewriter, &mut s.w, &mut s.l)?;
    }
    let mut w = vec![vec![Expr::zero(); nz]; nz];
    for (i, row) in s.w.iter().enumerate() {
        for (j, e) in row {
            w[i][*j] = e.clone();
        }
    }
    let mut z: Vec<Expr> = model.states.iter().map(|x| Expr::sym(*x)).collect();
    z.extend(s.coords.iter().map(|c| c.expr.clone()));
    let verification: Verification = verify_immersion(model, &z, &w, &s.l, opts.points, opts.seed)?;
    let independent = verify_along_flow(model, &z, &w, &s.l, opts.points, opts.seed);
    agree(model, &z, &verification, &independent)?;
    Ok(Immersion {
        n,
        phi: s.coords,
        w,
        l: s.l,
        z,
        rewriter,
        verification,
        independent,
    })
}

/// Fails when the symbolic and the independent verdicts differ.
pub fn agree(
    model: &Model,
    z: &[Expr],
    symbolic: &Verification,
    independent: &FlowVerification,
) -> Result<(), ImmersionError> {
    if symbolic.verified == independent.verified {
        return Ok(());
    }
    let names = |r: usize| {
        z.get(r)
            .map_or_else(String::new, |e| e.to_text(&model.symbols))
    };
    Err(ImmersionError::VerifiersDisagree {
        what: "immersion",
        symbolic: if symbolic.verified {
            format!(
                "symbolic yes (max relative residual {:.1e})",
                symbolic.relative_residual
            )
        } else {
            format!(
                "symbolic NO (failed rows {:?})",
                symbolic
                    .failed_rows
                    .iter()
                    .map(|r| r + 1)
                    .collect::<Vec<_>>()
            )
        },
        independent: independent.summary(&names),
    })
}

impl Search<'_> {
    fn add_proposed(&mut self, k: usize, phi: &Expr) -> Result<(), ImmersionError> {
        let bad = |message: String| ImmersionError::BadProposed {
            index: k + 1,
            message,
        };
        let parts = self.kinds.decompose(phi);
        let [(mono, scale)] = parts.as_slice() else {
            return Err(bad(format!(
                "`{}` is not a constant multiple of one monomial in the states",
                phi.to_text(&self.model.symbols)
            )));
        };
        if mono.is_one() || self.kinds.single_state(mono).is_some() {
            return Err(bad(
                "a state (or a constant) is not an extra coordinate".into()
            ));
        }
        if self.kinds.has_signal(scale) || self.kinds.has_state(scale) {
            return Err(bad("the scale must be a constant".into()));
        }
        if self.find(mono).is_some() {
            return Err(bad("it repeats an earlier coordinate".into()));
        }
        self.coords.push(Coordinate {
            monomial: mono.clone(),
            scale: scale.clone(),
            expr: phi.clone(),
            origin: Origin::Proposed(k),
        });
        Ok(())
    }

    fn find(&self, m: &Monomial) -> Option<usize> {
        self.coords.iter().position(|c| &c.monomial == m)
    }

    /// Places `expr` (the derivative of row `row`) into W and L, adding coordinates for the
    /// monomials not yet covered.
    fn place(&mut self, row: usize, expr: &Expr) -> Result<(), ImmersionError> {
        let n = self.model.n();
        for (mono, coeff) in self.kinds.decompose(expr) {
            let col = if mono.is_one() {
                self.l[row] = self.l[row].add(&coeff);
                continue;
            } else if let Some(i) = self.kinds.single_state(&mono) {
                i
            } else if let Some(k) = self.find(&mono) {
                let c = coeff.div(&self.coords[k].scale)?;
                add_entry(&mut self.w[row], n + k, &c);
                continue;
            } else {
                self.admit(row, &mono)?;
                n + self.coords.len() - 1
            };
            add_entry(&mut self.w[row], col, &coeff);
        }
        Ok(())
    }

    /// Checks a new monomial against the bounds and adds it as a coordinate.
    fn admit(&mut self, row: usize, mono: &Monomial) -> Result<(), ImmersionError> {
        let syms = &self.model.symbols;
        let text = mono.to_expr().to_text(syms);
        let fail = |this: &Self, reason: String, help: String| {
            let mut chain = this.chain(row);
            chain.push((
                text.clone(),
                format!("appears in d/dt of {}", this.row_name(row)),
            ));
            ImmersionError::NotClosed(NotClosed {
                reason,
                help,
                chain,
            })
        };
        for (a, _) in mono.factors() {
            if self.kinds.atom_has_signal(a) {
                let atom = Monomial::atom(a.clone(), 1).to_expr().to_text(syms);
                return Err(fail(
                    self,
                    format!("`{atom}` mixes measured signals with unmeasured states, so its derivative would need the derivative of a measured signal"),
                    "rewrite the model so that functions take either states or measured signals".into(),
                ));
            }
        }
        if let Some((a, _)) = mono
            .factors()
            .iter()
            .find(|(a, e)| matches!(a, Atom::Sym(_)) && *e < 0)
        {
            let atom = Monomial::atom(a.clone(), 1).to_expr().to_text(syms);
            if self.coords.len() >= self.opts.max_extra || mono.degree() > self.opts.max_degree {
                return Err(fail(
                    self,
                    format!("{atom} is not measured and `{text}` is not polynomial in it; the coordinates generated from it do not close"),
                    format!("measure {atom}, or rewrite the model so that it appears polynomially"),
                ));
            }
        }
        if mono.degree() > self.opts.max_degree {
            return Err(fail(
                self,
                format!("the term `{text}` has degree {}, above the bound of {}; the chain of derivatives keeps raising the degree", mono.degree(), self.opts.max_degree),
                "the model may not be immersible by monomials; raise the degree limit (max_degree) to search further".into(),
            ));
        }
        if self.coords.len() >= self.opts.max_extra {
            return Err(fail(
                self,
                format!(
                    "more than {} extra coordinates are needed; each derivative brings a new term",
                    self.opts.max_extra
                ),
                "the model may not be immersible by monomials; raise the limit on extra coordinates (max_extra) to search further"
                    .into(),
            ));
        }
        self.coords.push(Coordinate {
            monomial: mono.clone(),
            scale: Expr::one(),
            expr: mono.to_expr(),
            origin: Origin::Term { row },
        });
        Ok(())
    }

    fn row_name(&self, row: usize) -> String {
        let n = self.model.n();
        if row < n {
            self.model.name_of(self.model.states[row]).to_string()
        } else {
            format!(
                "({})",
                self.coords[row - n].expr.to_text(&self.model.symbols)
            )
        }
    }

    /// The chain of coordinates that led to row `row`.
    fn chain(&self, mut row: usize) -> Vec<(String, String)> {
        let n = self.model.n();
        let mut out = Vec::new();
        while row >= n {
            let c = &self.coords[row - n];
            let text = c.expr.to_text(&self.model.symbols);
            match c.origin {
                Origin::Proposed(k) => {
                    out.push((text, format!("proposed phi{}", k + 1)));
                    break;
                }
                Origin::Term { row: parent } => {
                    out.push((
                        text,
                        format!("appears in d/dt of {}", self.row_name(parent)),
                    ));
                    row = parent;
                }
            }
        }
        out.reverse();
        out
    }
}

fn add_entry(row: &mut BTreeMap<usize, Expr>, col: usize, c: &Expr) {
    let e = row.entry(col).or_insert_with(Expr::zero);
    *e = e.add(c);
    if e.is_zero() {
        row.remove(&col);
    }
}

/// A state measured directly (`y = a·x_i`) is a coordinate like any other: linear terms
/// `c·y` with a constant `c` go to `W` as `(c/a)·x_i` instead of into `L`, as the paper
/// writes them (Remark 4: `ẋ2 = −x1`, not `−y`).
fn prefer_measured_states(
    rw: &Rewriter,
    w: &mut [BTreeMap<usize, Expr>],
    l: &mut [Expr],
) -> Result<(), SymError> {
    for sub in &rw.substitutions {
        let (Some(scale), Some(i)) = (&sub.direct_scale, rw.kinds.state_index(sub.state)) else {
            continue;
        };
        let y = match sub.value.terms() {
            [t] => t.mono.factors().iter().find_map(|(a, _)| match a {
                Atom::Sym(s) if rw.kinds.is_signal(*s) => Some(*s),
                _ => None,
            }),
            _ => None,
        };
        let Some(y) = y else { continue };
        for (row, entry) in l.iter_mut().enumerate() {
            let mut moved = Expr::zero();
            for t in entry.terms() {
                let (ys, rest) = t.mono.split(|a| *a == Atom::Sym(y));
                let constant = rest
                    .factors()
                    .iter()
                    .all(|(a, _)| !rw.kinds.atom_has_signal(a));
                if ys == Monomial::atom(Atom::Sym(y), 1) && constant {
                    moved = moved.add(&Expr::term(t.coeff.clone(), rest));
                }
            }
            if moved.is_zero() {
                continue;
            }
            *entry = entry.sub(&moved.mul(&Expr::sym(y))?);
            add_entry(&mut w[row], i, &moved.div(scale)?);
        }
    }
    Ok(())
}
