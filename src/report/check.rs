//! The report of `gpebo check`.

use super::{num, sci, texts};
use crate::immersion::check::CheckReport;
use crate::model::Model;
use serde_json::{json, Value};
use std::fmt::Write;

/// Text report of a check.
pub fn check_text(m: &Model, r: &CheckReport) -> String {
    let syms = &m.symbols;
    let mut s = format!("{}  ({})\n", m.name, m.path);
    let _ = writeln!(s, "proposed z = [{}]", texts(&r.z, syms).join(", "));
    let has_wl = m.proposed.as_ref().is_some_and(|p| p.w.is_some());
    if !has_wl {
        match &r.derived {
            Some(d) => {
                let _ = writeln!(s, "no W, L proposed; derived in these coordinates:");
                s.push_str(&super::matrix_text(&d.w, syms, "  "));
                let _ = writeln!(s, "  L = [{}]", texts(&d.l, syms).join(", "));
                if d.nz() > r.z.len() {
                    let _ = writeln!(
                        s,
                        "  (needed {} more coordinates: {})",
                        d.nz() - r.z.len(),
                        texts(&d.z[r.z.len()..], syms).join(", ")
                    );
                }
                let _ = writeln!(
                    s,
                    "  verified: {}",
                    if d.verification.verified { "yes" } else { "NO" }
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "these coordinates do not close: {}",
                    r.derive_error.clone().unwrap_or_default()
                );
            }
        }
        return s;
    }
    if r.wrong.is_empty() {
        let _ = writeln!(
            s,
            "correct: every row of dz/dt = W z + L holds ({} of {} exactly, max relative residual {})",
            r.proved_rows.len(),
            r.z.len(),
            sci(r.relative_residual)
        );
        return s;
    }
    let _ = writeln!(
        s,
        "WRONG: {} of {} rows do not hold",
        r.wrong.len(),
        r.z.len()
    );
    for w in &r.wrong {
        let _ = writeln!(
            s,
            "  row {} (d/dt of {}):",
            w.row + 1,
            r.z[w.row].to_text(syms)
        );
        let _ = writeln!(
            s,
            "    printed W row: [{}], L: {}",
            texts(&w.proposed_w, syms).join(", "),
            w.proposed_l.to_text(syms)
        );
        if let (Some(cw), Some(cl)) = (&w.correct_w, &w.correct_l) {
            let _ = writeln!(
                s,
                "    correct W row: [{}], L: {}",
                texts(cw, syms).join(", "),
                cl.to_text(syms)
            );
        }
        let _ = writeln!(
            s,
            "    true derivative: {}",
            w.true_derivative.to_text(syms)
        );
        let pt: Vec<String> = w
            .point
            .iter()
            .map(|(n, v)| format!("{n} = {v:.4}"))
            .collect();
        let _ = writeln!(
            s,
            "    counterexample: {}: dz/dt = {:.6}, (W z + L) = {:.6}",
            pt.join(", "),
            w.values.0,
            w.values.1
        );
    }
    s
}

/// JSON report of a check.
pub fn check_json(m: &Model, r: &CheckReport) -> Value {
    let syms = &m.symbols;
    json!({
        "model": m.name,
        "file": m.path,
        "z": texts(&r.z, syms),
        "correct": r.wrong.is_empty(),
        "proved_rows": r.proved_rows,
        "relative_residual": num(r.relative_residual),
        "derived": r.derived.as_ref().map(|d| json!({"W": d.w.iter().map(|row| texts(row, syms)).collect::<Vec<_>>(), "L": texts(&d.l, syms), "z": texts(&d.z, syms), "verified": d.verification.verified})),
        "derive_error": r.derive_error,
        "wrong_rows": r.wrong.iter().map(|w| json!({
            "row": w.row + 1,
            "printed_W": texts(&w.proposed_w, syms),
            "printed_L": w.proposed_l.to_text(syms),
            "correct_W": w.correct_w.as_ref().map(|c| texts(c, syms)),
            "correct_L": w.correct_l.as_ref().map(|c| c.to_text(syms)),
            "true_derivative": w.true_derivative.to_text(syms),
            "counterexample": w.point.iter().map(|(n, v)| (n.clone(), num(*v))).collect::<serde_json::Map<_, _>>(),
            "lhs": num(w.values.0),
            "rhs": num(w.values.1),
        })).collect::<Vec<_>>(),
    })
}
