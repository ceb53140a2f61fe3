//! Parser for the expression syntax of model and scenario files.
//!
//! Grammar (usual precedence, `^` binds tighter than unary minus, so `-x^2 = -(x^2)`):
//! ```text
//! expr    := term (('+' | '-') term)*
//! term    := unary (('*' | '/') unary)*
//! unary   := ('-' | '+') unary | power
//! power   := primary ('^' unary)?
//! primary := number | ident | ident '(' expr (',' expr)* ')' | '(' expr ')'
//! ```
//! Exponents must be integer constants. Numbers are decimal or scientific and become exact
//! rationals (`6.404e-3` = 6404/10⁶).

use super::canonical::{Expr, Func, Rat};
use super::limits::{self, SymError, MAX_DEPTH, MAX_EXPR_LEN};
use super::symbols::SymId;
use num_bigint::BigInt;
use num_traits::{One, ToPrimitive, Zero};
use std::ops::Range;

/// Byte range inside the expression's text.
pub type Span = Range<usize>;

/// An error located in the expression's text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    /// What is wrong.
    pub message: String,
    /// Where, as a byte range of the expression text.
    pub span: Span,
    /// What to do about it.
    pub help: Option<String>,
}

impl ParseError {
    fn new(message: impl Into<String>, span: Span) -> Self {
        ParseError {
            message: message.into(),
            span,
            help: None,
        }
    }

    fn with_help(mut self, help: impl Into<String>) -> Self {
        self.help = Some(help.into());
        self
    }

    fn from_sym(e: SymError, span: Span) -> Self {
        let help = match &e {
            SymError::TooManyTerms { .. } => {
                Some("simplify the expression or raise the term limit")
            }
            SymError::ExponentTooLarge { .. } => Some("exponents are limited to ±64"),
            _ => None,
        };
        ParseError {
            message: e.to_string(),
            span,
            help: help.map(str::to_string),
        }
    }
}

/// Binary operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinOp {
    /// `+`
    Add,
    /// `-`
    Sub,
    /// `*`
    Mul,
    /// `/`
    Div,
    /// `^`
    Pow,
}

/// Syntax tree with source spans.
#[derive(Debug, Clone, PartialEq)]
pub enum Ast {
    /// A number literal.
    Num(Rat, Span),
    /// An identifier.
    Ident(String, Span),
    /// Unary minus.
    Neg(Box<Ast>, Span),
    /// A binary operation; the span is the operator's.
    Bin(BinOp, Box<Ast>, Box<Ast>, Span),
    /// A function call; the span is the name's.
    Call(String, Vec<Ast>, Span),
}

impl Ast {
    /// The span of the whole node (approximate for binary nodes: left start to right end).
    pub fn span(&self) -> Span {
        // Iterative along the left spine: `a + b + ... + z` is a left-deep tree as long as
        // the expression, and recursion there could exhaust the stack.
        let mut left = self;
        while let Ast::Bin(_, l, _, _) = left {
            left = l;
        }
        let start = match left {
            Ast::Num(_, s) | Ast::Ident(_, s) | Ast::Neg(_, s) | Ast::Call(_, _, s) => s.start,
            Ast::Bin(..) => unreachable!("the loop above leaves a non-binary node"),
        };
        start..self.end()
    }

    fn end(&self) -> usize {
        match self {
            Ast::Num(_, s) | Ast::Ident(_, s) => s.end,
            Ast::Neg(a, _) => a.end(),
            Ast::Bin(_, _, r, _) => r.end(),
            Ast::Call(_, args, s) => args.last().map_or(s.end, |a| a.end() + 1),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(Rat),
    Ident(String),
    Op(char),
    End,
}

struct Lexer<'a> {
    src: &'a str,
    pos: usize,
}

impl<'a> Lexer<'a> {
    fn next(&mut self) -> Result<(Tok, Span), ParseError> {
        let bytes = self.src.as_bytes();
        while self.pos < bytes.len() && (bytes[self.pos] as char).is_ascii_whitespace() {
            self.pos += 1;
        }
        let start = self.pos;
        let Some(&b) = bytes.get(self.pos) else {
            return Ok((Tok::End, start..start));
        };
        let c = b as char;
        if c.is_ascii_digit() || (c == '.' && bytes.get(start + 1).is_some_and(u8::is_ascii_digit))
        {
            return self.number();
        }
        if c.is_ascii_alphabetic() || c == '_' {
            while self.pos < bytes.len()
                && ((bytes[self.pos] as char).is_ascii_alphanumeric() || bytes[self.pos] == b'_')
            {
                self.pos += 1;
            }
            return Ok((
                Tok::Ident(self.src[start..self.pos].to_string()),
                start..self.pos,
            ));
        }
        if "+-*/^(),".contains(c) {
            self.pos += 1;
            return Ok((Tok::Op(c), start..self.pos));
        }
        // Report the whole (possibly multi-byte) character.
        let ch = self.src[start..].chars().next().unwrap_or('?');
        let end = start + ch.len_utf8();
        let help = match ch {
            '*' | '·' | '×' => "write multiplication as `*`",
            '−' | '–' => "write minus as the ASCII `-`",
            _ if !ch.is_ascii() => "identifiers are ASCII: write `lambda_m`, not `λm`",
            _ => "expressions use numbers, identifiers, + - * / ^, parentheses and function calls",
        };
        Err(ParseError::new(format!("unexpected character `{ch}`"), start..end).with_help(help))
    }

    fn number(&mut self) -> Result<(Tok, Span), ParseError> {
        let bytes = self.src.as_bytes();
        let start = self.pos;
        let mut digits = String::new();
        let mut frac_digits: i64 = 0;
        let mut seen_dot = false;
        while let Some(&b) = bytes.get(self.pos) {
            if b.is_ascii_digit() {
                digits.push(b as char);
                if seen_dot {
                    frac_digits += 1;
                }
            } else if b == b'.' && !seen_dot {
                seen_dot = true;
            } else {
                break;
            }
            self.pos += 1;
        }
        let mut exp: i64 = 0;
        if matches!(bytes.get(self.pos), Some(b'e' | b'E')) {
            let save = self.pos;
            self.pos += 1;
            let mut sign = 1;
            if let Some(&s @ (b'+' | b'-')) = bytes.get(self.pos) {
                sign = if s == b'-' { -1 } else { 1 };
                self.pos += 1;
            }
            let es = self.pos;
            while bytes.get(self.pos).is_some_and(u8::is_ascii_digit) {
                self.pos += 1;
            }
            if es == self.pos {
                // `2e` followed by something else: not an exponent.
                self.pos = save;
            } else {
                let text = &self.src[es..self.pos];
                exp = match text.parse::<i64>() {
                    Ok(v) if v <= 400 => sign * v,
                    _ => {
                        return Err(ParseError::new(
                            format!("number exponent `{text}` is out of range"),
                            start..self.pos,
                        )
                        .with_help("decimal exponents are limited to ±400"))
                    }
                };
            }
        }
        let span = start..self.pos;
        if digits.len() > 400 {
            return Err(ParseError::new("number has too many digits", span)
                .with_help("numbers are limited to 400 digits"));
        }
        let mantissa: BigInt = digits.parse().unwrap_or_else(|_| BigInt::zero());
        let p = exp - frac_digits;
        let ten = BigInt::from(10);
        let value = if p >= 0 {
            Rat::from_integer(mantissa * num_traits::pow(ten, p as usize))
        } else {
            Rat::new(mantissa, num_traits::pow(ten, p.unsigned_abs() as usize))
        };
        Ok((Tok::Num(value), span))
    }
}

struct Parser<'a> {
    lexer: Lexer<'a>,
    tok: Tok,
    span: Span,
    depth: usize,
}

impl<'a> Parser<'a> {
    fn bump(&mut self) -> Result<(), ParseError> {
        let (t, s) = self.lexer.next()?;
        self.tok = t;
        self.span = s;
        Ok(())
    }

    fn enter(&mut self) -> Result<(), ParseError> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return Err(
                ParseError::new("expression is nested too deeply", self.span.clone())
                    .with_help(format!("nesting is limited to {MAX_DEPTH} levels")),
            );
        }
        Ok(())
    }

    // Depth counts nesting levels as a reader sees them: a parenthesis, a call, a prefix sign,
    // an exponent. Each level costs a bounded number of stack frames, so MAX_DEPTH levels are
    // safe; counting every parser frame allowed only 21 levels where 64 are documented.
    fn expr(&mut self) -> Result<Ast, ParseError> {
        let mut lhs = self.term()?;
        while let Tok::Op(c @ ('+' | '-')) = self.tok {
            let span = self.span.clone();
            self.bump()?;
            let rhs = self.term()?;
            let op = if c == '+' { BinOp::Add } else { BinOp::Sub };
            lhs = Ast::Bin(op, Box::new(lhs), Box::new(rhs), span);
        }
        Ok(lhs)
    }

    fn term(&mut self) -> Result<Ast, ParseError> {
        let mut lhs = self.unary()?;
        while let Tok::Op(c @ ('*' | '/')) = self.tok {
            let span = self.span.clone();
            self.bump()?;
            let rhs = self.unary()?;
            let op = if c == '*' { BinOp::Mul } else { BinOp::Div };
            lhs = Ast::Bin(op, Box::new(lhs), Box::new(rhs), span);
        }
        Ok(lhs)
    }

    fn unary(&mut self) -> Result<Ast, ParseError> {
        match self.tok {
            Tok::Op('-') => {
                let span = self.span.clone();
                self.enter()?;
                self.bump()?;
                let inner = self.unary()?;
                self.depth -= 1;
                Ok(Ast::Neg(Box::new(inner), span))
            }
            Tok::Op('+') => {
                self.enter()?;
                self.bump()?;
                let inner = self.unary()?;
                self.depth -= 1;
                Ok(inner)
            }
            _ => self.power(),
        }
    }

    fn power(&mut self) -> Result<Ast, ParseError> {
        let base = self.primary()?;
        if self.tok == Tok::Op('^') {
            let span = self.span.clone();
            self.enter()?;
            self.bump()?;
            let exp = self.unary()?;
            self.depth -= 1;
            return Ok(Ast::Bin(BinOp::Pow, Box::new(base), Box::new(exp), span));
        }
        Ok(base)
    }

    fn primary(&mut self) -> Result<Ast, ParseError> {
        let span = self.span.clone();
        match std::mem::replace(&mut self.tok, Tok::End) {
            Tok::Num(v) => {
                self.bump()?;
                Ok(Ast::Num(v, span))
            }
            Tok::Ident(name) => {
                self.bump()?;
                if self.tok == Tok::Op('(') {
                    self.enter()?;
                    self.bump()?;
                    let mut args = vec![self.expr()?];
                    while self.tok == Tok::Op(',') {
                        self.bump()?;
                        args.push(self.expr()?);
                    }
                    self.expect_close("the argument list")?;
                    self.depth -= 1;
                    Ok(Ast::Call(name, args, span))
                } else {
                    Ok(Ast::Ident(name, span))
                }
            }
            Tok::Op('(') => {
                self.enter()?;
                self.bump()?;
                let inner = self.expr()?;
                self.expect_close("this parenthesis")?;
                self.depth -= 1;
                Ok(inner)
            }
            other => {
                self.tok = other.clone();
                let found = match other {
                    Tok::End => "the end of the expression".to_string(),
                    Tok::Op(c) => format!("`{c}`"),
                    _ => "this".to_string(),
                };
                let before = self.lexer.src.get(..span.start).unwrap_or("");
                let err = ParseError::new(
                    format!("expected a number, a name or `(`, found {found}"),
                    span,
                );
                // `x1**2`: the second `*` is where the parse fails.
                Err(
                    if other == Tok::Op('*') && before.trim_end().ends_with('*') {
                        err.with_help("the power is `^`: write `x1^2`, not `x1**2`")
                    } else {
                        err
                    },
                )
            }
        }
    }

    fn expect_close(&mut self, what: &str) -> Result<(), ParseError> {
        if self.tok != Tok::Op(')') {
            let found = match &self.tok {
                Tok::End => "the end of the expression".to_string(),
                Tok::Op(c) => format!("`{c}`"),
                Tok::Ident(n) => format!("`{n}`"),
                Tok::Num(_) => "a number".to_string(),
            };
            return Err(ParseError::new(
                format!("expected `)` to close {what}, found {found}"),
                self.span.clone(),
            )
            .with_help("check the parentheses"));
        }
        self.bump()
    }
}

/// Parses expression text into a syntax tree.
pub fn parse(src: &str) -> Result<Ast, ParseError> {
    if src.len() > MAX_EXPR_LEN {
        return Err(
            ParseError::new("expression is too long", 0..src.len().min(40))
                .with_help(format!("one expression is limited to {MAX_EXPR_LEN} bytes")),
        );
    }
    let mut p = Parser {
        lexer: Lexer { src, pos: 0 },
        tok: Tok::End,
        span: 0..0,
        depth: 0,
    };
    p.bump()?;
    if p.tok == Tok::End {
        return Err(ParseError::new("empty expression", 0..src.len())
            .with_help("write an expression such as `-R*y + u`"));
    }
    let ast = p.expr()?;
    if p.tok != Tok::End {
        let msg = match &p.tok {
            Tok::Op(')') => "unmatched `)`".to_string(),
            Tok::Ident(n) => format!("unexpected `{n}` after a complete expression"),
            Tok::Num(_) => "unexpected number after a complete expression".to_string(),
            Tok::Op(c) => format!("unexpected `{c}`"),
            Tok::End => unreachable!(),
        };
        return Err(
            ParseError::new(msg, p.span.clone()).with_help("is an operator such as `*` missing?")
        );
    }
    Ok(ast)
}

/// Turns a syntax tree into a canonical expression. `resolve` maps an identifier to a symbol
/// (or explains why it may not be used here).
pub fn lower(
    ast: &Ast,
    resolve: &mut dyn FnMut(&str, &Span) -> Result<SymId, ParseError>,
) -> Result<Expr, ParseError> {
    match ast {
        Ast::Num(v, _) => Ok(Expr::constant(v.clone())),
        Ast::Ident(name, span) => {
            if let Some(c) = named_constant(name) {
                return Ok(c);
            }
            resolve(name, span).map(Expr::sym)
        }
        Ast::Neg(a, _) => Ok(lower(a, resolve)?.neg()),
        Ast::Bin(op, _, _, _) if *op != BinOp::Pow => {
            // Left-deep chains (`a + b + ... + z`) are folded in a loop, not by recursion.
            let mut spine = Vec::new();
            let mut node = ast;
            while let Ast::Bin(op, l, r, span) = node {
                if *op == BinOp::Pow {
                    break;
                }
                spine.push((*op, r.as_ref(), span));
                node = l;
            }
            let mut acc = lower(node, resolve)?;
            for (op, r, span) in spine.into_iter().rev() {
                acc = lower_bin(op, acc, r, span, resolve)?;
            }
            Ok(acc)
        }
        Ast::Bin(op, l, r, span) => {
            let a = lower(l, resolve)?;
            if *op == BinOp::Pow {
                let n = integer_exponent(r, resolve)?;
                return a.pow(n).map_err(|e| ParseError::from_sym(e, span.clone()));
            }
            let b = lower(r, resolve)?;
            let res = match op {
                BinOp::Add => Ok(a.add(&b)),
                BinOp::Sub => Ok(a.sub(&b)),
                BinOp::Mul => a.mul(&b),
                BinOp::Div => {
                    if b.is_zero() {
                        return Err(ParseError::new("division by zero", r.span()));
                    }
                    // Keep denominators factored: `a/(S)^2` becomes a * S^-2, not the
                    // inverse of the expanded square.
                    let inv = inverse(r, resolve)?;
                    a.mul(&inv)
                }
                BinOp::Pow => unreachable!(),
            };
            res.map_err(|e| ParseError::from_sym(e, span.clone()))
        }
        Ast::Call(name, args, span) => {
            let Some(f) = Func::from_name(name) else {
                let names: Vec<&str> = Func::ALL.iter().map(|f| f.name()).collect();
                let mut err = ParseError::new(format!("unknown function `{name}`"), span.clone());
                err.help = Some(match function_hint(name, args) {
                    Some(h) => h,
                    None => match suggest(name, names.iter().copied()) {
                        Some(s) => {
                            format!("did you mean `{s}`? known functions: {}", names.join(", "))
                        }
                        None => format!("known functions: {}", names.join(", ")),
                    },
                });
                return Err(err);
            };
            if args.len() != f.arity() {
                return Err(ParseError::new(
                    format!(
                        "`{name}` takes {} argument(s), found {}",
                        f.arity(),
                        args.len()
                    ),
                    span.clone(),
                ));
            }
            let mut lowered = Vec::with_capacity(args.len());
            for a in args {
                lowered.push(lower(a, resolve)?);
            }
            Expr::func(f, lowered).map_err(|e| ParseError::from_sym(e, span.clone()))
        }
    }
}

/// `1/ast`, pushing the inversion through products and powers.
fn inverse(
    ast: &Ast,
    resolve: &mut dyn FnMut(&str, &Span) -> Result<SymId, ParseError>,
) -> Result<Expr, ParseError> {
    let span = ast.span();
    match ast {
        Ast::Bin(BinOp::Pow, base, exp, s) => {
            let n = integer_exponent(exp, resolve)?;
            let b = lower(base, resolve)?;
            if b.is_zero() && n > 0 {
                return Err(ParseError::new("division by zero", span));
            }
            b.pow(-n).map_err(|e| ParseError::from_sym(e, s.clone()))
        }
        Ast::Bin(BinOp::Mul, l, r, s) => inverse(l, resolve)?
            .mul(&inverse(r, resolve)?)
            .map_err(|e| ParseError::from_sym(e, s.clone())),
        Ast::Neg(a, _) => Ok(inverse(a, resolve)?.neg()),
        _ => {
            let v = lower(ast, resolve)?;
            if v.is_zero() {
                return Err(ParseError::new("division by zero", span));
            }
            v.pow(-1).map_err(|e| ParseError::from_sym(e, span))
        }
    }
}

/// `acc op r` for `+ - * /`.
fn lower_bin(
    op: BinOp,
    a: Expr,
    r: &Ast,
    span: &Span,
    resolve: &mut dyn FnMut(&str, &Span) -> Result<SymId, ParseError>,
) -> Result<Expr, ParseError> {
    let res = match op {
        BinOp::Add => Ok(a.add(&lower(r, resolve)?)),
        BinOp::Sub => Ok(a.sub(&lower(r, resolve)?)),
        BinOp::Mul => a.mul(&lower(r, resolve)?),
        BinOp::Div => {
            let inv = inverse(r, resolve)?;
            a.mul(&inv)
        }
        BinOp::Pow => unreachable!("powers are lowered by `lower`"),
    };
    res.map_err(|e| ParseError::from_sym(e, span.clone()))
}

fn integer_exponent(
    ast: &Ast,
    resolve: &mut dyn FnMut(&str, &Span) -> Result<SymId, ParseError>,
) -> Result<i64, ParseError> {
    let e = lower(ast, resolve)?;
    let err = || {
        ParseError::new("exponents must be integer constants", ast.span())
            .with_help("write `sqrt(x)` for x^(1/2), or `x^2`")
    };
    let c = e.as_constant().ok_or_else(err)?;
    if !c.is_integer() {
        return Err(err());
    }
    let n = c.to_integer().to_i64().unwrap_or(i64::MAX);
    limits::check_exponent(n).map_err(|e| ParseError::from_sym(e, ast.span()))?;
    Ok(n)
}

/// `pi` is the only named constant; it stays symbolic-free as an exact-looking atom would be
/// wrong, so it is a 20-digit rational, enough for f64 evaluation.
fn named_constant(name: &str) -> Option<Expr> {
    (name == "pi").then(|| {
        Expr::constant(Rat::new(
            "314159265358979323846"
                .parse()
                .unwrap_or_else(|_| BigInt::one()),
            num_traits::pow(BigInt::from(10), 20),
        ))
    })
}

/// Advice for a call of an unknown function that a newcomer writes from habit.
fn function_hint(name: &str, args: &[Ast]) -> Option<String> {
    match name {
        "log" => Some("the natural logarithm is `ln`: write `ln(x)`".into()),
        "log10" | "log2" => Some(format!(
            "write it with `ln`: {name}(x) = ln(x)/ln({})",
            &name[3..]
        )),
        "pow" => Some("the power is `^`: write `x^2`".into()),
        "arctan" => Some("the arctangent is `atan` (or `atan2(a, b)` for the angle of the point (b, a))".into()),
        _ if args.len() == 1
            && matches!(args[0], Ast::Num(..))
            && name.chars().all(|c| c.is_ascii_alphabetic()) =>
        {
            Some(format!(
                "names are not indexed: write `{name}1` for the first of `{name}1, {name}2, …` as the model declares them"
            ))
        }
        _ => None,
    }
}

/// The closest name by edit distance, if it is close enough to be a likely typo.
pub fn suggest<'a>(name: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    candidates
        .map(|c| (strsim::damerau_levenshtein(name, c), c))
        // One edit is a likely typo even between one-letter names (`v` for `u`).
        .filter(|(d, c)| *d <= 2.max(c.len() / 3) && (*d < c.len().max(name.len()) || *d == 1))
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// Parses and lowers in one go.
pub fn parse_expr(
    src: &str,
    resolve: &mut dyn FnMut(&str, &Span) -> Result<SymId, ParseError>,
) -> Result<Expr, ParseError> {
    lower(&parse(src)?, resolve)
}
