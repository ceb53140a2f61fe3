//! Resource limits: each holds for any input and gives a diagnostic that names it, quickly.

use assert_cmd::Command;
use predicates::prelude::*;
use std::time::{Duration, Instant};

fn gpebo() -> Command {
    Command::cargo_bin("gpebo").unwrap()
}

fn model_with(dynamics_x1: &str) -> String {
    format!("name='m'\nstates=['x1','x2','x3','x4','x5','x6']\noutputs=['y']\n[dynamics]\nx1='{dynamics_x1}'\nx2='0'\nx3='0'\nx4='0'\nx5='0'\nx6='0'\n[output]\ny='x1'\n")
}

fn run_model(text: &str, extra: &[&str]) -> (assert_cmd::assert::Assert, Duration) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.toml");
    std::fs::write(&p, text).unwrap();
    let start = Instant::now();
    let a = gpebo().arg("design").arg(&p).args(extra).assert();
    (a, start.elapsed())
}

#[test]
fn file_size_limit() {
    let mut text = model_with("x2");
    text.push_str(&"# padding\n".repeat(120_000));
    let (a, _) = run_model(&text, &[]);
    a.code(2)
        .stderr(predicate::str::contains("larger than the limit"));
}

#[test]
fn expression_length_limit() {
    let long = vec!["x2"; 8000].join(" + ");
    let (a, _) = run_model(&model_with(&long), &[]);
    a.code(2)
        .stderr(predicate::str::contains("expression is too long"));
}

#[test]
fn expansion_term_limit_names_the_flag_and_is_fast() {
    let (a, t) = run_model(&model_with("(x1 + x2 + x3 + x4 + x5 + x6 + 1)^60"), &[]);
    a.code(2).stderr(
        predicate::str::contains("limit of 20000").and(predicate::str::contains("--max-terms")),
    );
    assert!(t < Duration::from_secs(5), "{t:?}");
}

#[test]
fn exponent_limit() {
    let (a, _) = run_model(&model_with("x2^1000"), &[]);
    a.code(2).stderr(predicate::str::contains(
        "exponent 1000 is larger than the limit of 64",
    ));
}

#[test]
fn coordinate_and_degree_limits_name_their_flags() {
    let grow = "name='g'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='x2'\nx2='x2^2'\n[output]\ny='x1'\n";
    let (a, t) = run_model(grow, &[]);
    a.code(1).stderr(predicate::str::contains("--max-degree"));
    assert!(t < Duration::from_secs(5));
    let (a, _) = run_model(grow, &["--max-extra", "3", "--max-degree", "50"]);
    a.code(1).stderr(
        predicate::str::contains("more than 3 extra coordinates")
            .and(predicate::str::contains("--max-extra")),
    );
}

#[test]
fn simulation_size_limits() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string("scenarios/levine_marino.toml")
        .unwrap()
        .replace(
            "../models/",
            &format!("{}/models/", env!("CARGO_MANIFEST_DIR")),
        );
    let p = dir.path().join("s.toml");
    let t_end = base
        .lines()
        .find(|l| l.starts_with("t_end"))
        .unwrap()
        .to_string();
    std::fs::write(&p, base.replace(&t_end, "t_end = 1e9")).unwrap();
    let start = Instant::now();
    gpebo()
        .args([
            "simulate",
            p.to_str().unwrap(),
            "--out",
            dir.path().join("o").to_str().unwrap(),
        ])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("more than the limit"));
    assert!(start.elapsed() < Duration::from_secs(5));
}

/// Found by fuzzing: exact coefficients that grow to thousands of digits made one expression
/// take seconds; the constant-size limit stops it at once.
#[test]
fn constant_size_limit() {
    let (a, t) = run_model(
        &model_with("0 - 3*((-1.3*x2)^44 - 6 - 1.3*x2)^22 - 66"),
        &[],
    );
    a.code(2).stderr(predicate::str::contains(
        "bits, more than the limit of 2048",
    ));
    assert!(t < Duration::from_secs(5), "{t:?}");
}
