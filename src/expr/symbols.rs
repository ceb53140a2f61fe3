//! Symbol table: every identifier an expression can mention, with what it stands for.

use std::collections::HashMap;

/// Index of a symbol in a [`SymbolTable`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SymId(pub u32);

impl SymId {
    /// The index as a `usize`, for slices of values.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// What a symbol stands for. The kind decides whether it is measured (a coefficient in the
/// immersion) or an unmeasured state (a variable of the polynomial canonical form).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SymbolKind {
    /// Unmeasured state `x_i` (index into the model's state list).
    State(usize),
    /// Input `u_i`.
    Input(usize),
    /// Measured output `y_i`.
    Output(usize),
    /// Constant parameter, kept symbolic in derivations.
    Parameter(usize),
    /// Observer state `ξ_i` (regression derivation).
    Xi(usize),
    /// Entry `Φ_ij` of the observer's transition matrix.
    Phi(usize, usize),
    /// Unknown initial-condition parameter `θ_j`.
    Theta(usize),
    /// Coordinate `z_i` of the immersion, as a variable (equations written in `z`).
    Coord(usize),
    /// The initial value `ξ_i(0)` of the observer, a constant of a run.
    XiInitial(usize),
    /// The unknown initial value `z_i(0) = ξ_i(0) − θ_i` of a homogeneous row, used in place
    /// of `θ_i` where that removes columns of `ψ` that are equal along every trajectory.
    InitialZ(usize),
    /// A run-time signal (estimate `x̂_i`, time, a controller constant, ...).
    Signal(usize),
}

impl SymbolKind {
    /// Measured quantities (and constants) are coefficients; states and θ are variables.
    pub fn is_measured(self) -> bool {
        !matches!(
            self,
            SymbolKind::State(_)
                | SymbolKind::Theta(_)
                | SymbolKind::Coord(_)
                | SymbolKind::InitialZ(_)
        )
    }

    /// Time-varying quantities whose time derivative is not available to the observer.
    pub fn is_signal(self) -> bool {
        matches!(
            self,
            SymbolKind::Input(_)
                | SymbolKind::Output(_)
                | SymbolKind::Xi(_)
                | SymbolKind::Phi(..)
                | SymbolKind::Signal(_)
        )
    }
}

/// All identifiers of one model (and the symbols derived from it).
#[derive(Clone, Debug, Default)]
pub struct SymbolTable {
    names: Vec<String>,
    latex: Vec<String>,
    kinds: Vec<SymbolKind>,
    by_name: HashMap<String, SymId>,
}

impl SymbolTable {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a symbol; returns `None` if the name is taken.
    pub fn try_add(&mut self, name: &str, kind: SymbolKind) -> Option<SymId> {
        if self.by_name.contains_key(name) {
            return None;
        }
        let id = SymId(self.names.len() as u32);
        self.names.push(name.to_string());
        self.latex.push(latex_name(name));
        self.kinds.push(kind);
        self.by_name.insert(name.to_string(), id);
        Some(id)
    }

    /// Adds a derived symbol, prefixing `_` until the name is free (derived names never
    /// shadow a user's identifier).
    pub fn add_fresh(&mut self, name: &str, kind: SymbolKind) -> SymId {
        let mut candidate = name.to_string();
        loop {
            if let Some(id) = self.try_add(&candidate, kind) {
                return id;
            }
            candidate.insert(0, '_');
        }
    }

    /// Looks a name up.
    pub fn get(&self, name: &str) -> Option<SymId> {
        self.by_name.get(name).copied()
    }

    /// The symbol's name.
    pub fn name(&self, id: SymId) -> &str {
        &self.names[id.index()]
    }

    /// The symbol's LaTeX rendering (`lambda_m` → `\\lambda_{m}`, `x12` → `x_{12}`).
    pub fn latex(&self, id: SymId) -> &str {
        &self.latex[id.index()]
    }

    /// Overrides the LaTeX rendering of a symbol.
    pub fn set_latex(&mut self, id: SymId, latex: String) {
        self.latex[id.index()] = latex;
    }

    /// The symbol's kind.
    pub fn kind(&self, id: SymId) -> SymbolKind {
        self.kinds[id.index()]
    }

    /// Number of symbols.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// True when there are no symbols.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// All names, in id order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.names.iter().map(String::as_str)
    }
}

const GREEK: [&str; 30] = [
    "alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "iota", "kappa",
    "lambda", "mu", "nu", "xi", "pi", "rho", "sigma", "tau", "upsilon", "phi", "chi", "psi",
    "omega", "Gamma", "Delta", "Theta", "Lambda", "Xi", "Phi", "Omega",
];

fn latex_base(base: &str) -> String {
    if GREEK.contains(&base) {
        format!("\\{base}")
    } else if base.chars().count() == 1 {
        base.to_string()
    } else {
        format!("\\mathrm{{{}}}", base.replace('_', "\\_"))
    }
}

/// Default LaTeX for an identifier: a Greek word becomes the letter, the part after the
/// first `_` (or trailing digits) becomes a subscript.
pub fn latex_name(name: &str) -> String {
    if let Some((base, sub)) = name.split_once('_') {
        if !base.is_empty() && !sub.is_empty() {
            return format!("{}_{{{}}}", latex_base(base), sub.replace('_', ","));
        }
    }
    let digits = name.len() - name.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    if digits > 0 && digits < name.len() {
        let (base, sub) = name.split_at(name.len() - digits);
        return format!("{}_{{{}}}", latex_base(base), sub);
    }
    latex_base(name)
}
