//! Independent evidence: checks of a design that share no code with the derivation
//! beyond plain numeric evaluation ([`crate::expr::Expr::eval`]) and the parser.
//!
//! - [`flow`]: `ż = W z + L` by finite differences of `z` along the model's flow;
//! - [`identity`]: the regression identity by evaluating the model's own output maps and
//!   relations at `D(ξ − Φθ)`, with `Φ` the exact flow of a random piecewise-constant `W`;
//! - [`printed`]: both read the result back from its printed text.
//!
//! The symbolic verification ([`crate::immersion::verify`]) uses the same derivative code
//! as the search; these checks do not differentiate, substitute or expand anything, so a
//! wrong derivative rule, closure step, printer or structure of `Φ` makes the two verdicts
//! disagree, and a design whose verdicts disagree is an error.

pub mod flow;
pub mod identity;
pub mod printed;

pub use flow::{verify_along_flow, FlowVerification};
pub use identity::{verify_identity, IdentityVerification};
