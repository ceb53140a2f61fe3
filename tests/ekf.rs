//! The extended Kalman filter as an observer of the same interface as the GPEBO: on a linear
//! model it is the Kalman filter, computed here independently (exact discretisation by matrix
//! exponentials with nalgebra, Van Loan's method for the process noise, the textbook update
//! `P⁺ = (I − KH) P⁻` instead of the runtime's Joseph form).

use gpebo::model::Model;
use gpebo::observer::{Ekf, EkfConfig, Observer, OnlineConfig, StateObserver};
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

#[test]
fn on_a_linear_model_the_ekf_is_the_kalman_filter() {
    let model = Model::from_toml_str(MODEL, "msd.toml").unwrap();
    let (k, c) = (2.0, 0.3);
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -k, -c]);
    let b = DVector::from_row_slice(&[0.0, 1.0]);
    let h = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let q = DMatrix::from_diagonal(&DVector::from_row_slice(&[0.01, 0.02]));
    let r = 0.05;
    let cfg = EkfConfig::new(vec![0.5, -0.2], vec![1.0, 2.0], vec![0.01, 0.02], vec![r]);
    let ekf = Ekf::new(&model, &model.parameter_values(), cfg).unwrap();
    let dt = 0.01;
    let mut obs = Observer::from_observer(
        Box::new(ekf),
        1,
        1,
        OnlineConfig::default().max_step(Some(dt / 50.0)),
    );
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
        let ps = &obs.state()[2..];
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
