//! Model files: every bad file gets a located, explained error.

use gpebo::model::parse_model;
use std::sync::Arc;

const GOOD: &str = r#"name = "test"
states = ["x1", "x2"]
inputs = ["u"]
outputs = ["y"]
[parameters]
k = 2.0
[dynamics]
x1 = 'x2'
x2 = '-k*x1 + u'
[output]
y = 'x1'
"#;

fn err(text: &str) -> gpebo::diagnostics::InputError {
    parse_model("m.toml", Arc::new(text.to_string())).unwrap_err()
}

#[test]
fn good_model_loads() {
    let m = parse_model("m.toml", Arc::new(GOOD.to_string())).unwrap();
    assert_eq!(m.n(), 2);
    assert_eq!(m.parameters.len(), 1);
}

#[test]
fn unknown_identifier_points_at_it_with_a_suggestion() {
    let e = err(&GOOD.replace("'-k*x1 + u'", "'-k*x3 + u'"));
    assert_eq!(e.message, "unknown identifier `x3`");
    assert_eq!((e.line, e.column), (9, 10));
    assert_eq!(e.snippet(), Some("x3"));
    assert!(
        e.help.as_deref().unwrap().contains("did you mean"),
        "{:?}",
        e.help
    );
}

#[test]
fn syntax_error_is_located_inside_the_string() {
    let e = err(&GOOD.replace("'x2'", "'x2 +* 3'"));
    assert_eq!((e.line, e.column), (8, 11));
    assert!(e.message.contains("expected"), "{}", e.message);
}

#[test]
fn toml_errors_are_located() {
    let e = err(&GOOD.replace("k = 2.0", "k = = 2.0"));
    assert_eq!(e.line, 6);
    let e = err(&GOOD.replace("[dynamics]", "[dynamic]"));
    assert!(e.message.contains("unknown field"), "{}", e.message);
}

#[test]
fn missing_and_duplicate_names() {
    let e = err(&GOOD.replace("x2 = '-k*x1 + u'\n", ""));
    assert!(
        e.message.contains("state `x2` has no dynamics"),
        "{}",
        e.message
    );
    let e = err(&GOOD.replace("inputs = [\"u\"]", "inputs = [\"x1\"]"));
    assert!(e.message.contains("declared twice"), "{}", e.message);
    let e = err(&GOOD.replace("y = 'x1'", "z = 'x1'"));
    assert!(e.message.contains("not a declared output"), "{}", e.message);
    let e = err(&GOOD.replace("x1 = 'x2'", "x1 = 'x2'\nx9 = 'x2'"));
    assert!(e.message.contains("not a state"), "{}", e.message);
}

#[test]
fn non_finite_parameters_are_rejected() {
    for bad in ["nan", "inf", "-inf", "'2'"] {
        let e = err(&GOOD.replace("k = 2.0", &format!("k = {bad}")));
        assert!(
            e.message.contains("not finite") || e.message.contains("must be a number"),
            "{bad}: {}",
            e.message
        );
        assert_eq!(e.line, 6);
    }
}

#[test]
fn outputs_cannot_use_outputs_and_w_cannot_use_states() {
    let e = err(&GOOD.replace("y = 'x1'", "y = 'y + x1'"));
    assert!(e.message.contains("is an output"), "{}", e.message);
    let text = GOOD.to_string() + "[proposed]\nphi = ['x2^2']\nW = [['0','1','0'],['x1','0','0'],['0','0','0']]\nL = ['0','0','0']\n";
    let e = err(&text);
    assert!(e.message.contains("is a state"), "{}", e.message);
    let text = GOOD.to_string()
        + "[proposed]\nphi = ['x2^2']\nW = [['0','1'],['0','0']]\nL = ['0','0','0']\n";
    assert!(err(&text).message.contains("rows"));
}

#[test]
fn bad_characters_and_reserved_names() {
    let e = err(&GOOD.replace("'x2'", "'λ*x2'"));
    assert!(
        e.message.contains("unexpected character `λ`"),
        "{}",
        e.message
    );
    let e = err(&GOOD.replace("k = 2.0", "sin = 2.0"));
    assert!(e.message.contains("reserved"), "{}", e.message);
}

#[test]
fn every_bundled_model_loads() {
    for (name, text) in gpebo::model::bundled::MODELS {
        parse_model(name, Arc::new(text.to_string()))
            .unwrap_or_else(|e| panic!("{}", e.one_line()));
    }
}
