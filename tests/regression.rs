//! Regression equations (Sec. 3 D2–D3, Sec. 4) derived for the paper's examples.

mod common;
use common::model;
use gpebo::design::{design, Design};
use gpebo::immersion::Options;
use gpebo::regression::Kind;

fn designed(name: &str) -> Design {
    design(&model(name), &Options::default()).unwrap()
}

fn g_texts(d: &Design) -> Vec<String> {
    d.regression
        .g
        .iter()
        .map(|e| e.to_text(&d.regression.symbols))
        .collect()
}

fn parse(d: &Design, text: &str) -> gpebo::expr::Expr {
    let syms = &d.regression.symbols;
    gpebo::expr::parse_expr(text, &mut |n, _| {
        syms.get(n).ok_or_else(|| panic!("unknown {n}"))
    })
    .unwrap()
}

/// Sec. 4.3: the paper's 14-entry G; with Φ's first row e1ᵀ (W's first row is zero),
/// 6 entries vanish and 8 remain (NOTES erratum 8).
#[test]
fn maglev_is_separable_with_8_of_14_entries() {
    let d = designed("maglev");
    let r = &d.regression;
    assert_eq!(r.kind, Kind::Separable);
    assert_eq!(r.unstructured_len, 14);
    assert_eq!(
        g_texts(&d),
        [
            "theta1",
            "theta2",
            "theta3",
            "theta4",
            "theta1^2",
            "theta1*theta2",
            "theta1*theta3",
            "theta1*theta4"
        ]
    );
    let dropped: Vec<String> = r.dropped.iter().map(|e| e.to_text(&r.symbols)).collect();
    assert_eq!(dropped.len(), 6);
    for t in [
        "theta2^2",
        "theta3^2",
        "theta4^2",
        "theta2*theta3",
        "theta2*theta4",
        "theta3*theta4",
    ] {
        assert!(dropped.contains(&t.to_string()), "{t} in {dropped:?}");
    }
    // The paper's equation, k y − ξ1 + ξ1ξ2 = [(ξ2 − 1)Φ1 + ξ1Φ2]ᵀθ − Φ1ᵀθ θᵀΦ2, with Φ1 = e1ᵀ:
    // gpebo writes E = h(x) − y, so Y and ψ are the paper's times −1.
    let e = &r.equations[0];
    assert_eq!(e.y, parse(&d, "-(k*y - xi1 + xi1*xi2)"));
    let paper_psi = [
        "(xi2 - 1) + xi1*Phi2_1",
        "xi1",
        "xi1*Phi2_3",
        "xi1*Phi2_4",
        "-Phi2_1",
        "-1",
        "-Phi2_3",
        "-Phi2_4",
    ];
    for (mine, paper) in e.psi.iter().zip(paper_psi) {
        assert_eq!(*mine, parse(&d, paper).neg(), "{paper}");
    }
    assert!(r.verification.verified);
    assert_eq!(r.theta_in_g, vec![Some(0), Some(1), Some(2), Some(3)]);
}

/// Sec. 4.4 with the corrections of NOTES erratum 4: Y = (L y1 − ξ1)² + (L y2 − ξ2)² − λm²,
/// ψ = (2(ξ1 − L y1), 2(ξ2 − L y2), −1), G = (θ1, θ2, θ1² + θ2²); Φ is not needed.
#[test]
fn pmsm_relation_gives_the_corrected_separable_regression() {
    let d = designed("pmsm");
    let r = &d.regression;
    assert_eq!(r.kind, Kind::Separable);
    assert_eq!(
        r.rejected.len(),
        2,
        "both current equations are non-separable"
    );
    assert!(r.rejected[0].reason.contains("cos(n_p*x3)"));
    assert_eq!(g_texts(&d), ["theta1", "theta2", "theta1^2 + theta2^2"]);
    let e = &r.equations[0];
    assert_eq!(
        e.y,
        parse(&d, "(L*y1 - xi1)^2 + (L*y2 - xi2)^2 - lambda_m^2")
    );
    assert_eq!(
        e.psi,
        vec![
            parse(&d, "2*(xi1 - L*y1)"),
            parse(&d, "2*(xi2 - L*y2)"),
            parse(&d, "-1")
        ]
    );
    assert!(
        r.rows_for_regression.is_empty(),
        "Φ need not be integrated for the regression"
    );
    assert_eq!(d.structure.constant_rows, vec![0, 1]);
    assert!(r.verification.verified);
}

#[test]
fn pmsm_without_the_relation_is_non_separable() {
    let mut m = model("pmsm");
    m.relations.clear();
    let d = design(&m, &Options::default()).unwrap();
    assert_eq!(d.regression.kind, Kind::NonSeparable);
    assert!(d.regression.equations.is_empty());
}

/// Sec. 4.5 and D2 with the sign of NOTES erratum 2: Y = [I 0]ξ − y, ψ = [I 0]Φ.
#[test]
fn prismatic_robot_is_linear_with_the_corrected_sign() {
    let d = designed("prismatic_robot");
    let r = &d.regression;
    assert_eq!(r.kind, Kind::Linear);
    assert_eq!(r.equations[0].y, parse(&d, "xi1 - y1"));
    assert_eq!(r.equations[1].y, parse(&d, "xi2 - y2"));
    // Row 3 of W is zero: Φ's third row stays e3ᵀ, and entries of ψ that are 0 or 1 show it.
    assert_eq!(
        r.equations[0].psi,
        ["1", "0", "Phi1_3", "0", "0"]
            .map(|t| parse(&d, t))
            .to_vec()
    );
}

#[test]
fn levine_marino_lre() {
    let d = designed("levine_marino");
    assert_eq!(d.regression.kind, Kind::Linear);
    assert_eq!(d.regression.equations[0].y, parse(&d, "xi1 - y"));
    // ψ = CΦ = the first row of Φ, whose diagonal entry stays 1 (row 1 is on no cycle of W).
    assert_eq!(
        d.regression.equations[0].psi,
        ["1", "Phi1_2", "Phi1_3"].map(|t| parse(&d, t)).to_vec()
    );
    assert_eq!(g_texts(&d), ["theta1", "theta2", "theta3"]);
    assert_eq!(d.regression.theta_in_g, vec![Some(0), Some(1), Some(2)]);
    assert_eq!(d.structure.phi_constant(0, 0), Some(1.0));
}

#[test]
fn every_regression_verifies() {
    for (name, _) in gpebo::model::bundled::MODELS {
        let d = designed(name);
        assert!(d.verified(), "{name}");
        assert!(
            d.regression.verification.relative_residual < 1e-12,
            "{name}"
        );
    }
}

/// A relation that does not hold is caught by the numeric check.
#[test]
fn a_false_relation_is_reported() {
    let mut m = model("pmsm");
    m.relations[0].expr = m
        .parse_expr("(L*y1 - x1)^2 + (L*y2 - x2)^2 - 2*lambda_m^2")
        .unwrap();
    let d = design(&m, &Options::default()).unwrap();
    assert_eq!(
        d.regression.verification.false_relations,
        vec!["circle".to_string()]
    );
    assert!(!d.verified());
}

fn inline(text: &str) -> gpebo::model::Model {
    gpebo::model::parse_model("inline.toml", std::sync::Arc::new(text.to_string())).unwrap()
}

fn implied_origins(d: &Design) -> Vec<String> {
    d.regression
        .implied
        .iter()
        .map(|r| r.origin.clone())
        .collect()
}

/// Coordinates that are products of others (`x1·x2`, its square, `x1³`) and one that is not
/// (`x2²·exp(x3)`), measured as `y = x1²x2²`.
const PRODUCTS_OF_COORDINATES: &str =
    "name='p'\nstates=['x1','x2','x3']\ninputs=['u']\noutputs=['y']\n[dynamics]\n\
     x1='-x1'\nx2='-x2'\nx3='u'\n[output]\ny='x1^2*x2^2'\n[proposed]\n\
     phi=['x1*x2', 'x1^2*x2^2', 'x1^3', 'x2^2*exp(x3)']\n";

/// Coordinates that are products and powers of others: the output `x1²x2²` is the larger
/// coordinate itself (the largest monomial is taken first, although `x1·x2` is proposed
/// before it), and each coordinate that factors completely into others and states gives a
/// relation, with two factors (`x1·x2`, `(x1·x2)²`) or three (`x1³`); `x2²·exp(x3)` does not
/// factor (`exp(x3)` is no coordinate) and gives none.
#[test]
fn coordinates_that_are_products_of_others_give_relations() {
    let m = inline(PRODUCTS_OF_COORDINATES);
    let d = design(&m, &Options::default()).unwrap();
    let r = &d.regression;
    let z: Vec<String> = d
        .immersion
        .z
        .iter()
        .map(|e| e.to_text(&r.symbols))
        .collect();
    assert_eq!(z[3..], ["x1*x2", "x1^2*x2^2", "x1^3", "x2^2*exp(x3)"]);
    let zy = r.equations[0].z_form.to_text(&r.symbols);
    assert_eq!(zy, "-y + z5");
    assert_eq!(
        implied_origins(&d),
        ["z4 = z1*z2", "z5 = z4^2", "z6 = z1^3"]
    );
}

/// `sin² + cos² = 1` only for a sine and a cosine of the same argument, `exp(a)·exp(b) = 1`
/// only for `b = −a`: two angles and three exponentials give exactly three relations.
#[test]
fn trigonometric_and_exponential_relations_pair_the_same_argument() {
    let m = inline(
        "name='p'\nstates=['x1','x2','x3']\ninputs=['u']\noutputs=['y']\n[dynamics]\n\
         x1='u'\nx2='u'\nx3='sin(x1) + cos(x2) + exp(x1) + exp(x2) + exp(-x1)'\n\
         [output]\ny='x3'\n",
    );
    let d = design(&m, &Options::default()).unwrap();
    let mut origins = implied_origins(&d);
    origins.sort();
    assert_eq!(
        origins,
        [
            "exp(-x1) * exp(x1) = 1",
            "sin(x1)^2 + cos(x1)^2 = 1",
            "sin(x2)^2 + cos(x2)^2 = 1"
        ]
    );
}

/// A negative power of a state is not a power of `z_i`: it stays in `x`, and the equation is
/// rejected as non-separable, naming `x2`.
#[test]
fn a_negative_power_of_a_state_stays_in_x() {
    let m = inline(
        "name='p'\nstates=['x1','x2']\noutputs=['y1','y2']\n[dynamics]\nx1='-x1'\nx2='-x2'\n\
         [output]\ny1='x1'\ny2='x1 + 1/x2'\n",
    );
    let d = design(&m, &Options::default()).unwrap();
    let r = &d.regression;
    assert_eq!(r.equations.len(), 1);
    assert_eq!(r.rejected.len(), 1);
    assert_eq!(r.rejected[0].source, "output y2");
    assert!(
        r.rejected[0]
            .reason
            .starts_with("`x2` appears with a negative power"),
        "{}",
        r.rejected[0].reason
    );
}

/// `same_equation` is true exactly for a non-zero constant multiple.
#[test]
fn same_equation_is_a_constant_multiple() {
    use gpebo::regression::coordinates::same_equation;
    let m = inline("name='p'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='-x1'\nx2='-x2'\n[output]\ny='x1'\n");
    let e = |t: &str| m.parse_expr(t).unwrap();
    assert!(same_equation(
        &e("x1^2 + 2*x2 - 1"),
        &e("-3*x1^2 - 6*x2 + 3")
    ));
    assert!(same_equation(&e("x1^2 + 2*x2 - 1"), &e("x1^2 + 2*x2 - 1")));
    assert!(same_equation(&e("0"), &e("0")));
    assert!(!same_equation(&e("0"), &e("x1")));
    assert!(!same_equation(&e("x1"), &e("0")));
    assert!(!same_equation(&e("x1^2 + 2*x2"), &e("x1^2 + 3*x2")));
    assert!(!same_equation(&e("x1^2 + 2*x2"), &e("x1^2 + 2*x2 + 1")));
    assert!(!same_equation(&e("x1^2 + 2*x2"), &e("x2 + 2*x1^2")));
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

/// The harmonic oscillator measured as `x1²`: `W = [[0, 1], [−1, 0]]` makes `Φ` a rotation,
/// and `y = (Φ11 z1_0 + Φ12 z2_0)²` is written with `Φ12² = 1 − Φ11²`. The design used to
/// fail ("the two verifications of the regression disagree"): the independent verifier
/// integrated `Φ` by RK4, whose step shrinks a rotation (`Φ11² + Φ12² = 0.9987`), and
/// rejected the regression for its own truncation error. Both verdicts now say yes, and the
/// GPEBO driven by samples of `y` estimates `G = (x1(0)², x2(0)², x1(0) x2(0))` to 1e-4.
#[test]
fn squared_position_of_an_oscillator_designs_and_its_observer_converges() {
    use gpebo::observer::Hold;
    use gpebo::{EstimatorConfig, Observer, OnlineConfig};
    let d = design(&inline(OSCILLATOR_SQUARED), &Options::default()).unwrap();
    assert_eq!(d.structure.rotations, vec![(0, 1)]);
    assert!(d.regression.verification.verified);
    assert!(d.independent.verified, "{}", d.independent.summary());
    assert!(d.verified());
    assert_eq!(d.regression.kind, Kind::Separable);
    let psi: Vec<String> = d.regression.equations[0]
        .psi
        .iter()
        .map(|e| e.to_text(&d.regression.symbols))
        .collect();
    assert!(psi.contains(&"Phi1_1^2 - 1".to_string()), "{psi:?}");
    assert_eq!(g_texts(&d), ["z1_0^2", "z2_0^2", "z1_0*z2_0"]);
    // x(t) = rotation of x(0) = (a, b); y = x1² sampled every 0.01 s for 10 s.
    let (a, b) = (1.0, 0.5);
    // y interpolated linearly between samples (a zero-order hold biases η̂ by O(dt)).
    let mut obs = Observer::new(&d, &EstimatorConfig::finite_time(d.regression.g.len()))
        .unwrap()
        .with_config(OnlineConfig::default().hold(Hold::Linear));
    for k in 0..=1000 {
        let t = f64::from(k) * 0.01;
        let x1 = a * t.cos() + b * t.sin();
        obs.update(t, &[], &[x1 * x1]).unwrap();
    }
    let eta = obs.inner().as_gpebo().unwrap().eta().to_vec();
    for (e, truth) in eta.iter().zip([a * a, b * b, a * b]) {
        assert!((e - truth).abs() < 1e-4, "eta = {eta:?}");
    }
}

/// `Kind::as_str` is the name the JSON report and the text print: the serde name of each kind.
#[test]
fn kind_names_are_the_json_names() {
    for (kind, name) in [
        (Kind::Linear, "linear"),
        (Kind::Separable, "separable"),
        (Kind::NonSeparable, "non_separable"),
        (Kind::None, "none"),
    ] {
        assert_eq!(kind.as_str(), name);
        assert_eq!(serde_json::to_value(kind).unwrap(), name);
    }
}

/// A constant `W` is checked for growth at design time, by its eigenvalues (nalgebra's Schur
/// form, compared here with the eigenvalues worked by hand): the double-well Duffing
/// oscillator's `W = [[0, 1], [1, −0.3]]` has `(−0.3 ± √4.09)/2`, Levine–Marino's upper
/// triangular `W` has its diagonal `0, 1, 2`; both reports warn, with the rate. A damped
/// pendulum measured in velocity has a `W` that depends on `y`: no verdict. The harmonic
/// oscillator's constant `W` has eigenvalues `±i`: no growth, no warning.
#[test]
fn a_constant_unstable_w_is_reported_at_design_time() {
    let dir = tempfile::tempdir().unwrap();
    common::write_duffing(dir.path());
    let duffing = gpebo::model::resolve(dir.path().join("duffing.toml").to_str().unwrap()).unwrap();
    let opts = Options::default();
    let d = design(&duffing, &opts).unwrap();
    let rate = d.constant_w_rate().unwrap();
    assert!(
        (rate - (-0.3 + 4.09f64.sqrt()) / 2.0).abs() < 1e-12,
        "{rate}"
    );
    let text = gpebo::report::design_text(&d, true);
    assert!(
        text.contains("warning: W is constant with an eigenvalue of real part 0.8612 > 0"),
        "{text}"
    );
    let lm = design(&common::model("levine_marino"), &opts).unwrap();
    assert!((lm.constant_w_rate().unwrap() - 2.0).abs() < 1e-12);
    let pend = design(&common::model("pendulum_velocity"), &opts).unwrap();
    assert_eq!(pend.constant_w_rate(), None);
    assert!(!gpebo::report::design_text(&pend, true).contains("warning: W is constant"));
    std::fs::write(
        dir.path().join("osc.toml"),
        "name = \"oscillator\"\nstates = [\"x1\", \"x2\"]\noutputs = [\"y\"]\n\
         [dynamics]\nx1 = 'x2'\nx2 = '-x1'\n[output]\ny = 'x1'\n",
    )
    .unwrap();
    let osc = gpebo::model::resolve(dir.path().join("osc.toml").to_str().unwrap()).unwrap();
    let d = design(&osc, &opts).unwrap();
    assert!(d.constant_w_rate().unwrap().abs() < 1e-12);
    assert!(!gpebo::report::design_text(&d, true).contains("warning: W is constant"));
}

/// An unforced oscillator `(x1, x2)` beside a decaying `x3`, with the output `OUTPUT`: every
/// row of `Φ` is homogeneous (`L ≡ 0`).
const OSCILLATOR_AND_DECAY: &str = "name='o'\nstates=['x1','x2','x3']\noutputs=['y']\n\
    [dynamics]\nx1='x2'\nx2='-x1'\nx3='-x3'\n[output]\ny='OUTPUT'\n";

fn initial_names(d: &Design) -> Vec<Option<String>> {
    let r = &d.regression;
    r.initial
        .iter()
        .map(|c| c.map(|c| r.symbols.name(c).to_string()))
        .collect()
}

/// Homogeneous rows are written in their initial values `z_k(0)` only where a nonlinear
/// equation (degree above 1, or a function: depth above 1) involves them. The linear output
/// `y = x3` keeps `ξ − Φθ`: no initial values, `G = (θ3)`, linear.
#[test]
fn a_linear_output_keeps_homogeneous_rows_in_theta() {
    let d = design(
        &inline(&OSCILLATOR_AND_DECAY.replace("OUTPUT", "x3")),
        &Options::default(),
    )
    .unwrap();
    assert_eq!(d.structure.homogeneous, vec![0, 1, 2]);
    assert_eq!(initial_names(&d), [None, None, None]);
    assert_eq!(d.regression.kind, Kind::Linear);
    assert_eq!(g_texts(&d), ["theta3"]);
}

/// `y = sin(x3)` has degree 1 but depth 2: a nonlinear equation, so the homogeneous rows are
/// written in `z1_0, z2_0, z3_0` (the equation itself is rejected: `sin` of an unmeasured
/// state is not separable).
#[test]
fn a_function_in_the_output_writes_homogeneous_rows_in_initial_values() {
    let d = design(
        &inline(&OSCILLATOR_AND_DECAY.replace("OUTPUT", "sin(x3)")),
        &Options::default(),
    )
    .unwrap();
    assert_eq!(d.structure.homogeneous, vec![0, 1, 2]);
    let names = ["z1_0", "z2_0", "z3_0"].map(|n| Some(n.to_string()));
    assert_eq!(initial_names(&d), names);
    assert_eq!(d.regression.kind, Kind::NonSeparable);
    assert_eq!(d.regression.rejected.len(), 1);
}

/// An implied relation is added when it determines an entry of `θ` (or `z_k(0)`) that the
/// model's equations do not. In the model of the test above, the output `y = z5` gives `θ5`;
/// `z4 = z1 z2` and `z6 = z1³` bring the new `z4_0` and `z6_0` and are added, while
/// `z5 = z4²` only brings `θ5` again and is left out as not needed.
#[test]
fn implied_relations_that_determine_new_entries_are_added() {
    let m = inline(PRODUCTS_OF_COORDINATES);
    let d = design(&m, &Options::default()).unwrap();
    let r = &d.regression;
    let sources: Vec<&str> = r.equations.iter().map(|e| e.source.as_str()).collect();
    assert_eq!(
        sources,
        ["output y", "implied z4 = z1*z2", "implied z6 = z1^3"]
    );
    assert_eq!(r.implied_left_out.len(), 1);
    assert_eq!(r.implied_left_out[0].0, "z5 = z4^2");
    assert!(r.implied_left_out[0].1.starts_with("not needed"));
    let g = g_texts(&d);
    for entry in ["theta5", "z4_0", "z6_0"] {
        assert!(g.contains(&entry.to_string()), "{entry} in {g:?}");
    }
    assert!(d.verified());
}

/// An implied relation whose coordinates depend only on states no measurement depends on is
/// left out, whatever the other coordinates: the angle `a` is driven by `u` alone and never
/// reaches `y = v`, so `sin(a)^2 + cos(a)^2 = 1` cannot inform the regression (the first
/// coordinate, `v`, is measured).
#[test]
fn an_implied_relation_in_uninformed_coordinates_is_left_out() {
    let m = inline(
        "name='p'\nstates=['v','a']\ninputs=['u']\noutputs=['y']\n[dynamics]\nv='-v'\n\
         a='u'\n[output]\ny='v'\n[proposed]\nphi=['sin(a)','cos(a)']\n",
    );
    let d = design(&m, &Options::default()).unwrap();
    let r = &d.regression;
    let z: Vec<String> = d
        .immersion
        .z
        .iter()
        .map(|e| e.to_text(&r.symbols))
        .collect();
    assert_eq!(z, ["v", "a", "sin(a)", "cos(a)"]);
    assert_eq!(
        r.implied_left_out,
        [(
            "sin(a)^2 + cos(a)^2 = 1".to_string(),
            "its coordinates depend on states that no measurement depends on".to_string()
        )]
    );
    let sources: Vec<&str> = r.equations.iter().map(|e| e.source.as_str()).collect();
    assert_eq!(sources, ["output y"]);
}
