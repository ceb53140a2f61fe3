//! A [`Tape`] as straight-line code: one local per register that computes something, loads
//! replaced by where the value lives, constants written as literals. The arithmetic is the
//! tape's, operation for operation, so the generated code rounds as the runtime does.

use super::emit::{Em, V};
use super::CodegenError;
use crate::compile::{Op, Tape};
use crate::expr::Func;

/// The C name of a one- or two-argument function for doubles.
fn c_name(f: Func) -> &'static str {
    match f {
        Func::Sin => "sin",
        Func::Cos => "cos",
        Func::Tan => "tan",
        Func::Exp => "exp",
        Func::Ln => "log",
        Func::Sqrt => "sqrt",
        Func::Abs => "fabs",
        Func::Tanh => "tanh",
        Func::Atan => "atan",
        Func::Atan2 => "atan2",
        Func::Min => "fmin",
        Func::Max => "fmax",
        Func::Clamp => "clamp",
    }
}

/// Whether a tape calls a function that needs the math library beyond `sqrt`/`fabs`.
pub(crate) fn calls(tape: &Tape) -> Vec<Func> {
    let prologue = tape.prologue().map(|p| p.tape.ops()).unwrap_or(&[]);
    let mut out: Vec<Func> = tape
        .ops()
        .iter()
        .chain(prologue)
        .filter_map(|op| match op {
            Op::Call1(f, _) | Op::Call2(f, ..) | Op::Call3(f, ..) => Some(*f),
            _ => None,
        })
        .collect();
    out.sort();
    out.dedup();
    out
}

/// Writes `tape` with registers named `{prefix}{i}`; `load(k)` is where input `k` lives;
/// `fill(i)` is where output `i` of the tape's prologue (a function of the parameters)
/// lives, `None` to write the value compiled in. Returns the outputs.
///
/// # Errors
///
/// What `load` returns for an input it cannot place.
pub(crate) fn emit(
    em: &mut Em,
    tape: &Tape,
    prefix: &str,
    load: &mut dyn FnMut(usize) -> Result<V, CodegenError>,
    fill: &mut dyn FnMut(usize) -> Option<V>,
) -> Result<Vec<V>, CodegenError> {
    let mut filled = std::collections::HashMap::new();
    for (i, &r) in tape
        .prologue()
        .map(|p| &p.fills[..])
        .unwrap_or(&[])
        .iter()
        .enumerate()
    {
        filled.insert(r as usize, i);
    }
    let mut regs: Vec<V> = Vec::with_capacity(tape.len());
    for (i, op) in tape.ops().iter().enumerate() {
        let value = {
            let r = |k: u32| regs[k as usize].clone();
            let text = |em: &Em, k: u32| em.atom(&regs[k as usize]);
            let expr = match *op {
                Op::Load(k) => Err(load(k as usize)?),
                Op::Const(bits) => Err(filled
                    .get(&i)
                    .and_then(|&k| fill(k))
                    .unwrap_or(V::Lit(f64::from_bits(bits)))),
                Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) => {
                    match (r(a), r(b)) {
                        (V::Lit(x), V::Lit(y)) => Err(V::Lit(match *op {
                            Op::Add(..) => x + y,
                            Op::Sub(..) => x - y,
                            Op::Mul(..) => x * y,
                            _ => x / y,
                        })),
                        // x·1 = x exactly (also for NaN and signed zeros).
                        (V::Lit(one), v) | (v, V::Lit(one))
                            if one == 1.0 && matches!(op, Op::Mul(..)) =>
                        {
                            Err(v)
                        }
                        _ => {
                            let sym = match *op {
                                Op::Add(..) => "+",
                                Op::Sub(..) => "-",
                                Op::Mul(..) => "*",
                                _ => "/",
                            };
                            Ok(format!("{} {sym} {}", text(em, a), text(em, b)))
                        }
                    }
                }
                Op::Neg(a) => match r(a) {
                    V::Lit(x) => Err(V::Lit(-x)),
                    _ => Ok(format!("-{}", text(em, a))),
                },
                Op::Call1(f, a) => Ok(em.call(c_name(f), &[&text(em, a)])),
                Op::Call2(f, a, b) => Ok(em.call(c_name(f), &[&text(em, a), &text(em, b)])),
                Op::Call3(_, a, lo, hi) => {
                    // clamp(v, lo, hi): NaN bounds or lo > hi give NaN (as Func::apply).
                    let (v, lo, hi) = (text(em, a), text(em, lo), text(em, hi));
                    let nan = em.lit(f64::NAN);
                    let inner = em.call("fmin", &[&em.call("fmax", &[&v, &lo]), &hi]);
                    Ok(if em.c() {
                        format!("(({lo} > {hi} || isnan({lo}) || isnan({hi})) ? {nan} : {inner})")
                    } else {
                        format!(
                            "if {lo} > {hi} || {lo}.is_nan() || {hi}.is_nan() {{ {nan} }} else {{ {inner} }}"
                        )
                    })
                }
            };
            expr
        };
        match value {
            Err(v) => regs.push(v),
            Ok(expr) => {
                let name = format!("{prefix}{i}");
                em.decl(&name, &expr);
                regs.push(V::N(name));
            }
        }
    }
    Ok(tape
        .output_regs()
        .iter()
        .map(|&o| regs[o as usize].clone())
        .collect())
}
