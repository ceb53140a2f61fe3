//! The runtime's [`crate::estimation::Tridiagonal`] unrolled for one size: the Householder
//! reduction, the warm-started Laguerre iteration for `λ_max` (its memory in `st.tlast`,
//! `st.tmargin`), the continuants of `det(I − cT)`, `adj(I − cT) w`, and `Q`, `Qᵀ` applied
//! to vectors, operation for operation in the runtime's order.

// Indices are the runtime's: the loops say which entry each line of generated code computes.
#![allow(clippy::needless_range_loop)]

use super::emit::{Em, V};
use crate::estimation::tridiagonal::{MAX_STEPS, MIN_MARGIN, SCALE_HIGH, SCALE_LOW};

/// The names the reduction leaves: `T`'s diagonal and off-diagonal, and the reflectors.
pub(crate) struct Tri {
    m: usize,
    alpha: Vec<String>,
    beta: Vec<String>,
    /// `tau[k]`, the reflector's scale (0: none).
    tau: Vec<String>,
    /// `v[k][i]`, entry `i` (> k) of reflector `k`.
    v: Vec<Vec<String>>,
}

/// The runtime's `dot2` order: the even terms and the odd terms each summed left to right,
/// then added.
fn sum2(terms: &[String]) -> String {
    let even: Vec<&str> = terms.iter().step_by(2).map(String::as_str).collect();
    let odd: Vec<&str> = terms
        .iter()
        .skip(1)
        .step_by(2)
        .map(String::as_str)
        .collect();
    if odd.is_empty() {
        even.join(" + ")
    } else {
        format!("({}) + ({})", even.join(" + "), odd.join(" + "))
    }
}

fn a(i: usize, j: usize) -> String {
    format!("ta_{}_{}", i.min(j), i.max(j))
}

/// `Tridiagonal::reduce` of the symmetric `f` (upper triangle read).
pub(crate) fn reduce(em: &mut Em, m: usize, f: &dyn Fn(usize, usize) -> V) -> Tri {
    let zero = em.lit(0.0);
    em.decl_mut("tam", &zero);
    for i in 0..m {
        for j in i..m {
            let t = em.atom(&f(i, j));
            em.decl_mut(&a(i, j), &t);
            let abs = em.call("fabs", &[&a(i, j)]);
            em.set("tam", &em.call("fmax", &["tam", &abs]));
        }
    }
    // The runtime's exact power-of-two scaling of inputs far from 1.
    em.decl_mut("tup", &em.lit(1.0));
    let fin = em.isfinite("tam");
    // f32 has its own range: 2^±40 leaves room for the squares of a column.
    let (lo, hi) = match em.float {
        super::Float::F64 => (SCALE_LOW, SCALE_HIGH),
        super::Float::F32 => (2f64.powi(-40), 2f64.powi(40)),
    };
    em.if_(&format!(
        "{fin} && tam > {zero} && (tam < {} || tam > {})",
        em.lit(lo),
        em.lit(hi)
    ));
    pow2_above(em, "tam", "tsu");
    em.set("tup", "tsu");
    em.decl("tdown", &format!("{} / tsu", em.lit(1.0)));
    for i in 0..m {
        for j in i..m {
            em.set(&a(i, j), &format!("{} * tdown", a(i, j)));
        }
    }
    em.close();
    let nr = m.saturating_sub(2);
    let mut tau = Vec::new();
    let mut beta = Vec::new();
    let mut v = Vec::new();
    for k in 0..nr {
        let n0 = k + 1;
        let x0 = a(k, n0);
        let (tk, bk, v0) = (format!("tt{k}"), format!("tb{k}"), format!("tv{k}"));
        em.decl_mut(&tk, &zero);
        em.decl_mut(&bk, &x0);
        em.decl_mut(&v0, &zero);
        let sq: Vec<String> = (n0 + 1..m).map(|j| format!("{0} * {0}", a(k, j))).collect();
        let sig = format!("ts{k}");
        em.decl(&sig, &sum2(&sq));
        let mut vk = vec![String::new(); m];
        vk[n0] = v0.clone();
        for (j, e) in vk.iter_mut().enumerate().skip(n0 + 1) {
            *e = a(k, j);
        }
        em.if_(&format!("{sig} != {zero}"));
        em.decl("tmu", &em.call("sqrt", &[&format!("{x0} * {x0} + {sig}")]));
        em.if_(&format!("{x0} < {zero}"));
        em.set(&v0, &format!("{x0} - tmu"));
        em.set(&bk, "tmu");
        em.else_();
        em.set(&v0, &format!("{x0} + tmu"));
        em.set(&bk, "(-tmu)");
        em.close();
        em.set(
            &tk,
            &format!(
                "{} / (tmu * (tmu + {}))",
                em.lit(1.0),
                em.call("fabs", &[&x0])
            ),
        );
        // p = τ S v, w = p − (τ/2)(pᵀv) v, S ← S − v wᵀ − w vᵀ.
        for i in n0..m {
            let terms: Vec<String> = (n0..m)
                .map(|j| format!("{} * {}", a(i, j), vk[j]))
                .collect();
            em.decl(&format!("tp{i}"), &format!("{tk} * ({})", sum2(&terms)));
        }
        let pv: Vec<String> = (n0..m).map(|i| format!("tp{i} * {}", vk[i])).collect();
        em.decl("tpv", &sum2(&pv));
        em.decl("tk", &format!("{} * {tk} * tpv", em.lit(0.5)));
        for i in n0..m {
            em.decl(&format!("tw{i}"), &format!("tp{i} - tk * {}", vk[i]));
        }
        for i in n0..m {
            for j in i..m {
                let x = a(i, j);
                em.set(
                    &x,
                    &format!("{x} - ({} * tw{j} + tw{i} * {})", vk[i], vk[j]),
                );
            }
        }
        em.close();
        tau.push(tk);
        beta.push(bk);
        v.push(vk);
    }
    if m >= 2 {
        beta.push(a(m - 2, m - 1));
    }
    let mut alpha = Vec::new();
    for i in 0..m {
        let name = format!("tA{i}");
        em.decl(&name, &format!("{} * tup", a(i, i)));
        alpha.push(name);
    }
    let beta = beta
        .iter()
        .enumerate()
        .map(|(k, b)| {
            let name = format!("tB{k}");
            em.decl(&name, &format!("{b} * tup"));
            name
        })
        .collect();
    Tri {
        m,
        alpha,
        beta,
        tau,
        v,
    }
}

/// `Tridiagonal::max_eigenvalue`: declares `tl` (λ_max) and updates `st.tlast`, `st.tmargin`.
pub(crate) fn max_eigenvalue(em: &mut Em, tri: &Tri) -> String {
    let m = tri.m;
    let (al, be) = (&tri.alpha, &tri.beta);
    let zero = em.lit(0.0);
    let last_st = em.st("tlast");
    let margin_st = em.st("tmargin");
    if m == 1 {
        // ‖T‖∞ = |α0|: the runtime returns its Gershgorin bound α0 + 0, or NaN.
        let fin = em.isfinite(&al[0]);
        let nan = em.lit(f64::NAN);
        if em.c() {
            em.decl("tl", &format!("{fin} ? ({} + {zero}) : {nan}", al[0]));
        } else {
            em.decl(
                "tl",
                &format!("if {fin} {{ {} + {zero} }} else {{ {nan} }}", al[0]),
            );
        }
        em.set(&last_st, "tl");
        let _ = margin_st;
        return "tl".into();
    }
    let absb: Vec<String> = (0..m - 1).map(|i| em.call("fabs", &[&be[i]])).collect();
    em.decl_mut("tn", &zero);
    em.decl_mut("tg", &em.lit(f64::NEG_INFINITY));
    for i in 0..m {
        let r = match i {
            0 => format!("{} + {zero}", absb[0]),
            i if i == m - 1 => format!("{zero} + {}", absb[m - 2]),
            i => format!("{} + {}", absb[i], absb[i - 1]),
        };
        em.open("");
        em.decl("tr", &r);
        em.set(
            "tn",
            &em.call(
                "fmax",
                &["tn", &format!("{} + tr", em.call("fabs", &[&al[i]]))],
            ),
        );
        em.set("tg", &em.call("fmax", &["tg", &format!("{} + tr", al[i])]));
        em.close();
    }
    let fin: Vec<String> = al
        .iter()
        .chain(&be[..m - 1])
        .map(|x| em.isfinite(x))
        .collect();
    em.decl_mut("tl", &em.lit(f64::NAN));
    em.if_(&fin.join(" && "));
    em.if_(&format!("tn == {zero}"));
    em.set("tl", "tg");
    em.else_();
    // s = 2^e with tn / s in [0.5, 1), as the runtime's `pow2_above`.
    pow2_above(em, "tn", "tsc");
    em.decl("tinv", &format!("{} / tsc", em.lit(1.0)));
    for (i, x) in al.iter().enumerate() {
        em.decl(&format!("tal{i}"), &format!("{x} * tinv"));
    }
    for (i, x) in be.iter().enumerate().take(m - 1) {
        em.decl(&format!("tbe{i}"), &format!("{x} * tinv"));
        em.decl(&format!("tb2{i}"), &format!("tbe{i} * tbe{i}"));
    }
    em.decl("tsn", "tn * tinv");
    // 4ε of the float type (f32 code cannot get closer than its own ε and would otherwise
    // run to the step limit); in f64 the runtime's (4ε)·‖T‖∞, folded the same way.
    let tol = match em.float {
        super::Float::F64 => em.lit(4.0 * f64::EPSILON),
        super::Float::F32 => em.lit(4.0 * f32::EPSILON as f64),
    };
    em.decl("ttol", &format!("{tol} * tsn"));
    em.decl("tgs", "tg * tinv");
    em.decl("tlast", &format!("{last_st} * tinv"));
    em.decl_mut("tmar", &em.call("fmax", &[&margin_st, &em.lit(MIN_MARGIN)]));
    em.decl_mut("tx", "tgs");
    let (tru, fal) = if em.c() {
        ("1", "0")
    } else {
        ("true", "false")
    };
    if em.c() {
        em.line("int twarm = 0;");
    } else {
        em.line("let mut twarm: bool = false;");
    }
    em.if_(&em.isfinite("tlast"));
    em.decl("txw", "tlast + tmar * tsn");
    em.if_("txw < tgs");
    em.set("tx", "txw");
    em.set("twarm", tru);
    em.close();
    em.close();
    if em.c() {
        em.open(format!("for (int tit = 0; tit < {MAX_STEPS}; tit++)"));
    } else {
        em.open(format!("for _ in 0..{MAX_STEPS}"));
    }
    em.decl_mut("cp0", &em.lit(1.0));
    em.decl_mut("cp1", "tal0 - tx");
    em.decl_mut("cq0", &zero);
    em.decl_mut("cq1", &em.lit(-1.0));
    em.decl_mut("cr0", &zero);
    em.decl_mut("cr1", &zero);
    if em.c() {
        em.line(format!("int tab = cp1 < {zero};"));
    } else {
        em.line(format!("let mut tab: bool = cp1 < {zero};"));
    }
    let two = em.lit(2.0);
    for i in 1..m {
        em.open("");
        em.decl("cd", &format!("tal{i} - tx"));
        em.decl("cp2", &format!("cd * cp1 - tb2{} * cp0", i - 1));
        em.decl("cq2", &format!("cd * cq1 - cp1 - tb2{} * cq0", i - 1));
        em.decl(
            "cr2",
            &format!("cd * cr1 - {two} * cq1 - tb2{} * cr0", i - 1),
        );
        em.set("tab", &format!("tab && cp2 * cp1 < {zero}"));
        em.set("cp0", "cp1");
        em.set("cp1", "cp2");
        em.set("cq0", "cq1");
        em.set("cq1", "cq2");
        em.set("cr0", "cr1");
        em.set("cr1", "cr2");
        em.close();
    }
    em.if_("!tab");
    em.if_("twarm");
    em.set("tmar", &format!("tmar * {}", em.lit(4.0)));
    em.set("tx", "tlast + tmar * tsn");
    em.if_("tx >= tgs");
    em.set("tx", "tgs");
    em.set("twarm", fal);
    em.close();
    em.line("continue;");
    em.close();
    em.line("break;");
    em.close();
    em.set("twarm", fal);
    let n = m as f64;
    em.decl("tG", "cq1 / cp1");
    em.decl("tH", "tG * tG - cr1 / cp1");
    em.decl(
        "tspr",
        &em.call("fmax", &[&format!("{} * tH - tG * tG", em.lit(n)), &zero]),
    );
    em.decl(
        "tstep",
        &format!(
            "{} / (tG + {})",
            em.lit(n),
            em.call("sqrt", &[&format!("{} * tspr", em.lit(n - 1.0))])
        ),
    );
    let sfin = em.isfinite("tstep");
    em.if_(&format!("!(tstep > ttol && {sfin})"));
    em.if_(&format!("tstep > {zero} && {sfin}"));
    em.set("tx", "tx - tstep");
    em.close();
    em.line("break;");
    em.close();
    em.set("tx", "tx - tstep");
    em.close();
    em.if_(&em.isfinite("tlast"));
    em.set(
        &margin_st,
        &em.call(
            "fmax",
            &[
                &format!("{two} * {} / tsn", em.call("fabs", &["tx - tlast"])),
                &format!("{} * tmar", em.lit(0.5)),
            ],
        ),
    );
    em.close();
    em.set("tl", "tx * tsc");
    em.close();
    em.close();
    em.set(&last_st, "tl");
    "tl".into()
}

/// `let out = 2^e` with `x / out` in [0.5, 1) (the runtime's `pow2_above`, exact).
fn pow2_above(em: &mut Em, x: &str, out: &str) {
    let f32 = em.float == super::Float::F32;
    let (lo, hi) = if f32 { (-126, 127) } else { (-1022, 1023) };
    if em.c() {
        em.line(format!("int {out}e;"));
        let fr = em.call("frexp", &[x, &format!("&{out}e")]);
        em.line(format!("(void){fr};"));
        em.line(format!("if ({out}e < {lo}) {out}e = {lo};"));
        em.line(format!("if ({out}e > {hi}) {out}e = {hi};"));
        let one = em.lit(1.0);
        em.decl(out, &em.call("ldexp", &[&one, &format!("{out}e")]));
    } else if f32 {
        em.line(format!(
            "let {out}b: i32 = (({x}.to_bits() >> 23) & 0xff) as i32;"
        ));
        em.line(format!(
            "let {out}e: i32 = (if {out}b == 0 {{ {lo} }} else {{ {out}b - 126 }}).clamp({lo}, {hi});"
        ));
        em.line(format!(
            "let {out}: f32 = f32::from_bits((({out}e + 127) as u32) << 23);"
        ));
    } else {
        em.line(format!(
            "let {out}b: i64 = (({x}.to_bits() >> 52) & 0x7ff) as i64;"
        ));
        em.line(format!(
            "let {out}e: i64 = (if {out}b == 0 {{ {lo} }} else {{ {out}b - 1022 }}).clamp({lo}, {hi});"
        ));
        em.line(format!(
            "let {out}: f64 = f64::from_bits((({out}e + 1023) as u64) << 52);"
        ));
    }
}

/// `x ← Qᵀ x` (`back` false) or `x ← Q x` on the mutable locals `x`.
pub(crate) fn apply(em: &mut Em, tri: &Tri, x: &[String], back: bool) {
    let m = tri.m;
    let nr = m.saturating_sub(2);
    for kk in 0..nr {
        let k = if back { nr - 1 - kk } else { kk };
        let tk = &tri.tau[k];
        em.if_(&format!("{tk} != {}", em.lit(0.0)));
        let terms: Vec<String> = (k + 1..m)
            .map(|i| format!("{} * {}", tri.v[k][i], x[i]))
            .collect();
        em.decl("td", &format!("{tk} * ({})", terms.join(" + ")));
        for i in k + 1..m {
            em.set(&x[i], &format!("{} - td * {}", x[i], tri.v[k][i]));
        }
        em.close();
    }
}

/// `Tridiagonal::shifted_adjugate(c, w, out)`: declares the mutable locals `out` (adj w)
/// and returns the name of `det(I − cT)`.
pub(crate) fn shifted_adjugate(
    em: &mut Em,
    tri: &Tri,
    c: &str,
    w: &[String],
    out: &[String],
) -> String {
    let m = tri.m;
    let (al, be) = (&tri.alpha, &tri.beta);
    let one = em.lit(1.0);
    if m == 1 {
        em.decl_mut(&out[0], &w[0]);
        em.decl("tth1", &format!("{one} - {c} * {}", al[0]));
        return "tth1".into();
    }
    let th = |i: usize| format!("tth{i}");
    let ph = |i: usize| format!("tph{i}");
    let ce = |i: usize| format!("tce{i}");
    for i in 0..m - 1 {
        em.decl(&ce(i), &format!("{c} * {}", be[i]));
    }
    em.decl(&th(0), &one);
    em.decl(&th(1), &format!("{one} - {c} * {}", al[0]));
    for i in 1..m {
        em.decl(
            &th(i + 1),
            &format!(
                "({one} - {c} * {}) * {} - {} * {} * {}",
                al[i],
                th(i),
                ce(i - 1),
                ce(i - 1),
                th(i - 1)
            ),
        );
    }
    em.decl(&ph(m), &one);
    em.decl(&ph(m - 1), &format!("{one} - {c} * {}", al[m - 1]));
    // φ_0 (= det) is not read: the runtime computes it, the generated code leaves it out.
    for i in (1..m.saturating_sub(1)).rev() {
        em.decl(
            &ph(i),
            &format!(
                "({one} - {c} * {}) * {} - {} * {} * {}",
                al[i],
                ph(i + 1),
                ce(i),
                ce(i),
                ph(i + 2)
            ),
        );
    }
    let sf = |i: usize| format!("tsf{i}");
    em.decl(&sf(m - 1), &w[m - 1]);
    for i in (0..m - 1).rev() {
        em.decl(
            &sf(i),
            &format!("{} * {} + {c} * {} * {}", ph(i + 1), w[i], be[i], sf(i + 1)),
        );
    }
    em.decl_mut(&out[0], &sf(0));
    em.decl_mut("tR", &em.lit(0.0));
    for i in 1..m {
        em.set(
            "tR",
            &format!("{c} * {} * (tR + {} * {})", be[i - 1], th(i - 1), w[i - 1]),
        );
        em.decl_mut(
            &out[i],
            &format!("{} * {} + {} * tR", th(i), sf(i), ph(i + 1)),
        );
    }
    th(m)
}
