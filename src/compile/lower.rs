//! Lowering canonical expressions to builder nodes: sums of terms, monomials as products of
//! integer powers, atoms as loads, function calls or nested sums.

use super::builder::{Builder, Val};
use crate::expr::{Atom, Expr, SymId, Term};
use std::collections::HashMap;

/// The run-time part of a term: the product of its positive powers and of its negative
/// powers (as a positive power), each `None` when empty. Terms whose run-time parts are
/// equal are merged by adding their coefficients.
type Key = (Option<u32>, Option<u32>);

/// Lowers expressions into one shared [`Builder`].
pub(crate) struct Lowerer {
    pub(crate) builder: Builder,
    n_inputs: usize,
    constants: HashMap<SymId, f64>,
}

impl Lowerer {
    /// A lowerer for symbols `< n_inputs`, with `constants` folded.
    pub(crate) fn new(n_inputs: usize, constants: &[(SymId, f64)]) -> Self {
        Lowerer {
            builder: Builder::default(),
            n_inputs,
            constants: constants.iter().copied().collect(),
        }
    }

    /// The value of a canonical expression.
    pub(crate) fn expr(&mut self, e: &Expr) -> Val {
        // -0.0 is the neutral element of `f64` addition (and what `Expr::eval` sums from), so
        // an empty sum is -0.0 there too; it matters only as `1/0 = ±∞`, but then it matters.
        let mut constant = Val::Const(-0.0);
        let mut groups: Vec<(Key, Val)> = Vec::new();
        let mut group_of: HashMap<Key, usize> = HashMap::new();
        for t in e.terms() {
            let (c, key) = self.term(t);
            if key == (None, None) {
                constant = self.builder.add(constant, c);
            } else if let Some(&g) = group_of.get(&key) {
                groups[g].1 = self.builder.add(groups[g].1, c);
            } else {
                group_of.insert(key, groups.len());
                groups.push((key, c));
            }
        }
        // A zero coefficient (terms that cancel) drops the term: its run-time part would
        // only be multiplied by 0. A coefficient computed from parameters is never dropped,
        // whatever its value: the instructions must not depend on the parameters' values.
        groups.retain(|g| g.1 != Val::Const(0.0));
        self.sum(groups, constant)
    }

    /// `Σ c·key + constant`, with signs folded into additions and subtractions so that a
    /// coefficient of ±1 costs no instruction at all. Only known coefficients are looked
    /// at: one computed from parameters keeps its place and its sign (`acc + c·key`).
    fn sum(&mut self, mut groups: Vec<(Key, Val)>, mut constant: Val) -> Val {
        if groups.is_empty() {
            return constant;
        }
        let positive = |c: &Val| matches!(c, Val::Const(x) if *x > 0.0);
        let start = if let Some(i) = groups.iter().position(|g| positive(&g.1)) {
            let (key, c) = groups.remove(i);
            self.scaled(key, c)
        } else if positive(&constant) {
            // `k - a - b`: start from the constant instead of negating a term.
            std::mem::replace(&mut constant, Val::Const(0.0))
        } else if let Some(i) = groups.iter().position(|&(key, c)| absorbs_sign(key, c)) {
            // A term that needs a multiplication (or is `c / den`) can take the sign for free.
            let (key, c) = groups.remove(i);
            self.scaled(key, c)
        } else {
            let (key, c) = groups.remove(0);
            let minus_c = self.builder.neg(c);
            let v = self.scaled(key, minus_c);
            self.builder.neg(v)
        };
        let mut acc = start;
        for (key, c) in groups {
            acc = match c {
                Val::Const(c) => {
                    let v = self.scaled(key, Val::Const(c.abs()));
                    if c > 0.0 {
                        self.builder.add(acc, v)
                    } else {
                        self.builder.sub(acc, v)
                    }
                }
                c => {
                    let v = self.scaled(key, c);
                    self.builder.add(acc, v)
                }
            };
        }
        self.builder.add(acc, constant)
    }

    /// `c · num / den`. With no numerator the coefficient becomes the dividend, so `c/den`
    /// is one division rather than a division and a multiplication.
    fn scaled(&mut self, (num, den): Key, c: Val) -> Val {
        match (num, den) {
            (Some(n), None) => self.builder.mul(Val::Reg(n), c),
            (Some(n), Some(d)) => {
                let q = self.builder.div(Val::Reg(n), Val::Reg(d));
                self.builder.mul(q, c)
            }
            (None, Some(d)) => self.builder.div(c, Val::Reg(d)),
            (None, None) => c,
        }
    }

    /// A term as its coefficient (known, or computed from parameters) and its run-time part.
    fn term(&mut self, t: &Term) -> (Val, Key) {
        let mut c = Val::Const(t.coeff.to_f64().unwrap_or(f64::NAN));
        let (mut num, mut den) = (None, None);
        for (atom, e) in t.mono.factors() {
            match self.atom(atom) {
                // Known atoms join the coefficient.
                Val::Const(v) => c = self.builder.mul(c, Val::Const(v.powi(*e))),
                // Functions of parameters too, by instructions of the prologue: the power
                // by its multiplication chain, a negative power as a division.
                Val::Def(p) => {
                    let power = self.builder.def_pow(p, e.unsigned_abs());
                    c = if *e > 0 {
                        self.builder.mul(c, power)
                    } else {
                        self.builder.div(c, power)
                    };
                }
                Val::Reg(r) => {
                    let p = self.builder.pow(r, e.unsigned_abs());
                    let slot = if *e > 0 { &mut num } else { &mut den };
                    *slot = Some(match *slot {
                        None => p,
                        Some(acc) => self.builder.mul_regs(acc, p),
                    });
                }
            }
        }
        (c, (num, den))
    }

    /// The value of an atom.
    fn atom(&mut self, a: &Atom) -> Val {
        match a {
            Atom::Sym(s) => {
                if self.constants.contains_key(s) {
                    return self.builder.constant(s.index());
                }
                assert!(
                    s.index() < self.n_inputs,
                    "symbol {} is neither a constant nor an input (n_inputs = {})",
                    s.index(),
                    self.n_inputs
                );
                self.builder.load(s.index())
            }
            Atom::Func(f, args) => {
                let mut vals = [Val::Const(0.0); 3];
                for (slot, arg) in vals.iter_mut().zip(args) {
                    *slot = self.expr(arg);
                }
                self.builder.call(*f, &vals[..args.len()])
            }
            Atom::Sum(e) => self.expr(e),
        }
    }
}

/// True when the term's instruction takes a signed coefficient at no extra cost.
fn absorbs_sign((num, den): Key, c: Val) -> bool {
    match c {
        Val::Const(c) => num.is_none() && den.is_some() || c.abs() != 1.0,
        _ => true,
    }
}
