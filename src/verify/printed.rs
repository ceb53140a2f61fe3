//! The printed form of a result, read back: every expression the report shows is printed
//! with the text printer and parsed again, so that what is evaluated by the independent
//! checks is what the user reads (a broken printer shows up as a failed check).

use crate::expr::{parse_expr, Expr, ParseError, SymbolTable};

/// `e` printed as text and parsed back in `symbols`.
///
/// The error names the printed text; a printer that produces something the parser rejects
/// is as much a failure as one that prints a different expression.
pub fn reparse(e: &Expr, symbols: &SymbolTable) -> Result<Expr, String> {
    let text = e.to_text(symbols);
    parse_expr(&text, &mut |name, span| {
        symbols.get(name).ok_or_else(|| ParseError {
            message: format!("unknown identifier `{name}`"),
            span: span.clone(),
            help: None,
        })
    })
    .map_err(|err| {
        format!(
            "the printed expression `{text}` does not parse: {}",
            err.message
        )
    })
}

/// Every entry of `es` read back, or the first that fails.
pub fn reparse_all(es: &[Expr], symbols: &SymbolTable) -> Result<Vec<Expr>, String> {
    es.iter().map(|e| reparse(e, symbols)).collect()
}
