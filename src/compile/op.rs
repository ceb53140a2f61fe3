//! The instruction set of a tape and its interpreter.
//!
//! A tape is in SSA form: instruction `i` writes register `i` and reads only registers
//! `< i`, so the destination is implicit and never stored. That keeps an instruction at 16
//! bytes and makes the interpreter a single forward pass with no bookkeeping.

use crate::expr::Func;

/// One instruction. Operands are register numbers (indices of earlier instructions).
///
/// `Const` stores the bit pattern of its value rather than the `f64` itself so that the
/// derived `Eq`/`Hash` are exact (bitwise): this is what lets the builder hash-cons
/// constants like any other node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Op {
    /// Reads `inputs[k]`.
    Load(u32),
    /// A constant, as `f64::to_bits`.
    Const(u64),
    /// `a + b`.
    Add(u32, u32),
    /// `a - b`.
    Sub(u32, u32),
    /// `a * b`.
    Mul(u32, u32),
    /// `a / b`.
    Div(u32, u32),
    /// `-a`.
    Neg(u32),
    /// A one-argument function.
    Call1(Func, u32),
    /// A two-argument function (`min`, `max`).
    Call2(Func, u32, u32),
    /// A three-argument function (`clamp`).
    Call3(Func, u32, u32, u32),
}

impl Op {
    /// Calls `f` on every register the instruction reads.
    pub(crate) fn for_each_operand(&self, mut f: impl FnMut(u32)) {
        match *self {
            Op::Load(_) | Op::Const(_) => {}
            Op::Neg(a) | Op::Call1(_, a) => f(a),
            Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) | Op::Call2(_, a, b) => {
                f(a);
                f(b);
            }
            Op::Call3(_, a, b, c) => {
                f(a);
                f(b);
                f(c);
            }
        }
    }

    /// The same instruction with every operand register renamed by `map`.
    pub(crate) fn rename(self, map: impl Fn(u32) -> u32) -> Op {
        match self {
            Op::Load(_) | Op::Const(_) => self,
            Op::Add(a, b) => Op::Add(map(a), map(b)),
            Op::Sub(a, b) => Op::Sub(map(a), map(b)),
            Op::Mul(a, b) => Op::Mul(map(a), map(b)),
            Op::Div(a, b) => Op::Div(map(a), map(b)),
            Op::Neg(a) => Op::Neg(map(a)),
            Op::Call1(f, a) => Op::Call1(f, map(a)),
            Op::Call2(f, a, b) => Op::Call2(f, map(a), map(b)),
            Op::Call3(f, a, b, c) => Op::Call3(f, map(a), map(b), map(c)),
        }
    }
}

/// Runs `ops` over `regs` (at least `ops.len()` long) reading `inputs`.
///
/// Written as one flat loop over a `match` so that the hot path is a jump table and a
/// handful of loads and stores; it never allocates (function calls go through
/// [`Func::apply`] on a stack array, so their semantics match [`crate::expr::Expr::eval`]
/// exactly, including `clamp`'s NaN handling).
///
/// Registers `0..start` are already written (the caller writes the leading constants and
/// loads without dispatching).
#[inline(always)]
pub(crate) fn run(ops: &[Op], start: usize, inputs: &[f64], regs: &mut [f64]) {
    run_in(ops, start, inputs, &mut regs[..ops.len()], |k| k as usize);
}

/// Registers of a tape of at most [`SMALL`] instructions, in a file of exactly that size.
pub(crate) const SMALL: usize = 256;

/// [`run`] for a tape of at most [`SMALL`] instructions: every register number is `< SMALL`
/// (SSA: an operand is an earlier instruction), so indexing with `k % SMALL` reads the same
/// register and needs no bounds check.
#[inline(always)]
pub(crate) fn run_small(ops: &[Op], start: usize, inputs: &[f64], regs: &mut [f64; SMALL]) {
    debug_assert!(ops.len() <= SMALL);
    run_in(ops, start, inputs, regs, |k| k as usize % SMALL);
}

/// The interpreter of both: register `k` is `regs[at(k)]`.
#[inline(always)]
fn run_in<R>(ops: &[Op], start: usize, inputs: &[f64], regs: &mut R, at: impl Fn(u32) -> usize)
where
    R: std::ops::IndexMut<usize, Output = f64> + ?Sized,
{
    for i in start..ops.len() {
        let r = |k: u32| regs[at(k)];
        let v = match ops[i] {
            Op::Load(k) => inputs[k as usize],
            Op::Const(bits) => f64::from_bits(bits),
            Op::Add(a, b) => r(a) + r(b),
            Op::Sub(a, b) => r(a) - r(b),
            Op::Mul(a, b) => r(a) * r(b),
            Op::Div(a, b) => r(a) / r(b),
            Op::Neg(a) => -r(a),
            Op::Call1(f, a) => f.apply(&[r(a)]),
            Op::Call2(f, a, b) => f.apply(&[r(a), r(b)]),
            Op::Call3(f, a, b, c) => f.apply(&[r(a), r(b), r(c)]),
        };
        regs[at(i as u32)] = v;
    }
}
