//! Models `ẋ = f(x,u)`, `y = h(x,u)`: what a model file says, resolved into symbols and
//! canonical expressions.

pub mod bundled;
pub(crate) mod load;

pub use load::{load_model, parse_model, MODEL_FILE_LIMIT};

use crate::diagnostics::InputError;
use std::path::Path;
use std::sync::Arc;

/// A model by file path or by bundled name (`maglev`, `maglev.toml`): an existing file
/// first, then the bundled models.
///
/// # Errors
///
/// A file that cannot be read or is not a valid model; a name that is neither a file nor
/// a bundled model (the error lists the bundled names).
pub fn resolve(arg: &str) -> Result<Model, InputError> {
    let path = Path::new(arg);
    match crate::files::exists(path) {
        Ok(true) => return load_model(path),
        Ok(false) => {}
        Err(e) => {
            return Err(InputError::file(
                arg,
                format!("cannot read: {}", crate::files::describe(&e)),
            ))
        }
    }
    if let Some(m) = bundled::load(arg) {
        return m;
    }
    let names: Vec<&str> = bundled::MODELS.iter().map(|m| m.0).collect();
    Err(
        InputError::file(arg, "no such file, and not a bundled model")
            .with_help(format!("bundled models: {}", names.join(", "))),
    )
}

use crate::expr::{Expr, SymId, SymbolTable};

/// A named identity `R(x, y, u) = 0` that holds along trajectories.
#[derive(Clone, Debug)]
pub struct Relation {
    /// Its name in the model file.
    pub name: String,
    /// The left-hand side `R`.
    pub expr: Expr,
}

/// An immersion printed somewhere (a paper), to check or to use as coordinates.
#[derive(Clone, Debug, Default)]
pub struct Proposed {
    /// The extra coordinates `φ(x)`.
    pub phi: Vec<Expr>,
    /// `W(y,u)`, if given.
    pub w: Option<Vec<Vec<Expr>>>,
    /// `L(y,u)`, if given.
    pub l: Option<Vec<Expr>>,
}

/// A model, resolved.
#[derive(Clone, Debug)]
pub struct Model {
    /// Display name.
    pub name: String,
    /// Free text.
    pub description: Option<String>,
    /// Where the model comes from.
    pub citation: Option<String>,
    /// Path of the file it was read from (or a label).
    pub path: String,
    /// All symbols.
    pub symbols: SymbolTable,
    /// State symbols, in order.
    pub states: Vec<SymId>,
    /// Input symbols.
    pub inputs: Vec<SymId>,
    /// Output symbols.
    pub outputs: Vec<SymId>,
    /// Parameters with their values.
    pub parameters: Vec<(SymId, f64)>,
    /// `f`, one expression per state.
    pub dynamics: Vec<Expr>,
    /// `h`, one expression per output.
    pub output_maps: Vec<Expr>,
    /// Relations.
    pub relations: Vec<Relation>,
    /// The `[proposed]` block.
    pub proposed: Option<Proposed>,
    /// Units by symbol name (documentation only).
    pub units: Vec<(String, String)>,
}

impl Model {
    /// A model from the text of a model file; `label` names it in error messages.
    ///
    /// # Errors
    ///
    /// The first problem in the text, located by line and column.
    pub fn from_toml_str(text: &str, label: &str) -> Result<Model, InputError> {
        parse_model(label, Arc::new(text.to_string()))
    }

    /// Number of states.
    pub fn n(&self) -> usize {
        self.states.len()
    }

    /// Name of a symbol.
    pub fn name_of(&self, s: SymId) -> &str {
        self.symbols.name(s)
    }

    /// A vector of values indexed by symbol with the parameters filled in and everything
    /// else NaN (so that a forgotten signal shows up as NaN, never as a silent 0).
    pub fn parameter_values(&self) -> Vec<f64> {
        let mut v = vec![f64::NAN; self.symbols.len()];
        for (s, val) in &self.parameters {
            v[s.index()] = *val;
        }
        v
    }
}

impl Model {
    /// Parses an expression in this model's symbols (any kind), e.g. for tests and tools.
    pub fn parse_expr(&self, text: &str) -> Result<Expr, crate::expr::ParseError> {
        let syms = &self.symbols;
        crate::expr::parse_expr(text, &mut |name, span| {
            load::resolve_name(syms, name, span, &|_| true, "expressions")
        })
    }
}
