//! The immersion of every example of the paper, compared with what the paper prints
//! (Ortega, Bobtsov, Romero, Fang, Sec. 4), up to a positive scale of each coordinate and
//! their order. The paper's prints are the `[proposed]` blocks of the bundled models.

mod common;
use common::{automatic, compare_with_paper, model, Mismatch};
use gpebo::immersion::{immerse, ImmersionError, Options};

#[test]
fn levine_marino_matches_sec_4_1() {
    assert_eq!(compare_with_paper(&model("levine_marino")), vec![]);
}

#[test]
fn bernard_7_1_matches_sec_4_2() {
    assert_eq!(compare_with_paper(&model("bernard_7_1")), vec![]);
}

#[test]
fn bernard_7_2_matches_sec_4_2() {
    assert_eq!(compare_with_paper(&model("bernard_7_2")), vec![]);
}

#[test]
fn maglev_matches_sec_4_3() {
    let m = model("maglev");
    assert_eq!(compare_with_paper(&m), vec![]);
    // The physical flux equation is reduced by the output rule, as the paper does by hand.
    let im = automatic(&m);
    assert_eq!(im.l[0], m.parse_expr("-R*y + u").unwrap());
}

#[test]
fn prismatic_robot_matches_sec_4_5() {
    assert_eq!(compare_with_paper(&model("prismatic_robot")), vec![]);
}

#[test]
fn robotic_leg_matches_sec_4_5() {
    assert_eq!(compare_with_paper(&model("robotic_leg")), vec![]);
}

/// NOTES erratum 1: the paper's Remark 4 prints row 4 as (0, -3y, 0, 1); the derivative of
/// x2^3 is -3 y x2^2, i.e. (0, 0, -3y, 0). gpebo disagrees exactly there.
#[test]
fn remark4_differs_from_the_print_only_in_row_4() {
    let mism = compare_with_paper(&model("remark4"));
    assert_eq!(
        mism,
        vec![
            Mismatch::W(4, 2, "0".into(), "-3*y".into()),
            Mismatch::W(4, 3, "-3*y".into(), "0".into()),
            Mismatch::W(4, 4, "0".into(), "1".into()),
        ]
    );
}

/// Sec. 4.4: the PMSM needs no extra coordinate once the currents rewrite cos and sin; W, L
/// are those printed (for the corrected model, NOTES erratum 3).
#[test]
fn pmsm_needs_no_extension() {
    let m = model("pmsm");
    let im = automatic(&m);
    assert!(im.phi.is_empty());
    let w = [
        ["0", "0", "0", "0"],
        ["0", "0", "0", "0"],
        ["0", "0", "0", "1"],
        ["n_p/J*y2", "-n_p/J*y1", "0", "-f/J"],
    ];
    for (r, row) in w.iter().enumerate() {
        for (c, e) in row.iter().enumerate() {
            assert_eq!(im.w[r][c], m.parse_expr(e).unwrap(), "W[{r}][{c}]");
        }
    }
    let l = ["-R*y1 + u1", "-R*y2 + u2", "0", "-tau_L/J"];
    for (r, e) in l.iter().enumerate() {
        assert_eq!(im.l[r], m.parse_expr(e).unwrap());
    }
    assert!(im.verification.verified && im.verification.symbolic);
}

#[test]
fn every_bundled_model_is_verified() {
    for (name, _) in gpebo::model::bundled::MODELS {
        let m = model(name);
        for use_proposed in [false, true] {
            let im = immerse(
                &m,
                &Options {
                    use_proposed,
                    ..Options::default()
                },
            )
            .unwrap();
            assert!(im.verification.verified, "{name}: {:?}", im.verification);
            assert!(im.verification.relative_residual < 1e-12, "{name}");
        }
    }
}

/// The scaled coordinates of the paper are honoured when asked for (maglev: x1^2/(2k)).
#[test]
fn proposed_phi_sets_the_coordinates() {
    let m = model("maglev");
    let im = immerse(&m, &Options::default()).unwrap();
    assert_eq!(im.phi[0].expr, m.parse_expr("x1^2/(2*k)").unwrap());
    assert_eq!(im.w[2][3], m.parse_expr("1").unwrap());
    assert_eq!(im.w[3][0], m.parse_expr("-(R*y - u)/k").unwrap());
}

fn inline(text: &str) -> gpebo::model::Model {
    gpebo::model::parse_model("inline.toml", std::sync::Arc::new(text.to_string())).unwrap()
}

/// A chain that never closes: each derivative of x2^k brings x2^(k+1).
#[test]
fn growing_chain_is_reported_with_its_terms() {
    let m = inline("name='grow'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='x2'\nx2='x2^2'\n[output]\ny='x1'\n");
    let err = immerse(
        &m,
        &Options {
            max_degree: 5,
            ..Options::default()
        },
    )
    .unwrap_err();
    let ImmersionError::NotClosed(nc) = err else {
        panic!("{err:?}")
    };
    let terms: Vec<&str> = nc.chain.iter().map(|(t, _)| t.as_str()).collect();
    assert_eq!(terms, vec!["x2^2", "x2^3", "x2^4", "x2^5", "x2^6"]);
    assert!(nc.reason.contains("degree"), "{}", nc.reason);
}

#[test]
fn coordinate_bound_is_reported() {
    let m = inline("name='grow'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='x2'\nx2='x2^2'\n[output]\ny='x1'\n");
    let err = immerse(
        &m,
        &Options {
            max_extra: 2,
            ..Options::default()
        },
    )
    .unwrap_err();
    let ImmersionError::NotClosed(nc) = err else {
        panic!()
    };
    assert!(
        nc.reason.contains("more than 2 extra coordinates"),
        "{}",
        nc.reason
    );
}

#[test]
fn mixed_atom_is_explained() {
    let m = inline("name='mix'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='sin(x1*x2)'\nx2='0'\n[output]\ny='x1'\n");
    let ImmersionError::NotClosed(nc) = immerse(&m, &Options::default()).unwrap_err() else {
        panic!()
    };
    assert!(
        nc.reason.contains("mixes measured signals"),
        "{}",
        nc.reason
    );
}

#[test]
fn inverse_of_unmeasured_state_is_explained() {
    let m = inline("name='inv'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='1/x2'\nx2='x1'\n[output]\ny='x1'\n");
    let ImmersionError::NotClosed(nc) = immerse(&m, &Options::default()).unwrap_err() else {
        panic!()
    };
    assert!(nc.reason.contains("x2 is not measured"), "{}", nc.reason);
}

/// Elementary functions of unmeasured states are atoms with their derivative rules: a
/// pendulum measured in its velocity closes with sin and cos of the angle.
#[test]
fn trigonometric_atoms_close() {
    let m = inline("name='pend'\nstates=['x1','x2']\noutputs=['y']\n[parameters]\na=2.0\n[dynamics]\nx1='x2'\nx2='-a*sin(x1)'\n[output]\ny='x2'\n");
    let im = automatic(&m);
    let phis: Vec<String> = im.phi.iter().map(|c| c.expr.to_text(&m.symbols)).collect();
    assert_eq!(phis, vec!["sin(x1)", "cos(x1)"]);
    assert!(im.verification.verified && im.verification.symbolic);
}

/// Random chains x_i' = x_{i+1}, x_n' = u, y = x1, with one term x_n^d added to a random
/// row: the known smallest closure is x_n^d, x_n^(d-1), ..., x_n^2, so ℓ = d − 1.
#[test]
fn random_chains_close_with_the_expected_size() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..20 {
        let n: usize = rng.random_range(2..6);
        let d: u32 = rng.random_range(2..7);
        let row = rng.random_range(1..n);
        let mut dynamics = String::new();
        for i in 1..n {
            let extra = if i == row {
                format!(" + x{n}^{d}")
            } else {
                String::new()
            };
            dynamics.push_str(&format!("x{i} = 'x{}{extra}'\n", i + 1));
        }
        dynamics.push_str(&format!("x{n} = 'u'\n"));
        let states: Vec<String> = (1..=n).map(|i| format!("'x{i}'")).collect();
        let text = format!("name='chain'\nstates=[{}]\ninputs=['u']\noutputs=['y']\n[dynamics]\n{dynamics}[output]\ny='x1'\n", states.join(","));
        let m = inline(&text);
        let im = automatic(&m);
        assert_eq!(im.phi.len(), d as usize - 1, "{text}");
        assert!(
            im.verification.verified && im.verification.symbolic,
            "{text}"
        );
    }
}

/// NOTES erratum 6: with Hamilton's equations the robot's entry is W[4,5] = +2a y2/(a y2² + b)²
/// in the paper's coordinate φ = x3²/2 (the printed −4a y2/(...)² fits the printed dynamics).
#[test]
fn hamiltonian_prismatic_robot_has_the_corrected_entry() {
    let m = model("prismatic_robot_hamiltonian");
    let im = immerse(&m, &Options::default()).unwrap();
    assert_eq!(im.w[3][4], m.parse_expr("2*a*y2/(a*y2^2 + b)^2").unwrap());
    let printed = immerse(&model("prismatic_robot"), &Options::default()).unwrap();
    assert_eq!(
        printed.w[3][4],
        m.parse_expr("-4*a*y2/(a*y2^2 + b)^2").unwrap()
    );
}

/// A `[proposed]` coordinate that is not a monomial is refused, named by its 1-based index.
#[test]
fn a_bad_proposed_coordinate_is_named_by_its_index() {
    let text = "name='p'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='x2'\nx2='-x1'\n[output]\ny='x1'\n[proposed]\nphi=['x2^2', 'x2 + x2^3']\n";
    let m = gpebo::model::parse_model("p.toml", std::sync::Arc::new(text.to_string())).unwrap();
    match immerse(&m, &Options::default()) {
        Err(ImmersionError::BadProposed { index, message }) => {
            assert_eq!(index, 2, "{message}");
        }
        other => panic!("{:?}", other.map(|im| im.nz())),
    }
}

/// Each entry of a chain that does not close says where its term appears: the derivative of
/// a state by name, of a coordinate by its expression in parentheses.
#[test]
fn growing_chain_names_the_row_each_term_appears_in() {
    let m = inline("name='grow'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='x2'\nx2='x2^2'\n[output]\ny='x1'\n");
    let err = immerse(
        &m,
        &Options {
            max_degree: 3,
            ..Options::default()
        },
    )
    .unwrap_err();
    let ImmersionError::NotClosed(nc) = err else {
        panic!("{err:?}")
    };
    assert_eq!(
        nc.chain,
        [
            ("x2^2".to_string(), "appears in d/dt of x2".to_string()),
            ("x2^3".to_string(), "appears in d/dt of (x2^2)".to_string()),
            ("x2^4".to_string(), "appears in d/dt of (x2^3)".to_string()),
        ]
    );
}

/// A negative power of an unmeasured state is given coordinates (`x2^-1`, `x2^-3`, …) until
/// the bound on extra coordinates, and only then refused as not polynomial, with the whole
/// chain.
#[test]
fn an_inverse_of_an_unmeasured_state_is_refused_at_the_coordinate_bound() {
    let m = inline("name='inv'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='1/x2'\nx2='x1'\n[output]\ny='x1'\n");
    let err = immerse(
        &m,
        &Options {
            max_extra: 3,
            ..Options::default()
        },
    )
    .unwrap_err();
    let ImmersionError::NotClosed(nc) = err else {
        panic!("{err:?}")
    };
    assert!(nc.reason.contains("x2 is not measured"), "{}", nc.reason);
    let terms: Vec<&str> = nc.chain.iter().map(|(t, _)| t.as_str()).collect();
    assert_eq!(terms, ["1/x2", "1/x2^2", "1/x2^3", "1/x2^4"]);
}

/// A proposed coordinate must be a constant multiple of a monomial of degree two or more in
/// the states: a state, or a scale with a measured signal, is refused, by index (a constant
/// is refused by the model's parser already).
#[test]
fn a_state_a_constant_or_a_signal_scale_is_not_a_proposed_coordinate() {
    for (phi, message) in [
        ("2*x1", "a state (or a constant) is not an extra coordinate"),
        ("y*x2^2", "the scale must be a constant"),
    ] {
        let text = "name='p'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='x2'\nx2='-x1'\n[output]\ny='x1'\n[proposed]\nphi=['x2^2', 'x1^2']\n";
        // Set through the library: the file parser refuses a signal in `phi` by itself.
        let mut m = inline(text);
        let e = m.parse_expr(phi).unwrap();
        m.proposed.as_mut().unwrap().phi[1] = e;
        match immerse(&m, &Options::default()) {
            Err(ImmersionError::BadProposed {
                index,
                message: got,
            }) => {
                assert_eq!((index, got.as_str()), (2, message), "{phi}");
            }
            other => panic!("{phi}: {:?}", other.map(|im| im.nz())),
        }
    }
}

/// A negative power of an unmeasured state at exactly the degree bound (8) is a coordinate
/// like any other monomial of that degree: `1/x2^8`, whose derivative is 0 here, closes.
#[test]
fn an_inverse_power_at_the_degree_bound_is_admitted() {
    let m = inline("name='inv8'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='1/x2^8'\nx2='0'\n[output]\ny='x1'\n");
    let im = immerse(&m, &Options::default()).unwrap();
    let phis: Vec<String> = im.phi.iter().map(|c| c.expr.to_text(&m.symbols)).collect();
    assert_eq!(phis, ["1/x2^8"]);
}

/// A state measured through a parameter (`y = a·x1`): the term `−x1 = −y/a` of `ẋ2`, linear in
/// `y` with a constant factor containing the parameter, goes to `W` as `−x1`, not into `L`.
#[test]
fn a_state_measured_through_a_parameter_goes_to_w() {
    let m = inline("name='scaled'\nstates=['x1','x2']\noutputs=['y']\n[parameters]\na=2.0\n[dynamics]\nx1='x2'\nx2='-x1 + a*x2'\n[output]\ny='a*x1'\n");
    let im = immerse(&m, &Options::default()).unwrap();
    let w: Vec<Vec<String>> =
        im.w.iter()
            .map(|r| r.iter().map(|e| e.to_text(&m.symbols)).collect())
            .collect();
    let l: Vec<String> = im.l.iter().map(|e| e.to_text(&m.symbols)).collect();
    assert_eq!(w, [["0", "1"], ["-1", "a"]]);
    assert_eq!(l, ["0", "0"]);
}

/// The rewriter, output by output: a state singled out linearly is substituted (with its
/// scale when it is a constant multiple of the output), a polynomial output gives a rule whose
/// lead is the transcendental atom or else the monomial of highest degree, and an output that
/// cannot be used is kept with its reason (a signal in the lead's coefficient, the states only
/// in negative powers, no state left after the substitutions).
#[test]
fn the_rewriter_substitutes_rules_and_explains_the_outputs_it_cannot_use() {
    use gpebo::immersion::rewrite::{direct_scale, Kinds, Rewriter};
    let m = inline(
        "name='rw'\nstates=['x1','x2','x3','x4']\ninputs=['u']\noutputs=['y1','y2','y3','y4','y5','y6']\n\
         [parameters]\na=2.0\n[dynamics]\nx1='0'\nx2='0'\nx3='0'\nx4='0'\n[output]\n\
         y1='a*x1'\ny2='x1*x4'\ny3='1/x4'\ny4='x1 + 1'\ny5='sin(x2) + x3^3'\ny6='x3^2 + x4'\n",
    );
    let e = |s: &str| m.parse_expr(s).unwrap();
    let sym = |s: &str| m.symbols.get(s).unwrap();
    let rw = Rewriter::from_outputs(&m.symbols, &m.outputs, &m.output_maps).unwrap();
    let text = |x: &gpebo::expr::Expr| x.to_text(&m.symbols);

    assert_eq!(rw.substitutions.len(), 1);
    let s = &rw.substitutions[0];
    assert_eq!((s.output, s.state), (0, sym("x1")));
    assert_eq!(s.value, e("y1/a"));
    assert_eq!(s.direct_scale, Some(e("1/a")));
    assert!(rw.is_substituted(sym("x1")));
    assert!(!rw.is_substituted(sym("x2")));

    let rules: Vec<(usize, String, String)> = rw
        .rules
        .iter()
        .map(|r| (r.output, text(&r.lead.to_expr()), text(&r.replacement)))
        .collect();
    assert_eq!(
        rules,
        [
            (4, text(&e("sin(x2)")), text(&e("y5 - x3^3"))),
            (5, text(&e("x3^2")), text(&e("y6 - x4"))),
        ]
    );
    let unused: Vec<(usize, &str)> = rw.unused.iter().map(|(j, w)| (*j, w.as_str())).collect();
    assert_eq!(
        unused,
        [
            (
                1,
                "its leading term has a signal-dependent coefficient (y1/a)"
            ),
            (2, "it depends on the states only through negative powers"),
            (
                3,
                "after rewriting with the other outputs it no longer depends on the states"
            ),
        ]
    );

    // Rewriting substitutes first, then applies the rules until none applies.
    assert_eq!(
        rw.rewrite(&e("x1 + x3^3 + sin(x2)*u")).unwrap(),
        e("y1/a + x3*y6 - x3*x4 + u*y5 - u*x3*y6 + u*x3*x4")
    );
    assert_eq!(rw.rewrite(&e("x4 + u")).unwrap(), e("x4 + u"));

    // The symbol classes and the scale of a substitution.
    let k = Kinds::new(&m.symbols);
    assert!(k.is_state(sym("x2")) && !k.is_state(sym("y1")) && !k.is_state(sym("a")));
    assert!(k.is_signal(sym("y1")) && k.is_signal(sym("u")) && !k.is_signal(sym("x1")));
    assert!(!k.is_signal(sym("a")));
    assert!(k.has_state(&e("a + sin(x2)")) && !k.has_state(&e("a*y1 + u")));
    assert!(k.has_signal(&e("a + sin(u)")) && !k.has_signal(&e("a*x1")));
    let y1 = sym("y1");
    for (value, want) in [
        ("y1", Some("1")),
        ("-3*y1", Some("-3")),
        ("a*y1", Some("a")),
        ("y1 + 1", None),
        ("y1^2", None),
        ("y1*u", None),
        ("y1*x2", None),
        ("y2", None),
        ("0", None),
    ] {
        assert_eq!(
            direct_scale(&e(value), y1, &k).map(|x| text(&x)),
            want.map(|w| text(&e(w))),
            "{value}"
        );
    }
}
