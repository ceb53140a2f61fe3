//! The canonical form: a sum of terms, each an exact rational times a product of atoms raised
//! to integer powers. Terms are sorted and unique, zero coefficients are removed, positive
//! powers of sums are always expanded, so two equal polynomials (in any atoms) compare equal.

use super::limits::{self, SymError};
pub use super::rational::Rat;
use super::symbols::SymId;

/// The elementary functions the model language knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Func {
    /// sine
    Sin,
    /// cosine
    Cos,
    /// tangent
    Tan,
    /// exponential
    Exp,
    /// natural logarithm
    Ln,
    /// square root
    Sqrt,
    /// absolute value
    Abs,
    /// hyperbolic tangent
    Tanh,
    /// arc tangent
    Atan,
    /// `atan2(a, b)`: the angle of the point `(b, a)`, in `(−π, π]`
    Atan2,
    /// minimum of two values (controllers only: not differentiable)
    Min,
    /// maximum of two values (controllers only: not differentiable)
    Max,
    /// `clamp(v, lo, hi)` (controllers only: not differentiable)
    Clamp,
}

impl Func {
    /// All functions, for name lookup and suggestions.
    pub const ALL: [Func; 13] = [
        Func::Sin,
        Func::Cos,
        Func::Tan,
        Func::Exp,
        Func::Ln,
        Func::Sqrt,
        Func::Abs,
        Func::Tanh,
        Func::Atan,
        Func::Atan2,
        Func::Min,
        Func::Max,
        Func::Clamp,
    ];

    /// The function's name in the model syntax.
    pub fn name(self) -> &'static str {
        match self {
            Func::Sin => "sin",
            Func::Cos => "cos",
            Func::Tan => "tan",
            Func::Exp => "exp",
            Func::Ln => "ln",
            Func::Sqrt => "sqrt",
            Func::Abs => "abs",
            Func::Tanh => "tanh",
            Func::Atan => "atan",
            Func::Atan2 => "atan2",
            Func::Min => "min",
            Func::Max => "max",
            Func::Clamp => "clamp",
        }
    }

    /// Looks a function up by name.
    pub fn from_name(name: &str) -> Option<Func> {
        Func::ALL.iter().copied().find(|f| f.name() == name)
    }

    /// Number of arguments.
    pub fn arity(self) -> usize {
        match self {
            Func::Min | Func::Max | Func::Atan2 => 2,
            Func::Clamp => 3,
            _ => 1,
        }
    }

    /// Evaluates on floats.
    pub fn apply(self, a: &[f64]) -> f64 {
        match self {
            Func::Sin => a[0].sin(),
            Func::Cos => a[0].cos(),
            Func::Tan => a[0].tan(),
            Func::Exp => a[0].exp(),
            Func::Ln => a[0].ln(),
            Func::Sqrt => a[0].sqrt(),
            Func::Abs => a[0].abs(),
            Func::Tanh => a[0].tanh(),
            Func::Atan => a[0].atan(),
            Func::Atan2 => a[0].atan2(a[1]),
            Func::Min => a[0].min(a[1]),
            Func::Max => a[0].max(a[1]),
            // NaN bounds propagate as NaN rather than panicking like f64::clamp would.
            Func::Clamp => {
                if a[1] > a[2] || a[1].is_nan() || a[2].is_nan() {
                    f64::NAN
                } else {
                    a[0].max(a[1]).min(a[2])
                }
            }
        }
    }
}

/// A factor of a monomial.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Atom {
    /// A symbol.
    Sym(SymId),
    /// A function application with canonical arguments.
    Func(Func, Vec<Expr>),
    /// A sum of two or more terms that cannot be expanded because it is raised to a negative
    /// power; normalised so that its first term has coefficient 1.
    Sum(Expr),
}

/// A product of atoms raised to non-zero integer powers, sorted by atom.
#[derive(Clone, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Monomial {
    factors: Vec<(Atom, i32)>,
}

/// One term: a monomial and its non-zero coefficient.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Term {
    /// The monomial (sorted first, so terms sort by monomial).
    pub mono: Monomial,
    /// The exact coefficient.
    pub coeff: Rat,
}

/// A canonical expression.
#[derive(Clone, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Expr {
    terms: Vec<Term>,
}

/// Converts a float parsed from decimal text to an exact rational is done by the parser; this
/// helper makes small integers.
pub fn rat(n: i64) -> Rat {
    Rat::int(n)
}

impl Monomial {
    /// The empty product (1).
    pub fn one() -> Self {
        Self::default()
    }

    /// A single atom to a power.
    pub fn atom(a: Atom, e: i32) -> Self {
        if e == 0 {
            return Self::one();
        }
        Monomial {
            factors: vec![(a, e)],
        }
    }

    /// Builds a monomial from unsorted factors, combining equal atoms.
    pub fn from_factors(mut factors: Vec<(Atom, i32)>) -> Self {
        factors.sort_by(|a, b| a.0.cmp(&b.0));
        let mut out: Vec<(Atom, i32)> = Vec::with_capacity(factors.len());
        for (a, e) in factors {
            match out.last_mut() {
                Some(last) if last.0 == a => last.1 += e,
                _ => out.push((a, e)),
            }
        }
        out.retain(|f| f.1 != 0);
        Monomial { factors: out }
    }

    /// The factors, sorted by atom.
    pub fn factors(&self) -> &[(Atom, i32)] {
        &self.factors
    }

    /// True for the empty product.
    pub fn is_one(&self) -> bool {
        self.factors.is_empty()
    }

    /// Sum of absolute exponents.
    pub fn degree(&self) -> u32 {
        self.factors
            .iter()
            .fold(0u32, |d, f| d.saturating_add(f.1.unsigned_abs()))
    }

    /// The product of two monomials.
    pub fn mul(&self, other: &Monomial) -> Monomial {
        let (a, b) = (&self.factors, &other.factors);
        let mut out = Vec::with_capacity(a.len() + b.len());
        let (mut i, mut j) = (0, 0);
        while i < a.len() && j < b.len() {
            match a[i].0.cmp(&b[j].0) {
                std::cmp::Ordering::Less => {
                    out.push(a[i].clone());
                    i += 1;
                }
                std::cmp::Ordering::Greater => {
                    out.push(b[j].clone());
                    j += 1;
                }
                std::cmp::Ordering::Equal => {
                    // Saturating: exponents are bounded by the checks in `Expr::pow`; this is a backstop.
                    let e = a[i].1.saturating_add(b[j].1);
                    if e != 0 {
                        out.push((a[i].0.clone(), e));
                    }
                    i += 1;
                    j += 1;
                }
            }
        }
        out.extend_from_slice(&a[i..]);
        out.extend_from_slice(&b[j..]);
        Monomial { factors: out }
    }

    /// The monomial with every exponent negated.
    pub fn inverse(&self) -> Monomial {
        Monomial {
            factors: self
                .factors
                .iter()
                .map(|(a, e)| (a.clone(), e.saturating_neg()))
                .collect(),
        }
    }

    /// The monomial to an integer power (exponents multiply).
    pub fn pow(&self, n: i32) -> Monomial {
        if n == 0 {
            return Monomial::one();
        }
        Monomial {
            factors: self
                .factors
                .iter()
                .map(|(a, e)| (a.clone(), e.saturating_mul(n)))
                .collect(),
        }
    }

    /// If `self = divisor * q` with every exponent of `divisor` positive and no smaller
    /// in `self`, returns `q`.
    pub fn divide(&self, divisor: &Monomial) -> Option<Monomial> {
        let mut q = self.clone();
        for (a, e) in &divisor.factors {
            let pos = q.factors.iter().position(|f| &f.0 == a)?;
            let have = q.factors[pos].1;
            if *e <= 0 || have < *e {
                return None;
            }
            if have == *e {
                q.factors.remove(pos);
            } else {
                q.factors[pos].1 = have - e;
            }
        }
        Some(q)
    }

    /// Splits into the factors that satisfy `pred` and the rest.
    pub fn split(&self, mut pred: impl FnMut(&Atom) -> bool) -> (Monomial, Monomial) {
        let (a, b): (Vec<_>, Vec<_>) = self.factors.iter().cloned().partition(|f| pred(&f.0));
        (Monomial { factors: a }, Monomial { factors: b })
    }

    /// The monomial as an expression with coefficient 1.
    pub fn to_expr(&self) -> Expr {
        Expr {
            terms: vec![Term {
                mono: self.clone(),
                coeff: Rat::one(),
            }],
        }
    }
}

impl Atom {
    /// Calls `f` on every symbol inside the atom.
    pub fn visit_symbols(&self, f: &mut impl FnMut(SymId)) {
        match self {
            Atom::Sym(s) => f(*s),
            Atom::Func(_, args) => args.iter().for_each(|a| a.visit_symbols(f)),
            Atom::Sum(e) => e.visit_symbols(f),
        }
    }

    /// True if any symbol inside satisfies `pred`.
    pub fn any_symbol(&self, pred: &mut impl FnMut(SymId) -> bool) -> bool {
        match self {
            Atom::Sym(s) => pred(*s),
            Atom::Func(_, args) => args.iter().any(|a| a.any_symbol(pred)),
            Atom::Sum(e) => e.any_symbol(pred),
        }
    }
}

impl Expr {
    /// Zero.
    pub fn zero() -> Self {
        Expr { terms: Vec::new() }
    }

    /// One.
    pub fn one() -> Self {
        Self::constant(Rat::one())
    }

    /// A rational constant.
    pub fn constant(c: Rat) -> Self {
        if c.is_zero() {
            return Self::zero();
        }
        Expr {
            terms: vec![Term {
                mono: Monomial::one(),
                coeff: c,
            }],
        }
    }

    /// A small integer constant.
    pub fn int(n: i64) -> Self {
        Self::constant(rat(n))
    }

    /// A symbol.
    pub fn sym(s: SymId) -> Self {
        Monomial::atom(Atom::Sym(s), 1).to_expr()
    }

    /// A single term.
    pub fn term(coeff: Rat, mono: Monomial) -> Self {
        if coeff.is_zero() {
            return Self::zero();
        }
        Expr {
            terms: vec![Term { mono, coeff }],
        }
    }

    /// Builds from arbitrary terms (sorted and combined here).
    pub fn from_terms(mut terms: Vec<Term>) -> Self {
        terms.sort_by(|a, b| a.mono.cmp(&b.mono));
        let mut out: Vec<Term> = Vec::with_capacity(terms.len());
        for t in terms {
            match out.last_mut() {
                Some(last) if last.mono == t.mono => last.coeff += t.coeff,
                _ => out.push(t),
            }
        }
        out.retain(|t| !t.coeff.is_zero());
        Expr { terms: out }
    }

    /// The terms, sorted by monomial.
    pub fn terms(&self) -> &[Term] {
        &self.terms
    }

    /// True for 0.
    pub fn is_zero(&self) -> bool {
        self.terms.is_empty()
    }

    /// The value if the expression is a rational constant.
    pub fn as_constant(&self) -> Option<Rat> {
        match self.terms.as_slice() {
            [] => Some(Rat::zero()),
            [t] if t.mono.is_one() => Some(t.coeff.clone()),
            _ => None,
        }
    }

    /// The symbol if the expression is exactly one symbol.
    pub fn as_symbol(&self) -> Option<SymId> {
        match self.terms.as_slice() {
            [t] if t.coeff.is_one() => match t.mono.factors.as_slice() {
                [(Atom::Sym(s), 1)] => Some(*s),
                _ => None,
            },
            _ => None,
        }
    }

    /// Number of terms.
    pub fn len(&self) -> usize {
        self.terms.len()
    }

    /// True for 0 (no terms).
    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }

    /// The sum.
    pub fn add(&self, other: &Expr) -> Expr {
        let (a, b) = (&self.terms, &other.terms);
        let mut out = Vec::with_capacity(a.len() + b.len());
        let (mut i, mut j) = (0, 0);
        while i < a.len() && j < b.len() {
            match a[i].mono.cmp(&b[j].mono) {
                std::cmp::Ordering::Less => {
                    out.push(a[i].clone());
                    i += 1;
                }
                std::cmp::Ordering::Greater => {
                    out.push(b[j].clone());
                    j += 1;
                }
                std::cmp::Ordering::Equal => {
                    let c = &a[i].coeff + &b[j].coeff;
                    if !c.is_zero() {
                        out.push(Term {
                            mono: a[i].mono.clone(),
                            coeff: c,
                        });
                    }
                    i += 1;
                    j += 1;
                }
            }
        }
        out.extend_from_slice(&a[i..]);
        out.extend_from_slice(&b[j..]);
        Expr { terms: out }
    }

    /// The difference.
    pub fn sub(&self, other: &Expr) -> Expr {
        self.add(&other.neg())
    }

    /// The negation.
    pub fn neg(&self) -> Expr {
        self.scale(&-Rat::one())
    }

    /// Multiplication by a rational.
    pub fn scale(&self, c: &Rat) -> Expr {
        if c.is_zero() {
            return Expr::zero();
        }
        Expr {
            terms: self
                .terms
                .iter()
                .map(|t| Term {
                    mono: t.mono.clone(),
                    coeff: &t.coeff * c,
                })
                .collect(),
        }
    }

    /// Multiplication by a monomial with a coefficient.
    pub fn mul_term(&self, coeff: &Rat, mono: &Monomial) -> Expr {
        if coeff.is_zero() {
            return Expr::zero();
        }
        Expr::from_terms(
            self.terms
                .iter()
                .map(|t| Term {
                    mono: t.mono.mul(mono),
                    coeff: &t.coeff * coeff,
                })
                .collect(),
        )
    }

    /// The product, expanded. Fails when it would exceed the term limit.
    pub fn mul(&self, other: &Expr) -> Result<Expr, SymError> {
        let needed = self.terms.len().saturating_mul(other.terms.len());
        limits::check_terms(needed)?;
        let mut out = Vec::with_capacity(needed);
        for a in &self.terms {
            for b in &other.terms {
                let coeff = &a.coeff * &b.coeff;
                // Exact constants can grow without bound under repeated products (`(1.3*t)^44`
                // raised again); stop them before they cost seconds.
                limits::check_coeff(coeff.bits())?;
                out.push(Term {
                    mono: a.mono.mul(&b.mono),
                    coeff,
                });
            }
        }
        Ok(Expr::from_terms(out))
    }

    /// Integer power. Positive powers expand; negative powers of a sum become a `Sum` atom.
    pub fn pow(&self, n: i64) -> Result<Expr, SymError> {
        limits::check_exponent(n)?;
        if n == 0 {
            return Ok(Expr::one());
        }
        if n > 0 {
            if let [t] = self.terms.as_slice() {
                // A single term: exponents multiply, no expansion.
                limits::check_coeff(t.coeff.bits().saturating_mul(n as u64) / 2)?;
                check_monomial_power(&t.mono, n)?;
                return Ok(Expr::term(
                    rat_pow(&t.coeff, n as i32),
                    t.mono.pow(n as i32),
                ));
            }
            let mut result = Expr::one();
            let mut base = self.clone();
            let mut k = n;
            while k > 0 {
                if k & 1 == 1 {
                    result = result.mul(&base)?;
                }
                k >>= 1;
                if k > 0 {
                    base = base.mul(&base)?;
                }
            }
            return Ok(result);
        }
        match self.terms.as_slice() {
            [] => Err(SymError::DivisionByZero),
            [t] => {
                // Checked before computing: `1e399^-64` would build a 25 536-digit constant.
                limits::check_coeff(t.coeff.bits().saturating_mul(n.unsigned_abs()) / 2)?;
                check_monomial_power(&t.mono, n)?;
                let inv = t.mono.pow(n as i32);
                let coeff = rat_pow(&t.coeff, n as i32);
                expand_positive_sums(coeff, inv)
            }
            _ => {
                // Pull the first coefficient out so that `S` and `c*S` share one atom.
                let c = self.terms[0].coeff.clone();
                limits::check_coeff(c.bits().saturating_mul(n.unsigned_abs()) / 2)?;
                let base = self.scale(&c.recip());
                Ok(Expr::term(
                    rat_pow(&c, n as i32),
                    Monomial::atom(Atom::Sum(base), n as i32),
                ))
            }
        }
    }

    /// The quotient `self / other`.
    pub fn div(&self, other: &Expr) -> Result<Expr, SymError> {
        self.mul(&other.pow(-1)?)
    }

    /// A function application, with exact folding of constant cases and the symmetries
    /// `sin(-a) = -sin(a)`, `cos(-a) = cos(a)`, `abs(-a) = abs(a)` so that equal
    /// expressions stay equal.
    pub fn func(f: Func, args: Vec<Expr>) -> Result<Expr, SymError> {
        let consts: Option<Vec<Rat>> = args.iter().map(Expr::as_constant).collect();
        if let Some(c) = &consts {
            let zero = Rat::zero();
            let folded = match f {
                Func::Sin | Func::Tan | Func::Tanh | Func::Atan | Func::Sqrt if c[0] == zero => {
                    Some(Rat::zero())
                }
                Func::Cos | Func::Exp if c[0] == zero => Some(Rat::one()),
                Func::Ln | Func::Sqrt if c[0] == Rat::one() => Some(if f == Func::Ln {
                    Rat::zero()
                } else {
                    Rat::one()
                }),
                Func::Ln if c[0] <= zero => return Err(SymError::Domain("ln", c[0].to_string())),
                Func::Sqrt if c[0] < zero => {
                    return Err(SymError::Domain("sqrt", c[0].to_string()))
                }
                Func::Abs => Some(c[0].abs()),
                Func::Min => Some(c[0].clone().min(c[1].clone())),
                Func::Max => Some(c[0].clone().max(c[1].clone())),
                Func::Clamp if c[1] <= c[2] => {
                    Some(c[0].clone().max(c[1].clone()).min(c[2].clone()))
                }
                _ => None,
            };
            if let Some(v) = folded {
                return Ok(Expr::constant(v));
            }
        }
        let negative_lead = |e: &Expr| e.terms.first().is_some_and(|t| t.coeff.is_negative());
        let odd = matches!(f, Func::Sin | Func::Tan | Func::Tanh | Func::Atan);
        let even = matches!(f, Func::Cos | Func::Abs);
        if args.len() == 1 && (odd || even) && negative_lead(&args[0]) {
            let inner = Expr::func_atom(f, vec![args[0].neg()]);
            return Ok(if odd { inner.neg() } else { inner });
        }
        Ok(Expr::func_atom(f, args))
    }

    fn func_atom(f: Func, args: Vec<Expr>) -> Expr {
        Monomial::atom(Atom::Func(f, args), 1).to_expr()
    }

    /// Calls `f` on every symbol.
    pub fn visit_symbols(&self, f: &mut impl FnMut(SymId)) {
        for t in &self.terms {
            for (a, _) in &t.mono.factors {
                a.visit_symbols(f);
            }
        }
    }

    /// True if any symbol satisfies `pred`.
    pub fn any_symbol(&self, pred: &mut impl FnMut(SymId) -> bool) -> bool {
        self.terms
            .iter()
            .any(|t| t.mono.factors.iter().any(|(a, _)| a.any_symbol(pred)))
    }

    /// The distinct symbols, sorted.
    pub fn symbols(&self) -> Vec<SymId> {
        let mut v = Vec::new();
        self.visit_symbols(&mut |s| v.push(s));
        v.sort();
        v.dedup();
        v
    }

    /// Evaluates with `values[sym.index()]` for every symbol.
    pub fn eval(&self, values: &[f64]) -> f64 {
        self.terms
            .iter()
            .map(|t| {
                let mut p = t.coeff.to_f64().unwrap_or(f64::NAN);
                for (a, e) in &t.mono.factors {
                    p *= eval_atom(a, values).powi(*e);
                }
                p
            })
            .sum()
    }

    /// Rebuilds the expression with every symbol replaced by `map(sym)` (or kept when it
    /// returns `None`), re-canonicalising inside functions and sums.
    pub fn substitute(
        &self,
        map: &mut impl FnMut(SymId) -> Option<Expr>,
    ) -> Result<Expr, SymError> {
        let mut acc: Vec<Term> = Vec::new();
        let mut extra = Expr::zero();
        for t in &self.terms {
            let mut product = Expr::constant(t.coeff.clone());
            let mut kept = Vec::new();
            for (a, e) in &t.mono.factors {
                match subst_atom(a, map)? {
                    None => kept.push((a.clone(), *e)),
                    Some(v) => product = product.mul(&v.pow(*e as i64)?)?,
                }
            }
            let kept = Monomial::from_factors(kept);
            if let Some(c) = product.as_constant() {
                acc.push(Term {
                    mono: kept,
                    coeff: c,
                });
            } else {
                extra = extra.add(&product.mul_term(&Rat::one(), &kept));
            }
        }
        Ok(Expr::from_terms(acc).add(&extra))
    }

    /// Maximum nesting depth of functions and sums (1 for a polynomial).
    pub fn depth(&self) -> usize {
        1 + self
            .terms
            .iter()
            .flat_map(|t| t.mono.factors.iter())
            .map(|(a, _)| match a {
                Atom::Sym(_) => 0,
                Atom::Func(_, args) => args.iter().map(Expr::depth).max().unwrap_or(0),
                Atom::Sum(e) => e.depth(),
            })
            .max()
            .unwrap_or(0)
    }
}

fn subst_atom(
    a: &Atom,
    map: &mut impl FnMut(SymId) -> Option<Expr>,
) -> Result<Option<Expr>, SymError> {
    match a {
        Atom::Sym(s) => Ok(map(*s)),
        Atom::Func(f, args) => {
            let mut changed = false;
            let mut new_args = Vec::with_capacity(args.len());
            for arg in args {
                let n = arg.substitute(map)?;
                changed |= &n != arg;
                new_args.push(n);
            }
            if changed {
                Ok(Some(Expr::func(*f, new_args)?))
            } else {
                Ok(None)
            }
        }
        Atom::Sum(base) => {
            let n = base.substitute(map)?;
            if &n == base {
                Ok(None)
            } else {
                Ok(Some(n))
            }
        }
    }
}

fn eval_atom(a: &Atom, values: &[f64]) -> f64 {
    match a {
        Atom::Sym(s) => values.get(s.index()).copied().unwrap_or(f64::NAN),
        Atom::Func(f, args) => {
            let mut v = [0.0; 3];
            for (slot, arg) in v.iter_mut().zip(args) {
                *slot = arg.eval(values);
            }
            f.apply(&v[..args.len()])
        }
        Atom::Sum(e) => e.eval(values),
    }
}

/// Powers of powers multiply exponents: `((x^64)^64)^64` stays one term but its exponent
/// must stay within the limit.
fn check_monomial_power(m: &Monomial, n: i64) -> Result<(), SymError> {
    for (_, e) in m.factors() {
        limits::check_monomial_exponent((*e as i64).saturating_mul(n))?;
    }
    Ok(())
}

/// `c^n` for a rational and a (possibly negative) integer power; `0^-n` is never asked for.
fn rat_pow(c: &Rat, n: i32) -> Rat {
    c.pow(n)
}

/// A monomial may hold a sum with a positive power after inversion of `S^-k`; expand it.
fn expand_positive_sums(coeff: Rat, mono: Monomial) -> Result<Expr, SymError> {
    if !mono
        .factors
        .iter()
        .any(|(a, e)| matches!(a, Atom::Sum(_)) && *e > 0)
    {
        return Ok(Expr::term(coeff, mono));
    }
    let (sums, rest) = mono.split(|a| matches!(a, Atom::Sum(_)));
    let mut result = Expr::term(coeff, rest);
    let mut negative = Vec::new();
    for (a, e) in sums.factors {
        match (a, e) {
            (Atom::Sum(base), e) if e > 0 => result = result.mul(&base.pow(e as i64)?)?,
            (a, e) => negative.push((a, e)),
        }
    }
    Ok(result.mul_term(&Rat::one(), &Monomial::from_factors(negative)))
}
