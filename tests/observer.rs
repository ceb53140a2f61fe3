//! The observer as a library object: fed sample by sample, it follows the closed loop's own
//! observer; checkpoints resume bit for bit; bad samples are refused with the reason; a
//! scenario built in code runs exactly as the same scenario from a file.

use gpebo::observer::{Checkpoint, Hold, Observer, OnlineConfig, StepMethod, UpdateError};
use gpebo::simulation::{run, Columns, Recorder, Scenario, ScenarioFile};
use gpebo::{design, EstimatorConfig, Options};
use std::path::Path;

fn scenario(path: &str) -> Scenario {
    Scenario::resolve(ScenarioFile::read(Path::new(path)).unwrap()).unwrap()
}

/// Runs `sc` recording every `sample`, then feeds the recorded `u`, `y` to an `Observer`
/// built from the same scenario, with linear interpolation and the scenario's step; returns
/// the largest deviation of `x̂` from the closed loop's `x̂`, relative to each state's peak,
/// over the delivered states, and the same for `x̂` against the true `x` at the end.
fn follow(path: &str, t_end: f64, skip: f64) -> (f64, f64) {
    let mut sc = scenario(path);
    sc.t_end = t_end;
    let dt = match sc.method {
        gpebo::integrators::Method::Rk4 { dt } => dt,
        _ => 1e-3,
    };
    // Samples at every step, so interpolating them is accurate to O(dt²).
    sc.sample = dt;
    let mut rec = Recorder::default();
    let (_, r) = run(&sc, &mut [&mut rec]);
    r.unwrap();
    let c = Columns::of(&sc.design);
    let m = sc.model();
    let (n, nu, ny) = (m.n(), m.inputs.len(), m.outputs.len());
    let mut obs = Observer::from_observer(
        sc.build_observer(),
        nu,
        ny,
        OnlineConfig::default().hold(Hold::Linear),
    );
    let delivered = sc.design.reconstruction.delivered();
    let peak: Vec<f64> = (0..n)
        .map(|i| {
            rec.column(c.x(i))
                .iter()
                .fold(0.0f64, |a, v| a.max(v.abs()))
                .max(1e-12)
        })
        .collect();
    let mut worst = 0.0f64;
    let mut last = 0.0;
    for row in rec.data.chunks(rec.width) {
        let u: Vec<f64> = (0..nu).map(|j| row[c.u(j)]).collect();
        let y: Vec<f64> = (0..ny).map(|j| row[c.y(j)]).collect();
        obs.update(row[0], &u, &y).unwrap();
        // Before the regressor is exciting the estimate solves an ill-conditioned system,
        // which amplifies the O(dt²) difference of the inputs: compared from `skip` on.
        if row[0] >= skip {
            for &i in &delivered {
                worst = worst.max((obs.x_hat()[i] - row[c.x_hat(i)]).abs() / peak[i]);
            }
        }
        last = delivered
            .iter()
            .map(|&i| (obs.x_hat()[i] - row[c.x(i)]).abs() / peak[i])
            .fold(0.0, f64::max);
    }
    (worst, last)
}

#[test]
fn fed_with_the_loop_s_measurements_the_observer_follows_the_loop_s_observer() {
    // The closed loop integrates the observer with y(t) from the plant at every RK4 stage;
    // the Observer sees y only at the steps and interpolates linearly: O(dt²) apart.
    for (path, t_end, skip, tol) in [
        ("scenarios/levine_marino.toml", 5.0, 0.0, 1e-5),
        ("scenarios/pendulum_velocity.toml", 5.0, 0.5, 1e-4),
        ("scenarios/prismatic_robot.toml", 2.0, 0.0, 1e-4),
    ] {
        let (worst, last) = follow(path, t_end, skip);
        assert!(worst < tol, "{path}: x̂ deviates by {worst:.3e} of the peak");
        assert!(
            worst > 0.0,
            "{path}: identical to the last bit is not expected"
        );
        eprintln!("{path}: deviation {worst:.2e}, final error {last:.2e}");
    }
}

#[test]
fn a_checkpoint_resumes_bit_for_bit() {
    let sc = scenario("scenarios/pendulum_velocity.toml");
    let m = sc.model();
    let (nu, ny) = (m.inputs.len(), m.outputs.len());
    let cfg = OnlineConfig::default();
    let mut a = Observer::from_observer(sc.build_observer(), nu, ny, cfg.clone());
    let sig = |k: usize| {
        let t = k as f64 * 1e-3;
        (t, vec![(2.0 * t).sin()], vec![6.0 * (0.9 * t).cos()])
    };
    for k in 0..1500 {
        let (t, u, y) = sig(k);
        a.update(t, &u, &y).unwrap();
    }
    let json = serde_json::to_string(&a.checkpoint()).unwrap();
    let c: Checkpoint = serde_json::from_str(&json).unwrap();
    let mut b = Observer::from_observer(sc.build_observer(), nu, ny, cfg);
    b.resume(&c).unwrap();
    assert_eq!(a.checkpoint(), c);
    assert_eq!(a.x_hat(), b.x_hat());
    for k in 1500..3000 {
        let (t, u, y) = sig(k);
        a.update(t, &u, &y).unwrap();
        b.update(t, &u, &y).unwrap();
        assert_eq!(a.x_hat(), b.x_hat(), "at t = {t}");
        assert_eq!(a.theta_hat(), b.theta_hat());
        assert_eq!(a.state(), b.state());
    }
    // A checkpoint of another observer does not fit.
    let other = scenario("scenarios/levine_marino.toml");
    let mut o = Observer::from_observer(other.build_observer(), 1, 1, OnlineConfig::default());
    assert!(matches!(o.resume(&c), Err(UpdateError::Length { .. })));
}

#[test]
fn bad_samples_are_refused_with_the_reason_and_change_nothing() {
    let model = gpebo::model::bundled::load("levine_marino")
        .unwrap()
        .unwrap();
    let d = design(&model, &Options::default()).unwrap();
    let m = d.regression.g.len();
    let mut obs = Observer::new(&d, &EstimatorConfig::finite_time(m)).unwrap();
    let (nu, ny) = (model.inputs.len(), model.outputs.len());
    obs.update(0.0, &vec![0.0; nu], &vec![1.0; ny]).unwrap();
    obs.update(0.1, &vec![0.0; nu], &vec![1.0; ny]).unwrap();
    let before = obs.state().to_vec();
    let e = obs.update(0.1, &vec![0.0; nu], &vec![1.0; ny]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "time does not advance: t = 0.1 after t = 0.1"
    );
    let e = obs
        .update(0.2, &vec![0.0; nu], &vec![f64::NAN; ny])
        .unwrap_err();
    assert_eq!(e.to_string(), "y1 is NaN at t = 0.2");
    let e = obs
        .update(0.2, &vec![0.0; nu + 1], &vec![1.0; ny])
        .unwrap_err();
    assert!(e.to_string().starts_with("u has"), "{e}");
    assert_eq!(obs.state(), &before[..]);
    assert_eq!(obs.time(), Some(0.1));
}

#[test]
fn a_scenario_built_in_code_runs_as_the_same_scenario_from_a_file() {
    let file = scenario("scenarios/pendulum_velocity.toml");
    let built = Scenario::builder(file.design.clone())
        .x0(&file.x0)
        .xi0(&file.xi0)
        .estimator(file.estimator.clone())
        .controller("u", "2*sin(t) + 1.5*cos(0.7*t)")
        .t_end(file.t_end)
        .sample(file.sample)
        .method(file.method.clone())
        .build()
        .unwrap();
    let (mut a, mut b) = (Recorder::default(), Recorder::default());
    run(&file, &mut [&mut a]).1.unwrap();
    run(&built, &mut [&mut b]).1.unwrap();
    assert_eq!(a.data.len(), b.data.len());
    assert!(a
        .data
        .iter()
        .zip(&b.data)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
}

#[test]
fn a_built_scenario_names_what_is_wrong() {
    let model = gpebo::model::bundled::load("pendulum_velocity")
        .unwrap()
        .unwrap();
    let d = design(&model, &Options::default()).unwrap();
    let err = |b: gpebo::simulation::ScenarioBuilder| b.build().unwrap_err().to_string();
    let b = || Scenario::builder(d.clone());
    assert_eq!(err(b().x0(&[1.0])), "x0 has 1 entries, expected 2");
    assert_eq!(
        err(b().controller("v", "0")),
        "`v` is not an input of the model"
    );
    assert!(err(b().controller("u", "2*")).starts_with("the law of `u` (`2*`)"));
    assert!(err(b().controller("u", "zz")).contains("zz"));
    assert_eq!(
        err(b().t_end(-1.0)),
        "t_end must be a positive number, got -1"
    );
    assert_eq!(err(b().noise("q", 0.1)), "`q` is not an output");
    assert_eq!(
        err(b().limit("x9", 0.0, 1.0)),
        "`x9` is not a recorded signal"
    );
    assert_eq!(
        err(b().plant_parameter("zeta", 1.0)),
        "`zeta` is not a parameter of the model"
    );
    assert!(err(b().method(gpebo::integrators::Method::Rk4 { dt: 1.0 })).contains("rk4 step"));
    // The defaults run.
    let sc = b().x0(&[0.5, 0.0]).t_end(1.0).build().unwrap();
    let mut rec = Recorder::default();
    run(&sc, &mut [&mut rec]).1.unwrap();
    assert_eq!(rec.rows(), 101);
}

#[test]
fn x0_hat_starts_the_gpebo_from_an_estimate() {
    // ξ(0) = col(x̂(0), φ(x̂(0))): the pendulum's z = (x1, x2, sin x1, cos x1).
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string("scenarios/pendulum_velocity.toml")
        .unwrap()
        .replace("xi0 = [1.5, 0.0, 0.9975, 0.0707]", "x0_hat = [1.5, 0.0]")
        .replace(
            "../models/",
            &format!("{}/models/", env!("CARGO_MANIFEST_DIR")),
        );
    let p = dir.path().join("s.toml");
    std::fs::write(&p, &text).unwrap();
    let sc = Scenario::resolve(ScenarioFile::read(&p).unwrap()).unwrap();
    let want = [1.5, 0.0, 1.5f64.sin(), 1.5f64.cos()];
    assert_eq!(sc.xi0, want);
    // θ̂(0) = 0 gives x̂(0) = x0_hat.
    let mut rec = Recorder::default();
    let mut short = sc.clone();
    short.t_end = 0.05;
    run(&short, &mut [&mut rec]).1.unwrap();
    let c = Columns::of(&sc.design);
    assert!((rec.data[c.x_hat(0)] - 1.5).abs() < 1e-12);
    // The builder says the same; both keys at once, or neither, are errors.
    let b = Scenario::builder(sc.design.clone())
        .x0(&sc.x0)
        .x0_hat(&[1.5, 0.0]);
    assert_eq!(b.clone().build().unwrap().xi0, want);
    assert_eq!(
        b.xi0(&want).build().unwrap_err().to_string(),
        "give either xi0 or x0_hat, not both"
    );
    std::fs::write(&p, text.replace("x0_hat = [1.5, 0.0]", "")).unwrap();
    let e = match Scenario::resolve(ScenarioFile::read(&p).unwrap()) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("accepted an observer with neither xi0 nor x0_hat"),
    };
    assert_eq!(e, "[observer] needs xi0 or x0_hat");
}

/// What one call of [`Probe::derivative`] was given.
#[derive(Clone, Debug, PartialEq)]
struct Call {
    t: f64,
    u: f64,
    y: f64,
    s: f64,
}

/// A scalar observer `ṡ = λ s + u + y` that records every call of its flow, so that the
/// driver's steps (times, held or interpolated signals, stage states) can be compared with
/// values derived by hand. `x̂ = s`, set by `estimate`; its parameters are `(λ, s₀)`.
struct Probe {
    lambda: f64,
    s0: f64,
    x: [f64; 1],
    theta: [f64; 2],
    calls: std::sync::Arc<std::sync::Mutex<Vec<Call>>>,
}

impl gpebo::StateObserver for Probe {
    fn name(&self) -> &'static str {
        "probe"
    }
    fn state_dim(&self) -> usize {
        1
    }
    fn init(&mut self, s: &mut [f64]) {
        s[0] = self.s0;
    }
    fn estimate(&mut self, _t: f64, _u: &[f64], _y: &[f64], s: &[f64]) {
        self.x[0] = s[0];
    }
    fn prepares(&self) -> bool {
        false
    }
    fn derivative(&mut self, t: f64, u: &[f64], y: &[f64], s: &[f64], ds: &mut [f64]) {
        let mut calls = self.calls.lock().unwrap();
        // A wrong step count (an interval cut into endless steps) fails here, not by hanging.
        assert!(
            calls.len() < 1000,
            "more flow evaluations than any test here makes"
        );
        calls.push(Call {
            t,
            u: u[0],
            y: y[0],
            s: s[0],
        });
        ds[0] = self.lambda * s[0] + u[0] + y[0];
    }
    fn x_hat(&self) -> &[f64] {
        &self.x
    }
    fn parameters(&self) -> &[f64] {
        &self.theta
    }
}

type Calls = std::sync::Arc<std::sync::Mutex<Vec<Call>>>;

fn probe(lambda: f64, s0: f64, cfg: OnlineConfig) -> (Observer, Calls) {
    let calls = Calls::default();
    let p = Probe {
        lambda,
        s0,
        x: [f64::NAN],
        theta: [lambda, s0],
        calls: calls.clone(),
    };
    (Observer::from_observer(Box::new(p), 1, 1, cfg), calls)
}

/// `R(z) = 1 + z + z²/2 + z³/6 + z⁴/24`, the growth of one classical RK4 step on `ṡ = λ s`
/// (`z = hλ`); on `ṡ = λ s + c` one step maps `s` to `R s + (R − 1) c / λ`.
fn rk4_growth(z: f64) -> f64 {
    1.0 + z + z * z / 2.0 + z * z * z / 6.0 + z * z * z * z / 24.0
}

/// Euler with a zero-order hold: one step per interval, `s₁ = s₀ + h (λ s₀ + u₀ + y₀)`, with
/// the flow evaluated once, at the interval's start and with the earlier sample's signals.
#[test]
fn an_euler_step_is_one_evaluation_with_the_earlier_sample() {
    let cfg = OnlineConfig::default().method(StepMethod::Euler);
    let (mut obs, calls) = probe(-0.5, 2.0, cfg);
    obs.update(1.0, &[3.0], &[0.25]).unwrap();
    assert!(
        calls.lock().unwrap().is_empty(),
        "the first sample only sets the time"
    );
    assert_eq!(obs.x_hat(), &[2.0]);
    obs.update(1.5, &[-7.0], &[9.0]).unwrap();
    assert_eq!(
        *calls.lock().unwrap(),
        vec![Call {
            t: 1.0,
            u: 3.0,
            y: 0.25,
            s: 2.0
        }]
    );
    // 2 + 0.5 (−1 + 3 + 0.25) = 3.125, exact in binary.
    assert_eq!(obs.state(), &[3.125]);
    assert_eq!(obs.x_hat(), &[3.125]);
    assert_eq!(obs.time(), Some(1.5));
    // The driven observer's parameters, as it gives them.
    assert_eq!(obs.theta_hat(), &[-0.5, 2.0]);
}

/// RK4 with a zero-order hold: the stages at `a`, `a + h/2`, `a + h/2`, `a + h`, from
/// `s`, `s + h/2 k₁`, `s + h/2 k₂`, `s + h k₃`, and one step is `R(hλ) s + (R − 1) c / λ`.
#[test]
fn an_rk4_step_has_the_classical_stages_and_growth() {
    let (lambda, s0, c) = (-0.8, 1.5, 0.75 + 0.5);
    let (mut obs, calls) = probe(lambda, s0, OnlineConfig::default());
    obs.update(2.0, &[0.75], &[0.5]).unwrap();
    let h = 0.25;
    obs.update(2.0 + h, &[100.0], &[-100.0]).unwrap();
    let got = calls.lock().unwrap().clone();
    assert_eq!(got.len(), 4);
    // Times and held signals.
    let times: Vec<f64> = got.iter().map(|c| c.t).collect();
    assert_eq!(times, [2.0, 2.125, 2.125, 2.25]);
    assert!(got.iter().all(|c| c.u == 0.75 && c.y == 0.5), "{got:?}");
    // Stage states, each from the previous stage's slope (by hand).
    let k1 = lambda * s0 + c;
    let s2 = s0 + h / 2.0 * k1;
    let k2 = lambda * s2 + c;
    let s3 = s0 + h / 2.0 * k2;
    let k3 = lambda * s3 + c;
    let s4 = s0 + h * k3;
    for (g, want) in got.iter().zip([s0, s2, s3, s4]) {
        assert!((g.s - want).abs() < 1e-15, "{got:?}");
    }
    let r = rk4_growth(h * lambda);
    let want = r * s0 + (r - 1.0) * c / lambda;
    assert!(
        (obs.state()[0] - want).abs() < 1e-14,
        "{} {want}",
        obs.state()[0]
    );
    assert_eq!(obs.x_hat(), obs.state());
}

/// A longest step splits an interval into equal steps (`⌈Δt / h⌉`); a linear hold
/// interpolates both signals at each stage's time; a longest step that is not a positive
/// number means one step per interval.
#[test]
fn steps_split_the_interval_and_a_linear_hold_interpolates() {
    // [2, 5] with steps of at most 1.5: two steps of 1.5, stage times 2, 2.75, 2.75, 3.5,
    // 3.5, 4.25, 4.25, 5; u from 4 to 10, y from 1 to −2 over the interval.
    let cfg = OnlineConfig::default()
        .hold(Hold::Linear)
        .max_step(Some(1.5));
    let (mut obs, calls) = probe(0.0, 0.0, cfg);
    obs.update(2.0, &[4.0], &[1.0]).unwrap();
    obs.update(5.0, &[10.0], &[-2.0]).unwrap();
    let got = calls.lock().unwrap().clone();
    let times: Vec<f64> = got.iter().map(|c| c.t).collect();
    assert_eq!(times, [2.0, 2.75, 2.75, 3.5, 3.5, 4.25, 4.25, 5.0]);
    let us: Vec<f64> = got.iter().map(|c| c.u).collect();
    assert_eq!(us, [4.0, 5.5, 5.5, 7.0, 7.0, 8.5, 8.5, 10.0]);
    let ys: Vec<f64> = got.iter().map(|c| c.y).collect();
    assert_eq!(ys, [1.0, 0.25, 0.25, -0.5, -0.5, -1.25, -1.25, -2.0]);
    // ṡ = u + y = 5 + (t − 2) is linear: RK4 (Simpson) integrates it exactly,
    // ∫₂⁵ = 3 (5 + 8) / 2 = 19.5.
    assert!((obs.state()[0] - 19.5).abs() < 1e-14, "{:?}", obs.state());
    // Without a usable longest step: one step over the interval.
    for h in [
        None,
        Some(0.0),
        Some(-1.0),
        Some(f64::INFINITY),
        Some(f64::NAN),
    ] {
        let cfg = OnlineConfig::default().hold(Hold::Linear).max_step(h);
        let (mut obs, calls) = probe(0.0, 0.0, cfg);
        obs.update(2.0, &[4.0], &[1.0]).unwrap();
        obs.update(5.0, &[10.0], &[-2.0]).unwrap();
        let times: Vec<f64> = calls.lock().unwrap().iter().map(|c| c.t).collect();
        assert_eq!(times, [2.0, 3.5, 3.5, 5.0], "max_step {h:?}");
        assert!((obs.state()[0] - 19.5).abs() < 1e-14, "{:?}", obs.state());
    }
}

/// A sample with several non-finite entries is refused, and the first of them is named (the
/// check counts none, one or more, not an odd number).
#[test]
fn a_sample_with_several_bad_entries_names_the_first() {
    let p = Probe {
        lambda: 0.0,
        s0: 0.0,
        x: [0.0],
        theta: [0.0; 2],
        calls: Calls::default(),
    };
    let mut obs = Observer::from_observer(Box::new(p), 3, 1, OnlineConfig::default());
    let e = obs
        .update(0.5, &[1.0, f64::NAN, f64::INFINITY], &[0.0])
        .unwrap_err();
    assert_eq!(e.to_string(), "u2 is NaN at t = 0.5");
    let e = obs
        .update(0.5, &[f64::NEG_INFINITY, f64::NAN, 2.0], &[0.0])
        .unwrap_err();
    assert_eq!(e.to_string(), "u1 is -inf at t = 0.5");
    assert_eq!(obs.time(), None);
    obs.update(0.5, &[1.0, 2.0, 3.0], &[0.0]).unwrap();
    assert_eq!(obs.time(), Some(0.5));
}
