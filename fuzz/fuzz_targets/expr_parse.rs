//! Expression parser: `parse` on arbitrary text, then `parse_expr` with a resolver that
//! accepts every identifier (as a fresh state), so lowering (powers, division, functions,
//! the term limit) is exercised too.
#![no_main]
use gpebo::expr::{parse, parse_expr, SymbolKind, SymbolTable};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(src) = std::str::from_utf8(data) else {
        return;
    };
    let _ = parse::parse(src);
    let mut symbols = SymbolTable::new();
    let mut resolve = |name: &str, _s: &parse::Span| {
        if let Some(id) = symbols.get(name) {
            return Ok(id);
        }
        let n = symbols.len();
        Ok(symbols.add_fresh(name, SymbolKind::State(n)))
    };
    if let Ok(e) = parse_expr(src, &mut resolve) {
        let _ = e.to_text(&symbols);
    }
});
