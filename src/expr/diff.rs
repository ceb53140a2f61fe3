//! Differentiation of canonical expressions with respect to a symbol.

use super::canonical::{rat, Atom, Expr, Func, Monomial, Rat};
use super::limits::SymError;
use super::symbols::SymId;

impl Expr {
    /// `∂self/∂s`, canonical.
    pub fn diff(&self, s: SymId) -> Result<Expr, SymError> {
        let mut out = Expr::zero();
        for t in self.terms() {
            let factors = t.mono.factors();
            for (i, (a, e)) in factors.iter().enumerate() {
                let da = diff_atom(a, s)?;
                if da.is_zero() {
                    continue;
                }
                // e * a^(e-1) * (the other factors) * da
                let mut rest: Vec<(Atom, i32)> = factors
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, f)| f.clone())
                    .collect();
                if *e != 1 {
                    rest.push((a.clone(), e - 1));
                }
                let coeff = &t.coeff * &rat(*e as i64);
                out = out.add(&da.mul_term(&coeff, &Monomial::from_factors(rest)));
            }
        }
        Ok(out)
    }

    /// The derivative along a vector field: `Σ_i ∂self/∂x_i · field_i`.
    pub fn lie_derivative(&self, vars: &[SymId], field: &[Expr]) -> Result<Expr, SymError> {
        let mut out = Expr::zero();
        for (v, f) in vars.iter().zip(field) {
            let d = self.diff(*v)?;
            if !d.is_zero() {
                out = out.add(&d.mul(f)?);
            }
        }
        Ok(out)
    }
}

fn diff_atom(a: &Atom, s: SymId) -> Result<Expr, SymError> {
    match a {
        Atom::Sym(x) => Ok(if *x == s { Expr::one() } else { Expr::zero() }),
        Atom::Sum(base) => base.diff(s),
        Atom::Func(f, args) => {
            let mut total = Expr::zero();
            for (k, arg) in args.iter().enumerate() {
                let dg = arg.diff(s)?;
                if dg.is_zero() {
                    continue;
                }
                let outer = func_derivative(*f, args, k)?;
                total = total.add(&outer.mul(&dg)?);
            }
            Ok(total)
        }
    }
}

/// `∂f(args)/∂args[k]`.
fn func_derivative(f: Func, args: &[Expr], k: usize) -> Result<Expr, SymError> {
    let g = &args[0];
    let same = |ff: Func| Expr::func(ff, vec![g.clone()]);
    let half = Rat::Small(1, 2);
    debug_assert!(k == 0 || f.arity() > 1);
    match f {
        Func::Sin => same(Func::Cos),
        Func::Cos => Ok(same(Func::Sin)?.neg()),
        Func::Tan => Ok(Expr::one().add(&same(Func::Tan)?.pow(2)?)),
        Func::Tanh => Ok(Expr::one().sub(&same(Func::Tanh)?.pow(2)?)),
        Func::Exp => same(Func::Exp),
        Func::Ln => g.pow(-1),
        Func::Sqrt => Ok(same(Func::Sqrt)?.pow(-1)?.scale(&half)),
        // d|g|/dg = g/|g| (away from 0)
        Func::Abs => g.mul(&same(Func::Abs)?.pow(-1)?),
        Func::Atan => Expr::one().add(&g.pow(2)?).pow(-1),
        // ∂atan2(a, b)/∂a = b/(a² + b²), ∂/∂b = −a/(a² + b²)
        Func::Atan2 => {
            let (a, b) = (&args[0], &args[1]);
            let r2 = a.pow(2)?.add(&b.pow(2)?).pow(-1)?;
            if k == 0 {
                b.mul(&r2)
            } else {
                Ok(a.mul(&r2)?.neg())
            }
        }
        Func::Min | Func::Max | Func::Clamp => Err(SymError::NotDifferentiable(f.name())),
    }
}
