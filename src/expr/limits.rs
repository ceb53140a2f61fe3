//! Resource limits of the symbolic core, and its error type.
//!
//! Every operation that can grow an expression (multiplication, powers, substitution,
//! differentiation) checks the term limit before it allocates, so no model file can make
//! gpebo run out of memory. The term limit is an option ([`crate::immersion::Options::max_terms`]
//! for a design, [`with_max_terms`] around any other work); inside the symbolic core it is
//! kept for the duration of that work in a thread-local, so that it need not be passed
//! through every arithmetic operation, and restored afterwards.

use std::cell::Cell;

/// Default maximum number of terms one expression may have.
pub const DEFAULT_MAX_TERMS: usize = 20_000;
/// Maximum absolute integer exponent accepted by `^` and produced by powers.
pub const MAX_EXPONENT: i64 = 64;
/// Largest exponent one factor of a monomial may reach (through powers of powers).
pub const MAX_MONOMIAL_EXPONENT: i64 = 4096;
/// Largest exact constant (numerator plus denominator bits) an operation may produce.
pub const MAX_COEFF_BITS: u64 = 2048;
/// Maximum nesting depth of a parsed expression.
pub const MAX_DEPTH: usize = 64;
/// Most states a model may have: the design's cost grows about as n³ (a 200-state chain
/// takes about a second, 1000 states a minute and gigabytes), and no observer of more
/// states is plotted or read by a person.
pub const MAX_STATES: usize = 256;
/// Maximum length of one expression's source text, in bytes.
pub const MAX_EXPR_LEN: usize = 20_000;

thread_local! {
    static MAX_TERMS: Cell<usize> = const { Cell::new(DEFAULT_MAX_TERMS) };
}

/// Sets this thread's term limit (returns the previous one).
fn set_max_terms(n: usize) -> usize {
    MAX_TERMS.with(|c| c.replace(n.max(1)))
}

/// Runs `f` with the term limit `n` (at least 1), and restores the limit in force before,
/// also when `f` panics.
pub fn with_max_terms<T>(n: usize, f: impl FnOnce() -> T) -> T {
    struct Restore(usize);
    impl Drop for Restore {
        fn drop(&mut self) {
            set_max_terms(self.0);
        }
    }
    let _restore = Restore(set_max_terms(n));
    f()
}

/// The term limit in force.
pub fn max_terms() -> usize {
    MAX_TERMS.with(Cell::get)
}

pub(crate) fn check_terms(needed: usize) -> Result<(), SymError> {
    let limit = max_terms();
    if needed > limit {
        Err(SymError::TooManyTerms { needed, limit })
    } else {
        Ok(())
    }
}

pub(crate) fn check_monomial_exponent(e: i64) -> Result<(), SymError> {
    if e.abs() > MAX_MONOMIAL_EXPONENT {
        Err(SymError::ExponentTooLarge {
            exponent: e,
            limit: MAX_MONOMIAL_EXPONENT,
        })
    } else {
        Ok(())
    }
}

pub(crate) fn check_coeff(bits: u64) -> Result<(), SymError> {
    if bits > MAX_COEFF_BITS {
        Err(SymError::ConstantTooLarge {
            bits,
            limit: MAX_COEFF_BITS,
        })
    } else {
        Ok(())
    }
}

pub(crate) fn check_exponent(n: i64) -> Result<(), SymError> {
    if n.abs() > MAX_EXPONENT {
        Err(SymError::ExponentTooLarge {
            exponent: n,
            limit: MAX_EXPONENT,
        })
    } else {
        Ok(())
    }
}

/// What can go wrong inside the symbolic core.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SymError {
    /// An expansion would produce more terms than allowed.
    #[error("expanding this expression needs {needed} terms, more than the limit of {limit} (raise the term limit)")]
    TooManyTerms {
        /// terms the operation would create
        needed: usize,
        /// the limit in force
        limit: usize,
    },
    /// An exponent outside ±MAX_EXPONENT.
    #[error("exponent {exponent} is larger than the limit of {limit} in absolute value")]
    ExponentTooLarge {
        /// the exponent
        exponent: i64,
        /// the limit
        limit: i64,
    },
    /// An exact constant grew beyond the size limit.
    #[error("an exact constant needs {bits} bits, more than the limit of {limit}; the expression multiplies out to enormous coefficients (lower the powers or the number of digits)")]
    ConstantTooLarge {
        /// bits needed
        bits: u64,
        /// the limit
        limit: u64,
    },
    /// Division by an expression that is identically zero.
    #[error("division by zero")]
    DivisionByZero,
    /// A function applied outside its domain to a constant.
    #[error("{0} is undefined at {1}")]
    Domain(&'static str, String),
    /// Differentiating a function that has no derivative (min, max, clamp).
    #[error("{0} is not differentiable; it may only be used in controller laws")]
    NotDifferentiable(&'static str),
    /// Rewriting with the output rules did not terminate.
    #[error("rewriting with the output equations did not terminate within {0} steps")]
    RewriteLimit(usize),
}
