//! The independent verifiers (`gpebo::verify`): they must say "no" to a wrong result that the
//! symbolic verification, sharing code with the search, would accept; and "yes" to every
//! bundled design.

mod common;
use common::model;
use gpebo::design::design;
use gpebo::expr::Expr;
use gpebo::immersion::closure::agree;
use gpebo::immersion::verify::verify_immersion;
use gpebo::immersion::{immerse, ImmersionError, Options};
use gpebo::model::{parse_model, Model};
use gpebo::observer::Structure;
use gpebo::regression;
use gpebo::verify::{verify_along_flow, verify_identity};
use std::sync::Arc;

const PENDULUM: &str = r#"
name = "pendulum"
states = ["x1", "x2"]
outputs = ["y"]
[dynamics]
x1 = 'x2'
x2 = '-sin(x1)'
[output]
y = 'x2'
"#;

fn pendulum() -> Model {
    parse_model("pendulum.toml", Arc::new(PENDULUM.to_string())).unwrap()
}

fn cos_row(m: &Model, z: &[Expr]) -> usize {
    let c = m.parse_expr("cos(x1)").unwrap();
    z.iter()
        .position(|e| *e == c)
        .expect("cos(x1) is a coordinate")
}

/// The audit's mutation, built by hand: the row of `cos x1` with the sign of its derivative
/// flipped (`d cos x1/dt = +y sin x1`). The check along the flow says no and names the row.
/// A model from its text (the file name only labels errors).
fn model_of(name: &str, text: &str) -> gpebo::model::Model {
    parse_model(name, Arc::new(text.to_string())).unwrap()
}

#[test]
fn flipped_cos_row_is_rejected_with_the_row_named() {
    let m = pendulum();
    let im = immerse(&m, &Options::default()).unwrap();
    assert!(im.verification.verified && im.independent.verified);
    let r = cos_row(&m, &im.z);
    let mut w = im.w.clone();
    for e in w[r].iter_mut() {
        *e = e.neg();
    }
    let v = verify_along_flow(&m, &im.z, &w, &im.l, 16, 7);
    assert!(!v.verified);
    assert_eq!(v.failed_rows, vec![r]);
    assert_eq!(v.failures[0].row, r);
    // The two sides have opposite signs: the wrong row's prediction is the negative.
    let f = &v.failures[0];
    assert!((f.along_flow + f.affine).abs() < 1e-6 * f.along_flow.abs().max(1.0));
    let names = |k: usize| im.z[k].to_text(&m.symbols);
    let line = v.summary(&names);
    assert!(
        line.starts_with(&format!("NO (row {} (cos(x1))", r + 1)),
        "{line}"
    );
}

/// When the symbolic verdict says yes for the wrong row (as it did with the mutated
/// derivative of cos, because it differentiates with the same code), the design fails with
/// both verdicts in the message.
#[test]
fn disagreeing_verdicts_are_an_error() {
    let m = pendulum();
    let im = immerse(&m, &Options::default()).unwrap();
    let r = cos_row(&m, &im.z);
    let mut w = im.w.clone();
    for e in w[r].iter_mut() {
        *e = e.neg();
    }
    let symbolic_yes = verify_immersion(&m, &im.z, &im.w, &im.l, 8, 1).unwrap();
    let flow_no = verify_along_flow(&m, &im.z, &w, &im.l, 8, 1);
    let err = agree(&m, &im.z, &symbolic_yes, &flow_no).unwrap_err();
    assert!(matches!(
        err,
        ImmersionError::VerifiersDisagree {
            what: "immersion",
            ..
        }
    ));
    let text = err.to_string();
    assert!(text.contains("symbolic yes"), "{text}");
    assert!(text.contains("cos(x1)"), "{text}");
    // Both "no" is not a disagreement (the design is reported as failing verification).
    let symbolic_no = verify_immersion(&m, &im.z, &w, &im.l, 8, 1).unwrap();
    assert!(!symbolic_no.verified);
    assert!(agree(&m, &im.z, &symbolic_no, &flow_no).is_ok());
}

/// A wrong entry anywhere (W or L, any row) of any bundled immersion is rejected along
/// the flow: a sign flip of each non-zero entry in turn.
#[test]
fn every_sign_flip_of_w_and_l_is_rejected() {
    for name in [
        "maglev",
        "pmsm",
        "remark4",
        "prismatic_robot",
        "robotic_leg",
    ] {
        let m = model(name);
        let im = immerse(&m, &Options::default()).unwrap();
        for r in 0..im.nz() {
            for c in 0..=im.nz() {
                let (mut w, mut l) = (im.w.clone(), im.l.clone());
                let e = if c < im.nz() { &mut w[r][c] } else { &mut l[r] };
                if e.is_zero() {
                    continue;
                }
                *e = e.neg();
                let v = verify_along_flow(&m, &im.z, &w, &l, 8, 3);
                assert!(!v.verified, "{name}: flipped entry ({r}, {c}) accepted");
                assert_eq!(v.failed_rows, vec![r], "{name} ({r}, {c})");
            }
        }
    }
}

/// Every bundled design passes both independent checks (and the design stage would
/// otherwise have failed with a disagreement).
#[test]
fn bundled_designs_pass_both_independent_checks() {
    for name in gpebo::model::bundled::MODELS.iter().map(|(n, _)| *n) {
        let m = model(name);
        let d = design(&m, &Options::default()).unwrap();
        assert!(d.immersion.independent.verified, "{name}");
        assert!(d.immersion.independent.points >= 32, "{name}");
        assert!(
            d.independent.verified,
            "{name}: {}",
            d.independent.summary()
        );
        assert!(d.verified(), "{name}");
    }
}

/// A wrong sign in one entry of ψ, or in Y, is rejected by the direct evaluation and the
/// failure names the equation's source.
#[test]
fn a_wrong_regression_entry_is_rejected() {
    for name in ["maglev", "pmsm", "prismatic_robot"] {
        let m = model(name);
        let d = design(&m, &Options::default()).unwrap();
        for (k, eq) in d.regression.equations.iter().enumerate() {
            for col in 0..=eq.psi.len() {
                let mut reg = d.regression.clone();
                let e = if col < eq.psi.len() {
                    &mut reg.equations[k].psi[col]
                } else {
                    &mut reg.equations[k].y
                };
                if e.is_zero() {
                    continue;
                }
                *e = e.neg();
                let v = verify_identity(&m, &d.immersion, &reg, 16, 5);
                assert!(!v.verified, "{name}: equation {k} entry {col} accepted");
                assert_eq!(v.failures[0].source, eq.source, "{name}");
            }
        }
    }
}

/// The structure of Φ declared wrong (an entry that the flow of W does reach declared
/// identically zero) gives a regression that the old check, which draws Φ with the same
/// zeros, accepts; the direct check with an integrated Φ rejects it.
#[test]
fn a_wrong_structure_of_phi_is_rejected() {
    let mut caught = 0;
    for name in ["maglev", "pmsm", "prismatic_robot", "remark4"] {
        let m = model(name);
        let opts = Options::default();
        let im = immerse(&m, &opts).unwrap();
        let good = Structure::from_w(im.n, &im.w);
        let reg0 = regression::derive(&m, &im, &good, &opts).unwrap();
        assert!(verify_identity(&m, &im, &reg0, 16, 9).verified);
        for i in 0..im.nz() {
            for j in 0..im.nz() {
                if good.phi_zero[i][j] || i == j {
                    continue;
                }
                let mut bad = good.clone();
                bad.phi_zero[i][j] = true;
                let reg = regression::derive(&m, &im, &bad, &opts).unwrap();
                let texts = |r: &regression::Regression| {
                    let mut v: Vec<String> = r
                        .state_in_theta
                        .iter()
                        .chain(r.equations.iter().flat_map(|e| e.psi.iter()))
                        .map(|e| e.to_text(&r.symbols))
                        .collect();
                    v.extend(r.g.iter().map(|e| e.to_text(&r.symbols)));
                    v
                };
                if texts(&reg) == texts(&reg0) {
                    continue; // the entry is used neither by x nor by the regression
                }
                assert!(
                    reg.verification.verified,
                    "the old check shares the structure"
                );
                let v = verify_identity(&m, &im, &reg, 16, 9);
                assert!(
                    !v.verified,
                    "{name}: Phi{}_{} declared zero accepted",
                    i + 1,
                    j + 1
                );
                caught += 1;
            }
        }
    }
    assert!(caught >= 5, "only {caught} structure mutations exercised");
}

const OSCILLATOR_SQUARED: &str = r#"
name = "harmonic oscillator, squared position"
states = ["x1", "x2"]
outputs = ["y"]
[dynamics]
x1 = 'x2'
x2 = '-x1'
[output]
y = 'x1^2'
"#;

/// Every bundled model, and the oscillator measured as `x1²` (a rotation block of `Φ` whose
/// `Φ_aa² + Φ_ab² = 1` its regression uses).
fn models_for_phi() -> Vec<(String, Model)> {
    let mut out: Vec<(String, Model)> = gpebo::model::bundled::MODELS
        .iter()
        .map(|(name, _)| (name.to_string(), model(name)))
        .collect();
    out.push((
        "oscillator_squared".into(),
        parse_model("osc.toml", Arc::new(OSCILLATOR_SQUARED.to_string())).unwrap(),
    ));
    out
}

/// Checks `Φ` against the rotation blocks of `st`: `Φ_bb = Φ_aa`, `Φ_ba = −Φ_ab` and
/// `Φ_aa² + Φ_ab² = 1` to `tol`; the number of blocks checked.
fn check_rotations(name: &str, st: &Structure, phi: &dyn Fn(usize, usize) -> f64, tol: f64) {
    for &(a, b) in &st.rotations {
        let (c, s) = (phi(a, a), phi(a, b));
        let errs = [phi(b, b) - c, phi(b, a) + s, c * c + s * s - 1.0];
        assert!(
            errs.iter().all(|e| e.abs() <= tol),
            "{name}: rotation block ({}, {}) of Phi: {errs:?}",
            a + 1,
            b + 1
        );
    }
}

/// The structure of Φ against Φ integrated densely (all n_z² entries) over random
/// `W(y(t), u(t))`, held over each step and stepped exactly (`exp(hW)` summed to rounding):
/// every entry declared 0 stays exactly 0, every diagonal entry declared 1 stays exactly 1,
/// every entry declared varying does vary (the structure is exact, not merely safe), and every
/// rotation block keeps `Φ_bb = Φ_aa`, `Φ_ba = −Φ_ab`, `Φ_aa² + Φ_ab² = 1` to rounding. RK4
/// steps instead lose the last identity by far more than rounding (the oscillator: 4e-4).
#[test]
fn structure_of_phi_matches_an_integrated_dense_phi() {
    use gpebo::immersion::verify::Sampler;
    use nalgebra::DMatrix;
    let mut rotations = 0;
    for (name, m) in models_for_phi() {
        let name = name.as_str();
        let im = immerse(&m, &Options::default()).unwrap();
        let st = Structure::from_w(im.n, &im.w);
        let nz = im.nz();
        let mut sampler = Sampler::new(&m, 42);
        let mut values = Vec::new();
        let mut phi = DMatrix::<f64>::identity(nz, nz);
        let mut phi_rk4 = DMatrix::<f64>::identity(nz, nz);
        for _ in 0..40 {
            sampler.draw(&mut values);
            let w = DMatrix::from_fn(nz, nz, |i, j| {
                if im.w[i][j].is_zero() {
                    0.0
                } else {
                    im.w[i][j].eval(&values)
                }
            });
            let h = 0.3 / w.abs().row_sum().max().max(1.0);
            // exp(hW) Φ by its series, to rounding (‖hW‖∞ ≤ 0.3).
            let mut term = phi.clone();
            let mut next = phi.clone();
            for k in 1..60 {
                term = &w * &term * (h / f64::from(k));
                next += &term;
                if term.amax() <= 1e-3 * f64::EPSILON * next.amax() {
                    break;
                }
            }
            phi = next;
            // One RK4 step of the linear system Φ' = WΦ.
            let k1 = &w * &phi_rk4;
            let k2 = &w * (&phi_rk4 + &k1 * (h / 2.0));
            let k3 = &w * (&phi_rk4 + &k2 * (h / 2.0));
            let k4 = &w * (&phi_rk4 + &k3 * h);
            phi_rk4 += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        for i in 0..nz {
            for j in 0..nz {
                let v = phi[(i, j)];
                match st.phi_constant(i, j) {
                    Some(c) => assert_eq!(v, c, "{name}: Phi{}_{} declared {c}", i + 1, j + 1),
                    None => {
                        let identity = if i == j { 1.0 } else { 0.0 };
                        assert!(
                            (v - identity).abs() > 1e-12,
                            "{name}: Phi{}_{} declared varying stays {identity}",
                            i + 1,
                            j + 1
                        );
                    }
                }
            }
        }
        // Rows that stay e_iᵀ are exactly the zero rows of W.
        for i in 0..nz {
            let stays = (0..nz).all(|j| phi[(i, j)] == if i == j { 1.0 } else { 0.0 });
            assert_eq!(
                stays,
                st.constant_rows.contains(&i),
                "{name}: row {}",
                i + 1
            );
        }
        check_rotations(name, &st, &|i, j| phi[(i, j)], 1e-13);
        rotations += st.rotations.len();
        // The oscillator's W = [[0, 1], [−1, 0]] turns by h = 0.3 per step: RK4's 40 steps
        // shrink it by 40 h⁶/72 = 4e-4 (where W_ab is a small random y, far less).
        if name == "oscillator_squared" {
            let (c, s) = (phi_rk4[(0, 0)], phi_rk4[(0, 1)]);
            assert!((c * c + s * s - 1.0).abs() > 1e-4, "RK4 keeps the rotation");
        }
    }
    assert!(rotations >= 2, "only {rotations} rotation blocks checked");
}

/// The Φ the independent verifier integrates (`verify::identity::integrate_phi`) has every
/// property that the structure declares, rotations included: a regression that uses one of
/// them is judged on its own error, not the integrator's. With the RK4 step it used to take,
/// the oscillator measured as `x1²` failed here (`Φ11² + Φ12² = 0.9987`) and its design
/// failed with the verdicts disagreeing.
#[test]
fn the_verifiers_phi_keeps_every_declared_property_of_phi() {
    use gpebo::immersion::verify::Sampler;
    use gpebo::verify::identity::integrate_phi;
    let mut rotations = 0;
    for (name, m) in models_for_phi() {
        let name = name.as_str();
        let im = immerse(&m, &Options::default()).unwrap();
        let st = Structure::from_w(im.n, &im.w);
        let mut sampler = Sampler::new(&m, 5);
        let mut values = Vec::new();
        let mut checked = 0;
        for _ in 0..8 {
            let Some(phi) = integrate_phi(&im.w, &mut sampler, &mut values) else {
                continue;
            };
            checked += 1;
            for (i, row) in phi.iter().enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    if let Some(c) = st.phi_constant(i, j) {
                        assert_eq!(v, c, "{name}: Phi{}_{}", i + 1, j + 1);
                    }
                }
            }
            check_rotations(name, &st, &|i, j| phi[i][j], 1e-13);
        }
        assert!(checked > 0, "{name}: no finite Phi");
        rotations += st.rotations.len();
    }
    assert!(rotations >= 2, "only {rotations} rotation blocks checked");
}

const PENDULUM_PROPOSED: &str = r#"
name = "pendulum"
states = ["x1", "x2"]
outputs = ["y"]
[dynamics]
x1 = 'x2'
x2 = '-sin(x1)'
[output]
y = 'x2'
[proposed]
phi = ['sin(x1)', 'cos(x1)']
W = [['0','0','0','0'], ['0','0','-1','0'], ['0','0','0','y'], ['0','0','SIGN*y','0']]
L = ['y', '0', '0', '0']
"#;

/// `gpebo check` answers each row with both verifiers: a correct print passes both, a wrong
/// row (the sign of d cos x1/dt flipped in the print) fails both, and is reported as wrong
/// rather than as a disagreement.
#[test]
fn check_of_a_printed_immersion_uses_both_verifiers() {
    use gpebo::immersion::check::check_proposed;
    let load = |sign: &str| {
        parse_model("p.toml", Arc::new(PENDULUM_PROPOSED.replace("SIGN", sign))).unwrap()
    };
    let ok = check_proposed(&load("-1"), &Options::default()).unwrap();
    assert!(ok.wrong.is_empty());
    let bad = check_proposed(&load("1"), &Options::default()).unwrap();
    assert_eq!(bad.wrong.len(), 1);
    assert_eq!(bad.wrong[0].row, 3);
}

/// A correct row whose residual is zero only by `sin² + cos² = 1` (not canonically zero):
/// both verifiers accept it, so it is neither wrong nor a disagreement, and it is not among
/// the rows proved symbolically.
#[test]
fn a_row_correct_only_numerically_is_correct_but_not_proved() {
    use gpebo::immersion::check::check_proposed;
    let text = PENDULUM_PROPOSED.replace("SIGN", "-1").replace(
        "W = [['0','0','0','0'],",
        "W = [['0','sin(y)^2 + cos(y)^2','0','0'],",
    );
    let text = text.replace("L = ['y', '0', '0', '0']", "L = ['0', '0', '0', '0']");
    let m = parse_model("p.toml", Arc::new(text)).unwrap();
    let report = check_proposed(&m, &Options::default()).unwrap();
    assert!(report.wrong.is_empty(), "{} wrong rows", report.wrong.len());
    assert_eq!(report.proved_rows, [1, 2, 3]);
    assert!(
        report.relative_residual <= 1e-12,
        "{}",
        report.relative_residual
    );
}

/// The pendulum's coordinates proposed in the other order (`cos x1` first). `gpebo check`
/// derives W and L in the proposed coordinates whatever the caller's `use_proposed` says, so
/// the derived immersion's rows line up with the proposal's, and a wrong row is reported with
/// the correct row next to it.
#[test]
fn check_derives_in_the_proposed_coordinates_even_when_told_not_to_use_them() {
    use gpebo::immersion::check::check_proposed;
    let toml = |sign: &str| {
        format!(
            r#"
name = "pendulum"
states = ["x1", "x2"]
outputs = ["y"]
[dynamics]
x1 = 'x2'
x2 = '-sin(x1)'
[output]
y = 'x2'
[proposed]
phi = ['cos(x1)', 'sin(x1)']
W = [['0','0','0','0'], ['0','0','0','-1'], ['0','0','0','-y'], ['0','0','{sign}*y','0']]
L = ['y', '0', '0', '0']
"#
        )
    };
    let opts = Options {
        use_proposed: false,
        ..Options::default()
    };
    let texts = |m: &Model, es: &[Expr]| -> Vec<String> {
        es.iter().map(|e| e.to_text(&m.symbols)).collect()
    };
    // Without the proposal the search finds the same two coordinates, sine first.
    let own = immerse(&parse_model("p.toml", Arc::new(toml("1"))).unwrap(), &opts).unwrap();
    assert_eq!(
        texts(&parse_model("p.toml", Arc::new(toml("1"))).unwrap(), &own.z),
        ["x1", "x2", "sin(x1)", "cos(x1)"]
    );
    for sign in ["1", "-1"] {
        let m = parse_model("p.toml", Arc::new(toml(sign))).unwrap();
        let report = check_proposed(&m, &opts).unwrap();
        let derived = report
            .derived
            .as_ref()
            .expect("derived in the proposed coordinates");
        assert_eq!(texts(&m, &report.z), ["x1", "x2", "cos(x1)", "sin(x1)"]);
        assert_eq!(texts(&m, &derived.z), texts(&m, &report.z), "sign {sign}");
        if sign == "1" {
            assert!(report.wrong.is_empty(), "{:?}", report.wrong.len());
        } else {
            assert_eq!(report.wrong.len(), 1);
            let wrong = &report.wrong[0];
            assert_eq!(wrong.row, 3);
            assert_eq!(texts(&m, &wrong.proposed_w), ["0", "0", "-y", "0"]);
            let correct = wrong.correct_w.as_ref().expect("the correct row");
            assert_eq!(texts(&m, correct), ["0", "0", "y", "0"]);
        }
    }
}

/// Random small models (polynomial and transcendental terms, one or two outputs): the two
/// verdicts never disagree on a correct derivation — no false alarm from the finite
/// differences.
#[test]
fn random_models_never_make_the_verdicts_disagree() {
    use rand::{Rng, SeedableRng};
    let atoms = [
        "x1",
        "x2",
        "x3",
        "x1^2",
        "x2*x3",
        "sin(x1)",
        "cos(x2)",
        "exp(x3/3)",
        "x1*x2",
        "u",
        "1/(2 + x1^2)",
        "tanh(x2)",
        "atan(x3)",
        "sqrt(2 + x2^2)",
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (mut closed, mut total) = (0, 0);
    for _ in 0..60 {
        let term = |rng: &mut rand_chacha::ChaCha8Rng| {
            let c = rng.random_range(-3i32..=3);
            let a = atoms[rng.random_range(0..atoms.len())];
            format!("{c}*{a}")
        };
        let f: Vec<String> = (0..3)
            .map(|_| {
                (0..rng.random_range(1..3))
                    .map(|_| term(&mut rng))
                    .collect::<Vec<_>>()
                    .join(" + ")
            })
            .collect();
        let outputs = if rng.random_bool(0.5) {
            "outputs = ['y']\n[output]\ny = 'x1'\n".to_string()
        } else {
            "outputs = ['y1', 'y2']\n[output]\ny1 = 'x1'\ny2 = 'x2'\n".to_string()
        };
        let (head, tail) = outputs.split_once('\n').unwrap();
        let text = format!(
            "name = 'r'\nstates = ['x1', 'x2', 'x3']\ninputs = ['u']\n{head}\n[dynamics]\nx1 = '{}'\nx2 = '{}'\nx3 = '{}'\n{tail}",
            f[0], f[1], f[2]
        );
        let m = parse_model("r.toml", Arc::new(text.clone())).unwrap();
        total += 1;
        match immerse(&m, &Options::default()) {
            Ok(im) => {
                closed += 1;
                assert!(
                    im.verification.verified && im.independent.verified,
                    "{text}"
                );
            }
            Err(ImmersionError::VerifiersDisagree { .. }) => panic!("false alarm on\n{text}"),
            Err(_) => {}
        }
    }
    assert!(closed >= 10, "only {closed} of {total} closed");
}

/// Where no sampled point gives finite values the immersion cannot be checked: both
/// verdicts say no (never "yes at 0 points"), and the search for points ends. The
/// oscillator `ẋ1 = x2, ẋ2 = −x1` with a third coordinate `sqrt(−1 − x1²)` (and its
/// derivative) NaN everywhere; rows 1 and 2 are right.
#[test]
fn an_immersion_that_is_nowhere_finite_is_not_verified() {
    let m = model_of(
        "osc.toml",
        "name='osc'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='x2'\nx2='-x1'\n[output]\ny='x1'\n",
    );
    let mut z: Vec<Expr> = m.states.iter().map(|s| Expr::sym(*s)).collect();
    z.push(m.parse_expr("sqrt(-1 - x1^2)").unwrap());
    let e = |t: &str| m.parse_expr(t).unwrap();
    let w = vec![
        vec![e("0"), e("1"), e("0")],
        vec![e("-1"), e("0"), e("0")],
        vec![e("0"), e("0"), e("0")],
    ];
    let l = vec![Expr::zero(), Expr::zero(), Expr::zero()];
    let v = verify_immersion(&m, &z, &w, &l, 8, 1).unwrap();
    assert!(!v.verified);
    assert!(v.failed_rows.contains(&2), "{:?}", v.failed_rows);
    let f = verify_along_flow(&m, &z, &w, &l, 8, 1);
    assert!(!f.verified);
    assert_eq!(f.points, 0);
    assert!(f.summary(&|_| String::new()).starts_with("NO (no point"));
    // Without the NaN coordinate both say yes.
    let v = verify_immersion(
        &m,
        &z[..2],
        &[w[0][..2].to_vec(), w[1][..2].to_vec()],
        &l[..2],
        8,
        1,
    )
    .unwrap();
    assert!(v.verified);
}

/// `Y − ψ G(θ)` of equation `k`, as one expression in the regression's symbols.
fn regression_residual(reg: &regression::Regression, k: usize) -> Expr {
    let eq = &reg.equations[k];
    eq.psi
        .iter()
        .zip(&reg.g)
        .fold(eq.y.clone(), |r, (p, g)| r.sub(&p.mul(g).unwrap()))
}

/// A correct design passes the identity check at exactly the number of points asked for
/// (each with every quantity finite), and the report line says so with those numbers.
#[test]
fn the_identity_check_of_a_correct_design_says_yes_at_the_points_asked_for() {
    use gpebo::verify::identity::IDENTITY_TOLERANCE;
    for name in ["maglev", "pmsm", "prismatic_robot"] {
        let m = model(name);
        let d = design(&m, &Options::default()).unwrap();
        for points in [1, 2, 5, 16] {
            let v = verify_identity(&m, &d.immersion, &d.regression, points, 5);
            assert!(v.verified, "{name} at {points}: {}", v.summary());
            assert_eq!(v.points, points, "{name}");
            assert!(v.error.is_none() && v.failures.is_empty() && v.false_relations.is_empty());
            assert!(v.relative_residual <= IDENTITY_TOLERANCE, "{name}");
            assert!(v.state_residual <= IDENTITY_TOLERANCE, "{name}");
            assert_eq!(
                v.summary(),
                format!(
                    "yes (direct evaluation of the outputs and relations at D(xi - Phi theta), \
                     integrated Phi: max relative residual {:.1e} at {points} points)",
                    v.relative_residual
                )
            );
        }
    }
}

/// A wrong sign in ψ: the failure names the equation and its worst point, and the report
/// line gives both sides there.
#[test]
fn a_wrong_regression_entry_is_reported_with_both_sides() {
    use gpebo::verify::identity::IDENTITY_TOLERANCE;
    let m = model("maglev");
    let d = design(&m, &Options::default()).unwrap();
    let mut reg = d.regression.clone();
    let col = reg.equations[0]
        .psi
        .iter()
        .position(|e| !e.is_zero())
        .unwrap();
    reg.equations[0].psi[col] = reg.equations[0].psi[col].neg();
    let v = verify_identity(&m, &d.immersion, &reg, 16, 5);
    assert!(!v.verified);
    assert_eq!(v.points, 16);
    assert!(v.false_relations.is_empty());
    assert_eq!(v.failures.len(), 1);
    let f = &v.failures[0];
    assert_eq!((f.equation, f.source.as_str()), (0, "output y"));
    assert!(f.relative > IDENTITY_TOLERANCE);
    // The reported point is the worst one (maglev has one equation: the worst of all).
    assert_eq!(d.regression.equations.len(), 1);
    assert_eq!(f.relative, v.relative_residual);
    assert!(v.state_residual <= IDENTITY_TOLERANCE);
    assert_eq!(
        v.summary(),
        format!(
            "NO (from output y: Y - psi G = {:.6e} but the equation itself gives {:.6e})",
            f.regression, f.direct
        )
    );
}

/// A regression that holds on `y = h(x,u)` but not off it: `Y` replaced by
/// `Y + (Y − ψG)²`, so `Y − ψG` becomes `r + r²` with `r = c E` the correct residual (zero
/// on the manifold, not a constant multiple of `E` off it). The points off the manifold
/// reject it; at one point (on the manifold only) it cannot be told from the right one.
#[test]
fn a_regression_right_only_on_the_output_manifold_is_rejected() {
    let mut relations = 0;
    for name in ["maglev", "prismatic_robot", "pmsm"] {
        let m = model(name);
        let d = design(&m, &Options::default()).unwrap();
        for k in 0..d.regression.equations.len() {
            relations += usize::from(d.regression.equations[k].source.starts_with("relation "));
            let r = regression_residual(&d.regression, k);
            let mut reg = d.regression.clone();
            reg.equations[k].y = reg.equations[k].y.add(&r.mul(&r).unwrap());
            let v = verify_identity(&m, &d.immersion, &reg, 16, 5);
            assert!(!v.verified, "{name}: equation {k} accepted");
            assert_eq!(v.failures.len(), 1, "{name}");
            assert_eq!(v.failures[0].equation, k, "{name}");
            assert!(v.false_relations.is_empty(), "{name}");
            let one = verify_identity(&m, &d.immersion, &reg, 1, 5);
            assert!(one.verified, "{name}: {}", one.summary());
        }
    }
    assert!(relations >= 1, "no equation from a model relation");
}

/// `x = D(ξ − Φθ)` printed wrong (one state off by a relative 1e-6, far above the tolerance
/// 1e-8, or by a constant): the check says no, with the state residual, and no equation
/// fails.
#[test]
fn a_wrong_state_in_theta_is_rejected() {
    use gpebo::verify::identity::IDENTITY_TOLERANCE;
    let m = model("maglev");
    let d = design(&m, &Options::default()).unwrap();
    let millionth = m.parse_expr("1000001/1000000").unwrap();
    for i in 0..m.n() {
        for wrong in [
            d.regression.state_in_theta[i].mul(&millionth).unwrap(),
            d.regression.state_in_theta[i].add(&Expr::int(1)),
        ] {
            let mut reg = d.regression.clone();
            reg.state_in_theta[i] = wrong;
            let v = verify_identity(&m, &d.immersion, &reg, 16, 5);
            assert!(!v.verified, "state {i}");
            assert!(v.state_residual > IDENTITY_TOLERANCE, "state {i}");
            assert!(v.failures.is_empty() && v.false_relations.is_empty());
            assert_eq!(
                v.summary(),
                format!(
                    "NO (x = D(xi - Phi theta) as printed is off by {:.1e})",
                    v.state_residual
                )
            );
        }
    }
}

/// A model relation that does not hold on `y = h(x,u)` (the PMSM's circle off by 1/100) is
/// named once, whatever the number of points where it fails, and the report line names it;
/// one off by less than the threshold `1e-8 (1 + max |z|)` is not.
#[test]
fn a_false_relation_is_named_once() {
    let m0 = model("pmsm");
    let d = design(&m0, &Options::default()).unwrap();
    let mut m = m0.clone();
    assert_eq!(m.relations[0].name, "circle");
    m.relations[0].expr = m.relations[0].expr.add(&m.parse_expr("1/100").unwrap());
    let v = verify_identity(&m, &d.immersion, &d.regression, 16, 5);
    assert!(!v.verified);
    assert_eq!(v.false_relations, ["circle"]);
    assert_eq!(
        v.summary(),
        "NO (relations that do not hold where y = h(x,u): circle)"
    );
    // The threshold is 1e-8 (1 + max |z|), at least 1.2e-8 since every state drawn has
    // |x| >= 0.2: the circle off by 1.1e-8 is not named.
    let mut m = m0.clone();
    m.relations[0].expr = m.relations[0]
        .expr
        .add(&m.parse_expr("11/1000000000").unwrap());
    let v = verify_identity(&m, &d.immersion, &d.regression, 16, 5);
    assert!(v.false_relations.is_empty(), "{:?}", v.false_relations);
}

/// Where no point gives a finite `Y` (one replaced by `sqrt(−1 − x1²)`), the check ends
/// after its bounded number of attempts with no point and says no.
#[test]
fn an_identity_that_is_nowhere_finite_is_not_verified() {
    let m = model("maglev");
    let d = design(&m, &Options::default()).unwrap();
    let mut reg = d.regression.clone();
    reg.equations[0].y = m.parse_expr("sqrt(-1 - x1^2)").unwrap();
    let v = verify_identity(&m, &d.immersion, &reg, 8, 5);
    assert!(!v.verified);
    assert_eq!(v.points, 0);
    assert_eq!(v.summary(), "NO (no point where every quantity is finite)");
}

/// `integrate_phi` on constant `W`s, against `exp(T W)` worked out by hand: six steps of
/// `h = 1/2 / max(‖W‖∞, 1)`, so `T = 3 / max(‖W‖∞, 1)`. A rotation with `‖W‖∞ = 2` turns
/// by `2 T = 3`, a decaying row gives `e^{−T}`, a nilpotent `W` with `‖W‖∞ = 1/2` gives
/// `I + 3 W`, and an upper triangular one (‖W‖∞ = 4, `T = 3/4`) gives `e^{±T}` on the
/// diagonal and `3 (e^T − e^{−T}) / 2` above it.
#[test]
fn integrate_phi_is_the_exact_flow_of_a_constant_w() {
    use gpebo::immersion::verify::Sampler;
    use gpebo::verify::identity::integrate_phi;
    let m = pendulum();
    let e = |t: &str| m.parse_expr(t).unwrap();
    let (c, s, d) = (3f64.cos(), 3f64.sin(), (-1.5f64).exp());
    let t = 0.75f64;
    type Matrix<T> = Vec<Vec<T>>;
    let cases: Vec<(Matrix<Expr>, Matrix<f64>)> = vec![
        (
            vec![
                vec![e("0"), e("2"), e("0")],
                vec![e("-2"), e("0"), e("0")],
                vec![e("0"), e("0"), e("-1")],
            ],
            vec![vec![c, s, 0.0], vec![-s, c, 0.0], vec![0.0, 0.0, d]],
        ),
        (
            vec![vec![e("0"), e("1/2")], vec![e("0"), e("0")]],
            vec![vec![1.0, 1.5], vec![0.0, 1.0]],
        ),
        (
            vec![vec![e("1"), e("3")], vec![e("0"), e("-1")]],
            vec![
                vec![t.exp(), 1.5 * (t.exp() - (-t).exp())],
                vec![0.0, (-t).exp()],
            ],
        ),
    ];
    for (w, want) in cases {
        let mut sampler = Sampler::new(&m, 3);
        let mut values = Vec::new();
        let phi = integrate_phi(&w, &mut sampler, &mut values).expect("finite");
        assert_eq!(phi.len(), want.len());
        for (i, (row, want_row)) in phi.iter().zip(&want).enumerate() {
            assert_eq!(row.len(), want_row.len());
            for (j, (&v, &x)) in row.iter().zip(want_row).enumerate() {
                assert!(
                    (v - x).abs() <= 1e-13 * x.abs().max(1.0),
                    "Phi{}_{} = {v}, exp(TW) has {x}",
                    i + 1,
                    j + 1
                );
            }
        }
    }
}

/// The seed selects the points: seeds 0, 1 and 2^16 give three different checks of a wrong
/// regression (different worst points). The oscillator measured as `x1²` has a constant
/// `W`, so its `Φ` is the same whatever is drawn for `W`, and the points differ only
/// through the draws of the state.
#[test]
fn different_seeds_draw_different_points() {
    let m = parse_model("osc.toml", Arc::new(OSCILLATOR_SQUARED.to_string())).unwrap();
    let d = design(&m, &Options::default()).unwrap();
    assert!(d
        .immersion
        .w
        .iter()
        .flatten()
        .all(|e| e.as_constant().is_some()));
    let mut reg = d.regression.clone();
    let col = reg.equations[0]
        .psi
        .iter()
        .position(|e| !e.is_zero())
        .unwrap();
    reg.equations[0].psi[col] = reg.equations[0].psi[col].neg();
    let runs: Vec<String> = [0u64, 1, 1 << 16]
        .iter()
        .map(|&seed| {
            let v = verify_identity(&m, &d.immersion, &reg, 16, seed);
            assert!(!v.verified, "seed {seed}");
            format!("{:?}", v.failures)
        })
        .collect();
    assert_ne!(runs[0], runs[1]);
    assert_ne!(runs[0], runs[2]);
    assert_ne!(runs[1], runs[2]);
}

/// The state residual is `|Δx| / (1 + |x|)` against the tolerance 1e-8: every state drawn
/// has `|x| ≥ 0.2`, so a state printed off by the constant 1.1e-8 is within it (at most
/// 1.1e-8 / 1.2) and one off by 3e-8 is not (at least 3e-8 / 2.5 = 1.2e-8).
#[test]
fn the_state_residual_is_relative_to_one_plus_the_state() {
    use gpebo::verify::identity::IDENTITY_TOLERANCE;
    assert_eq!(IDENTITY_TOLERANCE, 1e-8);
    let m = model("maglev");
    let d = design(&m, &Options::default()).unwrap();
    for (delta, ok) in [("11/1000000000", true), ("3/100000000", false)] {
        let delta = m.parse_expr(delta).unwrap();
        for i in 0..m.n() {
            let mut reg = d.regression.clone();
            reg.state_in_theta[i] = reg.state_in_theta[i].add(&delta);
            let v = verify_identity(&m, &d.immersion, &reg, 16, 5);
            assert_eq!(v.verified, ok, "state {i}: {}", v.summary());
            assert!(v.state_residual > 1e-9, "state {i}: {}", v.state_residual);
            assert!(v.state_residual < 2.6e-8, "state {i}: {}", v.state_residual);
        }
    }
}

/// An equation emptied to `0 = 0` (`Y` and every entry of `ψ` zero) is the identity with
/// `c = 0`, which the check must not accept (`c ≠ 0`): the point off `y = h(x,u)` among
/// two points already shows that the equation itself is not zero there.
#[test]
fn an_equation_emptied_to_zero_is_rejected() {
    for name in ["maglev", "pmsm"] {
        let m = model(name);
        let d = design(&m, &Options::default()).unwrap();
        for k in 0..d.regression.equations.len() {
            let mut reg = d.regression.clone();
            reg.equations[k].y = Expr::zero();
            for p in reg.equations[k].psi.iter_mut() {
                *p = Expr::zero();
            }
            for points in [2, 16] {
                let v = verify_identity(&m, &d.immersion, &reg, points, 5);
                assert!(!v.verified, "{name}: equation {k} at {points} points");
                assert_eq!(v.failures.len(), 1, "{name}");
                assert_eq!(v.failures[0].equation, k, "{name}");
                assert_eq!(v.failures[0].relative, 1.0, "{name}");
            }
        }
    }
}

/// Points where some quantity is not finite are drawn again, up to 50 attempts per point
/// asked for: `z1` printed as `x1 + |sqrt(x1 − 13/10)| − sqrt(x1 − 13/10)` (the same value
/// where it is finite, which is at 1/13 of the draws: `x1` is drawn from ±[0.2, 1.5]) still
/// gets all 16 points of a correct design, within the 800 attempts.
#[test]
fn points_where_z_is_not_finite_are_drawn_again() {
    let m = model("maglev");
    let d = design(&m, &Options::default()).unwrap();
    let mut im = d.immersion.clone();
    assert_eq!(im.z[0].to_text(&m.symbols), "x1");
    im.z[0] = m
        .parse_expr("x1 + abs(sqrt(x1 - 13/10)) - sqrt(x1 - 13/10)")
        .unwrap();
    let v = verify_identity(&m, &im, &d.regression, 16, 5);
    assert!(v.verified, "{}", v.summary());
    assert_eq!(v.points, 16);
}

/// An equation from a relation the coordinates imply (`z4 = z1·z2`, …: no output map or
/// model relation to evaluate directly, so it must vanish at every point on `y = h(x,u)`)
/// with a wrong sign in `ψ` is rejected too.
#[test]
fn a_wrong_implied_equation_is_rejected() {
    let m = model_of(
        "p.toml",
        "name='p'\nstates=['x1','x2','x3']\ninputs=['u']\noutputs=['y']\n[dynamics]\n\
             x1='-x1'\nx2='-x2'\nx3='u'\n[output]\ny='x1^2*x2^2'\n[proposed]\n\
             phi=['x1*x2', 'x1^2*x2^2', 'x1^3', 'x2^2*exp(x3)']\n",
    );
    let d = design(&m, &Options::default()).unwrap();
    assert!(d.independent.verified, "{}", d.independent.summary());
    let mut implied = 0;
    for (k, eq) in d.regression.equations.iter().enumerate() {
        if eq.source.starts_with("output ") || eq.source.starts_with("relation ") {
            continue;
        }
        for col in 0..eq.psi.len() {
            if eq.psi[col].is_zero() {
                continue;
            }
            let mut reg = d.regression.clone();
            reg.equations[k].psi[col] = eq.psi[col].neg();
            let v = verify_identity(&m, &d.immersion, &reg, 16, 5);
            assert!(!v.verified, "{}: entry {col} accepted", eq.source);
            assert_eq!(v.failures[0].source, eq.source);
            implied += 1;
        }
    }
    assert!(implied >= 1, "no implied equation");
}

/// A wrong sign in `ψ` is rejected at a single point, which is on `y = h(x,u)`: there the
/// equation itself is zero (to rounding), so no constant `c` may be fitted to it and
/// `Y − ψG` must vanish on its own.
#[test]
fn a_wrong_regression_entry_is_rejected_at_one_point_on_the_manifold() {
    for name in ["maglev", "pmsm", "prismatic_robot"] {
        let m = model(name);
        let d = design(&m, &Options::default()).unwrap();
        for (k, eq) in d.regression.equations.iter().enumerate() {
            for col in 0..eq.psi.len() {
                if eq.psi[col].is_zero() {
                    continue;
                }
                let mut reg = d.regression.clone();
                reg.equations[k].psi[col] = eq.psi[col].neg();
                let v = verify_identity(&m, &d.immersion, &reg, 1, 5);
                assert_eq!(v.points, 1);
                assert!(!v.verified, "{name}: equation {k} entry {col} accepted");
                assert_eq!(v.failures[0].source, eq.source, "{name}");
            }
        }
    }
}

/// The residual is relative to the size of the terms: an equation multiplied through by
/// 10¹² is still the identity (with `c` 10¹² times larger) and passes, and a wrong one
/// multiplied by 10⁻¹² still fails.
#[test]
fn the_identity_residual_is_relative_to_the_size_of_the_terms() {
    for name in ["maglev", "pmsm", "prismatic_robot"] {
        let m = model(name);
        let d = design(&m, &Options::default()).unwrap();
        for (factor, flip) in [("1000000000000", false), ("1/1000000000000", true)] {
            let factor = m.parse_expr(factor).unwrap();
            for k in 0..d.regression.equations.len() {
                let mut reg = d.regression.clone();
                let eq = &mut reg.equations[k];
                eq.y = eq.y.mul(&factor).unwrap();
                for p in eq.psi.iter_mut() {
                    *p = p.mul(&factor).unwrap();
                }
                if flip {
                    let col = eq.psi.iter().position(|e| !e.is_zero()).unwrap();
                    eq.psi[col] = eq.psi[col].neg();
                }
                let v = verify_identity(&m, &d.immersion, &reg, 16, 5);
                assert_eq!(v.verified, !flip, "{name}: equation {k}: {}", v.summary());
            }
        }
    }
}

/// A correct immersion passes the check along the flow at exactly the number of points
/// asked for, every row within its tolerance (`worst_ratio ≤ 1`), and the report line says
/// so with those numbers.
#[test]
fn the_flow_check_of_a_correct_immersion_says_yes_at_the_points_asked_for() {
    for name in ["maglev", "pmsm", "prismatic_robot"] {
        let m = model(name);
        let im = immerse(&m, &Options::default()).unwrap();
        for points in [1, 2, 5, 16] {
            let v = verify_along_flow(&m, &im.z, &im.w, &im.l, points, 7);
            assert!(v.verified, "{name} at {points}");
            assert_eq!(v.points, points, "{name}");
            assert!(v.error.is_none() && v.failed_rows.is_empty() && v.failures.is_empty());
            assert!(
                v.worst_ratio > 0.0 && v.worst_ratio <= 1.0,
                "{}",
                v.worst_ratio
            );
            assert!(
                v.relative_residual < 1e-6,
                "{name}: {}",
                v.relative_residual
            );
            assert_eq!(
                v.summary(&|_| String::new()),
                format!(
                    "yes (finite differences along the flow: max relative residual {:.1e} at \
                     {points} points)",
                    v.relative_residual
                )
            );
        }
    }
}

/// Ridders' tableau through the public function, on tables like the check's (ten steps
/// `h0 / 1.4^i`): sin, exp and tan to 1e-10 with an error estimate that covers the true
/// error 16 times over, and a line's slope to rounding.
#[test]
fn ridders_is_accurate_and_its_error_estimate_covers_the_error() {
    use gpebo::verify::flow::{ridders, ERROR_FACTOR};
    let tabulate = |g: &dyn Fn(f64) -> f64, h0: f64| {
        let mut h = h0;
        let (mut p, mut m) = (Vec::new(), Vec::new());
        for _ in 0..10 {
            p.push(g(h));
            m.push(g(-h));
            h /= 1.4;
        }
        (p, m)
    };
    type F = fn(f64) -> f64;
    let cases: [(F, F, f64); 4] = [
        (f64::sin, f64::cos, 0.7),
        (f64::exp, f64::exp, -0.3),
        (f64::tan, |x| 1.0 + x.tan().powi(2), 1.2),
        (|x| x.powi(5), |x| 5.0 * x.powi(4), 1.1),
    ];
    for (g, d, x) in cases {
        for h0 in [0.05, 0.02] {
            let (p, m) = tabulate(&|s| g(x + s), h0);
            let (est, err) = ridders(h0, &p, &m);
            let truth = d(x);
            assert!(
                (est - truth).abs() < 1e-10 * truth.abs().max(1.0),
                "{est} vs {truth}"
            );
            assert!(err.is_finite() && err >= 0.0, "{err}");
            assert!(err < 1e-9 * truth.abs().max(1.0), "{err}");
            assert!((est - truth).abs() <= ERROR_FACTOR * err + 1e-12, "{err}");
        }
    }
    // From a coarse first step (h0 = 0.2) the extrapolation in h², h⁴, h⁶, … (factors
    // 1.4², 1.4⁴, …) still reaches 1e-13: a wrong factor leaves a low-order term (x⁵: 4e-12).
    for (g, d, x) in cases {
        let (p, m) = tabulate(&|s| g(x + s), 0.2);
        let (est, _) = ridders(0.2, &p, &m);
        let truth = d(x);
        assert!(
            (est - truth).abs() < 1e-13 * truth.abs(),
            "h0 = 0.2: {est} vs {truth}"
        );
    }
    let (p, m) = tabulate(&|s| 3.0 - 2.0 * s, 0.1);
    let (est, err) = ridders(0.1, &p, &m);
    assert!((est + 2.0).abs() < 1e-13, "{est}");
    assert!(err < 1e-12, "{err}");
}

/// The pendulum's `cos x1` row flipped: on that row `W z + L = −d/dt cos x1` exactly, so the
/// difference is twice the derivative and the size of the terms (`|d/dt| + Σ|W_rc z_c| +
/// |L_r|`) is twice it too: the relative residual is 1. The failure reported is the row's
/// worst point: its `|difference| / tolerance` is the worst ratio.
#[test]
fn a_flipped_row_has_relative_residual_one_and_is_reported_at_its_worst_point() {
    let m = pendulum();
    let im = immerse(&m, &Options::default()).unwrap();
    let r = cos_row(&m, &im.z);
    let mut w = im.w.clone();
    for e in w[r].iter_mut() {
        *e = e.neg();
    }
    let v = verify_along_flow(&m, &im.z, &w, &im.l, 16, 7);
    assert!(!v.verified);
    assert_eq!(v.points, 16);
    assert!(
        (v.relative_residual - 1.0).abs() < 1e-9,
        "{}",
        v.relative_residual
    );
    let f = &v.failures[0];
    let ratio = (f.along_flow - f.affine).abs() / f.tolerance;
    assert!(
        (ratio - v.worst_ratio).abs() <= 1e-12 * v.worst_ratio,
        "{ratio} vs {}",
        v.worst_ratio
    );
    // The point is named by the states, inputs and outputs, with y = h(x) = x2 there.
    let names: Vec<&str> = f.point.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["x1", "x2", "y"]);
    assert_eq!(f.point[2].1, f.point[1].1);
}

/// The tolerance is `16 × (Ridders' error estimate) + 1e-7 × (size of the terms)`: an entry
/// of `W` off by a relative 1e-5 is rejected on its row, one off by 1e-9 is accepted. (The
/// pendulum's `d/dt sin x1 = y cos x1`: the entry `y` of the `sin x1` row, in the column of
/// `cos x1`.)
#[test]
fn the_flow_tolerance_separates_relative_errors_of_1e_5_and_1e_9() {
    use gpebo::verify::flow::{ERROR_FACTOR, RELATIVE_FLOOR};
    assert_eq!((ERROR_FACTOR, RELATIVE_FLOOR), (16.0, 1e-7));
    let m = pendulum();
    let im = immerse(&m, &Options::default()).unwrap();
    let sin = m.parse_expr("sin(x1)").unwrap();
    let r = im.z.iter().position(|e| *e == sin).unwrap();
    let c = cos_row(&m, &im.z);
    assert_eq!(im.w[r][c].to_text(&m.symbols), "y");
    for (factor, ok) in [("100001/100000", false), ("1000000001/1000000000", true)] {
        let mut w = im.w.clone();
        w[r][c] = w[r][c].mul(&m.parse_expr(factor).unwrap()).unwrap();
        let v = verify_along_flow(&m, &im.z, &w, &im.l, 16, 7);
        assert_eq!(v.verified, ok, "{factor}: worst ratio {}", v.worst_ratio);
        if !ok {
            assert_eq!(v.failed_rows, [r]);
        }
    }
}

/// The seed selects the points: seeds 0, 1 and 2^16 give three different worst points of
/// a wrong row.
#[test]
fn different_seeds_give_the_flow_check_different_points() {
    let m = pendulum();
    let im = immerse(&m, &Options::default()).unwrap();
    let r = cos_row(&m, &im.z);
    let mut w = im.w.clone();
    for e in w[r].iter_mut() {
        *e = e.neg();
    }
    let points: Vec<String> = [0u64, 1, 1 << 16]
        .iter()
        .map(|&seed| {
            let v = verify_along_flow(&m, &im.z, &w, &im.l, 16, seed);
            assert!(!v.verified);
            format!("{:?}", v.failures[0].point)
        })
        .collect();
    assert_ne!(points[0], points[1]);
    assert_ne!(points[0], points[2]);
    assert_ne!(points[1], points[2]);
}

/// Ridders' method as published (Numerical Recipes' `dfridr`, here with the tables given):
/// the tableau of central differences, each order extrapolated with the factor `1.4^{2j}`,
/// the error of an entry the larger of its differences from the two entries of the order
/// below, the entry of least error kept, and a stop as soon as the diagonal moves by at
/// least `SAFE = 2` times the least error. `ridders` gives exactly its numbers, on smooth
/// functions and on ones where the stop is taken early.
#[test]
fn ridders_is_numerical_recipes_dfridr() {
    use gpebo::verify::flow::ridders;
    fn dfridr(h0: f64, plus: &[f64], minus: &[f64]) -> (f64, f64) {
        let (con2, safe) = (1.4f64 * 1.4, 2.0);
        // cols[i][j]: step i, order j (j <= i).
        let mut cols: Vec<Vec<f64>> = Vec::new();
        let (mut ans, mut err) = (f64::NAN, f64::INFINITY);
        let mut hh = h0;
        for i in 0..plus.len() {
            if i > 0 {
                hh /= 1.4;
            }
            let mut col = vec![(plus[i] - minus[i]) / (2.0 * hh)];
            if i == 0 {
                ans = col[0];
            }
            let mut fac = con2;
            for j in 1..=i {
                let prev = &cols[i - 1];
                let v = (col[j - 1] * fac - prev[j - 1]) / (fac - 1.0);
                fac *= con2;
                let errt = (v - col[j - 1]).abs().max((v - prev[j - 1]).abs());
                if errt <= err {
                    err = errt;
                    ans = v;
                }
                col.push(v);
            }
            if i > 0 && (col[i] - cols[i - 1][i - 1]).abs() >= safe * err {
                break;
            }
            cols.push(col);
        }
        (ans, err)
    }
    let tabulate = |g: &dyn Fn(f64) -> f64, h0: f64| {
        let mut h = h0;
        let (mut p, mut m) = (Vec::new(), Vec::new());
        for _ in 0..10 {
            p.push(g(h));
            m.push(g(-h));
            h /= 1.4;
        }
        (p, m)
    };
    type F = fn(f64) -> f64;
    let functions: [(F, f64); 6] = [
        (f64::sin, 0.7),
        (f64::exp, -0.3),
        (f64::tan, 1.2),
        (|x| x.powi(5), 1.1),
        (|x| (3.0 * x).sin() * x.exp(), 0.4),
        (|x| (1.0 / (x - 0.9)).sin(), 1.0),
    ];
    let mut compared = 0;
    for (g, x) in functions {
        for h0 in [1.0, 0.5, 0.2, 0.1, 0.05, 0.02, 0.005] {
            let (p, m) = tabulate(&|s| g(x + s), h0);
            let (want, want_err) = dfridr(h0, &p, &m);
            if !want.is_finite() {
                continue;
            }
            let (est, err) = ridders(h0, &p, &m);
            assert_eq!((est, err), (want, want_err), "h0 = {h0}, x = {x}");
            compared += 1;
        }
    }
    assert!(compared >= 35, "{compared}");
}

/// Points where some quantity is not finite are drawn again, up to 50 attempts per point
/// asked for: `z1` printed as `x1 + |sqrt(x1 − 13/10)| − sqrt(x1 − 13/10)` (the same
/// function where it is finite, at about 1/13 of the draws) still gets all 16 points of a
/// correct immersion checked along the flow.
#[test]
fn flow_points_where_z_is_not_finite_are_drawn_again() {
    let m = model("maglev");
    let im = immerse(&m, &Options::default()).unwrap();
    let mut z = im.z.clone();
    assert_eq!(z[0].to_text(&m.symbols), "x1");
    z[0] = m
        .parse_expr("x1 + abs(sqrt(x1 - 13/10)) - sqrt(x1 - 13/10)")
        .unwrap();
    let v = verify_along_flow(&m, &z, &im.w, &im.l, 16, 7);
    assert!(v.verified, "{}", v.summary(&|_| String::new()));
    assert_eq!(v.points, 16);
}

/// The first step moves the states by at most 0.05 whatever the speed (`h0 = 0.05 /
/// max|f|`), so a coordinate defined only for `x1 > 0` is differentiated wherever
/// `x1 ≥ 0.2` is drawn: `ẋ1 = −100 x1`, `z = (x1, ln x1)`, `ż2 = −100`. A step of
/// 0.05 in time, or of 1, would carry `x1` through 0.
#[test]
fn the_flow_steps_stay_within_the_drawn_distance_from_zero_at_any_speed() {
    let m = model_of(
        "fast.toml",
        "name='fast'\nstates=['x1']\noutputs=['y']\n[dynamics]\nx1='-100*x1'\n[output]\ny='x1'\n",
    );
    let e = |t: &str| m.parse_expr(t).unwrap();
    let z = vec![e("x1"), e("ln(x1)")];
    let w = vec![vec![e("-100"), e("0")], vec![e("0"), e("0")]];
    let l = vec![e("0"), e("-100")];
    let v = verify_along_flow(&m, &z, &w, &l, 16, 7);
    assert!(v.verified, "{}", v.summary(&|_| String::new()));
    assert_eq!(v.points, 16);
}

/// Where the flow stands still (`ẋ1 = 0`) every point is still checked (with the step 1).
#[test]
fn the_flow_check_works_where_the_flow_is_zero() {
    let m = model_of(
        "still.toml",
        "name='still'\nstates=['x1']\noutputs=['y']\n[dynamics]\nx1='0'\n[output]\ny='x1'\n",
    );
    let e = |t: &str| m.parse_expr(t).unwrap();
    let v = verify_along_flow(
        &m,
        &[e("x1"), e("x1^2")],
        &[vec![e("0"), e("0")], vec![e("0"), e("0")]],
        &[e("0"), e("0")],
        8,
        7,
    );
    assert!(v.verified, "{}", v.summary(&|_| String::new()));
    assert_eq!(v.points, 8);
}

/// The worst ratio is the largest over all the points: with the same seed the first `k`
/// points are the same for every `k`, so the worst over 16 points is the largest of the
/// worsts over their prefixes, and here it is not the first point's.
#[test]
fn the_worst_ratio_is_the_largest_over_the_points() {
    let m = pendulum();
    let im = immerse(&m, &Options::default()).unwrap();
    let r = cos_row(&m, &im.z);
    let mut w = im.w.clone();
    for e in w[r].iter_mut() {
        *e = e.neg();
    }
    let worst: Vec<f64> = (1..=16)
        .map(|k| verify_along_flow(&m, &im.z, &w, &im.l, k, 7).worst_ratio)
        .collect();
    for k in 1..16 {
        assert!(worst[k] >= worst[k - 1], "{worst:?}");
    }
    assert!(worst[15] > worst[0], "{worst:?}");
}

/// A printed `W` entry that is nowhere finite (`sqrt(−1 − x1²)`) leaves no point where the
/// row can be checked: the check says no rather than passing the row unexamined.
#[test]
fn a_w_entry_that_is_nowhere_finite_is_not_verified() {
    let m = pendulum();
    let im = immerse(&m, &Options::default()).unwrap();
    let r = cos_row(&m, &im.z);
    let mut w = im.w.clone();
    let c = w[r].iter().position(|e| !e.is_zero()).unwrap();
    w[r][c] = m.parse_expr("sqrt(-1 - x1^2)").unwrap();
    let v = verify_along_flow(&m, &im.z, &w, &im.l, 8, 7);
    assert!(!v.verified);
    assert_eq!(v.points, 0);
}

/// A printed row whose terms cancel symbolically but are nowhere finite numerically
/// (`W₁₂ = −s`, `L₁ = y + s·y` with `s = sqrt(−1 − y²)`, and `z₂ = x2 = y`): the check along the flow
/// accepts no point, so it cannot confirm any row, and `gpebo check` must not call the
/// proposal correct on the symbolic verdict alone: it is a disagreement, with the flow's
/// "no point" named. (`check.rs`: `flow.points > 0` → `>=` accepted it.)
#[test]
fn a_proposal_the_flow_check_cannot_evaluate_anywhere_is_a_disagreement() {
    use gpebo::immersion::check::check_proposed;
    let text = PENDULUM_PROPOSED.replace("SIGN", "-1").replace(
        "W = [['0','0','0','0'],",
        "W = [['0','-sqrt(-1 - y^2)','0','0'],",
    );
    let text = text.replace("L = ['y',", "L = ['y + sqrt(-1 - y^2)*y',");
    let m = parse_model("p.toml", Arc::new(text)).unwrap();
    let err = check_proposed(&m, &Options::default()).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("disagree") && msg.contains("no point"),
        "{msg}"
    );
}

/// `ẋ1 = x2, ẋ2 = −x1 + a·exp(k·x1), y = x2`: the coordinate `exp(k x1)` of a diode-like
/// term. At the drawn points `ẋ2` reaches 10¹¹ while `ẋ1` stays below 1.5, and `exp(k x1)`
/// changes by `e^(k/20)` over a first step of 0.05.
fn stiff_exponential(k: u32) -> Model {
    model_of(
        "stiff.toml",
        &format!(
            "name='stiff'\nstates=['x1','x2']\noutputs=['y']\nparameters={{a=1}}\n\
             [dynamics]\nx1='x2'\nx2='-x1 + a*exp({k}*x1)'\n[output]\ny='x2'\n"
        ),
    )
}

/// The check along the flow takes each group of states of similar speed with its own step,
/// and a smaller first step where the tableau's error is large: before, one step for all
/// made `x1`'s share of the derivative round-off (a false disagreement for k = 20 … 100:
/// "row 1 (x1): d/dt z = −1.195587e0 along the flow, W z + L = −1.195256e0"), and for
/// k ≥ 200 the step 0.05 left a relative residual of 1 inside the tolerance.
#[test]
fn a_stiff_exponential_coordinate_is_verified_by_both_checks() {
    for k in [5, 20, 40, 100, 200, 400] {
        let m = stiff_exponential(k);
        let d = design(&m, &Options::default()).unwrap_or_else(|e| panic!("k = {k}: {e}"));
        let f = verify_along_flow(&m, &d.immersion.z, &d.immersion.w, &d.immersion.l, 64, 1);
        assert!(f.verified, "k = {k}: {}", f.summary(&|_| String::new()));
        assert_eq!(f.points, 64, "k = {k}");
        assert!(
            f.relative_residual < 1e-10,
            "k = {k}: {:e}",
            f.relative_residual
        );
        let v = verify_identity(&m, &d.immersion, &d.regression, 64, 1);
        assert!(v.verified, "k = {k}: {}", v.summary());
    }
}

/// The same models with the exponential's row of `W` 1 % off: caught at every k, with the
/// relative residual of a 1 % error (5e-3 of the two sides' sum), not lost in the tolerance.
#[test]
fn a_one_percent_error_in_a_stiff_row_is_caught() {
    for k in [20, 100, 400] {
        let m = stiff_exponential(k);
        let d = design(&m, &Options::default()).unwrap();
        let im = &d.immersion;
        let r =
            im.z.iter()
                .position(|e| e.to_text(&m.symbols).starts_with("exp("))
                .unwrap();
        let off = m.parse_expr("101/100").unwrap();
        let mut w = im.w.clone();
        for e in &mut w[r] {
            *e = e.mul(&off).unwrap();
        }
        let f = verify_along_flow(&m, &im.z, &w, &im.l, 64, 1);
        assert!(!f.verified, "k = {k}");
        assert_eq!(f.failed_rows, [r], "k = {k}");
        assert!(
            (f.relative_residual - 0.005).abs() < 1e-4,
            "k = {k}: {:e}",
            f.relative_residual
        );
    }
}
