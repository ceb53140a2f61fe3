//! Reading model files (TOML) into a [`Model`], with every error located in the file.

use super::{Model, Proposed, Relation};
use crate::diagnostics::{read_text, InputError};
use crate::expr::parse::{self, suggest};
use crate::expr::{Expr, Func, ParseError, Span, SymId, SymbolKind, SymbolTable};
use serde::Deserialize;
use serde_spanned::Spanned;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// Largest model file accepted, in bytes.
pub const MODEL_FILE_LIMIT: u64 = 1 << 20;

type SpannedValue = Spanned<toml::Value>;
type SpannedMap = BTreeMap<Spanned<String>, SpannedValue>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModel {
    name: Spanned<String>,
    description: Option<String>,
    citation: Option<String>,
    #[allow(dead_code)]
    notes: Option<String>,
    states: Spanned<Vec<Spanned<String>>>,
    #[serde(default)]
    inputs: Vec<Spanned<String>>,
    #[serde(default)]
    outputs: Vec<Spanned<String>>,
    #[serde(default)]
    parameters: SpannedMap,
    dynamics: Spanned<SpannedMap>,
    #[serde(default)]
    output: SpannedMap,
    #[serde(default)]
    relations: SpannedMap,
    proposed: Option<Spanned<RawProposed>>,
    #[serde(default)]
    units: BTreeMap<String, String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProposed {
    #[serde(default)]
    phi: Vec<SpannedValue>,
    #[serde(rename = "W")]
    w: Option<Spanned<Vec<Spanned<Vec<SpannedValue>>>>>,
    #[serde(rename = "L")]
    l: Option<Spanned<Vec<SpannedValue>>>,
}

/// Reads and resolves a model file.
pub fn load_model(path: &Path) -> Result<Model, InputError> {
    let src = read_text(path, MODEL_FILE_LIMIT)?;
    parse_model(&path.display().to_string(), src)
}

/// Reads a model file that another file names (a scenario's `model`): an error in a file
/// that is recognisably a model shows its lines; any other file is reported by its path
/// alone, so a scenario naming `/etc/shadow` or `/proc/self/environ` shows none of it.
pub fn load_referenced_model(path: &Path) -> Result<Model, InputError> {
    let shown = path.display().to_string();
    let src = read_text(path, MODEL_FILE_LIMIT)?;
    let looks_like_model = looks_like_model(&src);
    parse_model(&shown, src).map_err(|e| {
        if looks_like_model {
            e
        } else {
            InputError::file(&shown, "is not a model file (it has no `states` and no [dynamics])")
                .with_help("the scenario's `model` must name a model file (TOML with name, states and [dynamics]), or a bundled model")
        }
    })
}

/// A line that only a scenario file has: `model = ...`, `[simulation]`, `[plant]`,
/// `[controller]`.
pub(crate) fn looks_like_scenario(src: &str) -> bool {
    src.lines().any(|l| {
        let l = l.trim_start();
        ["[simulation]", "[plant]", "[controller]", "[estimator]"]
            .iter()
            .any(|t| l.starts_with(t))
            || l.strip_prefix("model")
                .is_some_and(|r| r.trim_start().starts_with('='))
    })
}

/// A line that only a model file has: `states = ...` or `[dynamics]`.
pub(crate) fn looks_like_model(src: &str) -> bool {
    src.lines().any(|l| {
        let l = l.trim_start();
        l.starts_with("[dynamics]")
            || l.strip_prefix("states")
                .is_some_and(|r| r.trim_start().starts_with('='))
    })
}

/// Resolves model text (`path` is used in messages only).
pub fn parse_model(path: &str, src: Arc<String>) -> Result<Model, InputError> {
    let cx = Cx { path, src: &src };
    let raw: RawModel = toml::from_str(&src).map_err(|e| {
        if !looks_like_model(&src) && looks_like_scenario(&src) {
            return InputError::file(path, "this is a scenario file, not a model file").with_help(
                format!("run it with `gpebo simulate {path}`; `gpebo design` takes the model file the scenario names"),
            );
        }
        cx.toml_error(&e)
    })?;
    let mut symbols = SymbolTable::new();
    let declare = |list: &[Spanned<String>],
                   what: &str,
                   kind: &dyn Fn(usize) -> SymbolKind,
                   symbols: &mut SymbolTable|
     -> Result<Vec<SymId>, InputError> {
        let mut out = Vec::new();
        for (i, name) in list.iter().enumerate() {
            cx.check_identifier(name, what)?;
            match symbols.try_add(name.get_ref(), kind(i)) {
                Some(id) => out.push(id),
                None => {
                    return Err(cx.at(name.span(), format!("`{}` is declared twice", name.get_ref()))
                        .with_help("states, inputs, outputs and parameters share one namespace; rename one of them"))
                }
            }
        }
        Ok(out)
    };
    if raw.name.get_ref().trim().is_empty() {
        return Err(cx.at(raw.name.span(), "the model name is empty"));
    }
    if raw.name.get_ref().chars().any(char::is_control) {
        return Err(cx
            .at(
                raw.name.span(),
                "the model name contains a control character (a line break, a tab, an escape)",
            )
            .with_help("the name is one line of plain text; put longer text in `description`"));
    }
    if raw.states.get_ref().is_empty() {
        return Err(cx.at(raw.states.span(), "a model needs at least one state"));
    }
    let max = crate::expr::limits::MAX_STATES;
    if raw.states.get_ref().len() > max {
        return Err(cx
            .at(
                raw.states.span().start..raw.states.span().start + 1,
                format!(
                    "the model has {} states, more than the limit of {max}",
                    raw.states.get_ref().len()
                ),
            )
            .with_help("the design's cost grows about as the cube of the number of states; split the system or reduce it"));
    }
    let states = declare(
        raw.states.get_ref(),
        "state",
        &SymbolKind::State,
        &mut symbols,
    )?;
    let inputs = declare(&raw.inputs, "input", &SymbolKind::Input, &mut symbols)?;
    let outputs = declare(&raw.outputs, "output", &SymbolKind::Output, &mut symbols)?;
    let mut params_sorted: Vec<_> = raw.parameters.iter().collect();
    params_sorted.sort_by_key(|(k, _)| k.span().start);
    let param_names: Vec<Spanned<String>> =
        params_sorted.iter().map(|(k, _)| (*k).clone()).collect();
    let param_ids = declare(
        &param_names,
        "parameter",
        &SymbolKind::Parameter,
        &mut symbols,
    )?;
    let mut parameters = Vec::new();
    for ((_, v), id) in params_sorted.iter().zip(&param_ids) {
        let value = match v.get_ref() {
            toml::Value::Float(f) => *f,
            toml::Value::Integer(i) => *i as f64,
            _ => {
                return Err(cx
                    .at(v.span(), "a parameter value must be a number")
                    .with_help("write e.g. `R = 2.52`"))
            }
        };
        if !value.is_finite() {
            return Err(cx
                .at(
                    v.span(),
                    format!("parameter `{}` is not finite", symbols.name(*id)),
                )
                .with_help("parameters are numbers such as 9.81; nan and inf are not allowed"));
        }
        parameters.push((*id, value));
    }

    // Dynamics: exactly one expression per state.
    let mut dynamics = vec![None; states.len()];
    for (key, value) in raw.dynamics.get_ref() {
        let Some(i) = states
            .iter()
            .position(|s| symbols.name(*s) == key.get_ref())
        else {
            let names: Vec<&str> = states.iter().map(|s| symbols.name(*s)).collect();
            let mut e = cx.at(
                key.span(),
                format!("`{}` in [dynamics] is not a state", key.get_ref()),
            );
            e = e.with_help(match suggest(key.get_ref(), names.iter().copied()) {
                Some(s) => format!("did you mean `{s}`? the states are {}", names.join(", ")),
                None => format!("the states are {}", names.join(", ")),
            });
            return Err(e);
        };
        let allowed = |k: SymbolKind| !matches!(k, SymbolKind::Signal(_));
        dynamics[i] = Some(cx.expression(value, &symbols, &allowed, "dynamics")?);
    }
    let mut dyn_exprs = Vec::with_capacity(states.len());
    for (i, d) in dynamics.into_iter().enumerate() {
        match d {
            Some(e) => dyn_exprs.push(e),
            None => {
                let name = symbols.name(states[i]).to_string();
                return Err(cx
                    .at(
                        raw.dynamics.span(),
                        format!("state `{name}` has no dynamics"),
                    )
                    .with_help(format!("add `{name} = '...'` to [dynamics]")));
            }
        }
    }

    // Output maps: one per output, in states, inputs and parameters.
    let mut maps = vec![None; outputs.len()];
    for (key, value) in &raw.output {
        let Some(i) = outputs
            .iter()
            .position(|s| symbols.name(*s) == key.get_ref())
        else {
            let names: Vec<&str> = outputs.iter().map(|s| symbols.name(*s)).collect();
            let help = if names.is_empty() {
                "declare it in `outputs = [...]` first".to_string()
            } else {
                match suggest(key.get_ref(), names.iter().copied()) {
                    Some(s) => format!("did you mean `{s}`? the outputs are {}", names.join(", ")),
                    None => format!("the outputs are {}", names.join(", ")),
                }
            };
            return Err(cx
                .at(
                    key.span(),
                    format!("`{}` in [output] is not a declared output", key.get_ref()),
                )
                .with_help(help));
        };
        let allowed = |k: SymbolKind| {
            matches!(
                k,
                SymbolKind::State(_) | SymbolKind::Input(_) | SymbolKind::Parameter(_)
            )
        };
        maps[i] = Some(cx.expression(value, &symbols, &allowed, "output maps")?);
    }
    let mut output_maps = Vec::new();
    for (i, m) in maps.into_iter().enumerate() {
        match m {
            Some(e) => output_maps.push(e),
            None => {
                let name = symbols.name(outputs[i]).to_string();
                return Err(cx
                    .at(
                        raw.outputs[i].span(),
                        format!("output `{name}` has no expression"),
                    )
                    .with_help(format!(
                        "add `{name} = '...'` (y = h(x, u)) to an [output] table"
                    )));
            }
        }
    }

    let mut rel_sorted: Vec<_> = raw.relations.iter().collect();
    rel_sorted.sort_by_key(|(k, _)| k.span().start);
    let mut relations = Vec::new();
    for (key, value) in rel_sorted {
        let allowed = |k: SymbolKind| !matches!(k, SymbolKind::Signal(_));
        let expr = cx.expression(value, &symbols, &allowed, "relations")?;
        if expr.is_zero() {
            return Err(cx.at(
                value.span(),
                format!("relation `{}` is identically zero", key.get_ref()),
            ));
        }
        relations.push(Relation {
            name: key.get_ref().clone(),
            expr,
        });
    }

    let proposed = match &raw.proposed {
        None => None,
        Some(p) => Some(cx.proposed(p, &symbols, states.len())?),
    };

    Ok(Model {
        name: raw.name.get_ref().trim().to_string(),
        description: raw.description,
        citation: raw.citation,
        path: path.to_string(),
        symbols,
        states,
        inputs,
        outputs,
        parameters,
        dynamics: dyn_exprs,
        output_maps,
        relations,
        proposed,
        units: raw.units.into_iter().collect(),
    })
}

/// Context for located errors in one file.
pub(crate) struct Cx<'a> {
    pub path: &'a str,
    pub src: &'a Arc<String>,
}

impl Cx<'_> {
    pub fn at(&self, span: std::ops::Range<usize>, msg: impl Into<String>) -> InputError {
        InputError::at(self.path, self.src, span, msg)
    }

    pub fn toml_error(&self, e: &toml::de::Error) -> InputError {
        let msg = e.message().trim().to_string();
        match e.span() {
            Some(s) => self.at(s, msg),
            None => InputError::file(self.path, msg),
        }
    }

    fn check_identifier(&self, name: &Spanned<String>, what: &str) -> Result<(), InputError> {
        let n = name.get_ref();
        let ok = n
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !ok {
            return Err(self
                .at(name.span(), format!("`{n}` is not a valid {what} name"))
                .with_help(
                    "names start with a letter or `_` and contain ASCII letters, digits and `_`",
                ));
        }
        if Func::from_name(n).is_some() || n == "pi" {
            return Err(self
                .at(name.span(), format!("`{n}` is a reserved name"))
                .with_help("choose another name"));
        }
        // Names gpebo generates for the simulation's columns and laws: time `t`, the
        // estimate `x1_hat` and error `x1_err` of every state, `theta1_hat`, `theta1_err`.
        if n == "t" {
            return Err(self
                .at(
                    name.span(),
                    format!("`t` cannot be {} name: it is time", article(what)),
                )
                .with_help(
                    "`t` is the time in control laws and the first CSV column; choose another name",
                ));
        }
        if let Some(suffix) = ["_hat", "_err"].iter().find(|s| n.ends_with(*s)) {
            return Err(self
                .at(name.span(), format!("`{n}` ends in `{suffix}`, which gpebo reserves"))
                .with_help("`NAME_hat` and `NAME_err` are the estimate and the estimation error gpebo generates for every state and every theta; choose another name"));
        }
        Ok(())
    }

    /// Byte offset of the first character of a string value's content in the file, if the
    /// value's text maps one-to-one onto the file (no escapes).
    fn content_offset(&self, span: &std::ops::Range<usize>, value: &str) -> Option<usize> {
        let raw = self.src.get(span.clone())?;
        for delim in ["'''", "\"\"\"", "'", "\""] {
            if let Some(rest) = raw.strip_prefix(delim) {
                let mut off = delim.len();
                let mut body = rest.strip_suffix(delim)?;
                if delim.len() == 3 && body.starts_with('\n') {
                    body = &body[1..];
                    off += 1;
                }
                return (body == value).then_some(span.start + off);
            }
        }
        None
    }

    /// Parses an expression value (a string, or a bare number) with the allowed symbol kinds.
    pub fn expression(
        &self,
        value: &SpannedValue,
        symbols: &SymbolTable,
        allowed: &dyn Fn(SymbolKind) -> bool,
        context: &str,
    ) -> Result<Expr, InputError> {
        let text = match value.get_ref() {
            toml::Value::String(s) => s.clone(),
            toml::Value::Integer(i) => i.to_string(),
            toml::Value::Float(f) if f.is_finite() => format!("{f:e}"),
            _ => {
                return Err(self
                    .at(value.span(), "expected an expression in quotes")
                    .with_help("write e.g. `x1 = '-R*y + u'`"))
            }
        };
        let span = value.span();
        let offset = self.content_offset(&span, &text);
        let mut resolve = |name: &str, s: &Span| -> Result<SymId, ParseError> {
            resolve_name(symbols, name, s, allowed, context)
        };
        parse::parse_expr(&text, &mut resolve).map_err(|pe| {
            let file_span = match offset {
                Some(o) => (o + pe.span.start)..(o + pe.span.end),
                None => span.clone(),
            };
            let mut e = self.at(file_span, pe.message);
            if let Some(h) = pe.help {
                e = e.with_help(h);
            }
            e
        })
    }

    fn proposed(
        &self,
        p: &Spanned<RawProposed>,
        symbols: &SymbolTable,
        n: usize,
    ) -> Result<Proposed, InputError> {
        let raw = p.get_ref();
        let in_states =
            |k: SymbolKind| matches!(k, SymbolKind::State(_) | SymbolKind::Parameter(_));
        let measured = |k: SymbolKind| {
            matches!(
                k,
                SymbolKind::Output(_) | SymbolKind::Input(_) | SymbolKind::Parameter(_)
            )
        };
        let mut phi = Vec::new();
        for v in &raw.phi {
            let e = self.expression(v, symbols, &in_states, "proposed phi")?;
            if e.as_constant().is_some() {
                return Err(self.at(v.span(), "a coordinate phi must depend on the states"));
            }
            phi.push(e);
        }
        let nz = n + phi.len();
        let w = match &raw.w {
            None => None,
            Some(rows) => {
                if rows.get_ref().len() != nz {
                    return Err(self.at(
                        rows.span(),
                        format!(
                            "W has {} rows; with {n} states and {} phi it needs {nz}",
                            rows.get_ref().len(),
                            phi.len()
                        ),
                    ));
                }
                let mut out = Vec::new();
                for row in rows.get_ref() {
                    if row.get_ref().len() != nz {
                        return Err(self.at(
                            row.span(),
                            format!(
                                "this row of W has {} entries, expected {nz}",
                                row.get_ref().len()
                            ),
                        ));
                    }
                    let mut r = Vec::new();
                    for v in row.get_ref() {
                        r.push(self.expression(v, symbols, &measured, "W")?);
                    }
                    out.push(r);
                }
                Some(out)
            }
        };
        let l = match &raw.l {
            None => None,
            Some(vals) => {
                if vals.get_ref().len() != nz {
                    return Err(self.at(
                        vals.span(),
                        format!("L has {} entries, expected {nz}", vals.get_ref().len()),
                    ));
                }
                let mut out = Vec::new();
                for v in vals.get_ref() {
                    out.push(self.expression(v, symbols, &measured, "L")?);
                }
                Some(out)
            }
        };
        if w.is_some() != l.is_some() {
            return Err(self
                .at(p.span(), "give both W and L, or neither")
                .with_help("with only phi, gpebo derives W and L in those coordinates"));
        }
        Ok(Proposed { phi, w, l })
    }
}

fn article(what: &str) -> String {
    match what.chars().next() {
        Some('a' | 'e' | 'i' | 'o' | 'u') => format!("an {what}"),
        _ => format!("a {what}"),
    }
}

fn kind_word(k: SymbolKind) -> &'static str {
    match k {
        SymbolKind::State(_) => "a state",
        SymbolKind::Input(_) => "an input",
        SymbolKind::Output(_) => "an output",
        SymbolKind::Parameter(_) => "a parameter",
        _ => "a signal",
    }
}

/// Resolves an identifier against the table, explaining unknown or misplaced names.
pub(crate) fn resolve_name(
    symbols: &SymbolTable,
    name: &str,
    span: &Span,
    allowed: &dyn Fn(SymbolKind) -> bool,
    context: &str,
) -> Result<SymId, ParseError> {
    match symbols.get(name) {
        Some(id) if allowed(symbols.kind(id)) => Ok(id),
        Some(id) => {
            let word = kind_word(symbols.kind(id));
            let help = match (symbols.kind(id), context) {
                (SymbolKind::State(_), "W" | "L") => "W and L are functions of the outputs and inputs only (y, u); a state that is measured appears through its output",
                (SymbolKind::Output(_), "output maps") => "an output map is y = h(x, u): write it in states, inputs and parameters",
                _ => "see the model-file documentation for what each table may use",
            };
            Err(ParseError {
                message: format!("`{name}` is {word}, which cannot appear in {context}"),
                span: span.clone(),
                help: Some(help.to_string()),
            })
        }
        None => {
            let candidates: Vec<&str> = symbols
                .names()
                .filter(|n| symbols.get(n).is_some_and(|id| allowed(symbols.kind(id))))
                .collect();
            let help = match suggest(name, candidates.iter().copied()) {
                _ if name.eq_ignore_ascii_case("pi") => {
                    "the constant π is written `pi` (lower case)".to_string()
                }
                Some(s) => format!("did you mean `{s}`?"),
                None if candidates.is_empty() => {
                    "declare it as a state, input, output or parameter".to_string()
                }
                None => format!("known here: {}", candidates.join(", ")),
            };
            Err(ParseError {
                message: format!("unknown identifier `{name}`"),
                span: span.clone(),
                help: Some(help),
            })
        }
    }
}
