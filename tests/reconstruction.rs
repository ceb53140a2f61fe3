//! Every state delivered, or named with the reason: the reconstruction maps chosen by the
//! design, checked in closed-loop simulation against the true plant.

use gpebo::design::design;
use gpebo::immersion::Options;
use gpebo::model::parse_model;
use gpebo::observer::Via;
use gpebo::regression::Kind;
use gpebo::simulation::{run, Recorder, Scenario, ScenarioFile, Summary};
use proptest::prelude::*;
use std::f64::consts::PI;
use std::sync::Arc;

/// The bundled textbook models this issue was found on.
fn bundled(name: &str) -> String {
    std::fs::read_to_string(format!("models/{name}.toml")).unwrap()
}

fn model(text: &str) -> gpebo::model::Model {
    parse_model("<test>", Arc::new(text.to_string())).unwrap()
}

/// Writes model and scenario into a temporary folder and simulates.
fn simulate(model: &str, scenario: &str) -> (Summary, Recorder, Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("m.toml"), model).unwrap();
    let path = dir.path().join("s.toml");
    std::fs::write(&path, format!("model = 'm.toml'\n{scenario}")).unwrap();
    let sc =
        Scenario::resolve(ScenarioFile::read(&path).unwrap()).unwrap_or_else(|e| panic!("{e}"));
    let mut rec = Recorder::default();
    let (stats, result) = run(&sc, &mut [&mut rec]);
    let cols = gpebo::simulation::columns(&sc.design);
    (Summary::new(&sc, &rec, stats, &result), rec, cols)
}

fn column(rec: &Recorder, cols: &[String], name: &str) -> Vec<f64> {
    let c = cols
        .iter()
        .position(|c| c == name)
        .unwrap_or_else(|| panic!("no column {name} in {cols:?}"));
    rec.column(c)
}

fn wrap(a: f64) -> f64 {
    a - 2.0 * PI * (a / (2.0 * PI)).round()
}

#[test]
fn pendulum_angle_is_reconstructed_from_sine_and_cosine() {
    let d = design(&model(&bundled("pendulum_velocity")), &Options::default()).unwrap();
    let rc = &d.reconstruction;
    assert_eq!(rc.states[0].via, Via::Coordinate);
    assert_eq!(rc.states[1].via, Via::Measured);
    let x1 = rc.states[0]
        .expr
        .as_ref()
        .unwrap()
        .to_text(&d.regression.symbols);
    assert_eq!(x1, "atan2(z3, z4)");
    assert!(rc.states[0].angle_factor.is_some());
    // θ1 is still not in the regression: the angle does not come from it.
    assert!(d.regression.theta_in_g[0].is_none());
}

/// From an initial offset of 1 rad, x̂1 converges to the angle modulo 2π and stays continuous
/// while the pendulum winds over the top several times.
#[test]
fn pendulum_angle_converges_and_is_continuous_while_winding() {
    for kind in ["finite-time", "ls+drem"] {
        let estimator = if kind == "finite-time" {
            "kind = 'finite-time'\n".to_string()
        } else {
            "kind = 'ls+drem'\ngamma = 10.0\nchi0 = 1.0\nf0 = 1.0\neta0 = 0.0\ngamma_i = 100.0\n"
                .to_string()
        };
        let (s, rec, cols) = simulate(
            &bundled("pendulum_velocity"),
            &format!(
                "[plant]\nx0 = [0.5, 6.0]\n[observer]\nxi0 = [1.5, 0.0, 0.9975, 0.0707]\n[estimator]\n{estimator}\
                 [controller]\nu = '2*sin(t) + 1.5*cos(0.7*t)'\n[simulation]\nt_end = 20.0\nmethod = 'rk4'\ndt = 1e-3\nsample = 1e-2\n"
            ),
        );
        assert!(s.success, "{kind}: {:?}", s.failure);
        assert_eq!(s.reconstructed_names, ["x1", "x2"]);
        assert!(s.not_reconstructed.is_empty());
        // The observer's first guess of the angle, atan2(ẑ3, ẑ4), is 1 rad off.
        let e0 = s.states[0].error.as_ref().unwrap().initial;
        assert!((e0 - 1.0).abs() < 1e-3, "{kind}: {e0}");
        let (x, xh) = (column(&rec, &cols, "x1"), column(&rec, &cols, "x1_hat"));
        // The angle winds past ±π several times.
        let turns = (x.iter().fold(f64::MIN, |a, b| a.max(*b)) - x[0]) / (2.0 * PI);
        assert!(turns > 2.0, "{kind}: only {turns} turns");
        let last = x.len() - 1;
        assert!(
            wrap(xh[last] - x[last]).abs() < 1e-6,
            "{kind}: {}",
            xh[last] - x[last]
        );
        // Continuous: no sample-to-sample jump larger than the true angle's (+ margin) once
        // the estimate has settled.
        let settled = x.len() / 4;
        for k in settled..last {
            let (dx, dxh) = (x[k + 1] - x[k], xh[k + 1] - xh[k]);
            assert!(
                (dxh - dx).abs() < 1e-3,
                "{kind}: jump at sample {k}: {dxh} vs {dx}"
            );
        }
        // The per-state error is below 1 % of the initial 1 rad error.
        let e = s.states[0].error.as_ref().unwrap();
        assert!(e.t_1pct.is_some(), "{kind}: {e:?}");
    }
}

#[test]
fn pendulum_without_auto_relations_keeps_todays_regression() {
    let m = model(&bundled("pendulum_velocity"));
    let off = Options {
        implied_relations: false,
        ..Options::default()
    };
    let d = design(&m, &off).unwrap();
    let r = &d.regression;
    assert_eq!(r.kind, Kind::Linear);
    let g: Vec<String> = r.g.iter().map(|e| e.to_text(&r.symbols)).collect();
    assert_eq!(g, ["theta2", "theta3", "theta4"]);
    assert_eq!(r.equations.len(), 1);
    assert!(r.implied_left_out.is_empty());
    // The default finds sin² + cos² = 1 and says why it is not needed here.
    let d = design(&m, &Options::default()).unwrap();
    assert_eq!(d.regression.implied.len(), 1);
    assert!(d.regression.implied[0]
        .origin
        .contains("sin(x1)^2 + cos(x1)^2 = 1"));
    assert_eq!(d.regression.g.len(), 3);
}

#[test]
fn smib_uses_both_outputs_and_delivers_every_state() {
    let d = design(&model(&bundled("smib_flux_decay")), &Options::default()).unwrap();
    let r = &d.regression;
    assert!(r.rejected.is_empty(), "{:?}", r.rejected);
    assert_eq!(r.equations.len(), 2);
    assert_eq!(
        r.equations[1].z_form.to_text(&r.symbols),
        "-y2 + V*z3*z5/xdp"
    );
    assert!(d.verified());
    let via: Vec<Via> = d.reconstruction.states.iter().map(|s| s.via).collect();
    assert_eq!(via, [Via::Coordinate, Via::Measured, Via::Theta]);
    let (s, _, _) = simulate(
        &bundled("smib_flux_decay"),
        "[plant]\nx0 = [0.6, 0.0, 1.0]\n[observer]\nxi0 = [0.0, 0.0, 0.5, 1.0, 0.0]\n[estimator]\nkind = 'finite-time'\n\
         [controller]\nPm = '0.8 + 0.3*sin(2*t)'\nEf = '1.5 + 0.5*sin(1.3*t)'\n[simulation]\nt_end = 10.0\nmethod = 'rk4'\ndt = 1e-3\nsample = 1e-2\n",
    );
    assert!(s.success, "{:?}", s.failure);
    assert_eq!(s.reconstructed_names, ["delta", "omega", "Eq"]);
    assert!(s.state_error.last < 1e-8, "{:?}", s.state_error);
    for st in &s.states {
        let e = st.error.as_ref().unwrap();
        assert!(e.last < 1e-8, "{}: {e:?}", st.name);
        assert!(e.t_01pct.is_some(), "{}: {e:?}", st.name);
    }
}

#[test]
fn sir_recovered_is_not_observable_and_left_out_by_name() {
    let d = design(&model(&bundled("sir")), &Options::default()).unwrap();
    let r = &d.reconstruction.states[2];
    assert_eq!(r.via, Via::None);
    assert!(r.note.contains("R is not observable"), "{}", r.note);
    let text = gpebo::report::design_text(&d, true);
    assert!(
        text.contains("warning: the observer does not deliver R"),
        "{text}"
    );
    let (s, _, _) = simulate(
        &bundled("sir"),
        "[plant]\nx0 = [0.9, 0.1, 0.0]\n[observer]\nxi0 = [0.5, 0.0, 0.2]\n[estimator]\nkind = 'finite-time'\n\
         [simulation]\nt_end = 10.0\nmethod = 'rk4'\ndt = 1e-3\nsample = 1e-2\n",
    );
    assert!(s.success, "{:?}", s.failure);
    assert_eq!(s.not_reconstructed, ["R"]);
    assert!(!s.reconstructed_names.contains(&"R".to_string()));
    assert!(s.states[2].error.is_none());
    assert!(s.text().contains("R        NOT DELIVERED"), "{}", s.text());
    // S and I are delivered and converge.
    assert!(s.state_error.last < 1e-6, "{:?}", s.state_error);
}

/// A measured state is shown from the sensor: its estimate is the measurement itself.
#[test]
fn measured_state_is_the_measurement() {
    let (s, rec, cols) = simulate(
        &bundled("pendulum_velocity"),
        "[plant]\nx0 = [0.5, 1.0]\n[observer]\nxi0 = [0.0, -0.2, 0.0, 1.0]\n[estimator]\nkind = 'finite-time'\n\
         [controller]\nu = 'sin(t)'\n[simulation]\nt_end = 1.0\nmethod = 'rk4'\ndt = 1e-3\nsample = 1e-2\n",
    );
    assert!(s.success);
    assert_eq!(column(&rec, &cols, "x2_hat"), column(&rec, &cols, "y"));
}

/// The controller reads the estimate of a coordinate (`phi1_hat` and its alias), and the
/// CSV records it.
#[test]
fn controller_reads_coordinate_estimates() {
    let (s, rec, cols) = simulate(
        &bundled("pendulum_velocity"),
        "[plant]\nx0 = [0.5, 1.0]\n[observer]\nxi0 = [0.0, 0.0, 0.0, 1.0]\n[estimator]\nkind = 'finite-time'\n\
         [controller]\nu = 'sin(t) - 0.1*sin_x1_hat - 0.1*phi2_hat'\n[simulation]\nt_end = 2.0\nmethod = 'rk4'\ndt = 1e-3\nsample = 1e-2\n",
    );
    assert!(s.success, "{:?}", s.failure);
    let (x1, phi1) = (column(&rec, &cols, "x1"), column(&rec, &cols, "phi1_hat"));
    let last = x1.len() - 1;
    assert!((phi1[last] - x1[last].sin()).abs() < 1e-8);
}

/// An error that is zero from the start has converged at t = 0, and says so.
#[test]
fn zero_initial_error_counts_as_converged() {
    use gpebo::simulation::summary::{Convergence, Reference};
    let t = [0.0, 1.0, 2.0];
    let c = Convergence::of(&t, &[0.0, 4e-14, 1e-15], 1.0);
    assert_eq!(c.t_1pct, Some(0.0));
    assert_eq!(c.reference_kind, Reference::Scale);
    let c = Convergence::of(&t, &[0.0, 0.5, 1e-4], 1.0);
    assert_eq!(c.reference_kind, Reference::FirstNonZero);
    assert_eq!(c.t_1pct, Some(2.0));
    let c = Convergence::of(&t, &[1.0, 0.5, 0.2], 1.0);
    assert_eq!(c.t_1pct, None);
}

/// Random pendulum-like models (a state entering through sin and cos, measured in velocity
/// or position): every state the design calls delivered is delivered in simulation, from a
/// random initial error.
#[test]
fn delivered_states_are_delivered_in_simulation() {
    let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig {
        cases: 12,
        ..ProptestConfig::default()
    });
    let strategy = (
        0.5f64..4.0,
        -2.0f64..2.0,
        0.0f64..0.5,
        any::<bool>(),
        -1.5f64..1.5,
        -1.0f64..1.0,
    );
    runner
        .run(&strategy, |(a, b, c, velocity, e1, e2)| {
            let model = format!(
                "name='p'\nstates=['x1','x2']\ninputs=['u']\noutputs=['y']\n[dynamics]\nx1='x2'\n\
                 x2='-{a}*sin(x1) + {b}*cos(x1) - {c}*x2 + u'\n[output]\ny='{}'\n",
                if velocity { "x2" } else { "x1" }
            );
            let d = design(&model_text(&model), &Options::default()).unwrap();
            let delivered = d.reconstruction.delivered();
            let x0 = [0.3, 0.5];
            let nz = d.immersion.nz();
            let mut xi0 = vec![0.0; nz];
            xi0[0] = x0[0] + e1;
            xi0[1] = x0[1] + e2;
            if nz > 3 {
                xi0[3] = 1.0;
            }
            let (s, _, _) = simulate(
                &model,
                &format!(
                    "[plant]\nx0 = [{}, {}]\n[observer]\nxi0 = {xi0:?}\n[estimator]\nkind = 'finite-time'\n\
                     [controller]\nu = '2*sin(1.3*t) + cos(0.4*t)'\n[simulation]\nt_end = 10.0\nmethod = 'rk4'\ndt = 1e-3\nsample = 1e-2\n",
                    x0[0], x0[1]
                ),
            );
            prop_assert!(s.success, "{:?}", s.failure);
            for &i in &delivered {
                let e = s.states[i].error.as_ref().unwrap();
                prop_assert!(e.last < 1e-6, "{model}: state {i}: {e:?}");
            }
            Ok(())
        })
        .unwrap();
}

fn model_text(text: &str) -> gpebo::model::Model {
    model(text)
}

/// `gpebo design` on a model with a state it cannot deliver: exit 0 (the design is valid),
/// the JSON's reconstruction object says `none` with the reason, and a warning names it.
#[test]
fn design_cli_names_the_state_it_does_not_deliver() {
    let out = assert_cmd::Command::cargo_bin("gpebo")
        .unwrap()
        .args(["design", "sir", "--format", "json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let r = &v["reconstruction"][2];
    assert_eq!(r["state"], "R");
    assert_eq!(r["via"], "none");
    assert!(r["reason"].as_str().unwrap().contains("not observable"));
    assert_eq!(v["reconstruction"][1]["via"], "measured");
    assert_eq!(v["reconstruction"][0]["expression"], "z1");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("warning: the observer does not deliver R"),
        "{err}"
    );
}

/// Every bundled model's reconstruction: the route and map of each state, and the order of
/// evaluation (measured states first, then those from θ, then the algebraic ones; a map that
/// reads other states, PMSM's angle from the currents, comes after them).
#[test]
fn every_bundled_reconstruction_route_and_order() {
    let expected: &[(&str, &[usize], &[&str])] = &[
        ("levine_marino", &[0, 1], &["measured y", "theta z2"]),
        (
            "bernard_7_1",
            &[0, 1, 2],
            &["measured y", "theta z2", "theta z3"],
        ),
        (
            "bernard_7_2",
            &[0, 1, 2],
            &["measured y", "theta z2", "theta z3"],
        ),
        ("remark4", &[0, 1], &["measured y", "theta z2"]),
        ("maglev", &[0, 1, 2], &["theta z1", "theta z2", "theta z3"]),
        (
            "pmsm",
            &[0, 1, 2],
            &[
                "theta z1",
                "theta z2",
                "coordinate atan2(-x2/lambda_m + L*y2/lambda_m, -x1/lambda_m + L*y1/lambda_m)/n_p",
                "none",
            ],
        ),
        (
            "prismatic_robot",
            &[0, 1, 2, 3],
            &["measured y1", "measured y2", "theta z3", "theta z4"],
        ),
        (
            "prismatic_robot_hamiltonian",
            &[0, 1, 2, 3],
            &["measured y1", "measured y2", "theta z3", "theta z4"],
        ),
        (
            "robotic_leg",
            &[0, 3, 4],
            &["measured y", "none", "none", "theta z4", "theta z5", "none"],
        ),
        (
            "pendulum_velocity",
            &[1, 0],
            &["coordinate atan2(z3, z4)", "measured y"],
        ),
        (
            "smib_flux_decay",
            &[1, 2, 0],
            &["coordinate atan2(z5, z4)", "measured y1", "theta z3"],
        ),
        ("sir", &[1, 0], &["theta z1", "measured y", "none"]),
    ];
    assert_eq!(expected.len(), gpebo::model::bundled::MODELS.len());
    for (name, order, routes) in expected {
        let d = design(&gpebo::model::resolve(name).unwrap(), &Options::default()).unwrap();
        let r = &d.reconstruction;
        let got: Vec<String> = r
            .states
            .iter()
            .map(|s| match &s.expr {
                Some(e) => format!("{} {}", s.via.as_str(), e.to_text(&d.regression.symbols)),
                None => s.via.as_str().to_string(),
            })
            .collect();
        assert_eq!(got, *routes, "{name}");
        assert_eq!(r.order, *order, "{name}");
        let delivered: Vec<usize> = (0..routes.len()).filter(|&i| routes[i] != "none").collect();
        assert_eq!(r.delivered(), delivered, "{name}");
        let not: Vec<usize> = (0..routes.len()).filter(|&i| routes[i] == "none").collect();
        assert_eq!(r.not_delivered(), not, "{name}");
    }
    // What the maps need: (estimated coordinates, coordinates read, θ entries needed, rows
    // of Φ to integrate), 0-based.
    type Needs = (
        &'static str,
        &'static [usize],
        &'static [usize],
        &'static [usize],
        &'static [usize],
    );
    let needs: &[Needs] = &[
        ("levine_marino", &[0, 1, 2], &[1], &[1], &[1]),
        (
            "bernard_7_1",
            &[0, 1, 2, 3, 4],
            &[1, 2],
            &[1, 2, 3, 4],
            &[1, 3, 4],
        ),
        (
            "bernard_7_2",
            &[0, 1, 2, 3, 4],
            &[1, 2],
            &[1, 2, 3, 4],
            &[1, 3, 4],
        ),
        ("remark4", &[0, 1, 2, 3], &[1], &[0, 1, 2, 3], &[0, 1, 2, 3]),
        (
            "maglev",
            &[0, 1, 2, 3],
            &[0, 1, 2],
            &[0, 1, 2, 3],
            &[1, 2, 3],
        ),
        ("pmsm", &[0, 1], &[0, 1], &[0, 1], &[]),
        (
            "prismatic_robot",
            &[0, 1, 2, 3, 4],
            &[2, 3],
            &[2, 3, 4],
            &[3, 4],
        ),
        (
            "prismatic_robot_hamiltonian",
            &[0, 1, 2, 3, 4],
            &[2, 3],
            &[2, 3, 4],
            &[3, 4],
        ),
        ("robotic_leg", &[0, 3, 4, 6], &[3, 4], &[3, 4, 6], &[3, 6]),
        ("pendulum_velocity", &[1, 2, 3], &[2, 3], &[2, 3], &[2, 3]),
        (
            "smib_flux_decay",
            &[1, 2, 3, 4],
            &[2, 3, 4],
            &[2, 3, 4],
            &[2, 3, 4],
        ),
        ("sir", &[0, 1], &[0], &[0], &[0]),
    ];
    // Why PMSM's load torque x4 is not delivered: the one θ entry its row needs.
    let d = design(&gpebo::model::resolve("pmsm").unwrap(), &Options::default()).unwrap();
    assert_eq!(
        d.reconstruction.states[3].note,
        "x = D(xi - Phi theta) needs theta4 for x4, which the regression does not determine, \
         and no estimated coordinate or output gives x4 algebraically"
    );
    for (name, est, read, theta, rows) in needs {
        let d = design(&gpebo::model::resolve(name).unwrap(), &Options::default()).unwrap();
        let r = &d.reconstruction;
        assert_eq!(r.estimated_coordinates, *est, "{name}");
        assert_eq!(r.coordinates_read, *read, "{name}");
        assert_eq!(r.theta_needed, *theta, "{name}");
        assert_eq!(r.rows, *rows, "{name}");
    }
}

/// A map that reads another state waits for it: `x1 = atan2(y3 − x2, y2 − x2)` (two output
/// rules) is evaluated after `x2 = atan2(ẑ_sin, ẑ_cos)`, although `x1` comes first and both
/// are algebraic.
#[test]
fn a_map_reading_a_later_state_is_evaluated_after_it() {
    let m = model(
        "name='p'\nstates=['x1','x2','x3']\ninputs=['u']\noutputs=['y1','y2','y3']\n\
         [dynamics]\nx1='u'\nx2='x3'\nx3='-sin(x2) + u'\n\
         [output]\ny1='x3'\ny2='cos(x1) + x2'\ny3='sin(x1) + x2'\n",
    );
    let d = design(&m, &Options::default()).unwrap();
    assert!(d.verified());
    let r = &d.reconstruction;
    let text = |i: usize| {
        r.states[i]
            .expr
            .as_ref()
            .unwrap()
            .to_text(&d.regression.symbols)
    };
    assert_eq!(text(0), "atan2(-x2 + y3, -x2 + y2)");
    assert_eq!(text(1), "atan2(z4, z5)");
    assert_eq!(r.order, [2, 1, 0]);
}

/// A measurement that reads another state comes after the states from θ: `y1 = x1 + 1/x2`
/// gives `x1 := y1 − 1/x2` (the negative power keeps `x2` out of the lead), which can be
/// evaluated only once `x2 := y2` is, so it is taken in the last pass, after `x3 = ẑ3`
/// (pass 0 sweeps once: measurements of measured signals alone). In simulation `x̂1` and `x̂2`
/// are the true states at every sample, `x̂3` converges.
#[test]
fn a_measurement_reading_another_state_comes_after_theta() {
    let text = "name='p'\nstates=['x1','x2','x3']\ninputs=['u']\noutputs=['y1','y2']\n\
                [dynamics]\nx1='-x1 + u'\nx2='-x2 + x3'\nx3='-2*x3 + u'\n\
                [output]\ny1='x1 + 1/x2'\ny2='x2'\n";
    let d = design(&model(text), &Options::default()).unwrap();
    assert!(d.verified());
    let r = &d.reconstruction;
    let got: Vec<(Via, String)> = r
        .states
        .iter()
        .map(|s| {
            (
                s.via,
                s.expr.as_ref().unwrap().to_text(&d.regression.symbols),
            )
        })
        .collect();
    assert_eq!(
        got,
        [
            (Via::Measured, "-1/x2 + y1".to_string()),
            (Via::Measured, "y2".to_string()),
            (Via::Theta, "z3".to_string()),
        ]
    );
    assert_eq!(r.order, [1, 2, 0]);
    let (s, rec, cols) = simulate(
        text,
        "[plant]\nx0 = [0.5, 1.0, 2.0]\n[observer]\nxi0 = [0.0, 0.0, 0.0]\n[estimator]\nkind = 'finite-time'\n\
         [controller]\nu = '3 + sin(t) + cos(2.7*t)'\n[simulation]\nt_end = 5.0\nmethod = 'rk4'\ndt = 1e-3\nsample = 1e-2\n",
    );
    assert!(s.success, "{:?}", s.failure);
    for name in ["x1", "x2"] {
        let (x, xh) = (
            column(&rec, &cols, name),
            column(&rec, &cols, &format!("{name}_hat")),
        );
        let worst = x
            .iter()
            .zip(&xh)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-12, "{name}: {worst}");
    }
    let e = s.states[2].error.as_ref().unwrap();
    assert!(e.initial > 0.1 && e.last < 1e-8, "{e:?}");
}

/// A state seen through `exp` and `cos` but not `sin` is the logarithm of the exponential:
/// no angle route may take `cos(x1)` or `exp(x1)` for a sine. `x̂1 = ln(y1)` is the true
/// state at every sample.
#[test]
fn exp_and_cos_without_sin_give_the_logarithm() {
    let text = "name='p'\nstates=['x1','x2']\ninputs=['u']\noutputs=['y1','y2','y3']\n\
                [dynamics]\nx1='u'\nx2='-x2 + u'\n\
                [output]\ny1='exp(x1)'\ny2='cos(x1)'\ny3='x2'\n";
    let d = design(&model(text), &Options::default()).unwrap();
    assert!(d.verified());
    let r = &d.reconstruction;
    assert_eq!(r.states[0].via, Via::Coordinate);
    assert_eq!(
        r.states[0]
            .expr
            .as_ref()
            .unwrap()
            .to_text(&d.regression.symbols),
        "ln(y1)"
    );
    assert!(r.states[0].angle_factor.is_none());
    assert_eq!(r.states[1].via, Via::Measured);
    let (s, rec, cols) = simulate(
        text,
        "[plant]\nx0 = [0.3, 1.0]\n[observer]\nxi0 = [0.0, 0.0]\n[estimator]\nkind = 'finite-time'\n\
         [controller]\nu = '2*cos(1.5*t)'\n[simulation]\nt_end = 5.0\nmethod = 'rk4'\ndt = 1e-3\nsample = 1e-2\n",
    );
    assert!(s.success, "{:?}", s.failure);
    let (x, xh) = (column(&rec, &cols, "x1"), column(&rec, &cols, "x1_hat"));
    // x1 sweeps over more than a radian, both signs.
    let (lo, hi) = x
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
    assert!(lo < -0.5 && hi > 1.0, "{lo} {hi}");
    let worst = x
        .iter()
        .zip(&xh)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-12, "{worst}");
}

/// `ẋ3 = −x3 + x1 + x1·x2` with `ẋ1 = u·x1`, `ẋ2 = −0.2·x2` (no implied relations):
/// the coordinate `x1·x2` is estimated (its row is closed), `x2`'s own row needs `θ2`, which
/// no equation has, so `x2 = ẑ4 / x̂1`, after `x1 = ẑ1`. In simulation both converge to the
/// true states.
#[test]
fn a_state_known_only_in_a_product_is_the_quotient_by_a_reconstructed_state() {
    let text = "name='p'\nstates=['x1','x2','x3']\ninputs=['u']\noutputs=['y']\n\
                [dynamics]\nx1='u*x1'\nx2='-0.2*x2'\nx3='-x3 + x1 + x1*x2'\n[output]\ny='x3'\n";
    let off = Options {
        implied_relations: false,
        ..Options::default()
    };
    let d = design(&model(text), &off).unwrap();
    assert!(d.verified());
    let r = &d.reconstruction;
    let got: Vec<(Via, String)> = r
        .states
        .iter()
        .map(|s| {
            (
                s.via,
                s.expr.as_ref().unwrap().to_text(&d.regression.symbols),
            )
        })
        .collect();
    assert_eq!(
        got,
        [
            (Via::Theta, "z1".to_string()),
            (Via::Coordinate, "z4/x1".to_string()),
            (Via::Measured, "y".to_string()),
        ]
    );
    assert_eq!(r.order, [2, 0, 1]);
    assert!(d.regression.theta_in_g[1].is_none());
    let (s, _, _) = simulate(
        text,
        "[design]\nauto_relations = false\n[plant]\nx0 = [1.0, 0.7, 0.2]\n[observer]\nxi0 = [0.5, 0.0, 0.0, 0.5]\n\
         [estimator]\nkind = 'finite-time'\n[controller]\nu = 'sin(t) + 0.5*cos(2.3*t)'\n\
         [simulation]\nt_end = 5.0\nmethod = 'rk4'\ndt = 1e-3\nsample = 1e-2\n",
    );
    assert!(s.success, "{:?}", s.failure);
    assert_eq!(s.reconstructed_names, ["x1", "x2", "x3"]);
    for i in 0..2 {
        let e = s.states[i].error.as_ref().unwrap();
        assert!(e.initial > 0.1 && e.last < 1e-10, "x{}: {e:?}", i + 1);
    }
}

/// Only the product `x1·x2` is estimated (`ẋ3 = −x3 + x1·x2`): neither factor is known, so
/// neither is delivered: a quotient by a state that is not reconstructed is no route.
#[test]
fn a_product_of_two_unknown_states_delivers_neither() {
    let text = "name='p'\nstates=['x1','x2','x3']\ninputs=['u']\noutputs=['y']\n\
                [dynamics]\nx1='u*x1'\nx2='-0.2*x2'\nx3='-x3 + x1*x2'\n[output]\ny='x3'\n";
    let off = Options {
        implied_relations: false,
        ..Options::default()
    };
    let d = design(&model(text), &off).unwrap();
    assert!(d.verified());
    let r = &d.reconstruction;
    assert_eq!(r.estimated_coordinates, [2, 3]);
    let via: Vec<Via> = r.states.iter().map(|s| s.via).collect();
    assert_eq!(via, [Via::None, Via::None, Via::Measured]);
    assert_eq!(r.delivered(), [2]);
    assert_eq!(r.coordinates_read, Vec::<usize>::new());
    assert!(
        r.states[0].note.contains("needs theta1 for x1"),
        "{}",
        r.states[0].note
    );
}

/// An error that dips under 1 % and rises again is "not settled", with its longest stretch
/// under: neither "converged" nor a bare "not reached".
#[test]
fn an_error_that_dips_and_rises_again_is_not_settled() {
    use gpebo::simulation::summary::Convergence;
    let t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    // Under 1 % at 1 (a crossing), then from 3 to 5; under 0.1 % at 4 only.
    let c = Convergence::of(&t, &[1.0, 0.005, 0.02, 0.005, 0.0005, 0.02, 0.03], 1.0);
    assert_eq!(c.t_1pct, None);
    assert_eq!(c.longest_dip_1pct, Some([3.0, 5.0]));
    assert_eq!(c.longest_dip_01pct, Some([4.0, 5.0]));
    assert_eq!(
        c.text_1pct(),
        "not settled (under from 3.0000 s to 5.0000 s at most)"
    );
    assert_eq!(
        c.text_01pct(),
        "not settled (under from 4.0000 s to 5.0000 s at most)"
    );
    // Of two stretches of equal length the first is kept.
    let c = Convergence::of(&t, &[1.0, 0.005, 0.02, 0.005, 0.02, 0.5, 0.5], 1.0);
    assert_eq!(c.longest_dip_1pct, Some([1.0, 2.0]));
    // Settles at the last stretch: the settling time, whatever came before.
    let c = Convergence::of(&t, &[1.0, 0.005, 0.02, 0.005, 0.004, 0.003, 0.002], 1.0);
    assert_eq!(c.t_1pct, Some(3.0));
    assert_eq!(c.longest_dip_1pct, Some([1.0, 2.0]));
    assert_eq!(c.text_1pct(), "3.0000 s");
    // Never under: "not reached". A NaN counts as above.
    let c = Convergence::of(&t, &[1.0, 0.5, 0.2, 0.1, 0.05, 0.04, 0.03], 1.0);
    assert_eq!(
        (c.longest_dip_1pct, c.text_1pct().as_str()),
        (None, "not reached")
    );
    let c = Convergence::of(&t, &[1.0, 0.005, 0.005, f64::NAN, 0.005, 0.5, 0.5], 1.0);
    assert_eq!(c.longest_dip_1pct, Some([1.0, 3.0]));
}
