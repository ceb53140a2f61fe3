//! Equations written in the coordinates of `z`, and the relations the coordinates imply.
//!
//! An output `y2 = Eq·V·sin(δ)/X'd` is transcendental in the states, but when `sin δ` is a
//! coordinate `z5` it is the polynomial `V·z3·z5/X'd` in `z`, and `z = ξ − Φθ` makes it a
//! separable regression equation. [`to_z`] does this rewriting for any equation: every factor
//! of a term that a coordinate's monomial divides becomes that coordinate (largest first), and
//! positive powers of states become `z_i`. What cannot be written in `z` (a function of a state
//! that is not a coordinate, a negative power) stays in `x` and makes the equation
//! non-separable later, with the reason.
//!
//! [`implied_relations`] finds the identities the coordinates satisfy by themselves:
//! `sin²a + cos²a = 1` for a sine and a cosine of the same argument, `exp(a)·exp(−a) = 1`, and
//! a coordinate that is a product or power of others (`x1²` next to `x1`). Each is a
//! polynomial equation in `z`, so a separable regression equation.

use crate::expr::{Atom, Expr, Func, Monomial, Rat, SymError, SymId};
use crate::immersion::rewrite::Kinds;
use crate::immersion::Immersion;

/// A relation between coordinates of `z` that holds by construction.
#[derive(Clone, Debug)]
pub struct ImpliedRelation {
    /// What it says, in the model's symbols (`sin(x1)^2 + cos(x1)^2 = 1`).
    pub origin: String,
    /// The relation `R(z) = 0` in the coordinate symbols.
    pub z_form: Expr,
}

/// One coordinate of `z` as a monomial to look for: `z_k = scale · monomial`.
struct Pattern {
    k: usize,
    monomial: Monomial,
    scale: Expr,
}

/// The coordinates of `z` and their symbols, for rewriting equations into `z`.
pub struct Coordinates<'a> {
    kinds: &'a Kinds,
    z: &'a [SymId],
    /// Extra coordinates, largest monomial first (so `x1²` is taken before `x1`).
    patterns: Vec<Pattern>,
}

fn size(m: &Monomial) -> (u32, usize) {
    (
        m.factors().iter().map(|(_, e)| e.unsigned_abs()).sum(),
        m.factors().len(),
    )
}

impl<'a> Coordinates<'a> {
    /// The coordinates of an immersion; `z[k]` is the symbol of `z_k`.
    pub fn new(im: &Immersion, kinds: &'a Kinds, z: &'a [SymId]) -> Self {
        let mut patterns: Vec<Pattern> = im
            .phi
            .iter()
            .enumerate()
            .filter(|(_, c)| c.monomial.factors().iter().all(|(_, e)| *e > 0))
            .map(|(k, c)| Pattern {
                k: im.n + k,
                monomial: c.monomial.clone(),
                scale: c.scale.clone(),
            })
            .collect();
        patterns.sort_by_key(|p| std::cmp::Reverse(size(&p.monomial)));
        Coordinates { kinds, z, patterns }
    }

    /// `monomial = z_k / scale` as an expression in `z_k`.
    fn value(&self, p: &Pattern) -> Result<Expr, SymError> {
        Expr::sym(self.z[p.k]).div(&p.scale)
    }

    /// Writes a monomial in unmeasured atoms as a product of coordinates, skipping
    /// coordinate `skip`: `(product in z, number of factors, what is left)`.
    fn factor(&self, m: &Monomial, skip: Option<usize>) -> Result<(Expr, u32, Monomial), SymError> {
        let mut rest = m.clone();
        let mut product = Expr::one();
        let mut count = 0;
        for p in self.patterns.iter().filter(|p| Some(p.k) != skip) {
            while let Some(q) = rest.divide(&p.monomial) {
                product = product.mul(&self.value(p)?)?;
                count += 1;
                rest = q;
            }
        }
        // Positive powers of states are powers of z_i.
        let mut left = Vec::new();
        for (a, e) in rest.factors() {
            let state = match a {
                Atom::Sym(s) if *e > 0 => self.kinds.state_index(*s),
                _ => None,
            };
            match state {
                Some(i) => {
                    product = product.mul(&Expr::sym(self.z[i]).pow(*e as i64)?)?;
                    count += e.unsigned_abs();
                }
                None => left.push((a.clone(), *e)),
            }
        }
        Ok((product, count, Monomial::from_factors(left)))
    }

    /// `e` with every part that is a coordinate of `z` written as that coordinate.
    pub fn to_z(&self, e: &Expr) -> Result<Expr, SymError> {
        let mut out = Expr::zero();
        for t in e.terms() {
            let (unmeasured, measured) = t.mono.split(|a| self.kinds.atom_has_state(a));
            let (product, _, left) = self.factor(&unmeasured, None)?;
            out = out.add(&product.mul_term(&t.coeff, &measured.mul(&left)));
        }
        Ok(out)
    }

    /// The identities the coordinates satisfy by themselves, as polynomials in `z`.
    pub fn implied_relations(
        &self,
        print: &dyn Fn(&Expr) -> String,
    ) -> Result<Vec<ImpliedRelation>, SymError> {
        let mut out = Vec::new();
        fn single(p: &Pattern) -> Option<(Func, &Expr)> {
            match p.monomial.factors() {
                [(Atom::Func(f, args), 1)] if args.len() == 1 => Some((*f, &args[0])),
                _ => None,
            }
        }
        let mut by_index: Vec<&Pattern> = self.patterns.iter().collect();
        by_index.sort_by_key(|p| p.k);
        for (ia, a) in by_index.iter().enumerate() {
            for b in &by_index[ia + 1..] {
                let (Some((fa, ga)), Some((fb, gb))) = (single(a), single(b)) else {
                    continue;
                };
                let (va, vb) = (self.value(a)?, self.value(b)?);
                let pair = |f: Func, g: &Expr| Expr::func(f, vec![g.clone()]);
                match (fa, fb) {
                    (Func::Sin, Func::Cos) | (Func::Cos, Func::Sin) if ga == gb => {
                        out.push(ImpliedRelation {
                            origin: format!(
                                "{}^2 + {}^2 = 1",
                                print(&pair(Func::Sin, ga)?),
                                print(&pair(Func::Cos, ga)?)
                            ),
                            z_form: va.pow(2)?.add(&vb.pow(2)?).sub(&Expr::one()),
                        });
                    }
                    (Func::Exp, Func::Exp) if ga.add(gb).is_zero() => {
                        out.push(ImpliedRelation {
                            origin: format!(
                                "{} * {} = 1",
                                print(&pair(Func::Exp, ga)?),
                                print(&pair(Func::Exp, gb)?)
                            ),
                            z_form: va.mul(&vb)?.sub(&Expr::one()),
                        });
                    }
                    _ => {}
                }
            }
        }
        // A coordinate that is a product or power of other coordinates and states.
        for p in &by_index {
            let (product, factors, left) = self.factor(&p.monomial, Some(p.k))?;
            if !left.is_one() || factors < 2 {
                continue;
            }
            out.push(ImpliedRelation {
                origin: format!(
                    "{} = {}",
                    print(&Expr::sym(self.z[p.k])),
                    print(&product.mul(&p.scale)?)
                ),
                z_form: self.value(p)?.sub(&product),
            });
        }
        Ok(out)
    }
}

/// True when `a = κ·b` for a constant (number) `κ ≠ 0`: the same equation.
pub fn same_equation(a: &Expr, b: &Expr) -> bool {
    let (Some(ta), Some(tb)) = (a.terms().first(), b.terms().first()) else {
        return a.is_zero() && b.is_zero();
    };
    if ta.mono != tb.mono || a.len() != b.len() {
        return false;
    }
    let k: Rat = &ta.coeff / &tb.coeff;
    b.scale(&k) == *a
}

impl std::fmt::Debug for Coordinates<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Coordinates").finish_non_exhaustive()
    }
}
