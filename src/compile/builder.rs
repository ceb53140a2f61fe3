//! The hash-consing graph builder: every node is created at most once, constants are folded
//! as they appear, and the result is pruned to what the outputs need.

use super::op::Op;
use crate::expr::Func;
use std::collections::{BTreeMap, HashMap};

/// A value during compilation: known now, computed from the constants (parameters), or
/// computed at run time in a register.
///
/// Keeping compile-time constants out of the graph until an instruction needs one as an
/// operand means folded sub-expressions leave no dead instructions behind.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Val {
    /// Known at compile time.
    Const(f64),
    /// A function of the constants only: the register of a node of the *prologue* (a
    /// second builder). No decision that shapes the graph looks at its value, so the same
    /// instructions serve any values of the constants; where an instruction needs it as an
    /// operand it becomes a placeholder constant, filled in by [`super::Tape::compile`].
    Def(u32),
    /// The register of a node.
    Reg(u32),
}

/// The prologue's view of a value with no run-time part.
fn lift(v: Val) -> Val {
    match v {
        Val::Def(r) => Val::Reg(r),
        c => c,
    }
}

/// The main graph's view of a prologue value.
fn unlift(v: Val) -> Val {
    match v {
        Val::Reg(r) => Val::Def(r),
        c => c,
    }
}

/// True when an operation on these operands belongs to the prologue: no run-time part,
/// at least one function of the constants.
fn deferred(args: &[Val]) -> bool {
    args.iter().all(|a| !matches!(a, Val::Reg(_))) && args.iter().any(|a| matches!(a, Val::Def(_)))
}

/// What [`Builder::finish`] returns: instructions, output registers, and the prologue.
pub(crate) struct Finished {
    pub ops: Vec<Op>,
    pub outputs: Vec<u32>,
    /// The prologue's instructions (its loads read constants by symbol index) and outputs,
    /// and the main register each output fills (a placeholder `Op::Const`).
    pub prologue: Option<(Vec<Op>, Vec<u32>, Vec<u32>)>,
}

impl From<f64> for Val {
    fn from(c: f64) -> Val {
        Val::Const(c)
    }
}

/// Builds a deduplicated instruction graph in topological (creation) order.
#[derive(Debug, Default)]
pub(crate) struct Builder {
    ops: Vec<Op>,
    /// Node → its register: the hash-consing table.
    index: HashMap<Op, u32>,
    /// Base register → exponent → register of that power, so that later powers of the same
    /// base are built from the ones already computed.
    powers: HashMap<u32, BTreeMap<u32, u32>>,
    /// The builder of the functions of the constants ([`Val::Def`]), created on first use.
    prologue: Option<Box<Builder>>,
    /// Prologue register → the main placeholder register that holds its value.
    placeholders: HashMap<u32, u32>,
}

impl Builder {
    /// The register of `op`, creating the node only if it is new.
    fn node(&mut self, op: Op) -> u32 {
        if let Some(&r) = self.index.get(&op) {
            return r;
        }
        let r = u32::try_from(self.ops.len()).expect("tape exceeds 2^32 instructions");
        self.ops.push(op);
        self.index.insert(op, r);
        r
    }

    fn prologue(&mut self) -> &mut Builder {
        self.prologue.get_or_insert_with(Default::default)
    }

    /// Reads constant `k` (by symbol index) into the prologue.
    pub(crate) fn constant(&mut self, k: usize) -> Val {
        unlift(self.prologue().load(k))
    }

    /// `c^k` (`k ≥ 1`) of a function of the constants, by the prologue's multiplication chain.
    pub(crate) fn def_pow(&mut self, c: u32, k: u32) -> Val {
        unlift(Val::Reg(self.prologue().pow(c, k)))
    }

    /// Reads input `k`.
    pub(crate) fn load(&mut self, k: usize) -> Val {
        let k = u32::try_from(k).expect("input index exceeds 2^32");
        Val::Reg(self.node(Op::Load(k)))
    }

    /// A register holding `v` (a `Const` node for a constant).
    pub(crate) fn reg(&mut self, v: Val) -> u32 {
        match v {
            Val::Reg(r) => r,
            Val::Const(c) => self.node(Op::Const(c.to_bits())),
            Val::Def(p) => {
                if let Some(&r) = self.placeholders.get(&p) {
                    return r;
                }
                // Not hash-consed: two functions of the constants are distinct registers
                // even when their values happen to be equal.
                let r = u32::try_from(self.ops.len()).expect("tape exceeds 2^32 instructions");
                self.ops.push(Op::Const(0));
                self.placeholders.insert(p, r);
                r
            }
        }
    }

    /// `a + b`. Operands are ordered so that `a + b` and `b + a` share a node.
    pub(crate) fn add(&mut self, a: Val, b: Val) -> Val {
        match (a, b) {
            (Val::Const(x), Val::Const(y)) => Val::Const(x + y),
            (Val::Const(z), v) | (v, Val::Const(z)) if z == 0.0 => v,
            _ if deferred(&[a, b]) => unlift(self.prologue().add(lift(a), lift(b))),
            _ => {
                let (x, y) = (self.reg(a), self.reg(b));
                Val::Reg(self.node(Op::Add(x.min(y), x.max(y))))
            }
        }
    }

    /// `a - b`.
    pub(crate) fn sub(&mut self, a: Val, b: Val) -> Val {
        match (a, b) {
            (Val::Const(x), Val::Const(y)) => Val::Const(x - y),
            (v, Val::Const(0.0)) => v,
            _ if deferred(&[a, b]) => unlift(self.prologue().sub(lift(a), lift(b))),
            _ => {
                let (x, y) = (self.reg(a), self.reg(b));
                Val::Reg(self.node(Op::Sub(x, y)))
            }
        }
    }

    /// `a * b`. Multiplying by ±1 costs nothing or a negation. Multiplying by 0 is *not*
    /// folded for a register operand, so `0·∞` stays NaN as in [`crate::expr::Expr::eval`].
    pub(crate) fn mul(&mut self, a: Val, b: Val) -> Val {
        match (a, b) {
            (Val::Const(x), Val::Const(y)) => Val::Const(x * y),
            (Val::Const(z), v) | (v, Val::Const(z)) if z == 1.0 => v,
            (Val::Const(z), v) | (v, Val::Const(z)) if z == -1.0 => self.neg(v),
            _ if deferred(&[a, b]) => unlift(self.prologue().mul(lift(a), lift(b))),
            _ => {
                let (x, y) = (self.reg(a), self.reg(b));
                Val::Reg(self.node(Op::Mul(x.min(y), x.max(y))))
            }
        }
    }

    /// Product of two registers (the common case in monomials).
    pub(crate) fn mul_regs(&mut self, a: u32, b: u32) -> u32 {
        self.node(Op::Mul(a.min(b), a.max(b)))
    }

    /// `a / b`.
    pub(crate) fn div(&mut self, a: Val, b: Val) -> Val {
        match (a, b) {
            (Val::Const(x), Val::Const(y)) => Val::Const(x / y),
            (v, Val::Const(1.0)) => v,
            _ if deferred(&[a, b]) => unlift(self.prologue().div(lift(a), lift(b))),
            _ => {
                let (x, y) = (self.reg(a), self.reg(b));
                Val::Reg(self.node(Op::Div(x, y)))
            }
        }
    }

    /// `-a`; a double negation cancels.
    pub(crate) fn neg(&mut self, a: Val) -> Val {
        match a {
            Val::Const(x) => Val::Const(-x),
            Val::Def(p) => unlift(self.prologue().neg(Val::Reg(p))),
            Val::Reg(r) => match self.ops[r as usize] {
                Op::Neg(inner) => Val::Reg(inner),
                _ => Val::Reg(self.node(Op::Neg(r))),
            },
        }
    }

    /// `f(args)`, evaluated now when every argument is constant.
    pub(crate) fn call(&mut self, f: Func, args: &[Val]) -> Val {
        debug_assert_eq!(args.len(), f.arity());
        if args.iter().all(|a| matches!(a, Val::Const(_))) {
            let mut v = [0.0; 3];
            for (slot, a) in v.iter_mut().zip(args) {
                if let Val::Const(c) = a {
                    *slot = *c;
                }
            }
            return Val::Const(f.apply(&v[..args.len()]));
        }
        if deferred(args) {
            let mut lifted = [Val::Const(0.0); 3];
            for (slot, a) in lifted.iter_mut().zip(args) {
                *slot = lift(*a);
            }
            return unlift(self.prologue().call(f, &lifted[..args.len()]));
        }
        let op = match *args {
            [a] => Op::Call1(f, self.reg(a)),
            [a, b] => {
                let (a, b) = (self.reg(a), self.reg(b));
                Op::Call2(f, a, b)
            }
            [a, b, c] => {
                let (a, b, c) = (self.reg(a), self.reg(b), self.reg(c));
                Op::Call3(f, a, b, c)
            }
            _ => unreachable!("functions take 1 to 3 arguments"),
        };
        Val::Reg(self.node(op))
    }

    /// `base^k` for `k ≥ 1` by multiplications only.
    ///
    /// If two powers of `base` already computed add up to `k` (or one plus `base` itself),
    /// one multiplication suffices; otherwise square-and-multiply (`x^8` = 3 products,
    /// `x^6 = (x^3)^2`), recording every intermediate power for later reuse.
    pub(crate) fn pow(&mut self, base: u32, k: u32) -> u32 {
        assert!(k >= 1, "pow needs a positive exponent");
        if k == 1 {
            return base;
        }
        let known = self.powers.get(&base);
        if let Some(&r) = known.and_then(|m| m.get(&k)) {
            return r;
        }
        let split = known.and_then(|m| {
            m.range(..k).rev().find_map(|(&j, &rj)| match k - j {
                1 => Some((rj, base)),
                rest => m.get(&rest).map(|&rr| (rj, rr)),
            })
        });
        let r = match split {
            Some((a, b)) => self.mul_regs(a, b),
            None if k % 2 == 0 => {
                let h = self.pow(base, k / 2);
                self.mul_regs(h, h)
            }
            None => {
                let h = self.pow(base, k - 1);
                self.mul_regs(h, base)
            }
        };
        self.powers.entry(base).or_default().insert(k, r);
        r
    }

    /// The final instruction list and output registers: nodes no output depends on are
    /// dropped (a node can become dead when, e.g., two terms cancel after parameters are
    /// folded) and the survivors renumbered, keeping their topological order.
    pub(crate) fn finish(mut self, outputs: &[Val]) -> Finished {
        let outs: Vec<u32> = outputs.iter().map(|&v| self.reg(v)).collect();
        let mut live = vec![false; self.ops.len()];
        for &o in &outs {
            live[o as usize] = true;
        }
        // Operands precede their users, so one backward sweep finds every live node.
        for i in (0..self.ops.len()).rev() {
            if live[i] {
                self.ops[i].for_each_operand(|a| live[a as usize] = true);
            }
        }
        // The constants first, then the loads, then the arithmetic (each in creation order,
        // still topological: constants and loads read no register), so that an evaluation
        // writes the first two groups without dispatching on each instruction.
        let mut renumber = vec![u32::MAX; self.ops.len()];
        let mut ops = Vec::with_capacity(live.iter().filter(|&&l| l).count());
        let group = |op: &Op| match op {
            Op::Const(_) => 0,
            Op::Load(_) => 1,
            _ => 2,
        };
        for g in 0..3 {
            for (i, op) in self.ops.iter().enumerate() {
                if live[i] && group(op) == g {
                    renumber[i] = ops.len() as u32;
                    ops.push(op.rename(|a| renumber[a as usize]));
                }
            }
        }
        let outputs = outs.iter().map(|&o| renumber[o as usize]).collect();
        let mut used: Vec<(u32, u32)> = self
            .placeholders
            .iter()
            .filter(|(_, &r)| live[r as usize])
            .map(|(&p, &r)| (renumber[r as usize], p))
            .collect();
        used.sort_unstable();
        let prologue = match self.prologue {
            Some(pro) if !used.is_empty() => {
                let vals: Vec<Val> = used.iter().map(|&(_, p)| Val::Reg(p)).collect();
                let f = pro.finish(&vals);
                debug_assert!(f.prologue.is_none(), "a prologue has no prologue");
                Some((f.ops, f.outputs, used.iter().map(|&(r, _)| r).collect()))
            }
            _ => None,
        };
        Finished {
            ops,
            outputs,
            prologue,
        }
    }
}
