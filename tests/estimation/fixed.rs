//! The fixed "estimator" (`src/estimation/fixed.rs`): a given `η̂`, held, without state.

use gpebo::estimation::{Estimator, EstimatorConfig, EstimatorConfigError as E, Fixed};

#[test]
fn holds_its_eta_without_state_directly_and_when_built() {
    let eta = vec![1.5, -2.0, 0.25];
    let mut f = Fixed::try_new(eta.clone()).unwrap();
    assert_eq!(f.eta(), eta.as_slice());
    assert_eq!(f.state_dim(), 0);
    assert_eq!(f.name(), "fixed");
    // Nothing to integrate: the derivative writes nothing, the estimate is `eta` over
    // whatever was in the buffer, whatever ψ and y are.
    let mut ds: [f64; 0] = [];
    f.derivative(&[], &[3.0], &[1.0, 2.0, 3.0], &mut ds);
    let mut out = [7.0; 3];
    f.estimate(&[], &mut out);
    assert_eq!(out, [1.5, -2.0, 0.25]);
    let mut built = EstimatorConfig::Fixed(eta.clone()).build(1).unwrap();
    assert_eq!((built.state_dim(), built.name()), (0, "fixed"));
    let mut out = [7.0; 3];
    built.estimate(&[], &mut out);
    assert_eq!(out, [1.5, -2.0, 0.25]);
    assert_eq!(
        Fixed::try_new(vec![]).unwrap_err(),
        E::ZeroDimension { name: "m" }
    );
    assert!(matches!(
        Fixed::try_new(vec![0.0, f64::INFINITY]),
        Err(E::NonFinite { name: "eta", .. })
    ));
}
