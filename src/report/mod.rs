//! Reports of the design stage in three formats: text for a terminal, LaTeX to paste into a
//! paper, JSON for other tools. Expressions in JSON are strings in the model-file syntax.

mod check;
mod design;

pub use check::{check_json, check_text};
pub use design::{design_json, design_latex, design_text, not_closed_json, not_closed_text};

use crate::expr::{Expr, SymbolTable};

/// Output format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Plain text for a terminal.
    Text,
    /// LaTeX (amsmath) to paste into a paper.
    Latex,
    /// JSON for other tools.
    Json,
}

/// A matrix of expressions as aligned text rows.
pub(crate) fn matrix_text(m: &[Vec<Expr>], syms: &SymbolTable, indent: &str) -> String {
    let cells: Vec<Vec<String>> = m
        .iter()
        .map(|r| r.iter().map(|e| e.to_text(syms)).collect())
        .collect();
    let cols = cells.first().map_or(0, Vec::len);
    let widths: Vec<usize> = (0..cols)
        .map(|j| {
            cells
                .iter()
                .map(|r| r[j].chars().count())
                .max()
                .unwrap_or(1)
        })
        .collect();
    let mut out = String::new();
    for r in &cells {
        out.push_str(indent);
        out.push_str("[ ");
        let row: Vec<String> = r
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c:<w$}"))
            .collect();
        out.push_str(row.join("  ").trim_end());
        out.push_str(" ]\n");
    }
    out
}

/// A matrix as a LaTeX `bmatrix`.
pub(crate) fn matrix_latex(m: &[Vec<Expr>], syms: &SymbolTable) -> String {
    let rows: Vec<String> = m
        .iter()
        .map(|r| {
            r.iter()
                .map(|e| e.to_latex(syms))
                .collect::<Vec<_>>()
                .join(" & ")
        })
        .collect();
    format!(
        "\\begin{{bmatrix}} {} \\end{{bmatrix}}",
        rows.join(" \\\\ ")
    )
}

/// A column vector as a LaTeX `bmatrix`.
pub(crate) fn column_latex(v: &[Expr], syms: &SymbolTable) -> String {
    let rows: Vec<String> = v.iter().map(|e| e.to_latex(syms)).collect();
    format!(
        "\\begin{{bmatrix}} {} \\end{{bmatrix}}",
        rows.join(" \\\\ ")
    )
}

/// Expressions as JSON strings.
pub(crate) fn texts(v: &[Expr], syms: &SymbolTable) -> Vec<String> {
    v.iter().map(|e| e.to_text(syms)).collect()
}

/// A float for JSON (non-finite values become null rather than invalid JSON).
pub(crate) fn num(v: f64) -> serde_json::Value {
    serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, serde_json::Value::Number)
}

/// A compact float for text (`3.6e-15`).
pub(crate) fn sci(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else {
        format!("{v:.1e}")
    }
}
