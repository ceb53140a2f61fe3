//! Compiled, allocation-free evaluation of groups of expressions.
//!
//! [`Expr::eval`] walks the tree, converts every rational coefficient and recomputes every
//! shared factor each time; that is fine for verification but wasteful when an observer
//! evaluates the same `W`, `L`, `Y`, `ψ` at every integration step. A [`Tape`] compiles a
//! group of expressions once into a flat list of `f64` instructions with
//!
//! - common sub-expressions shared across *all* outputs (every node is hash-consed: the same
//!   operation on the same registers is the same register),
//! - integer powers by multiplication chains that reuse lower powers already computed, and a
//!   negative power as one division by the positive power,
//! - coefficients folded to `f64`, `±1` costing nothing (signs become `+`/`−`),
//! - known parameters and every constant sub-expression evaluated at compile time,
//!
//! and evaluates it with one `match` loop over a caller-provided register file.
//!
//! ```
//! use gpebo::compile::Tape;
//! use gpebo::expr::{Expr, SymId};
//!
//! let (x, y, k) = (Expr::sym(SymId(0)), Expr::sym(SymId(1)), Expr::sym(SymId(2)));
//! let x2 = x.pow(2).unwrap();
//! let outputs = [x2.mul(&y).unwrap(), x2.mul(&k).unwrap().add(&y)]; // x²y, k·x² + y
//! let tape = Tape::compile(&outputs, 3, &[(SymId(2), 3.0)]); // k = 3 is folded
//! let mut scratch = vec![0.0; tape.scratch_len()];
//! let mut out = [0.0; 2];
//! tape.eval(&[2.0, 5.0, f64::NAN], &mut scratch, &mut out);
//! assert_eq!(out, [20.0, 17.0]);
//! ```

mod builder;
mod lower;
mod op;
#[cfg(test)]
mod tests;

use crate::expr::{Expr, SymId};
pub(crate) use op::Op;
use std::fmt;
use std::sync::atomic::{AtomicU64, Ordering};

/// A number no other tape of this process has: what [`Registers`] are checked against.
fn fresh_id() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// A compiled group of expressions sharing one register file ("tape").
///
/// Instruction `i` writes register `i` (SSA), so [`Tape::scratch_len`] equals
/// [`Tape::len`] and every node is computed exactly once per evaluation.
#[derive(Clone, Debug)]
pub struct Tape {
    ops: Vec<Op>,
    /// Register holding each output.
    outputs: Vec<u32>,
    n_inputs: usize,
    /// The values of the leading `Const` instructions (registers `0..consts.len()`).
    consts: Vec<f64>,
    /// The inputs read by the `Load` instructions that follow them.
    loads: Vec<u32>,
    /// How the constants' contributions were computed, when there are any.
    prologue: Option<Box<Prologue>>,
    /// Which [`Registers`] hold this tape's constants (a clone has the same constants, so
    /// the same id).
    id: u64,
}

/// A register file kept for one [`Tape`], with the tape's constants already written
/// ([`Tape::registers`]): [`Tape::eval_with`] then only gathers the inputs and runs the
/// arithmetic. For a tape evaluated at every stage of a step, where copying the constants
/// again is a noticeable part of a small tape's cost.
///
/// ```
/// use gpebo::compile::Tape;
/// use gpebo::expr::{Expr, SymId};
///
/// let (x, k) = (Expr::sym(SymId(0)), Expr::sym(SymId(1)));
/// let tape = Tape::compile(&[x.mul(&k).unwrap()], 2, &[(SymId(1), 3.0)]); // 3·x
/// let mut regs = tape.registers();
/// let mut out = [0.0];
/// for x in [1.0, 2.0] {
///     tape.eval_with(&[x, f64::NAN], &mut regs, &mut out);
///     assert_eq!(out[0], 3.0 * x);
/// }
/// ```
#[derive(Clone, Debug)]
pub struct Registers {
    tape: u64,
    /// Registers `inputs.start..inputs.end` take the loads ([`Registers::inputs_mut`]).
    inputs: std::ops::Range<usize>,
    regs: Vec<f64>,
}

impl Registers {
    /// The registers the tape's inputs are loaded into, in the order of [`Tape::loads`]:
    /// a caller that knows where each input comes from writes them here and calls
    /// [`Tape::eval_loaded`] (no input slice indexed by symbol in between). A register
    /// not written keeps its last value.
    pub fn inputs_mut(&mut self) -> &mut [f64] {
        &mut self.regs[self.inputs.clone()]
    }
}

/// The functions of the constants a [`Tape`] uses, as a tape of their own.
///
/// Compilation computes every coefficient that involves a constant with these
/// instructions (not with ad hoc folding), and no decision that shapes the main tape looks
/// at a constant's value; so generated code can run the prologue once for other values of
/// the constants (parameters given at run time) and then the main instructions, and round
/// exactly as the runtime does for the values compiled in.
#[derive(Clone, Debug)]
pub(crate) struct Prologue {
    /// Its loads read constants by symbol index.
    pub(crate) tape: Tape,
    /// The main register (an `Op::Const`) each output of `tape` fills.
    pub(crate) fills: Vec<u32>,
    /// The constants' values compiled in, by symbol index.
    pub(crate) values: Vec<(usize, f64)>,
}

/// Number of instructions of each kind in a [`Tape`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct OpCounts {
    /// Reads of an input.
    pub loads: usize,
    /// Constants written to a register.
    pub consts: usize,
    /// Additions.
    pub adds: usize,
    /// Subtractions.
    pub subs: usize,
    /// Multiplications (including those of power chains).
    pub muls: usize,
    /// Divisions.
    pub divs: usize,
    /// Negations.
    pub negs: usize,
    /// Calls of elementary functions (`sin`, `exp`, `min`, `clamp`, ...).
    pub calls: usize,
}

impl OpCounts {
    /// Arithmetic operations and function calls: everything but loads and constants.
    pub fn arithmetic(&self) -> usize {
        self.adds + self.subs + self.muls + self.divs + self.negs + self.calls
    }
}

impl fmt::Display for OpCounts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} add, {} sub, {} mul, {} div, {} neg, {} call ({} loads, {} constants)",
            self.adds,
            self.subs,
            self.muls,
            self.divs,
            self.negs,
            self.calls,
            self.loads,
            self.consts
        )
    }
}

impl Tape {
    /// Compiles `outputs` (expressions over symbols with ids `< n_inputs`). Inputs are read
    /// from a slice indexed by [`SymId::index`].
    ///
    /// `constants`: symbols whose values are known at compile time (model parameters); they
    /// are folded in, together with every sub-expression that depends only on them, and
    /// their slots of the input slice are never read.
    ///
    /// Every coefficient that involves a constant is computed once, here, by instructions
    /// that do not depend on the constants' values (a coefficient equal to 0 or 1 still
    /// multiplies), so the arithmetic is the same whatever the values: code generation
    /// relies on it to take parameters at run time and still round as the runtime does.
    /// The tape and [`Expr::eval`] agree up to rounding.
    ///
    /// # Panics
    /// If an expression mentions a symbol that is neither constant nor `< n_inputs`.
    pub fn compile(outputs: &[Expr], n_inputs: usize, constants: &[(SymId, f64)]) -> Tape {
        let mut lower = lower::Lowerer::new(n_inputs, constants);
        let vals: Vec<_> = outputs.iter().map(|e| lower.expr(e)).collect();
        let f = lower.builder.finish(&vals);
        let (mut ops, outputs) = (f.ops, f.outputs);
        let prologue = f.prologue.map(|(pro_ops, pro_outputs, fills)| {
            let width = constants
                .iter()
                .map(|(s, _)| s.index() + 1)
                .max()
                .unwrap_or(0);
            let mut values = vec![f64::NAN; width];
            for &(s, v) in constants {
                values[s.index()] = v;
            }
            let tape = Tape::from_parts(pro_ops, pro_outputs, width, None);
            let mut scratch = vec![0.0; tape.scratch_len()];
            let mut out = vec![0.0; tape.n_outputs()];
            tape.eval(&values, &mut scratch, &mut out);
            for (&r, v) in fills.iter().zip(&out) {
                ops[r as usize] = Op::Const(v.to_bits());
            }
            Box::new(Prologue {
                tape,
                fills,
                values: constants.iter().map(|&(s, v)| (s.index(), v)).collect(),
            })
        });
        Tape::from_parts(ops, outputs, n_inputs, prologue)
    }

    /// A tape of finished instructions (constants first, then loads: see `Builder::finish`).
    fn from_parts(
        ops: Vec<Op>,
        outputs: Vec<u32>,
        n_inputs: usize,
        prologue: Option<Box<Prologue>>,
    ) -> Tape {
        // `finish` puts the constants first and the loads next.
        let consts = ops
            .iter()
            .map_while(|op| match op {
                Op::Const(bits) => Some(f64::from_bits(*bits)),
                _ => None,
            })
            .collect::<Vec<_>>();
        let loads: Vec<u32> = ops[consts.len()..]
            .iter()
            .map_while(|op| match op {
                Op::Load(k) => Some(*k),
                _ => None,
            })
            .collect();
        Tape {
            ops,
            outputs,
            n_inputs,
            consts,
            loads,
            prologue,
            id: fresh_id(),
        }
    }

    /// Number of instructions (for reporting the arithmetic of a step).
    pub fn len(&self) -> usize {
        self.ops.len()
    }

    /// True when the tape has no instructions (it has no outputs).
    pub fn is_empty(&self) -> bool {
        self.ops.is_empty()
    }

    /// Number of outputs.
    pub fn n_outputs(&self) -> usize {
        self.outputs.len()
    }

    /// Length the input slice of [`Tape::eval`] must have at least.
    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    /// Count of operations by kind (adds, muls, divs, function calls), for reporting.
    pub fn op_counts(&self) -> OpCounts {
        let mut c = OpCounts::default();
        for op in &self.ops {
            match op {
                Op::Load(_) => c.loads += 1,
                Op::Const(_) => c.consts += 1,
                Op::Add(..) => c.adds += 1,
                Op::Sub(..) => c.subs += 1,
                Op::Mul(..) => c.muls += 1,
                Op::Div(..) => c.divs += 1,
                Op::Neg(_) => c.negs += 1,
                Op::Call1(..) | Op::Call2(..) | Op::Call3(..) => c.calls += 1,
            }
        }
        c
    }

    /// Length of the register file [`Tape::eval`] needs.
    pub fn scratch_len(&self) -> usize {
        self.ops.len()
    }

    /// Evaluates into `out` (len = outputs.len()), using `scratch` (len ≥
    /// [`Tape::scratch_len`]) as registers. Does not allocate.
    ///
    /// # Panics
    /// If `inputs` is shorter than [`Tape::n_inputs`], `scratch` shorter than
    /// [`Tape::scratch_len`] or `out` not [`Tape::n_outputs`] long.
    pub fn eval(&self, inputs: &[f64], scratch: &mut [f64], out: &mut [f64]) {
        assert!(inputs.len() >= self.n_inputs, "tape: input slice too short");
        assert!(scratch.len() >= self.ops.len(), "tape: scratch too short");
        assert_eq!(
            out.len(),
            self.outputs.len(),
            "tape: wrong number of outputs"
        );
        let (nc, nl) = (self.consts.len(), self.loads.len());
        scratch[..nc].copy_from_slice(&self.consts);
        for (r, &k) in scratch[nc..nc + nl].iter_mut().zip(&self.loads) {
            *r = inputs[k as usize];
        }
        op::run(&self.ops, nc + nl, inputs, scratch);
        for (o, &r) in out.iter_mut().zip(&self.outputs) {
            *o = scratch[r as usize];
        }
    }

    /// A register file for [`Tape::eval_with`], with this tape's constants written.
    pub fn registers(&self) -> Registers {
        // A small tape gets a file of exactly `SMALL` registers (see `eval_with`).
        let len = if self.ops.len() <= op::SMALL {
            op::SMALL
        } else {
            self.ops.len()
        };
        let mut regs = vec![0.0; len];
        regs[..self.consts.len()].copy_from_slice(&self.consts);
        let nc = self.consts.len();
        Registers {
            tape: self.id,
            inputs: nc..nc + self.loads.len(),
            regs,
        }
    }

    /// [`Tape::eval`] into registers made by [`Tape::registers`] of this tape (or of a
    /// clone of it): the same values, without copying the constants again. Does not
    /// allocate.
    ///
    /// # Panics
    /// If `regs` were made for another tape, `inputs` is shorter than [`Tape::n_inputs`] or
    /// `out` not [`Tape::n_outputs`] long.
    pub fn eval_with(&self, inputs: &[f64], regs: &mut Registers, out: &mut [f64]) {
        assert_eq!(regs.tape, self.id, "tape: registers of another tape");
        assert!(inputs.len() >= self.n_inputs, "tape: input slice too short");
        for (r, &k) in regs.inputs_mut().iter_mut().zip(&self.loads) {
            *r = inputs[k as usize];
        }
        self.eval_loaded(regs, out);
    }

    /// The inputs the tape reads (indices into [`Tape::eval`]'s input slice), in the order
    /// of [`Registers::inputs_mut`].
    pub fn loads(&self) -> &[u32] {
        &self.loads
    }

    /// [`Tape::eval_with`] with the inputs already written into
    /// [`Registers::inputs_mut`]. Does not allocate.
    ///
    /// # Panics
    /// If `regs` were made for another tape or `out` is not [`Tape::n_outputs`] long.
    pub fn eval_loaded(&self, regs: &mut Registers, out: &mut [f64]) {
        assert_eq!(regs.tape, self.id, "tape: registers of another tape");
        assert_eq!(
            out.len(),
            self.outputs.len(),
            "tape: wrong number of outputs"
        );
        let inputs: &[f64] = &[];
        // Registers `0..nc` hold the constants since `registers`, the next `nl` the
        // inputs: `run` writes only from `nc + nl` on (a `Load` after them reads
        // nothing: the builder puts every load first).
        let (nc, nl) = (self.consts.len(), self.loads.len());
        if let Ok(small) = <&mut [f64; op::SMALL]>::try_from(&mut regs.regs[..]) {
            // At most `SMALL` instructions (`registers` made the file that size).
            op::run_small(&self.ops, nc + nl, inputs, small);
            for (o, &r) in out.iter_mut().zip(&self.outputs) {
                *o = small[r as usize % op::SMALL];
            }
        } else {
            let regs = &mut regs.regs[..self.ops.len()];
            op::run(&self.ops, nc + nl, inputs, regs);
            for (o, &r) in out.iter_mut().zip(&self.outputs) {
                *o = regs[r as usize];
            }
        }
    }
}

/// The listing, one instruction per line (`r5 = mul r2 r4`), then the output registers.
impl fmt::Display for Tape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, op) in self.ops.iter().enumerate() {
            write!(f, "r{i} = ")?;
            match *op {
                Op::Load(k) => writeln!(f, "in[{k}]")?,
                Op::Const(bits) => writeln!(f, "{:?}", f64::from_bits(bits))?,
                Op::Add(a, b) => writeln!(f, "r{a} + r{b}")?,
                Op::Sub(a, b) => writeln!(f, "r{a} - r{b}")?,
                Op::Mul(a, b) => writeln!(f, "r{a} * r{b}")?,
                Op::Div(a, b) => writeln!(f, "r{a} / r{b}")?,
                Op::Neg(a) => writeln!(f, "-r{a}")?,
                Op::Call1(g, a) => writeln!(f, "{}(r{a})", g.name())?,
                Op::Call2(g, a, b) => writeln!(f, "{}(r{a}, r{b})", g.name())?,
                Op::Call3(g, a, b, c) => writeln!(f, "{}(r{a}, r{b}, r{c})", g.name())?,
            }
        }
        let outs: Vec<String> = self.outputs.iter().map(|r| format!("r{r}")).collect();
        writeln!(f, "out = [{}]", outs.join(", "))
    }
}

/// What code generation reads of a tape (crate-internal).
impl Tape {
    /// The instructions, in SSA order (instruction `i` writes register `i`).
    pub(crate) fn ops(&self) -> &[Op] {
        &self.ops
    }

    /// The register of each output.
    pub(crate) fn output_regs(&self) -> &[u32] {
        &self.outputs
    }

    /// The functions of the constants, when the tape uses any.
    pub(crate) fn prologue(&self) -> Option<&Prologue> {
        self.prologue.as_deref()
    }

    /// The same instructions with the constants' contributions recomputed for other values
    /// (by symbol index; constants not named keep theirs): what generated code with
    /// run-time parameters computes.
    #[cfg(test)]
    pub(crate) fn with_constants(&self, values: &[(usize, f64)]) -> Tape {
        let mut t = self.clone();
        // Other constants: registers made for `self` must not serve it.
        t.id = fresh_id();
        if let Some(pro) = &self.prologue {
            let mut inputs = vec![f64::NAN; pro.tape.n_inputs];
            for &(s, v) in pro.values.iter().chain(values) {
                if s < inputs.len() {
                    inputs[s] = v;
                }
            }
            let mut scratch = vec![0.0; pro.tape.scratch_len()];
            let mut out = vec![0.0; pro.tape.n_outputs()];
            pro.tape.eval(&inputs, &mut scratch, &mut out);
            for (&r, v) in pro.fills.iter().zip(&out) {
                t.ops[r as usize] = Op::Const(v.to_bits());
                t.consts[r as usize] = *v;
            }
        }
        t
    }
}
