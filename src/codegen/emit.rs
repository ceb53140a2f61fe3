//! A small emitter that writes the same statements as C99 or as Rust, and values that know
//! when they are literals (so that products with structural zeros and ones are not written).

use super::{Float, Lang};

/// A value in generated code: a literal known at generation time or an expression.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum V {
    /// A literal.
    Lit(f64),
    /// An expression (a local, a state entry, ...).
    N(String),
}

impl V {
    pub(crate) fn n(s: impl Into<String>) -> V {
        V::N(s.into())
    }

    fn is(&self, c: f64) -> bool {
        matches!(self, V::Lit(v) if *v == c)
    }
}

/// Appends generated code in one language.
pub(crate) struct Em {
    pub lang: Lang,
    pub float: Float,
    pub out: String,
    /// The estimator's gains are literals (`--fold-gains`), not fields `g.…` of the state.
    pub fold_gains: bool,
    ind: usize,
}

/// Words neither language allows as a name.
pub(crate) fn is_keyword(s: &str) -> bool {
    const WORDS: &[&str] = &[
        "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
        "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
        "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch", "typedef",
        "union", "unsigned", "void", "volatile", "while", "as", "async", "await", "crate", "dyn",
        "false", "fn", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref",
        "self", "Self", "super", "trait", "true", "type", "unsafe", "use", "where", "abstract",
        "become", "box", "final", "macro", "override", "priv", "typeof", "unsized", "virtual",
        "yield", "try", "gen", "main", "st", "t", "u", "y", "s", "ds", "p", "f64", "f32", "libm",
        "core", "std", "NAN", "INFINITY",
    ];
    WORDS.contains(&s)
}

impl Em {
    pub(crate) fn new(lang: Lang, float: Float) -> Em {
        Em {
            lang,
            float,
            out: String::new(),
            fold_gains: true,
            ind: 0,
        }
    }

    pub(crate) fn c(&self) -> bool {
        self.lang == Lang::C
    }

    /// One line at the current indentation.
    pub(crate) fn line(&mut self, s: impl AsRef<str>) {
        for _ in 0..self.ind {
            self.out.push_str("    ");
        }
        self.out.push_str(s.as_ref());
        self.out.push('\n');
    }

    /// `head {` and indent.
    pub(crate) fn open(&mut self, head: impl AsRef<str>) {
        let h = head.as_ref();
        if h.is_empty() {
            self.line("{");
        } else {
            self.line(format!("{h} {{"));
        }
        self.ind += 1;
    }

    /// `}`.
    pub(crate) fn close(&mut self) {
        self.ind -= 1;
        self.line("}");
    }

    /// `if cond {`.
    pub(crate) fn if_(&mut self, cond: &str) {
        if self.c() {
            self.open(format!("if ({cond})"));
        } else {
            self.open(format!("if {cond}"));
        }
    }

    /// `} else {`.
    pub(crate) fn else_(&mut self) {
        self.ind -= 1;
        self.line("} else {");
        self.ind += 1;
    }

    /// The float type.
    pub(crate) fn ty(&self) -> &'static str {
        match (self.lang, self.float) {
            (Lang::C, Float::F64) => "double",
            (Lang::C, Float::F32) => "float",
            (Lang::Rust, Float::F64) => "f64",
            (Lang::Rust, Float::F32) => "f32",
        }
    }

    /// A literal of the float type (the f64 value rounded to f32 in f32 code).
    pub(crate) fn lit(&self, v: f64) -> String {
        let f32 = self.float == Float::F32;
        let nonfinite = |v: f64| match (self.lang, f32) {
            (Lang::C, _) if v.is_nan() => "NAN".to_string(),
            (Lang::C, _) if v > 0.0 => "INFINITY".to_string(),
            (Lang::C, _) => "(-INFINITY)".to_string(),
            (Lang::Rust, false) if v.is_nan() => "f64::NAN".to_string(),
            (Lang::Rust, false) if v > 0.0 => "f64::INFINITY".to_string(),
            (Lang::Rust, false) => "f64::NEG_INFINITY".to_string(),
            (Lang::Rust, true) if v.is_nan() => "f32::NAN".to_string(),
            (Lang::Rust, true) if v > 0.0 => "f32::INFINITY".to_string(),
            (Lang::Rust, true) => "f32::NEG_INFINITY".to_string(),
        };
        if !v.is_finite() {
            return nonfinite(v);
        }
        let mut s = if f32 {
            let x = v as f32;
            if !x.is_finite() {
                return nonfinite(x as f64);
            }
            format!("{x:?}")
        } else {
            format!("{v:?}")
        };
        if !s.contains('.') && !s.contains('e') && !s.contains("inf") {
            s.push_str(".0");
        }
        if self.c() && f32 {
            s.push('f');
        }
        if s.starts_with('-') {
            format!("({s})")
        } else {
            s
        }
    }

    /// The text of a value.
    pub(crate) fn v(&self, v: &V) -> String {
        match v {
            V::Lit(x) => self.lit(*x),
            V::N(s) => s.clone(),
        }
    }

    /// The text of a value as an operand: parenthesised unless it is one token.
    pub(crate) fn atom(&self, v: &V) -> String {
        let s = self.v(v);
        if s.contains(' ') {
            format!("({s})")
        } else {
            s
        }
    }

    /// `const T name = expr;` / `let name: T = expr;`
    pub(crate) fn decl(&mut self, name: &str, expr: &str) {
        let ty = self.ty();
        if self.c() {
            self.line(format!("const {ty} {name} = {expr};"));
        } else {
            self.line(format!("let {name}: {ty} = {expr};"));
        }
    }

    /// A mutable local.
    pub(crate) fn decl_mut(&mut self, name: &str, expr: &str) {
        let ty = self.ty();
        if self.c() {
            self.line(format!("{ty} {name} = {expr};"));
        } else {
            self.line(format!("let mut {name}: {ty} = {expr};"));
        }
    }

    /// `lhs = rhs;`
    pub(crate) fn set(&mut self, lhs: &str, rhs: &str) {
        self.line(format!("{lhs} = {rhs};"));
    }

    /// A field of the state `st`.
    pub(crate) fn st(&self, f: &str) -> String {
        if self.c() {
            format!("st->{f}")
        } else {
            format!("st.{f}")
        }
    }

    /// A call of a math function by its C name for doubles (`sin`, `fabs`, `fmax`, ...).
    pub(crate) fn call(&self, f: &str, args: &[&str]) -> String {
        let name = match self.float {
            Float::F64 => f.to_string(),
            Float::F32 => format!("{f}f"),
        };
        let args = args.join(", ");
        if self.c() {
            format!("{name}({args})")
        } else {
            format!("libm::{name}({args})")
        }
    }

    /// An estimator gain: its value (folded) or the field `g.NAME` of the state.
    pub(crate) fn gain(&self, name: &str, v: f64) -> V {
        if self.fold_gains {
            V::Lit(v)
        } else {
            V::N(self.st(&format!("g.{name}")))
        }
    }

    /// The negative of an estimator gain (the runtime's `-gain`, exact).
    pub(crate) fn neg_gain(&self, name: &str, v: f64) -> V {
        if self.fold_gains {
            V::Lit(-v)
        } else {
            V::N(format!("(-{})", self.st(&format!("g.{name}"))))
        }
    }

    /// `isfinite(x)`.
    pub(crate) fn isfinite(&self, x: &str) -> String {
        if self.c() {
            format!("isfinite({x})")
        } else {
            format!("{x}.is_finite()")
        }
    }

    /// Machine epsilon of the float type.
    pub(crate) fn eps(&self) -> String {
        match self.float {
            Float::F64 => self.lit(f64::EPSILON),
            Float::F32 => self.lit(f32::EPSILON as f64),
        }
    }

    /// `a * b`, or what it is exactly when one is a literal 0 (`None`: the product vanishes
    /// for finite operands), 1 or −1.
    pub(crate) fn mul(&self, a: &V, b: &V) -> Option<V> {
        if a.is(0.0) || b.is(0.0) {
            return None;
        }
        if let (V::Lit(x), V::Lit(y)) = (a, b) {
            return Some(V::Lit(x * y));
        }
        if a.is(1.0) {
            return Some(b.clone());
        }
        if b.is(1.0) {
            return Some(a.clone());
        }
        if a.is(-1.0) {
            return Some(V::N(format!("(-{})", self.atom(b))));
        }
        if b.is(-1.0) {
            return Some(V::N(format!("(-{})", self.atom(a))));
        }
        Some(V::N(format!("{} * {}", self.atom(a), self.atom(b))))
    }

    /// `t0 + t1 + …` left to right (as the runtime's loops add), products that vanish left
    /// out; literal 0 when nothing is left.
    pub(crate) fn sum(&self, terms: &[Option<V>]) -> V {
        let mut acc: Option<String> = None;
        for t in terms.iter().flatten() {
            if t.is(0.0) {
                continue;
            }
            let s = self.v(t);
            acc = Some(match acc {
                None => s,
                Some(a) => format!("{a} + {s}"),
            });
        }
        acc.map_or(V::Lit(0.0), V::N)
    }

    /// `start − t0 − t1 − …` left to right.
    pub(crate) fn minus(&self, start: &V, terms: &[Option<V>]) -> V {
        let mut acc = self.v(start);
        let mut any = false;
        for t in terms.iter().flatten() {
            if t.is(0.0) {
                continue;
            }
            any = true;
            let s = self.v(t);
            acc = format!("{acc} - {s}");
        }
        if any {
            V::N(acc)
        } else {
            start.clone()
        }
    }

    /// `(void)x;` / `let _ = x;`
    pub(crate) fn unused(&mut self, names: &[&str]) {
        for n in names {
            if self.c() {
                self.line(format!("(void){n};"));
            } else {
                self.line(format!("let _ = {n};"));
            }
        }
    }
}
