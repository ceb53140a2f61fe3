//! The Kalman filters (`observer::Ekf`, `observer::Ukf`, their shared `kalman` module) as
//! observers of the same interface as the GPEBO: on a linear model each is the Kalman filter,
//! computed here independently (exact discretisation by matrix exponentials with nalgebra,
//! Van Loan's method for the process noise, the textbook update `P⁺ = (I − KH) P⁻` instead of
//! the runtime's Joseph forms); on a nonlinear model each reproduces values computed with
//! another tool chain (`tests/reference/kalman_vdp.py`: SymPy, SciPy, NumPy); in the closed
//! loop of a scenario they run with the same runner, outputs and summary as the GPEBO.

use gpebo::model::Model;
use gpebo::observer::{
    Ekf, EkfConfig, KalmanConfig, Observer, OnlineConfig, SigmaPoints, StateObserver, Ukf,
};
use nalgebra::{DMatrix, DVector};

const MODEL: &str = r#"
name = "mass-spring-damper"
states = ["x1", "x2"]
inputs = ["u"]
outputs = ["y"]
[parameters]
k = 2.0
c = 0.3
[dynamics]
x1 = 'x2'
x2 = '-k*x1 - c*x2 + u'
[output]
y = 'x1'
"#;

fn expm(m: &DMatrix<f64>) -> DMatrix<f64> {
    m.clone().exp()
}

fn ekf_of(model: &Model, cfg: KalmanConfig) -> Box<dyn StateObserver> {
    Box::new(Ekf::new(model, &model.parameter_values(), cfg).unwrap())
}

fn ukf_of(model: &Model, cfg: KalmanConfig) -> Box<dyn StateObserver> {
    Box::new(
        Ukf::new(
            model,
            &model.parameter_values(),
            cfg,
            SigmaPoints::default(),
        )
        .unwrap(),
    )
}

#[test]
fn on_a_linear_model_the_ekf_is_the_kalman_filter() {
    equals_the_kalman_filter(ekf_of);
}

#[test]
fn on_a_linear_model_the_ukf_is_the_kalman_filter() {
    equals_the_kalman_filter(ukf_of);
}

/// The covariance `P` (row-major) from a filter's state after `x̂` (`n` entries): the EKF
/// keeps `P`, the UKF its factor `A` (`P = AAᵀ`).
fn covariance(ukf: bool, s: &[f64], n: usize) -> Vec<f64> {
    let m = &s[n..n + n * n];
    if ukf {
        let mut p = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                p[i * n + j] = (0..n).map(|k| m[i * n + k] * m[j * n + k]).sum();
            }
        }
        p
    } else {
        m.to_vec()
    }
}

fn equals_the_kalman_filter(filter: fn(&Model, KalmanConfig) -> Box<dyn StateObserver>) {
    let model = Model::from_toml_str(MODEL, "msd.toml").unwrap();
    let (k, c) = (2.0, 0.3);
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -k, -c]);
    let b = DVector::from_row_slice(&[0.0, 1.0]);
    let h = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let q = DMatrix::from_diagonal(&DVector::from_row_slice(&[0.01, 0.02]));
    let r = 0.05;
    let cfg = KalmanConfig::new(vec![0.5, -0.2], vec![1.0, 2.0], vec![0.01, 0.02], vec![r]);
    let dt = 0.01;
    let mut obs = Observer::from_observer(
        filter(&model, cfg),
        1,
        1,
        OnlineConfig::default().max_step(Some(dt / 50.0)),
    );
    let ukf = obs.inner().name() == "ukf";
    // Exact discretisation over one sample with u held: Φ, Γ, Q_d (Van Loan).
    let phi = expm(&(&a * dt));
    let mut aug = DMatrix::zeros(3, 3);
    aug.view_mut((0, 0), (2, 2)).copy_from(&a);
    aug.view_mut((0, 2), (2, 1)).copy_from(&b);
    let gamma = expm(&(aug * dt)).view((0, 2), (2, 1)).into_owned();
    let mut vl = DMatrix::zeros(4, 4);
    vl.view_mut((0, 0), (2, 2)).copy_from(&(-&a));
    vl.view_mut((0, 2), (2, 2)).copy_from(&q);
    vl.view_mut((2, 2), (2, 2)).copy_from(&a.transpose());
    let e = expm(&(vl * dt));
    let qd = e.view((2, 2), (2, 2)).transpose() * e.view((0, 2), (2, 2));
    let mut x = DVector::from_row_slice(&[0.5, -0.2]);
    let mut p = DMatrix::from_diagonal(&DVector::from_row_slice(&[1.0, 2.0]));
    let (mut u_prev, mut worst_x, mut worst_p) = (0.0, 0.0f64, 0.0f64);
    for step in 0..2000 {
        let t = step as f64 * dt;
        let u = (0.7 * t).sin();
        let y = (1.3 * t).cos() + 0.1 * (5.0 * t).sin();
        if step > 0 {
            x = &phi * &x + &gamma * u_prev;
            p = &phi * &p * phi.transpose() + &qd;
        }
        let s = (&h * &p * h.transpose())[(0, 0)] + r;
        let kk = &p * h.transpose() / s;
        x += &kk * (y - (&h * &x)[(0, 0)]);
        p = (DMatrix::identity(2, 2) - &kk * &h) * &p;
        obs.update(t, &[u], &[y]).unwrap();
        u_prev = u;
        let xs = obs.x_hat();
        let ps = &covariance(ukf, obs.state(), 2);
        for i in 0..2 {
            worst_x = worst_x.max((xs[i] - x[i]).abs());
            for j in 0..2 {
                worst_p = worst_p.max((ps[i * 2 + j] - p[(i, j)]).abs());
            }
        }
    }
    assert!(worst_x < 1e-10, "x̂ differs by {worst_x:e}");
    assert!(worst_p < 1e-10, "P differs by {worst_p:e}");
    assert!(worst_x > 0.0, "bit-identical would mean the same code");
}

/// `equals_the_kalman_filter` for a coupled linear model of `n` states (one input) and `p`
/// outputs, each `h` mixing states: the textbook filter (Van Loan discretisation, dense
/// `S = H P Hᵀ + R`, `K = P Hᵀ S⁻¹`, `P⁺ = (I − KH) P⁻`) against the runtime's, at the sizes
/// where `S` is a matrix and `H` has off-diagonal entries (the two-state model has `p = 1`).
#[allow(clippy::too_many_arguments)]
fn equals_the_dense_kalman_filter(
    filter: fn(&Model, KalmanConfig) -> Box<dyn StateObserver>,
    toml: &str,
    a: DMatrix<f64>,
    b: DVector<f64>,
    h: DMatrix<f64>,
    q: Vec<f64>,
    r: Vec<f64>,
    x0: Vec<f64>,
    p0: Vec<f64>,
) {
    let (n, p) = (a.nrows(), h.nrows());
    let model = Model::from_toml_str(toml, "coupled.toml").unwrap();
    assert_eq!((model.n(), model.outputs.len()), (n, p));
    let cfg = KalmanConfig::new(x0.clone(), p0.clone(), q.clone(), r.clone());
    let dt = 0.01;
    let mut obs = Observer::from_observer(
        filter(&model, cfg),
        1,
        p,
        OnlineConfig::default().max_step(Some(dt / 50.0)),
    );
    let ukf = obs.inner().name() == "ukf";
    let qm = DMatrix::from_diagonal(&DVector::from_vec(q));
    let rm = DMatrix::from_diagonal(&DVector::from_vec(r));
    let phi = expm(&(&a * dt));
    let mut aug = DMatrix::zeros(n + 1, n + 1);
    aug.view_mut((0, 0), (n, n)).copy_from(&a);
    aug.view_mut((0, n), (n, 1)).copy_from(&b);
    let gamma = expm(&(aug * dt)).view((0, n), (n, 1)).into_owned();
    let mut vl = DMatrix::zeros(2 * n, 2 * n);
    vl.view_mut((0, 0), (n, n)).copy_from(&(-&a));
    vl.view_mut((0, n), (n, n)).copy_from(&qm);
    vl.view_mut((n, n), (n, n)).copy_from(&a.transpose());
    let e = expm(&(vl * dt));
    let qd = e.view((n, n), (n, n)).transpose() * e.view((0, n), (n, n));
    let mut x = DVector::from_vec(x0);
    let mut pm = DMatrix::from_diagonal(&DVector::from_vec(p0));
    let (mut u_prev, mut worst_x, mut worst_p) = (0.0, 0.0f64, 0.0f64);
    for step in 0..400 {
        let t = step as f64 * dt;
        let u = (0.7 * t).sin();
        let y: Vec<f64> = (0..p)
            .map(|i| ((1.3 + 0.4 * i as f64) * t).cos() + 0.1 * (5.0 * t).sin())
            .collect();
        if step > 0 {
            x = &phi * &x + &gamma * u_prev;
            pm = &phi * &pm * phi.transpose() + &qd;
        }
        let s = &h * &pm * h.transpose() + &rm;
        let kk = &pm * h.transpose() * s.try_inverse().unwrap();
        x += &kk * (DVector::from_row_slice(&y) - &h * &x);
        pm = (DMatrix::identity(n, n) - &kk * &h) * &pm;
        obs.update(t, &[u], &y).unwrap();
        u_prev = u;
        let xs = obs.x_hat();
        let ps = &covariance(ukf, obs.state(), n);
        for i in 0..n {
            worst_x = worst_x.max((xs[i] - x[i]).abs());
            for j in 0..n {
                worst_p = worst_p.max((ps[i * n + j] - pm[(i, j)]).abs());
            }
        }
    }
    assert!(worst_x < 1e-9, "x̂ differs by {worst_x:e}");
    assert!(worst_p < 1e-9, "P differs by {worst_p:e}");
    assert!(worst_x > 0.0, "bit-identical would mean the same code");
}

/// Three states, two outputs that each mix states (the `sized!` arm (3, 2)).
fn three_states_two_outputs(filter: fn(&Model, KalmanConfig) -> Box<dyn StateObserver>) {
    let toml = r#"
name = "chain"
states = ["x1", "x2", "x3"]
inputs = ["u"]
outputs = ["y1", "y2"]
[parameters]
a0 = 1.5
[dynamics]
x1 = 'x2'
x2 = 'x3 - 0.2*x1'
x3 = '-a0*x1 - 0.8*x2 - 0.4*x3 + u'
[output]
y1 = 'x1 + 0.5*x3'
y2 = 'x2 - 0.3*x1'
"#;
    let a = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, -0.2, 0.0, 1.0, -1.5, -0.8, -0.4]);
    let b = DVector::from_row_slice(&[0.0, 0.0, 1.0]);
    let h = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.5, -0.3, 1.0, 0.0]);
    equals_the_dense_kalman_filter(
        filter,
        toml,
        a,
        b,
        h,
        vec![0.01, 0.03, 0.02],
        vec![0.05, 0.2],
        vec![0.5, -0.2, 0.1],
        vec![1.0, 2.0, 0.5],
    );
}

/// Five states, three outputs: no `sized!` arm (the generic fallback).
fn five_states_three_outputs(filter: fn(&Model, KalmanConfig) -> Box<dyn StateObserver>) {
    let toml = r#"
name = "chain5"
states = ["x1", "x2", "x3", "x4", "x5"]
inputs = ["u"]
outputs = ["y1", "y2", "y3"]
[parameters]
a0 = 1.5
[dynamics]
x1 = 'x2'
x2 = 'x3 - 0.2*x1'
x3 = 'x4 - 0.1*x3'
x4 = 'x5 + 0.3*x2'
x5 = '-a0*x1 - 0.8*x2 - 0.4*x3 - 0.5*x4 - 0.6*x5 + u'
[output]
y1 = 'x1 + 0.5*x3'
y2 = 'x2 - 0.3*x5'
y3 = 'x4 + 0.2*x1'
"#;
    let a = DMatrix::from_row_slice(
        5,
        5,
        &[
            0.0, 1.0, 0.0, 0.0, 0.0, //
            -0.2, 0.0, 1.0, 0.0, 0.0, //
            0.0, 0.0, -0.1, 1.0, 0.0, //
            0.0, 0.3, 0.0, 0.0, 1.0, //
            -1.5, -0.8, -0.4, -0.5, -0.6,
        ],
    );
    let b = DVector::from_row_slice(&[0.0, 0.0, 0.0, 0.0, 1.0]);
    let h = DMatrix::from_row_slice(
        3,
        5,
        &[
            1.0, 0.0, 0.5, 0.0, 0.0, //
            0.0, 1.0, 0.0, 0.0, -0.3, //
            0.2, 0.0, 0.0, 1.0, 0.0,
        ],
    );
    equals_the_dense_kalman_filter(
        filter,
        toml,
        a,
        b,
        h,
        vec![0.01, 0.03, 0.02, 0.015, 0.025],
        vec![0.05, 0.2, 0.1],
        vec![0.5, -0.2, 0.1, 0.3, -0.4],
        vec![1.0, 2.0, 0.5, 1.5, 0.7],
    );
}

#[test]
fn with_three_states_and_two_outputs_the_ekf_is_the_kalman_filter() {
    three_states_two_outputs(ekf_of);
}

#[test]
fn with_three_states_and_two_outputs_the_ukf_is_the_kalman_filter() {
    three_states_two_outputs(ukf_of);
}

#[test]
fn with_five_states_and_three_outputs_the_ekf_is_the_kalman_filter() {
    five_states_three_outputs(ekf_of);
}

#[test]
fn with_five_states_and_three_outputs_the_ukf_is_the_kalman_filter() {
    five_states_three_outputs(ukf_of);
}

/// The mass-spring-damper model of this file with one filter setting (`x̂(0)`, `P0`, `Q`, `R`).
fn msd_with_config() -> (Model, KalmanConfig) {
    let model = Model::from_toml_str(MODEL, "msd.toml").unwrap();
    let cfg = KalmanConfig::new(
        vec![0.5, -0.2],
        vec![1.0, 2.0],
        vec![0.01, 0.02],
        vec![0.05],
    );
    (model, cfg)
}

#[test]
fn the_ekf_names_itself_and_its_debug_its_sizes_and_settings() {
    let (model, cfg) = msd_with_config();
    let ekf = Ekf::new(&model, &model.parameter_values(), cfg.clone()).unwrap();
    assert_eq!(
        format!("{ekf:?}"),
        format!("Ekf {{ n: 2, outputs: 1, config: {cfg:?}, .. }}")
    );
    assert_eq!(ekf.name(), "ekf");
    // The online observer reports the inner filter's name.
    let obs = Observer::from_observer(Box::new(ekf), 1, 1, OnlineConfig::default());
    assert!(format!("{obs:?}").contains("observer: \"ekf\""), "{obs:?}");
}

/// A resumed EKF starts from the checkpoint's estimate (`x̂` is read back from the state, not
/// left at `x̂(0)`), and continues bit for bit.
#[test]
fn a_resumed_ekf_continues_from_the_checkpoint_s_estimate() {
    let (model, cfg) = msd_with_config();
    let make =
        || Observer::from_observer(ekf_of(&model, cfg.clone()), 1, 1, OnlineConfig::default());
    let sig = |k: usize| {
        let t = k as f64 * 0.01;
        (t, [(0.7 * t).sin()], [(1.3 * t).cos()])
    };
    let mut a = make();
    for k in 0..50 {
        let (t, u, y) = sig(k);
        a.update(t, &u, &y).unwrap();
    }
    let c = a.checkpoint();
    assert_eq!(c.observer, "ekf");
    let mut b = make();
    b.resume(&c).unwrap();
    assert_ne!(a.x_hat(), &[0.5, -0.2][..]);
    assert_eq!(a.x_hat(), &c.state[..2]);
    assert_eq!(b.x_hat(), a.x_hat());
    for k in 50..100 {
        let (t, u, y) = sig(k);
        a.update(t, &u, &y).unwrap();
        b.update(t, &u, &y).unwrap();
    }
    assert_eq!(a.state(), b.state());
}

/// An EKF whose innovation covariance `H P Hᵀ + R` is not positive definite (`P11 = −10`,
/// `R = 1`) says so and poisons `P`; a healthy one reports no failure, before and after
/// an update.
#[test]
fn an_innovation_covariance_that_is_not_positive_definite_is_named() {
    let model = Model::from_toml_str(MODEL, "msd.toml").unwrap();
    let cfg = KalmanConfig::new(vec![0.0; 2], vec![1.0; 2], vec![0.0; 2], vec![1.0]);
    let mut ekf = Ekf::new(&model, &model.parameter_values(), cfg).unwrap();
    let mut st = [0.0; 6];
    ekf.init(&mut st);
    assert_eq!(st, [0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
    assert_eq!(ekf.failure(), None);
    ekf.at_sample(0.0, &[0.0], &[0.5], &mut st);
    assert_eq!(ekf.failure(), None);
    // The textbook update from P = I, R = 1, y = 0.5: K = (1/2, 0), x̂ = (1/4, 0).
    // (Through the Cholesky factor √2: equal to rounding.)
    assert!((st[0] - 0.25).abs() < 1e-15 && st[1] == 0.0, "{st:?}");
    let mut st = [0.0, 0.0, -10.0, 0.0, 0.0, 1.0];
    ekf.at_sample(0.0, &[0.0], &[0.5], &mut st);
    assert_eq!(
        ekf.failure(),
        Some("the EKF's innovation covariance H P Hᵀ + R is not positive definite")
    );
    assert!(st[2..].iter().all(|v| v.is_nan()));
    ekf.init(&mut st);
    assert_eq!(ekf.failure(), None);
}

#[test]
fn bad_settings_are_refused() {
    let model = Model::from_toml_str(MODEL, "msd.toml").unwrap();
    let v = model.parameter_values();
    let e = |cfg| Ekf::new(&model, &v, cfg).unwrap_err().to_string();
    assert_eq!(
        e(EkfConfig::new(
            vec![0.0],
            vec![1.0; 2],
            vec![0.0; 2],
            vec![1.0]
        )),
        "x0_hat has 1 entries, expected 2"
    );
    assert_eq!(
        e(EkfConfig::new(
            vec![0.0; 2],
            vec![0.0, 1.0],
            vec![0.0; 2],
            vec![1.0]
        )),
        "P0 must be positive, got 0"
    );
    let ekf = Ekf::new(
        &model,
        &v,
        EkfConfig::new(vec![0.0; 2], vec![1.0; 2], vec![0.0; 2], vec![1.0]),
    )
    .unwrap();
    assert_eq!(ekf.state_dim(), 6);
    assert!(ekf.updates_at_samples());
    assert!(ekf.entry_name(3).starts_with("P1_2"));
}
const EKF_REFERENCE: [(usize, [f64; 2], [f64; 3]); 4] = [
    (
        1,
        [0.0982703732229134, -0.22499617759807766],
        [
            0.010440152813194537,
            0.022362651795094942,
            0.9216054357336103,
        ],
    ),
    (
        50,
        [1.5779968610903117, -0.7351525016326264],
        [
            0.0033886145489263643,
            0.0019261710214242096,
            0.008975427774671989,
        ],
    ),
    (
        120,
        [-1.5717671116183836, 0.885811804303668],
        [
            0.0034828194226280934,
            0.002295650403642515,
            0.009555820237833782,
        ],
    ),
    (
        199,
        [0.960500733229247, -1.4666630223041304],
        [
            0.0037902282242877777,
            0.003919377014723803,
            0.017110449881438426,
        ],
    ),
];
const UKF_REFERENCE: [(usize, [f64; 2], [f64; 3]); 4] = [
    (
        1,
        [0.09827118135043947, -0.22493661942188878],
        [
            0.010439867270311732,
            0.022344416885909414,
            0.9215779677084409,
        ],
    ),
    (
        50,
        [1.5775682751318145, -0.7367541438279622],
        [
            0.0033892961599826213,
            0.0019283275860200626,
            0.008982153782569596,
        ],
    ),
    (
        120,
        [-1.57136162419665, 0.8875899661868257],
        [
            0.003483314252247567,
            0.0022973723473738365,
            0.009562065468082387,
        ],
    ),
    (
        199,
        [0.9600413951501782, -1.4688669507158378],
        [
            0.0037903004088173167,
            0.003918939948613569,
            0.017116187551966883,
        ],
    ),
];

const VDP: &str = r#"
name = "Van der Pol"
states = ["x1", "x2"]
inputs = ["u"]
outputs = ["y"]
[parameters]
mu = 0.8
[dynamics]
x1 = 'x2'
x2 = 'mu*(1 - x1^2)*x2 - x1 + u'
[output]
y = 'x1'
"#;

/// Both filters on the Van der Pol oscillator against `tests/reference/kalman_vdp.py`
/// (SymPy Jacobians, SciPy DOP853 at rtol 1e-12, NumPy updates in the form `P − K S Kᵀ`).
/// The two filters differ from each other by about 1e-3 here, so each is checked against
/// its own reference, not the other's.
fn reproduces_the_reference(
    filter: fn(&Model, KalmanConfig) -> Box<dyn StateObserver>,
    reference: &[(usize, [f64; 2], [f64; 3])],
    other: &[(usize, [f64; 2], [f64; 3])],
) {
    let model = Model::from_toml_str(VDP, "vdp.toml").unwrap();
    let cfg = KalmanConfig::new(
        vec![0.5, -0.3],
        vec![0.4, 0.9],
        vec![0.01, 0.03],
        vec![0.02],
    );
    let dt = 0.05;
    let mut obs = Observer::from_observer(
        filter(&model, cfg),
        1,
        1,
        OnlineConfig::default().max_step(Some(dt / 100.0)),
    );
    let ukf = obs.inner().name() == "ukf";
    let (mut worst, mut worst_other) = (0.0f64, 0.0f64);
    let mut checked = 0;
    for k in 0..200 {
        let t = k as f64 * dt;
        // The reference holds u(t_{k-1}) over [t_{k-1}, t_k]: the zero-order hold.
        let u = 0.3 * (0.5 * t).sin();
        let y = 2.0 * (0.9 * t).sin() + 0.05 * (7.0 * t).cos();
        obs.update(t, &[u], &[y]).unwrap();
        let find = |r: &[(usize, [f64; 2], [f64; 3])]| r.iter().find(|e| e.0 == k).copied();
        if let (Some((_, m, p)), Some((_, m2, p2))) = (find(reference), find(other)) {
            let s = obs.state();
            let pc = covariance(ukf, s, 2);
            let got = [s[0], s[1], pc[0], pc[1], pc[3]];
            let want = [m[0], m[1], p[0], p[1], p[2]];
            let want2 = [m2[0], m2[1], p2[0], p2[1], p2[2]];
            for i in 0..5 {
                worst = worst.max((got[i] - want[i]).abs() / want[i].abs().max(1e-2));
                worst_other = worst_other.max((got[i] - want2[i]).abs() / want2[i].abs().max(1e-2));
            }
            checked += 1;
        }
    }
    assert_eq!(checked, reference.len());
    assert!(worst < 1e-8, "differs from the reference by {worst:e}");
    assert!(worst_other > 1e-4, "the two references must be told apart");
}

#[test]
fn the_ekf_reproduces_an_independent_reference_on_van_der_pol() {
    reproduces_the_reference(ekf_of, &EKF_REFERENCE, &UKF_REFERENCE);
}

#[test]
fn the_ukf_reproduces_an_independent_reference_on_van_der_pol() {
    reproduces_the_reference(ukf_of, &UKF_REFERENCE, &EKF_REFERENCE);
}

#[test]
fn a_covariance_that_is_not_positive_definite_is_named() {
    let mut ukf = msd_ukf();
    assert_eq!(ukf.failure(), None);
    // The state holds A (P = AAᵀ): a zero on its diagonal is a singular P.
    let mut s = [0.1, 0.2, 1.0, 0.0, 2.0, 0.0];
    ukf.at_sample(0.0, &[0.0], &[0.5], &mut s);
    assert!(s.iter().all(|v| v.is_nan()), "{s:?}");
    assert_eq!(
        ukf.failure(),
        Some("the UKF's covariance P stopped being positive definite")
    );
    let mut s0 = [0.0; 6];
    ukf.init(&mut s0);
    assert_eq!(ukf.failure(), None, "init starts afresh");
    assert_eq!(s0, [0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
}

#[test]
fn bad_sigma_points_are_refused() {
    let model = Model::from_toml_str(MODEL, "msd.toml").unwrap();
    let v = model.parameter_values();
    let cfg = KalmanConfig::new(vec![0.0; 2], vec![1.0; 2], vec![0.0; 2], vec![1.0]);
    let e = |alpha, beta, kappa| {
        Ukf::new(&model, &v, cfg.clone(), SigmaPoints { alpha, beta, kappa })
            .unwrap_err()
            .to_string()
    };
    assert_eq!(e(0.0, 2.0, 0.0), "alpha must be positive, got 0");
    assert_eq!(e(1.0, -1.0, 0.0), "beta must be non-negative, got -1");
    assert_eq!(e(1.0, 2.0, -2.0), "n + kappa must be positive, got 0");
    assert_eq!(e(f64::NAN, 2.0, 0.0), "sigma point scaling contains NaN");
}

// ---- In the closed loop of a scenario ----

use gpebo::simulation::{
    run, ObserverKind, Recorder, RunError, Scenario, ScenarioFile, SetupError, Summary,
};
use std::path::Path;
use std::sync::Arc;

const ROBOT_KALMAN: &str = r#"[observer]
x0_hat = [0.1, -0.1, 1.0, -1.0]
P0 = 1.0
Q = [1e-6, 1e-6, 1e-2, 1e-2]
R = 1e-4
"#;

/// `scenarios/<base>` with textual edits, resolved from `scenarios/`.
fn scenario(base: &str, edits: &[(&str, &str)]) -> Result<Scenario, SetupError> {
    let mut text = std::fs::read_to_string(format!("scenarios/{base}")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{base} has no `{from}`");
        text = text.replacen(from, to, 1);
    }
    let file = ScenarioFile::parse(base, Arc::new(text), Some(Path::new("scenarios")))?;
    Scenario::resolve(file)
}

fn robot(kind: Option<&str>, more: &str) -> Result<Scenario, SetupError> {
    let obs = match kind {
        Some(k) => format!("{ROBOT_KALMAN}kind = \"{k}\"\n{more}"),
        None => format!("{ROBOT_KALMAN}{more}"),
    };
    scenario(
        "prismatic_robot.toml",
        &[
            ("[observer]\nxi0 = [1.0, 2.0, 3.0, 4.0, 5.0]", &obs),
            ("t_end = 40.0", "t_end = 5.0"),
        ],
    )
}

fn simulate(sc: &Scenario) -> (Summary, Recorder, Result<(), RunError>) {
    let mut rec = Recorder::default();
    let (stats, result) = run(sc, &mut [&mut rec]);
    (Summary::new(sc, &rec, stats, &result), rec, result)
}

#[test]
fn ekf_and_ukf_run_in_the_scenario_loop_with_the_same_outputs() {
    for kind in ["ekf", "ukf"] {
        let sc = robot(Some(kind), "").unwrap();
        assert_eq!(sc.observer.name(), kind);
        let (s, rec, result) = simulate(&sc);
        assert!(result.is_ok(), "{kind}: {result:?}");
        let cols = sc.columns();
        assert!(
            cols.position("theta1_hat").is_none(),
            "a Kalman filter has no θ"
        );
        assert_eq!(rec.width, cols.len());
        assert_eq!(s.observer, sc.observer);
        assert!(s.theta_error.is_none() && s.theta.is_empty());
        assert_eq!(s.reconstructed_names, ["x1", "x2", "x3", "x4"]);
        assert!(s.states.iter().all(|st| st.via == kind));
        // The momenta (unmeasured) start 1 off and converge: the estimate reaches the
        // controller, and the update runs at each sample.
        for i in 2..4 {
            let c = s.states[i].error.as_ref().unwrap();
            assert!(c.initial > 0.5, "{kind} x{}: {c:?}", i + 1);
            assert!(c.last < 1e-3, "{kind} x{}: {c:?}", i + 1);
        }
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["observer"], kind);
        assert!(json["theta_error"].is_null());
        assert!(s.text().contains(&format!("observer {kind}")));
        assert!(!s.text().contains("theta~"));
    }
}

#[test]
fn the_update_at_each_sample_uses_that_sample_s_measurement() {
    // At t = 0 the first measurement y1 = x1(0) = 0 is taken in: x̂1 = 0.1 with P0 = 1 and
    // R = 1e-4 becomes 0.1 − 0.1·P0/(P0 + R) (x1 is uncorrelated with the others at t = 0),
    // which the recorded first row shows; without the update it would be 0.1.
    for kind in ["ekf", "ukf"] {
        let sc = robot(Some(kind), "").unwrap();
        let (_, rec, _) = simulate(&sc);
        let cols = sc.columns();
        let x1_hat = rec.data[cols.x_hat(0)];
        let want = 0.1 - 0.1 * 1.0 / (1.0 + 1e-4);
        assert!((x1_hat - want).abs() < 1e-15, "{kind}: {x1_hat} vs {want}");
    }
}

#[test]
fn kalman_settings_do_not_change_a_gpebo_run() {
    let plain = scenario(
        "prismatic_robot.toml",
        &[
            (
                "xi0 = [1.0, 2.0, 3.0, 4.0, 5.0]",
                "x0_hat = [0.1, -0.1, 1.0, -1.0]",
            ),
            ("t_end = 40.0", "t_end = 2.0"),
        ],
    )
    .unwrap();
    let with = scenario(
        "prismatic_robot.toml",
        &[
            ("[observer]\nxi0 = [1.0, 2.0, 3.0, 4.0, 5.0]", ROBOT_KALMAN),
            ("t_end = 40.0", "t_end = 2.0"),
        ],
    )
    .unwrap();
    assert_eq!(with.observer, ObserverKind::Gpebo);
    assert!(with.kalman.is_some() && plain.kalman.is_none());
    let (a, ra, _) = simulate(&plain);
    let (b, rb, _) = simulate(&with);
    assert_eq!(ra.data, rb.data);
    assert!(a.theta_error.is_some() && b.theta_error.is_some());
    // The same scenario with the EKF in the loop instead (what `compare` does).
    let ekf = with.with_observer(ObserverKind::Ekf).unwrap();
    let (s, _, r) = simulate(&ekf);
    assert!(r.is_ok() && s.observer == ObserverKind::Ekf);
    let e = plain
        .with_observer(ObserverKind::Ukf)
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "the UKF needs x0_hat, P0, Q and R ([observer] x0_hat, P0, Q, R)"
    );
}

/// The message of a scenario that must not resolve.
fn fails(r: Result<Scenario, SetupError>) -> String {
    match r {
        Ok(_) => panic!("the scenario resolved"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_observer_settings_are_located_errors() {
    let err = |kind: Option<&str>, more: &str| fails(robot(kind, more));
    let unknown = err(Some("kf"), "");
    assert!(unknown.contains("unknown observer `kf`"), "{unknown}");
    let e = fails(scenario(
        "prismatic_robot.toml",
        &[(
            "xi0 = [1.0, 2.0, 3.0, 4.0, 5.0]",
            "measurements = \"held\"\nxi0 = [1.0, 2.0, 3.0, 4.0, 5.0]",
        )],
    ));
    assert!(e.contains("unknown measurements `held`"), "{e}");
    let e = fails(scenario(
        "prismatic_robot.toml",
        &[(
            "xi0 = [1.0, 2.0, 3.0, 4.0, 5.0]",
            "kind = \"ekf\"\nxi0 = [1.0, 2.0, 3.0, 4.0, 5.0]\nP0 = 1\nQ = 0\nR = 1",
        )],
    ));
    assert!(e.contains("the EKF starts from x0_hat"), "{e}");
    let e = fails(scenario(
        "prismatic_robot.toml",
        &[(
            "[observer]\nxi0 = [1.0, 2.0, 3.0, 4.0, 5.0]",
            "[observer]\nkind = \"ukf\"\nx0_hat = [0, 0, 0, 0]\nP0 = 1\nR = 1",
        )],
    ));
    assert!(e.contains("the UKF needs `Q`"), "{e}");
    let e = fails(scenario(
        "prismatic_robot.toml",
        &[(
            "xi0 = [1.0, 2.0, 3.0, 4.0, 5.0]",
            "xi0 = [1.0, 2.0, 3.0, 4.0, 5.0]\nalpha = 0.5",
        )],
    ));
    assert!(e.contains("`alpha` is a setting of the UKF"), "{e}");
    let e = err(Some("ukf"), "alpha = -1.0\n");
    assert!(e.contains("alpha must be positive"), "{e}");
    let e = fails(scenario(
        "prismatic_robot.toml",
        &[(
            "[observer]\nxi0 = [1.0, 2.0, 3.0, 4.0, 5.0]",
            "[observer]\nkind = \"ekf\"\nx0_hat = [0, 0, 0, 0]\nP0 = 1\nQ = 0\nR = [1, 0]",
        )],
    ));
    assert!(e.contains("R must be positive"), "{e}");
    // The controller reads an estimate only the GPEBO has.
    let e = fails(scenario(
        "prismatic_robot.toml",
        &[
            (
                "[observer]\nxi0 = [1.0, 2.0, 3.0, 4.0, 5.0]",
                &format!("{ROBOT_KALMAN}kind = \"ekf\"\n"),
            ),
            ("- Kd*x3_hat'", "- Kd*x3_hat - 1e-9*phi1_hat'"),
        ],
    ));
    assert!(
        e.contains("the controller reads `phi1_hat`, an estimate only the GPEBO gives"),
        "{e}"
    );
    // A limit on θ̂ has no column with the EKF.
    let e = fails(scenario(
        "prismatic_robot.toml",
        &[
            (
                "[observer]\nxi0 = [1.0, 2.0, 3.0, 4.0, 5.0]",
                &format!("{ROBOT_KALMAN}kind = \"ekf\"\n"),
            ),
            (
                "[simulation]",
                "[limits]\ntheta1_hat = [-10, 10]\n\n[simulation]",
            ),
        ],
    ));
    assert!(e.contains("`theta1_hat` is not a recorded signal"), "{e}");
}

#[test]
fn a_covariance_that_stops_being_positive_definite_stops_the_run_with_the_time() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("fast.toml"),
        "name = \"fast decay\"\nstates = [\"x1\"]\noutputs = [\"y\"]\n[parameters]\nk = 1000.0\n[dynamics]\nx1 = '-k*x1'\n[output]\ny = 'x1'\n",
    )
    .unwrap();
    // RK4 with k·dt = 10 is unstable: the flow of the factor A overshoots and the run stops
    // at the first step, naming the estimate that jumped and the time.
    let text = "model = \"fast.toml\"\n[plant]\nx0 = [0.0]\n[observer]\nkind = \"ukf\"\nx0_hat = [1.0]\nP0 = 1.0\nQ = 0.0\nR = 1.0\n[simulation]\nt_end = 1.0\nsample = 0.1\nmethod = \"rk4\"\ndt = 0.01\n";
    let file =
        ScenarioFile::parse("fast_sc.toml", Arc::new(text.into()), Some(dir.path())).unwrap();
    let sc = Scenario::resolve(file).unwrap();
    let (s, _, result) = simulate(&sc);
    match result {
        Err(RunError::Unresolved { signal, t, .. }) => {
            assert_eq!(signal, "x1_hat (the UKF's estimate)");
            assert_eq!(t, 0.01);
        }
        other => panic!("{other:?}"),
    }
    assert!(s.failure.unwrap().contains("x1_hat (the UKF's estimate)"));
    // A factor A that is singular when the measurement comes: the update says P.
    let mut ukf = msd_ukf();
    let mut st = [0.0, 0.0, 1.0, 0.0, 1.0, 0.0];
    ukf.at_sample(0.0, &[0.0], &[0.5], &mut st);
    assert_eq!(
        ukf.failure(),
        Some("the UKF's covariance P stopped being positive definite")
    );
}

/// A nearly exact measurement of one state of a coupled pair (Lotka–Volterra, prey counted,
/// R = 1e-4 against P0 = diag(0.1, 4)): over the first prediction `P12` grows faster than
/// `P11`, and the RK4 stage at `h/2` of a 10 ms step of the covariance form `Ṗ = …` is not
/// positive definite (the UKF stopped there before it integrated the factor `A` of
/// `P = AAᵀ`). The square-root form runs through at 10 ms and agrees with 1 ms.
#[test]
fn the_square_root_prediction_survives_a_coarse_step() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("lv.toml"),
        "name = \"LV\"\nstates = [\"x1\", \"x2\"]\noutputs = [\"y\"]\n[parameters]\na = 1.0\nb = 0.5\nc = 0.8\nd = 0.2\n[dynamics]\nx1 = 'a*x1 - b*x1*x2'\nx2 = '-c*x2 + d*x1*x2'\n[output]\ny = 'x1'\n",
    )
    .unwrap();
    let run = |dt: &str| {
        let text = format!("model = \"lv.toml\"\n[plant]\nx0 = [2.0, 1.0]\n[observer]\nkind = \"ukf\"\nx0_hat = [2.0, 3.0]\nP0 = [0.1, 4.0]\nQ = [1e-6, 1e-6]\nR = 1e-4\n[simulation]\nt_end = 2.0\nsample = 0.01\nmethod = \"rk4\"\ndt = {dt}\n");
        let file = ScenarioFile::parse("lv_sc.toml", Arc::new(text), Some(dir.path())).unwrap();
        simulate(&Scenario::resolve(file).unwrap())
    };
    let (coarse, rc, result) = run("0.01");
    assert!(result.is_ok(), "{result:?}");
    let (fine, rf, result) = run("0.001");
    assert!(result.is_ok(), "{result:?}");
    assert!(coarse.failure.is_none() && fine.failure.is_none());
    // The estimates at the end agree (both converged to the plant's x2).
    let last = |r: &Recorder| r.data[r.data.len() - r.width..].to_vec();
    let (a, b) = (last(&rc), last(&rf));
    let x2_hat = 4; // t, x1, x2, x1_hat, x2_hat
    for r in [&a, &b] {
        assert!(
            (r[x2_hat] - r[2]).abs() < 1e-4,
            "x2_hat {} vs x2 {}",
            r[x2_hat],
            r[2]
        );
    }
    assert!(
        (a[x2_hat] - b[x2_hat]).abs() < 1e-4,
        "{} vs {}",
        a[x2_hat],
        b[x2_hat]
    );
}

/// Every entry of an EKF's state is named: `x̂` first, then `P` row-major, `Pi_j` for the
/// entry at `(i − 1) n + j − 1` after `x̂` (1-based `i`, `j`), at two and three states.
#[test]
fn the_ekf_names_every_entry_of_its_state() {
    let (model, cfg) = msd_with_config();
    let ekf = Ekf::new(&model, &model.parameter_values(), cfg).unwrap();
    let names: Vec<String> = (0..6).map(|k| ekf.entry_name(k)).collect();
    assert_eq!(names[0], "x1_hat (the EKF's estimate)");
    assert_eq!(names[1], "x2_hat (the EKF's estimate)");
    assert_eq!(names[2], "P1_1 (entry (1, 1) of the EKF's covariance P)");
    assert_eq!(names[3], "P1_2 (entry (1, 2) of the EKF's covariance P)");
    assert_eq!(names[4], "P2_1 (entry (2, 1) of the EKF's covariance P)");
    assert_eq!(names[5], "P2_2 (entry (2, 2) of the EKF's covariance P)");
    let chain = Model::from_toml_str(
        r#"
name = "chain"
states = ["x1", "x2", "x3"]
outputs = ["y"]
[dynamics]
x1 = 'x2'
x2 = 'x3'
x3 = '-x1'
[output]
y = 'x1'
"#,
        "chain.toml",
    )
    .unwrap();
    let cfg = KalmanConfig::new(vec![0.0; 3], vec![1.0; 3], vec![0.0; 3], vec![1.0]);
    let ekf = Ekf::new(&chain, &chain.parameter_values(), cfg).unwrap();
    assert_eq!(ekf.entry_name(2), "x3_hat (the EKF's estimate)");
    let short = |k: usize| ekf.entry_name(k).split(' ').next().unwrap().to_string();
    let want = [
        "P1_1", "P1_2", "P1_3", "P2_1", "P2_2", "P2_3", "P3_1", "P3_2", "P3_3",
    ];
    for (k, w) in (3..12).zip(want) {
        assert_eq!(short(k), w, "entry {k}");
    }
}

/// The settings' signs: `Q` may be zero but not negative, `R` and `P0` must be positive,
/// every value finite; each refusal names the setting and what it must be.
#[test]
fn each_setting_s_sign_and_finiteness_is_checked() {
    let model = Model::from_toml_str(MODEL, "msd.toml").unwrap();
    let v = model.parameter_values();
    let e = |x0: Vec<f64>, p0: Vec<f64>, q: Vec<f64>, r: Vec<f64>| {
        let cfg = KalmanConfig::new(x0, p0, q, r);
        let ekf = Ekf::new(&model, &v, cfg.clone()).map(|_| ());
        let ukf = Ukf::new(&model, &v, cfg, SigmaPoints::default()).map(|_| ());
        let (a, b) = (
            ekf.map_err(|e| e.to_string()),
            ukf.map_err(|e| e.to_string()),
        );
        assert_eq!(a, b, "the EKF and the UKF check alike");
        a
    };
    let ok = (vec![-3.0, 4.0], vec![1.0, 2.0], vec![0.0, 0.5], vec![0.1]);
    assert_eq!(
        e(ok.0.clone(), ok.1.clone(), ok.2.clone(), ok.3.clone()),
        Ok(())
    );
    assert_eq!(
        e(ok.0.clone(), ok.1.clone(), vec![0.0, -1.0], ok.3.clone()),
        Err("Q must be non-negative, got -1".into())
    );
    assert_eq!(
        e(ok.0.clone(), ok.1.clone(), ok.2.clone(), vec![0.0]),
        Err("R must be positive, got 0".into())
    );
    assert_eq!(
        e(ok.0.clone(), ok.1.clone(), ok.2.clone(), vec![-0.5]),
        Err("R must be positive, got -0.5".into())
    );
    assert_eq!(
        e(ok.0.clone(), vec![1.0, -2.0], ok.2.clone(), ok.3.clone()),
        Err("P0 must be positive, got -2".into())
    );
    assert_eq!(
        e(
            vec![0.0, f64::INFINITY],
            ok.1.clone(),
            ok.2.clone(),
            ok.3.clone()
        ),
        Err("x0_hat contains inf".into())
    );
    assert_eq!(
        e(
            ok.0.clone(),
            ok.1.clone(),
            vec![f64::NAN, 0.0],
            ok.3.clone()
        ),
        Err("Q contains NaN".into())
    );
    assert_eq!(
        e(ok.0.clone(), ok.1.clone(), ok.2.clone(), vec![0.1, 0.1]),
        Err("R has 2 entries, expected 1".into())
    );
}

/// A factor `A` whose diagonal is fine but with a non-finite entry elsewhere, or with a zero
/// on its diagonal, is a covariance that stopped being positive definite: refused before any
/// sigma point is formed, at a measurement (the state poisoned) and in the flow (the
/// integration step's message), rather than failing later in the innovation covariance or
/// dividing by the zero.
#[test]
fn a_factor_with_a_non_finite_entry_off_its_diagonal_is_refused() {
    let mut ukf = msd_ukf();
    let mut s = [0.1, 0.2, 1.0, 0.0, f64::NAN, 1.0];
    ukf.at_sample(0.0, &[0.0], &[0.5], &mut s);
    assert!(s.iter().all(|v| v.is_nan()), "{s:?}");
    assert_eq!(
        ukf.failure(),
        Some("the UKF's covariance P stopped being positive definite")
    );
    let mut s0 = [0.0; 6];
    ukf.init(&mut s0);
    let mut ds = [0.0; 6];
    let s = [0.1, 0.2, 1.0, f64::INFINITY, 0.5, 1.0];
    ukf.derivative(0.0, &[0.0], &[0.0], &s, &mut ds);
    assert!(ds.iter().all(|v| v.is_nan()), "{ds:?}");
    let coarse = Some("in an integration step too coarse for it (try a smaller dt), the UKF's covariance P stopped being positive definite");
    assert_eq!(ukf.failure(), coarse);
    // A zero on the diagonal, every entry finite: a singular P, refused in the flow too.
    ukf.init(&mut s0);
    let mut ds = [0.0; 6];
    ukf.derivative(
        0.0,
        &[0.0],
        &[0.0],
        &[0.1, 0.2, 1.0, 0.0, 2.0, 0.0],
        &mut ds,
    );
    assert!(ds.iter().all(|v| v.is_nan()), "{ds:?}");
    assert_eq!(ukf.failure(), coarse);
}

/// The UKF of the mass-spring-damper with unit covariances, from zero.
fn msd_ukf() -> Ukf {
    let model = Model::from_toml_str(MODEL, "msd.toml").unwrap();
    let cfg = KalmanConfig::new(vec![0.0; 2], vec![1.0; 2], vec![0.0; 2], vec![1.0]);
    Ukf::new(
        &model,
        &model.parameter_values(),
        cfg,
        SigmaPoints::default(),
    )
    .unwrap()
}
