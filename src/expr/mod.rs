//! The symbolic core: exact canonical expressions, their parser, printers, derivatives,
//! substitution and evaluation. Small and self-contained on purpose: it knows nothing of
//! models, immersions or observers.

mod canonical;
mod diff;
pub mod limits;
pub mod parse;
pub mod print;
mod rational;
pub mod symbols;

pub use canonical::{rat, Atom, Expr, Func, Monomial, Rat, Term};
pub use limits::SymError;
pub use parse::{parse_expr, ParseError, Span};
pub use print::Style;
pub use symbols::{SymId, SymbolKind, SymbolTable};
