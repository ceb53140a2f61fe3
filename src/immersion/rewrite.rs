//! Rewriting with what the outputs measure.
//!
//! Each output equation `h_j(x,u) − y_j = 0` becomes a rule. When it singles out one state
//! linearly (`y = x1`, `y = x1 + x2`), the state is substituted everywhere, inside functions
//! and denominators too. Otherwise its leading monomial (transcendental atoms first, then
//! total degree) is rewritten in terms of the rest: maglev's `y = (1 − x2) x1 / k` gives
//! `x1·x2 → x1 − k·y`, PMSM's `y1 = (x1 + λm cos(np x3))/L` gives
//! `cos(np x3) → (L y1 − x1)/λm`. This is one step of a Gröbner-style reduction with a
//! monomial order, so repeated rewriting terminates; a step limit guards it anyway.

use crate::expr::{Atom, Expr, Monomial, SymError, SymId, SymbolKind, SymbolTable, Term};
use std::collections::BTreeMap;

/// Rewriting steps allowed for one expression.
pub const REWRITE_STEP_LIMIT: usize = 10_000;

/// Which symbols are unmeasured states and which are time-varying signals.
#[derive(Clone, Debug)]
pub struct Kinds {
    state: Vec<bool>,
    signal: Vec<bool>,
    state_index: Vec<Option<usize>>,
}

impl Kinds {
    /// Classifies every symbol of a table.
    pub fn new(symbols: &SymbolTable) -> Self {
        let n = symbols.len();
        let mut k = Kinds {
            state: vec![false; n],
            signal: vec![false; n],
            state_index: vec![None; n],
        };
        for i in 0..n {
            let id = SymId(i as u32);
            match symbols.kind(id) {
                SymbolKind::State(j) => {
                    k.state[i] = true;
                    k.state_index[i] = Some(j);
                }
                kind => k.signal[i] = kind.is_signal(),
            }
        }
        k
    }

    /// True for an unmeasured-state symbol.
    pub fn is_state(&self, s: SymId) -> bool {
        self.state.get(s.index()).copied().unwrap_or(false)
    }

    /// The state's index in the model, for a state symbol.
    pub fn state_index(&self, s: SymId) -> Option<usize> {
        self.state_index.get(s.index()).copied().flatten()
    }

    /// True for a signal (input, output, observer quantity).
    pub fn is_signal(&self, s: SymId) -> bool {
        self.signal.get(s.index()).copied().unwrap_or(false)
    }

    /// True when the atom depends on an unmeasured state.
    pub fn atom_has_state(&self, a: &Atom) -> bool {
        a.any_symbol(&mut |s| self.is_state(s))
    }

    /// True when the atom depends on a signal.
    pub fn atom_has_signal(&self, a: &Atom) -> bool {
        a.any_symbol(&mut |s| self.is_signal(s))
    }

    /// True when an expression depends on a signal.
    pub fn has_signal(&self, e: &Expr) -> bool {
        e.any_symbol(&mut |s| self.is_signal(s))
    }

    /// True when an expression depends on a state.
    pub fn has_state(&self, e: &Expr) -> bool {
        e.any_symbol(&mut |s| self.is_state(s))
    }

    /// Splits `e` into a polynomial in the unmeasured atoms: monomial (in atoms that depend on
    /// states) ↦ coefficient (in measured signals and parameters). Sorted by monomial.
    pub fn decompose(&self, e: &Expr) -> Vec<(Monomial, Expr)> {
        let mut groups: BTreeMap<Monomial, Vec<Term>> = BTreeMap::new();
        for t in e.terms() {
            let (unmeasured, measured) = t.mono.split(|a| self.atom_has_state(a));
            groups.entry(unmeasured).or_default().push(Term {
                mono: measured,
                coeff: t.coeff.clone(),
            });
        }
        groups
            .into_iter()
            .map(|(m, ts)| (m, Expr::from_terms(ts)))
            .collect()
    }

    /// If the monomial is one state to the first power, that state's index.
    pub fn single_state(&self, m: &Monomial) -> Option<usize> {
        match m.factors() {
            [(Atom::Sym(s), 1)] => self.state_index(*s),
            _ => None,
        }
    }
}

/// Ordering key for choosing a rule's leading monomial: transcendental atoms (functions,
/// inverted sums) weigh most, then total degree.
fn lead_key(m: &Monomial) -> (u32, u32) {
    let transcendental = m
        .factors()
        .iter()
        .filter(|(a, _)| !matches!(a, Atom::Sym(_)))
        .map(|(_, e)| e.unsigned_abs())
        .sum();
    (transcendental, m.degree())
}

/// A polynomial rule `lead → replacement` derived from one output.
#[derive(Clone, Debug)]
pub struct Rule {
    /// Index of the output it comes from.
    pub output: usize,
    /// The monomial that is eliminated.
    pub lead: Monomial,
    /// What it is replaced by.
    pub replacement: Expr,
}

/// A substitution `x_i := expression`, from an output that determines a state.
#[derive(Clone, Debug)]
pub struct Substitution {
    /// Index of the output it comes from.
    pub output: usize,
    /// The state symbol.
    pub state: SymId,
    /// Its value in terms of measured signals (and possibly other states).
    pub value: Expr,
    /// `Some(a)` when the state is exactly `a · y_j`: such a state is a measured coordinate,
    /// and linear terms in it are kept in `W` rather than moved into `L`.
    pub direct_scale: Option<Expr>,
}

/// All rules derived from the outputs.
#[derive(Clone, Debug)]
pub struct Rewriter {
    /// Symbol classes.
    pub kinds: Kinds,
    /// State substitutions, applied first, in order.
    pub substitutions: Vec<Substitution>,
    /// Polynomial rules.
    pub rules: Vec<Rule>,
    /// Outputs that could not be used, with the reason.
    pub unused: Vec<(usize, String)>,
}

impl Rewriter {
    /// Derives the rules from the output maps `h` (one per output symbol in `outputs`).
    pub fn from_outputs(
        symbols: &SymbolTable,
        outputs: &[SymId],
        maps: &[Expr],
    ) -> Result<Self, SymError> {
        let kinds = Kinds::new(symbols);
        let mut substitutions: Vec<Substitution> = Vec::new();
        // Restart whenever a substitution is found, so that every rule is expressed after all
        // substitutions (there are at most as many restarts as outputs).
        'restart: loop {
            let mut rw = Rewriter {
                kinds: kinds.clone(),
                substitutions: substitutions.clone(),
                rules: Vec::new(),
                unused: Vec::new(),
            };
            for (j, (y, h)) in outputs.iter().zip(maps).enumerate() {
                if substitutions.iter().any(|s| s.output == j) {
                    continue;
                }
                let e = rw.rewrite(&h.sub(&Expr::sym(*y)))?;
                let parts = kinds.decompose(&e);
                let candidates: Vec<&(Monomial, Expr)> = parts
                    .iter()
                    .filter(|(m, _)| !m.is_one() && m.factors().iter().all(|(_, p)| *p > 0))
                    .collect();
                let Some((lead, coeff)) = candidates
                    .iter()
                    .max_by(|a, b| lead_key(&a.0).cmp(&lead_key(&b.0)).then(a.0.cmp(&b.0)))
                    .map(|p| (&p.0, &p.1))
                else {
                    let why = if parts.iter().any(|(m, _)| !m.is_one()) {
                        "it depends on the states only through negative powers"
                    } else {
                        "after rewriting with the other outputs it no longer depends on the states"
                    };
                    rw.unused.push((j, why.to_string()));
                    continue;
                };
                if kinds.has_signal(coeff) {
                    rw.unused.push((
                        j,
                        format!(
                            "its leading term has a signal-dependent coefficient ({})",
                            coeff.to_text(symbols)
                        ),
                    ));
                    continue;
                }
                // lead * coeff + rest = 0  =>  lead = -rest / coeff
                let rest = e.sub(&coeff.mul(&lead.to_expr())?);
                let replacement = rest.neg().div(coeff)?;
                if let Some(i) = kinds.single_state(lead) {
                    let direct_scale = direct_scale(&replacement, *y, &kinds);
                    let state = match lead.factors() {
                        [(Atom::Sym(s), _)] => *s,
                        _ => unreachable!("single_state checked the shape"),
                    };
                    debug_assert_eq!(kinds.state_index(state), Some(i));
                    substitutions.push(Substitution {
                        output: j,
                        state,
                        value: replacement,
                        direct_scale,
                    });
                    continue 'restart;
                }
                rw.rules.push(Rule {
                    output: j,
                    lead: lead.clone(),
                    replacement,
                });
            }
            return Ok(rw);
        }
    }

    /// True when a state is eliminated by a substitution.
    pub fn is_substituted(&self, s: SymId) -> bool {
        self.substitutions.iter().any(|x| x.state == s)
    }

    /// Applies the substitutions, then the polynomial rules until none applies.
    pub fn rewrite(&self, e: &Expr) -> Result<Expr, SymError> {
        let mut e = e.clone();
        for s in &self.substitutions {
            e = e.substitute(&mut |x| (x == s.state).then(|| s.value.clone()))?;
        }
        if self.rules.is_empty() {
            return Ok(e);
        }
        for _ in 0..REWRITE_STEP_LIMIT {
            let mut hit = None;
            'terms: for t in e.terms() {
                let (unmeasured, measured) = t.mono.split(|a| self.kinds.atom_has_state(a));
                for r in &self.rules {
                    if let Some(q) = unmeasured.divide(&r.lead) {
                        hit = Some((t.clone(), measured.mul(&q), r));
                        break 'terms;
                    }
                }
            }
            let Some((term, rest, rule)) = hit else {
                return Ok(e);
            };
            let replaced = rule.replacement.mul_term(&term.coeff, &rest);
            e = e
                .sub(&Expr::term(term.coeff.clone(), term.mono.clone()))
                .add(&replaced);
        }
        Err(SymError::RewriteLimit(REWRITE_STEP_LIMIT))
    }
}

/// `Some(a)` when `value == a · y` with `a` a non-zero constant (numbers and parameters).
pub fn direct_scale(value: &Expr, y: SymId, kinds: &Kinds) -> Option<Expr> {
    let [t] = value.terms() else { return None };
    let (ys, rest) = t.mono.split(|a| *a == Atom::Sym(y));
    let constant_rest = rest
        .factors()
        .iter()
        .all(|(a, _)| !kinds.atom_has_signal(a) && !kinds.atom_has_state(a));
    (ys == Monomial::atom(Atom::Sym(y), 1) && constant_rest && !t.coeff.is_zero())
        .then(|| Expr::term(t.coeff.clone(), rest))
}
