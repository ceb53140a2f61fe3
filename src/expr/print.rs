//! Printers: plain text in the model-file syntax (re-parseable) and LaTeX.

use super::canonical::{Atom, Expr, Func, Monomial, Rat, Term};
use super::symbols::{SymbolKind, SymbolTable};
use num_traits::One;

/// Output syntax.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// The model-file syntax (`x1^2/(2*k)`).
    Text,
    /// LaTeX (`\frac{x_{1}^{2}}{2 k}`).
    Latex,
}

impl Expr {
    /// Prints in the model-file syntax.
    pub fn to_text(&self, syms: &SymbolTable) -> String {
        print_expr(self, syms, Style::Text)
    }

    /// Prints as LaTeX.
    pub fn to_latex(&self, syms: &SymbolTable) -> String {
        print_expr(self, syms, Style::Latex)
    }
}

/// Prints an expression in the given style.
pub fn print_expr(e: &Expr, syms: &SymbolTable, style: Style) -> String {
    if e.is_zero() {
        return "0".into();
    }
    // Constants read best last (`-R*y + u`, `x1^2/(2*k) - g*m`).
    let mut terms: Vec<&Term> = e.terms().iter().filter(|t| !t.mono.is_one()).collect();
    terms.extend(e.terms().iter().filter(|t| t.mono.is_one()));
    let mut out = String::new();
    for (i, t) in terms.iter().enumerate() {
        let neg = t.coeff.is_negative();
        match (i, neg) {
            (0, true) => out.push('-'),
            (0, false) => {}
            (_, true) => out.push_str(" - "),
            (_, false) => out.push_str(" + "),
        }
        out.push_str(&print_term_abs(&t.coeff.abs(), &t.mono, syms, style));
    }
    out
}

fn print_term_abs(c: &Rat, mono: &Monomial, syms: &SymbolTable, style: Style) -> String {
    let mut num: Vec<String> = Vec::new();
    let mut den: Vec<String> = Vec::new();
    if !c.numer().is_one() {
        num.push(c.numer().to_string());
    }
    if !c.denom().is_one() {
        den.push(c.denom().to_string());
    }
    // Parameters first, as one writes them (`R*y`, `a*y2^2`).
    let is_param =
        |a: &Atom| matches!(a, Atom::Sym(s) if matches!(syms.kind(*s), SymbolKind::Parameter(_)));
    let mut factors: Vec<&(Atom, i32)> = mono.factors().iter().collect();
    factors.sort_by_key(|(a, _)| !is_param(a));
    for (a, e) in factors {
        let s = print_power(a, e.unsigned_abs(), syms, style);
        if *e > 0 {
            num.push(s);
        } else {
            den.push(s);
        }
    }
    let sep = if style == Style::Text { "*" } else { " " };
    let n = if num.is_empty() {
        "1".to_string()
    } else {
        num.join(sep)
    };
    if den.is_empty() {
        return n;
    }
    let d = den.join(sep);
    match style {
        Style::Latex => format!("\\frac{{{n}}}{{{d}}}"),
        Style::Text if den.len() == 1 => format!("{n}/{d}"),
        Style::Text => format!("{n}/({d})"),
    }
}

fn print_power(a: &Atom, e: u32, syms: &SymbolTable, style: Style) -> String {
    let base = print_atom(a, syms, style);
    if e == 1 {
        return base;
    }
    match style {
        Style::Text => format!("{base}^{e}"),
        Style::Latex => format!("{base}^{{{e}}}"),
    }
}

fn print_atom(a: &Atom, syms: &SymbolTable, style: Style) -> String {
    match (a, style) {
        (Atom::Sym(s), Style::Text) => syms.name(*s).to_string(),
        (Atom::Sym(s), Style::Latex) => syms.latex(*s).to_string(),
        (Atom::Sum(e), Style::Text) => format!("({})", print_expr(e, syms, style)),
        (Atom::Sum(e), Style::Latex) => format!("\\left({}\\right)", print_expr(e, syms, style)),
        (Atom::Func(f, args), Style::Text) => {
            let args: Vec<String> = args.iter().map(|x| print_expr(x, syms, style)).collect();
            format!("{}({})", f.name(), args.join(", "))
        }
        (Atom::Func(f, args), Style::Latex) => {
            let args: Vec<String> = args.iter().map(|x| print_expr(x, syms, style)).collect();
            let joined = args.join(", ");
            match f {
                Func::Sqrt => format!("\\sqrt{{{joined}}}"),
                Func::Abs => format!("\\left|{joined}\\right|"),
                Func::Atan => format!("\\arctan\\left({joined}\\right)"),
                Func::Clamp => format!("\\operatorname{{clamp}}\\left({joined}\\right)"),
                Func::Atan2 => format!("\\operatorname{{atan2}}\\left({joined}\\right)"),
                _ => format!("\\{}\\left({joined}\\right)", f.name()),
            }
        }
    }
}
