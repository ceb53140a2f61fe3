//! The `gpebo` binary as a user runs it.

use assert_cmd::Command;
use predicates::prelude::*;

fn gpebo() -> Command {
    Command::cargo_bin("gpebo").unwrap()
}

fn json(args: &[&str]) -> (serde_json::Value, i32) {
    let out = gpebo()
        .args(args)
        .args(["--format", "json"])
        .output()
        .unwrap();
    let v = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    (v, out.status.code().unwrap())
}

#[test]
fn design_json_has_the_documented_fields() {
    let (v, code) = json(&["design", "models/maglev.toml"]);
    assert_eq!(code, 0);
    assert_eq!(v["n"], 3);
    assert_eq!(v["n_z"], 4);
    assert_eq!(v["phi"][0], "x1^2/(2*k)");
    assert_eq!(v["W"].as_array().unwrap().len(), 4);
    assert_eq!(v["W"][3].as_array().unwrap().len(), 4);
    assert_eq!(v["L"][0], "u - R*y");
    assert_eq!(v["verified"], true);
    assert!(v["residual"].as_f64().unwrap() < 1e-9);
    assert_eq!(v["regression"]["kind"], "separable");
    assert_eq!(v["regression"]["G"].as_array().unwrap().len(), 8);
    assert_eq!(v["regression"]["psi"][0].as_array().unwrap().len(), 8);
    assert_eq!(v["regression"]["Y"].as_array().unwrap().len(), 1);
    assert_eq!(v["regression"]["unstructured_len"], 14);
}

#[test]
fn every_bundled_model_designs_and_verifies() {
    for (name, _) in gpebo::model::bundled::MODELS {
        let (v, code) = json(&["design", name]);
        assert_eq!(code, 0, "{name}");
        assert_eq!(v["verified"], true, "{name}");
    }
}

#[test]
fn not_closed_exits_1_with_reason() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("grow.toml");
    std::fs::write(&p, "name='grow'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='x2'\nx2='x2^2'\n[output]\ny='x1'\n").unwrap();
    let (v, code) = json(&["design", p.to_str().unwrap(), "--max-degree", "4"]);
    assert_eq!(code, 1);
    assert_eq!(v["closed"], false);
    assert!(v["reason"].as_str().unwrap().contains("degree"));
    assert!(v["chain"].as_array().unwrap().len() >= 3);
    gpebo()
        .args(["design", p.to_str().unwrap()])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("no immersion found"));
}

#[test]
fn check_shows_the_wrong_row_of_remark_4() {
    gpebo()
        .args(["check", "models/remark4.toml"])
        .assert()
        .code(1)
        .stdout(
            predicate::str::contains("row 4")
                .and(predicate::str::contains("correct W row: [0, 0, -3*y, 0]")),
        );
    // The verdict line itself, not the word inside "correct W row".
    gpebo().args(["check", "maglev"]).assert().success().stdout(
        predicate::str::contains("correct: every row of dz/dt = W z + L holds (4 of 4 exactly")
            .and(predicate::str::contains("WRONG").not())
            .and(predicate::str::contains("correct W row").not()),
    );
}

#[test]
fn bad_model_exits_2_with_file_line_column() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, "name='bad'\nstates=['x1']\n[dynamics]\nx1='-x1 + q'\n").unwrap();
    gpebo()
        .args(["design", p.to_str().unwrap()])
        .assert()
        .code(2)
        .stderr(
            predicate::str::contains("unknown identifier `q`")
                .and(predicate::str::contains("bad.toml:4:")),
        );
    let (v, code) = json(&["design", p.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert_eq!(v["line"], 4);
    assert_eq!(v["column"], 11);
}

#[test]
fn missing_file_and_bad_arguments_exit_2() {
    gpebo()
        .args(["design", "no/such/file.toml"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("bundled models"));
    gpebo().args(["design"]).assert().code(2);
    gpebo()
        .args(["design", "maglev", "--points", "0"])
        .assert()
        .code(2);
    gpebo().args(["frobnicate"]).assert().code(2);
}

#[test]
fn latex_output_is_pasteable() {
    gpebo()
        .args(["design", "maglev", "--format", "latex"])
        .assert()
        .success()
        .stdout(
            predicate::str::contains("\\begin{align*}")
                .and(predicate::str::contains("\\frac{x_{1}^{2}}{2 k}")),
        );
}

#[test]
fn models_lists_the_bundled_models() {
    gpebo()
        .arg("models")
        .assert()
        .success()
        .stdout(predicate::str::contains("maglev").and(predicate::str::contains("pmsm")));
    gpebo().arg("--version").assert().success();
    gpebo()
        .args(["design", "maglev", "--quiet"])
        .assert()
        .success()
        .stdout("");
}

#[test]
fn text_report_snapshot() {
    let out = gpebo().args(["design", "maglev"]).output().unwrap();
    insta::assert_snapshot!("design_maglev_text", String::from_utf8_lossy(&out.stdout));
    let out = gpebo()
        .args(["design", "pmsm", "--format", "latex"])
        .output()
        .unwrap();
    insta::assert_snapshot!("design_pmsm_latex", String::from_utf8_lossy(&out.stdout));
}
