//! The design report.

use super::{column_latex, matrix_latex, matrix_text, num, sci, texts};
use crate::design::Design;
use crate::expr::{Expr, SymbolTable};
use crate::immersion::{NotClosed, Origin};
use crate::model::Model;
use serde_json::{json, Value};
use std::fmt::Write;

fn rules_text(d: &Design) -> Vec<String> {
    let m = &d.model;
    let rw = &d.immersion.rewriter;
    let mut out = Vec::new();
    for s in &rw.substitutions {
        out.push(format!(
            "{}: {} := {}",
            m.name_of(m.outputs[s.output]),
            m.name_of(s.state),
            s.value.to_text(&m.symbols)
        ));
    }
    for r in &rw.rules {
        out.push(format!(
            "{}: {} -> {}",
            m.name_of(m.outputs[r.output]),
            r.lead.to_expr().to_text(&m.symbols),
            r.replacement.to_text(&m.symbols)
        ));
    }
    for (j, why) in &rw.unused {
        out.push(format!(
            "{}: not used for rewriting ({why})",
            m.name_of(m.outputs[*j])
        ));
    }
    out
}

fn origin_text(d: &Design, o: &Origin) -> String {
    match o {
        Origin::Proposed(k) => format!("proposed phi{}", k + 1),
        Origin::Term { row } => {
            let n = d.immersion.n;
            if *row < n {
                format!(
                    "nonlinear term of d{}/dt",
                    d.model.name_of(d.model.states[*row])
                )
            } else {
                format!("appears in d(phi{})/dt", row - n + 1)
            }
        }
    }
}

fn list(v: &[usize]) -> String {
    if v.is_empty() {
        "none".into()
    } else {
        v.iter()
            .map(|i| (i + 1).to_string())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// The text report of a design; `full = false` stops after the immersion (`gpebo immerse`).
pub fn design_text(d: &Design, full: bool) -> String {
    let m = &d.model;
    let im = &d.immersion;
    let syms = &m.symbols;
    let reg = &d.regression;
    let mut s = String::new();
    let _ = writeln!(s, "{}  ({})", m.name, m.path);
    let _ = writeln!(
        s,
        "n = {} states, n_z = {} (phi adds {})",
        im.n,
        im.nz(),
        im.phi.len()
    );
    let rules = rules_text(d);
    if !rules.is_empty() {
        let _ = writeln!(s, "\nWhat the outputs measure (rewriting rules)");
        for r in rules {
            let _ = writeln!(s, "  {r}");
        }
    }
    let _ = writeln!(
        s,
        "\nImmersion  z = col(x, phi(x)),  dz/dt = W(y,u) z + L(y,u)"
    );
    if im.phi.is_empty() {
        let _ = writeln!(
            s,
            "  no extra coordinates: the model is already state-affine (z = x)"
        );
    }
    for (k, c) in im.phi.iter().enumerate() {
        let _ = writeln!(
            s,
            "  phi{} = {}    ({})",
            k + 1,
            c.expr.to_text(syms),
            origin_text(d, &c.origin)
        );
    }
    let _ = writeln!(s, "  z = [{}]", texts(&im.z, syms).join(", "));
    let _ = writeln!(s, "  W =");
    s.push_str(&matrix_text(&im.w, syms, "    "));
    let _ = writeln!(s, "  L = [{}]", texts(&im.l, syms).join(", "));
    let v = &im.verification;
    let _ = writeln!(
        s,
        "  verified: {} (symbolic: {} of {} rows exact; numeric: max relative residual {} at {} points)",
        if v.verified { "yes" } else { "NO" },
        v.symbolic_rows.len(),
        im.nz(),
        sci(v.relative_residual),
        v.points
    );
    if !v.failed_rows.is_empty() {
        let _ = writeln!(s, "  FAILED rows: {}", list(&v.failed_rows));
    }
    let _ = writeln!(
        s,
        "  verified independently: {}",
        im.independent
            .summary(&|r| im.z.get(r).map_or_else(String::new, |e| e.to_text(syms)))
    );
    if !full {
        return s;
    }

    let st = &d.structure;
    let _ = writeln!(
        s,
        "\nGPEBO  dxi/dt = W xi + L,  dPhi/dt = W Phi,  Phi(0) = I,  theta = xi(0) - z(0)"
    );
    let _ = writeln!(s, "  x = D(xi - Phi theta):");
    for (i, e) in reg.state_in_theta.iter().enumerate() {
        let _ = writeln!(
            s,
            "    {} = {}",
            m.name_of(m.states[i]),
            e.to_text(&reg.symbols)
        );
    }
    let _ = writeln!(
        s,
        "  Phi rows that stay e_i^T (not integrated): {}",
        list(&st.constant_rows)
    );
    let rc = &d.reconstruction;
    let _ = writeln!(
        s,
        "  Phi rows integrated for x_hat: {}; for the regression: {}",
        list(&rc.rows),
        list(&reg.rows_for_regression)
    );
    let _ = writeln!(
        s,
        "  Phi entries that vary: {} of {}",
        st.varying_entries(),
        st.nz * st.nz
    );
    let _ = writeln!(s, "  theta entries x_hat needs: {}", list(&rc.theta_needed));
    if let Some(w) = growth_warning(d) {
        let _ = writeln!(s, "  {w}");
    }

    let _ = writeln!(s, "\nRegression ({})", reg.kind.as_str());
    for r in &reg.rejected {
        let _ = writeln!(s, "  {} is not used: {}", r.source, r.reason);
    }
    if reg.kind == crate::regression::Kind::None {
        let _ = writeln!(
            s,
            "  the model has no outputs and no relations: nothing to estimate theta from"
        );
    } else if reg.equations.is_empty() {
        let _ = writeln!(
            s,
            "  no separable equation: Y = phi(t, theta) is transcendental in theta"
        );
        for r in &reg.rejected {
            let _ = writeln!(s, "    0 = {}", r.equation.to_text(&reg.symbols));
        }
    } else {
        let _ = writeln!(s, "  Y = psi G(theta), G has {} entries", reg.g.len());
        if !reg.dropped.is_empty() {
            let _ = writeln!(
                s,
                "  ({} without the structure of Phi; identically zero and dropped: {})",
                reg.unstructured_len,
                texts(&reg.dropped, &reg.symbols).join(", ")
            );
        }
        for e in &reg.equations {
            let _ = writeln!(s, "  from {}:", e.source);
            let _ = writeln!(s, "    0   = {}", e.z_form.to_text(&reg.symbols));
            let _ = writeln!(s, "    Y   = {}", e.y.to_text(&reg.symbols));
            let _ = writeln!(s, "    psi = [{}]", texts(&e.psi, &reg.symbols).join(", "));
        }
        let _ = writeln!(s, "  G = [{}]", texts(&reg.g, &reg.symbols).join(", "));
        for (origin, why) in &reg.implied_left_out {
            let _ = writeln!(s, "  implied {origin}: not added ({why})");
        }
        let rv = &reg.verification;
        let _ = writeln!(
            s,
            "  verified: {} (numeric: max relative residual {} at {} points{})",
            if rv.verified { "yes" } else { "NO" },
            sci(rv.relative_residual),
            rv.points,
            if rv.false_relations.is_empty() {
                String::new()
            } else {
                format!(
                    "; relations that do not hold: {}",
                    rv.false_relations.join(", ")
                )
            }
        );
        let _ = writeln!(s, "  verified independently: {}", d.independent.summary());
    }
    reconstruction_text(d, &mut s);
    s
}

/// The table of how each state is delivered, and a warning line per state that is not.
fn reconstruction_text(d: &Design, s: &mut String) {
    let m = &d.model;
    let reg = &d.regression;
    let rc = &d.reconstruction;
    let _ = writeln!(
        s,
        "\nReconstruction of the states (z_k stands for its estimate xi_k - Phi_k theta_hat)"
    );
    let width = m
        .states
        .iter()
        .map(|x| m.name_of(*x).len())
        .max()
        .unwrap_or(1);
    for (i, st) in rc.states.iter().enumerate() {
        let name = m.name_of(m.states[i]);
        let value = st
            .expr
            .as_ref()
            .map_or("-".to_string(), |e| e.to_text(&reg.symbols));
        let _ = writeln!(s, "  {name:<width$}  {:<10}  {value}", st.via.as_str());
        let mut note = st.note.clone();
        if let Some(a) = &st.angle_factor {
            let period = if a.as_constant().is_some_and(|c| c.is_one()) {
                "2*pi".to_string()
            } else {
                let t = a.to_text(&m.symbols);
                if t.chars()
                    .all(|c| c.is_alphanumeric() || c == '_' || c == '.')
                {
                    format!("2*pi/{t}")
                } else {
                    format!("2*pi/({t})")
                }
            };
            note.push_str(&format!(
                "; kept continuous in time, determined modulo {period}"
            ));
        }
        let _ = writeln!(s, "  {:<width$}  {:<10}  ({note})", "", "");
    }
    for i in rc.not_delivered() {
        let _ = writeln!(
            s,
            "warning: the observer does not deliver {}: {}",
            m.name_of(m.states[i]),
            rc.states[i].note
        );
    }
}

/// The reconstruction as JSON: one object per state.
/// A constant `W` with an eigenvalue in the right half plane makes `Φ = e^{Wt}` grow: the
/// paper's D5 fails whatever the run. Round-off of a zero eigenvalue is not growth.
fn growth_warning(d: &Design) -> Option<String> {
    let rate = d.constant_w_rate()?;
    let scale = d
        .immersion
        .w
        .iter()
        .flatten()
        .map(|e| e.eval(&d.model.parameter_values()).abs())
        .fold(0.0, f64::max);
    // Below this a real part is round-off of zero.
    let roundoff = 1e-9 * scale.max(1e-300);
    (rate > roundoff).then(|| {
        let mut s = format!(
            "warning: W is constant with an eigenvalue of real part {rate:.4} > 0: Phi = e^(W t) grows like e^({rate:.4} t), so psi is unbounded (the paper's condition D5 fails on every run); runs much longer than 1/{rate:.4} = {:.3} s risk a numerical failure (Phi passes 1e6 near t = {:.3} s)",
            1.0 / rate,
            (1e6f64).ln() / rate
        );
        if let Some(r) = d.rate_with_measured_in_l.filter(|r| *r < rate) {
            let _ = write!(
                s,
                "; with the measured states' linear terms left in L (an output injection: `--measured-in-l`, or `measured_in_l = true` in a scenario's [design]) W's largest real part is {:.4}{}",
                if r.abs() <= roundoff { 0.0 } else { r },
                if r <= roundoff { ", so Phi does not grow exponentially" } else { "" }
            );
        }
        s
    })
}

fn reconstruction_json(d: &Design) -> Value {
    let m = &d.model;
    let reg = &d.regression;
    let rc = &d.reconstruction;
    Value::Array(
        rc.states
            .iter()
            .enumerate()
            .map(|(i, st)| {
                json!({
                    "state": m.name_of(m.states[i]),
                    "via": st.via.as_str(),
                    "expression": st.expr.as_ref().map(|e| e.to_text(&reg.symbols)),
                    "angle_factor": st.angle_factor.as_ref().map(|e| e.to_text(&m.symbols)),
                    "note": if st.via == crate::observer::Via::None { Value::Null } else { Value::String(st.note.clone()) },
                    "reason": if st.via == crate::observer::Via::None { Value::String(st.note.clone()) } else { Value::Null },
                })
            })
            .collect(),
    )
}

fn d_matrix(n: usize, nz: usize) -> Vec<Vec<u8>> {
    (0..n)
        .map(|i| (0..nz).map(|j| u8::from(i == j)).collect())
        .collect()
}

/// The JSON report of a design; `full = false` leaves out the GPEBO and the regression.
pub fn design_json(d: &Design, full: bool) -> Value {
    let m = &d.model;
    let im = &d.immersion;
    let syms = &m.symbols;
    let reg = &d.regression;
    let st = &d.structure;
    let v = &im.verification;
    let w: Vec<Vec<String>> = im.w.iter().map(|r| texts(r, syms)).collect();
    let xi_dot: Vec<String> = (0..im.nz())
        .map(|i| {
            let mut e = im.l[i].clone();
            for j in 0..im.nz() {
                if let Ok(t) = im.w[i][j].mul(&Expr::sym(reg.xi[j])) {
                    e = e.add(&t);
                }
            }
            e.to_text(&reg.symbols)
        })
        .collect();
    let mut out = json!({
        "model": m.name,
        "file": m.path,
        "closed": true,
        "n": im.n,
        "n_z": im.nz(),
        "states": m.states.iter().map(|s| m.name_of(*s)).collect::<Vec<_>>(),
        "inputs": m.inputs.iter().map(|s| m.name_of(*s)).collect::<Vec<_>>(),
        "outputs": m.outputs.iter().map(|s| m.name_of(*s)).collect::<Vec<_>>(),
        "rules": rules_text(d),
        "phi": im.phi.iter().map(|c| c.expr.to_text(syms)).collect::<Vec<_>>(),
        "phi_origin": im.phi.iter().map(|c| origin_text(d, &c.origin)).collect::<Vec<_>>(),
        "z": texts(&im.z, syms),
        "W": w,
        "L": texts(&im.l, syms),
        "verified": d.verified(),
        "residual": num(v.residual),
        "relative_residual": num(v.relative_residual),
        "verification": {
            "symbolic": v.symbolic,
            "symbolic_rows": v.symbolic_rows,
            "numeric_points": v.points,
            "failed_rows": v.failed_rows,
            "independent": im.independent,
        },
        "gpebo": {
            "xi_dot": xi_dot,
            "D": d_matrix(im.n, im.nz()),
            "x": texts(&reg.state_in_theta, &reg.symbols),
            "constant_phi_rows": st.constant_rows,
            "phi_rows_for_state": d.reconstruction.rows,
            "phi_rows_for_regression": reg.rows_for_regression,
            "varying_phi_entries": st.varying_entries(),
            "phi_zero": st.phi_zero,
            "phi_one": st.phi_one,
            "theta_for_state": d.reconstruction.theta_needed,
            "estimated_coordinates": d.reconstruction.estimated_coordinates,
            "constant_w_rate": d.constant_w_rate(),
            "rate_with_measured_in_l": d.rate_with_measured_in_l,
            "growth_warning": growth_warning(d),
        },
        "reconstruction": reconstruction_json(d),
        "regression": {
            "kind": reg.kind.as_str(),
            "sources": reg.equations.iter().map(|e| e.source.clone()).collect::<Vec<_>>(),
            "z_form": reg.equations.iter().map(|e| e.z_form.to_text(&reg.symbols)).collect::<Vec<_>>(),
            "implied_left_out": reg.implied_left_out.iter().map(|(o, w)| json!({"relation": o, "reason": w})).collect::<Vec<_>>(),
            "Y": reg.equations.iter().map(|e| e.y.to_text(&reg.symbols)).collect::<Vec<_>>(),
            "psi": reg.equations.iter().map(|e| texts(&e.psi, &reg.symbols)).collect::<Vec<_>>(),
            "G": texts(&reg.g, &reg.symbols),
            "theta_in_G": reg.theta_in_g,
            "unstructured_len": reg.unstructured_len,
            "dropped": texts(&reg.dropped, &reg.symbols),
            "rejected": reg.rejected.iter().map(|r| json!({"source": r.source, "reason": r.reason, "equation": r.equation.to_text(&reg.symbols)})).collect::<Vec<_>>(),
            "verified": reg.verification.verified,
            "residual": num(reg.verification.residual),
            "relative_residual": num(reg.verification.relative_residual),
            "false_relations": reg.verification.false_relations,
            "independent": d.independent,
        },
    });
    if !full {
        if let Some(o) = out.as_object_mut() {
            o.remove("gpebo");
            o.remove("regression");
            o.remove("reconstruction");
            o.insert("verified".into(), Value::Bool(v.verified));
        }
    }
    out
}

/// The LaTeX report of a design (amsmath; paste inside a document).
pub fn design_latex(d: &Design) -> String {
    let m = &d.model;
    let im = &d.immersion;
    let syms = &m.symbols;
    let reg = &d.regression;
    let rs: &SymbolTable = &reg.symbols;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "% {} -- generated by gpebo {}",
        crate::escape::latex_comment(&m.name),
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(s, "\\begin{{align*}}");
    if !im.phi.is_empty() {
        let _ = writeln!(
            s,
            "\\phi(x) &= {} \\\\",
            column_latex(
                &im.phi.iter().map(|c| c.expr.clone()).collect::<Vec<_>>(),
                syms
            )
        );
    }
    let _ = writeln!(s, "W(y,u) &= {} \\\\", matrix_latex(&im.w, syms));
    let _ = writeln!(s, "L(y,u) &= {}", column_latex(&im.l, syms));
    let _ = writeln!(s, "\\end{{align*}}");
    let _ = writeln!(
        s,
        "% verified: symbolic {}; independently {}",
        if im.verification.verified {
            "yes"
        } else {
            "NO"
        },
        im.independent
            .summary(&|r| im.z.get(r).map_or_else(String::new, |e| e.to_text(syms)))
    );
    let _ = writeln!(s, "\\begin{{align*}}");
    let xs: Vec<String> = reg
        .state_in_theta
        .iter()
        .enumerate()
        .map(|(i, e)| format!("{} &= {}", syms.latex(m.states[i]), e.to_latex(rs)))
        .collect();
    let _ = writeln!(s, "{}", xs.join(" \\\\\n"));
    let _ = writeln!(s, "\\end{{align*}}");
    // How each state is delivered (ẑ_k = ξ_k − Φ_k θ̂).
    let rc = &d.reconstruction;
    // In a map, another state stands for its estimate.
    let mut hats = rs.clone();
    for x in &m.states {
        hats.set_latex(*x, format!("\\hat{{{}}}", syms.latex(*x)));
    }
    let delivered: Vec<String> = rc
        .states
        .iter()
        .enumerate()
        .filter_map(|(i, st)| {
            st.expr.as_ref().map(|e| {
                format!(
                    "\\hat{{{}}} &= {} && \\text{{({})}}",
                    syms.latex(m.states[i]),
                    e.to_latex(&hats),
                    st.via.as_str()
                )
            })
        })
        .collect();
    if !delivered.is_empty() {
        let _ = writeln!(s, "\\begin{{align*}}");
        let _ = writeln!(s, "{}", delivered.join(" \\\\\n"));
        let _ = writeln!(s, "\\end{{align*}}");
    }
    for i in rc.not_delivered() {
        let _ = writeln!(
            s,
            "% not delivered: {}",
            crate::escape::latex_comment(&rc.states[i].note)
        );
    }
    if !reg.equations.is_empty() {
        let _ = writeln!(s, "\\begin{{align*}}");
        let ys: Vec<Expr> = reg.equations.iter().map(|e| e.y.clone()).collect();
        let psi: Vec<Vec<Expr>> = reg.equations.iter().map(|e| e.psi.clone()).collect();
        let _ = writeln!(s, "\\mathcal{{Y}} &= {} \\\\", column_latex(&ys, rs));
        let _ = writeln!(s, "\\psi &= {} \\\\", matrix_latex(&psi, rs));
        let _ = writeln!(s, "\\mathcal{{G}}(\\theta) &= {}", column_latex(&reg.g, rs));
        let _ = writeln!(s, "\\end{{align*}}");
    }
    s
}

/// The text report when no immersion closes.
pub fn not_closed_text(m: &Model, nc: &NotClosed) -> String {
    let mut s = format!(
        "{}  ({})\nno immersion found: {}\n",
        m.name, m.path, nc.reason
    );
    if !nc.chain.is_empty() {
        s.push_str("  the chain of terms:\n");
        for (t, w) in &nc.chain {
            let _ = writeln!(s, "    {t:<24} {w}");
        }
    }
    let _ = writeln!(s, "  help: {}", nc.help);
    s
}

/// The JSON report when no immersion closes.
pub fn not_closed_json(m: &Model, nc: &NotClosed) -> Value {
    json!({
        "model": m.name,
        "file": m.path,
        "closed": false,
        "verified": false,
        "reason": nc.reason,
        "help": nc.help,
        "chain": nc.chain.iter().map(|(t, w)| json!({"term": t, "where": w})).collect::<Vec<_>>(),
    })
}
