//! Gain validation of every member.

use gpebo::estimation::{
    Drem, DremConfig, EstimatorConfigError as E, Gain, Gradient, KreisselmeierDrem,
    KreisselmeierDremConfig, LeastSquares, LeastSquaresConfig, MatrixNorm,
};

fn ls_cfg() -> LeastSquaresConfig {
    LeastSquaresConfig::new(1.0, 1.0, 2.0, vec![0.0; 3])
}

#[test]
fn least_squares_rejects_bad_gains() {
    let bad = |f: fn(&mut LeastSquaresConfig)| {
        let mut c = ls_cfg();
        f(&mut c);
        LeastSquares::try_new(1, c).unwrap_err()
    };
    assert_eq!(
        bad(|c| c.k = Some(0.4)),
        E::NormBoundTooSmall { k: 0.4, min: 0.5 }
    );
    assert_eq!(
        bad(|c| c.gamma = -1.0),
        E::NotPositive {
            name: "gamma",
            value: -1.0
        }
    );
    assert!(
        matches!(bad(|c| c.gamma = f64::NAN), E::NonFinite { name: "gamma", value } if value.is_nan())
    );
    assert_eq!(
        bad(|c| c.chi0 = -0.1),
        E::Negative {
            name: "chi0",
            value: -0.1
        }
    );
    assert_eq!(
        bad(|c| c.f0 = 0.0),
        E::NotPositive {
            name: "f0",
            value: 0.0
        }
    );
    assert_eq!(
        bad(|c| c.f0 = f64::INFINITY),
        E::NonFinite {
            name: "f0",
            value: f64::INFINITY
        }
    );
    assert!(matches!(
        bad(|c| c.eta0[1] = f64::NAN),
        E::NonFinite { name: "eta0", .. }
    ));
    assert_eq!(bad(|c| c.eta0.clear()), E::ZeroDimension { name: "m" });
    // Frobenius: ‖I/f0‖_F = sqrt(3)/2 > 0.5.
    let e = bad(|c| {
        c.norm = MatrixNorm::Frobenius;
        c.k = Some(0.6);
    });
    assert!(
        matches!(e, E::NormBoundTooSmall { k, min } if k == 0.6 && (min - 3f64.sqrt() / 2.0).abs() < 1e-15)
    );
    // k exactly 1/f0 is fine, chi0 = 0 is fine.
    let mut c = ls_cfg();
    c.k = Some(0.5);
    c.chi0 = 0.0;
    assert!(LeastSquares::try_new(1, c).is_ok());
    assert_eq!(
        LeastSquares::try_new(0, ls_cfg()).unwrap_err(),
        E::ZeroDimension { name: "p" }
    );
}

#[test]
fn drem_rejects_bad_gains_and_indices() {
    let mk = |gamma: Gain, indices: Option<Vec<usize>>| {
        Drem::try_new(1, ls_cfg(), DremConfig { gamma, indices }).unwrap_err()
    };
    assert_eq!(
        mk((-2.0).into(), None),
        E::NotPositive {
            name: "drem gamma",
            value: -2.0
        }
    );
    assert_eq!(
        mk(vec![1.0, 1.0].into(), None),
        E::LengthMismatch {
            name: "drem gamma",
            expected: 3,
            got: 2
        }
    );
    assert_eq!(
        mk(1.0.into(), Some(vec![0, 3])),
        E::IndexOutOfRange { index: 3, m: 3 }
    );
    assert_eq!(
        mk(1.0.into(), Some(vec![1, 1])),
        E::DuplicateIndex { index: 1 }
    );
    assert_eq!(mk(1.0.into(), Some(vec![])), E::EmptyIndexSet);
    assert!(Drem::try_new(
        1,
        ls_cfg(),
        DremConfig {
            gamma: vec![1.0, 2.0].into(),
            indices: Some(vec![0, 2])
        }
    )
    .is_ok());
    // LS errors propagate.
    let mut c = ls_cfg();
    c.k = Some(0.1);
    assert!(matches!(
        Drem::try_new(
            1,
            c,
            DremConfig {
                gamma: 1.0.into(),
                indices: None
            }
        ),
        Err(E::NormBoundTooSmall { .. })
    ));
}

#[test]
fn gradient_and_kreisselmeier_reject_bad_gains() {
    assert_eq!(
        Gradient::try_new(1, vec![1.0, -3.0, 1.0], vec![0.0; 3]).unwrap_err(),
        E::NotPositive {
            name: "gamma",
            value: -3.0
        }
    );
    assert!(matches!(
        Gradient::try_new(1, f64::NAN, vec![0.0; 3]),
        Err(E::NonFinite { name: "gamma", .. })
    ));
    let cfg = |a: f64| KreisselmeierDremConfig {
        a,
        gamma: 1.0.into(),
        indices: None,
        eta0: vec![0.0; 2],
    };
    assert_eq!(
        KreisselmeierDrem::try_new(1, cfg(0.0)).unwrap_err(),
        E::NotPositive {
            name: "a",
            value: 0.0
        }
    );
    assert!(KreisselmeierDrem::try_new(1, cfg(1.0)).is_ok());
}

#[test]
fn errors_display_the_bad_value() {
    let e = E::NormBoundTooSmall { k: 0.4, min: 0.5 };
    assert!(e.to_string().contains("0.4"));
    let e = E::NotPositive {
        name: "gamma",
        value: -1.5,
    };
    assert!(e.to_string().contains("-1.5") && e.to_string().contains("gamma"));
}

#[test]
#[should_panic(expected = "invalid least-squares configuration")]
fn new_panics_on_bad_config() {
    let mut c = ls_cfg();
    c.gamma = 0.0;
    let _ = LeastSquares::new(1, c);
}

/// Every scenario kind is found by its name (and `"drem"` is LS + DREM); `"fixed"` is not a
/// scenario's choice; the help of an unknown name lists the five names, quoted, in order.
#[test]
fn kinds_parse_by_name_and_list_their_names() {
    use gpebo::estimation::EstimatorKind as K;
    let named = [
        ("gradient", K::Gradient),
        ("ls", K::LeastSquares),
        ("ls+drem", K::LsDrem),
        ("kreisselmeier+drem", K::KreisselmeierDrem),
        ("finite-time", K::FiniteTime),
    ];
    for (name, kind) in named {
        assert_eq!(K::parse(name), Some(kind), "{name}");
        assert_eq!(kind.name(), name);
    }
    assert_eq!(K::ALL.map(K::name), named.map(|(n, _)| n));
    assert_eq!(K::parse("drem"), Some(K::LsDrem));
    assert_eq!(K::Fixed.name(), "fixed");
    for name in ["fixed", "lsq", "", "Gradient"] {
        assert_eq!(K::parse(name), None, "{name}");
    }
    assert_eq!(
        K::names_help(),
        "use \"gradient\", \"ls\", \"ls+drem\", \"kreisselmeier+drem\", \"finite-time\""
    );
}

/// The keys each kind reads: LS + DREM reads the LS keys and `gamma_i`; every kind but the
/// fixed one reads `eta0`; each key but `eta0` (and the LS keys of LS + DREM, which its help
/// refers to as a whole) is named in the kind's help, in backquotes.
#[test]
fn keys_and_help_of_each_kind() {
    use gpebo::estimation::EstimatorKind as K;
    let ls = K::LeastSquares.keys();
    let drem = K::LsDrem.keys();
    assert_eq!(drem.len(), ls.len() + 1);
    assert!(ls.iter().all(|k| drem.contains(k)));
    assert!(drem.contains(&"gamma_i") && !ls.contains(&"gamma_i"));
    assert!(K::LsDrem.help().contains("LS keys"));
    for kind in K::ALL {
        assert!(kind.keys().contains(&"eta0"), "{kind:?}");
        for key in kind.keys() {
            if *key == "eta0" || (kind == K::LsDrem && ls.contains(key)) {
                continue;
            }
            assert!(
                kind.help().contains(&format!("`{key}`")),
                "{kind:?}: {key} in {}",
                kind.help()
            );
        }
    }
    assert_eq!(
        K::Gradient.keys(),
        ["gamma", "eta0"],
        "the gradient reads its gain and start"
    );
    assert_eq!(K::KreisselmeierDrem.keys(), ["a", "gamma_i", "eta0"]);
    assert_eq!(K::FiniteTime.keys(), ["delta", "eta0", "weighting"]);
    assert!(K::Fixed.keys().is_empty());
    assert!(K::Fixed.help().contains("given estimate"));
}

/// The design's index set fills DREM's only where none is given, and only for the two DREM
/// kinds; `kind` names each member; `finite_time` is the default threshold from zero.
#[test]
fn default_indices_fill_only_an_unset_drem_index_set() {
    use gpebo::estimation::{
        EstimatorConfig as C, EstimatorKind as K, FiniteTimeConfig, Weighting, FINITE_TIME_DELTA,
    };
    let drem = |indices: Option<Vec<usize>>| {
        C::LsDrem(
            ls_cfg(),
            DremConfig {
                gamma: 1.0.into(),
                indices,
            },
        )
    };
    let kreis = |indices: Option<Vec<usize>>| {
        C::KreisselmeierDrem(KreisselmeierDremConfig {
            a: 1.0,
            gamma: 1.0.into(),
            indices,
            eta0: vec![0.0; 3],
        })
    };
    assert_eq!(
        drem(None).with_default_indices(&[0, 2]),
        drem(Some(vec![0, 2]))
    );
    assert_eq!(
        drem(Some(vec![1])).with_default_indices(&[0, 2]),
        drem(Some(vec![1]))
    );
    assert_eq!(kreis(None).with_default_indices(&[2]), kreis(Some(vec![2])));
    assert_eq!(
        kreis(Some(vec![0, 1])).with_default_indices(&[2]),
        kreis(Some(vec![0, 1]))
    );
    let others = [
        C::Gradient {
            gamma: 2.0.into(),
            eta0: vec![0.0; 3],
        },
        C::LeastSquares(ls_cfg()),
        C::finite_time(3),
        C::Fixed(vec![1.0, 2.0, 3.0]),
    ];
    for c in others.clone() {
        assert_eq!(c.clone().with_default_indices(&[1]), c);
    }
    assert_eq!(
        others.iter().map(C::kind).collect::<Vec<_>>(),
        [K::Gradient, K::LeastSquares, K::FiniteTime, K::Fixed]
    );
    assert_eq!(
        (drem(None).kind(), kreis(None).kind()),
        (K::LsDrem, K::KreisselmeierDrem)
    );
    assert_eq!(
        C::finite_time(2),
        C::FiniteTime(FiniteTimeConfig {
            delta: 1e-10,
            eta0: vec![0.0, 0.0],
            weighting: Weighting::None,
        })
    );
    assert_eq!(FINITE_TIME_DELTA, 1e-10);
}
