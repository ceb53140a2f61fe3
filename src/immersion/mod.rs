//! Immersion into state-affine form (Proposition 2, D1 of the paper).
//!
//! Finds `φ(x)`, `W(y,u)`, `L(y,u)` with `z = col(x, φ(x))` and `ż = W z + L`:
//! 1. [`rewrite`]: the outputs become rewriting rules (what is measured);
//! 2. [`closure`]: every remaining nonlinear monomial in unmeasured atoms becomes a
//!    coordinate, its derivative along `f` is rewritten and placed, until the set closes
//!    (or a bound is hit, with the chain of terms that keeps growing);
//! 3. [`verify`]: the result is checked symbolically and at random points with `y = h(x,u)`.
//!
//! [`check`] verifies an immersion printed elsewhere (`[proposed]`).

pub mod check;
pub mod closure;
pub mod rewrite;
pub mod verify;

use crate::expr::{Expr, Monomial};

pub use closure::{immerse, ImmersionError, NotClosed, Options};
pub use verify::Verification;

/// Why a coordinate was added.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Origin {
    /// Asked for in the model's `[proposed]` block (its index there).
    Proposed(usize),
    /// Appeared as a nonlinear term in the derivative of row `row` of `z`.
    Term {
        /// Row of `z` (0-based; rows `< n` are the states).
        row: usize,
    },
}

/// One extra coordinate `φ_k = scale · monomial`.
#[derive(Clone, Debug)]
pub struct Coordinate {
    /// The monomial in unmeasured atoms.
    pub monomial: Monomial,
    /// A constant (numbers and parameters) scale, 1 unless the user asked for another.
    pub scale: Expr,
    /// `scale · monomial` as an expression in the states.
    pub expr: Expr,
    /// Why it is there.
    pub origin: Origin,
}

/// A verified immersion.
#[derive(Clone, Debug)]
pub struct Immersion {
    /// Number of states.
    pub n: usize,
    /// The extra coordinates.
    pub phi: Vec<Coordinate>,
    /// `W(y,u)`, `n_z × n_z`.
    pub w: Vec<Vec<Expr>>,
    /// `L(y,u)`, `n_z`.
    pub l: Vec<Expr>,
    /// `z` as expressions in the states (`x` then `φ`).
    pub z: Vec<Expr>,
    /// The output rules used (for the report).
    pub rewriter: rewrite::Rewriter,
    /// The verdict of the verification.
    pub verification: Verification,
    /// The verdict of the independent check along the flow (finite differences, no
    /// symbolic derivative); it agrees with `verification` or [`immerse`] fails.
    pub independent: crate::verify::FlowVerification,
}

impl Immersion {
    /// `n + ℓ`.
    pub fn nz(&self) -> usize {
        self.n + self.phi.len()
    }
}
