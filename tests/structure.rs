//! The structure of Φ (`observer::Structure`) on hand-made patterns of W whose answer is
//! known by inspection.

use gpebo::expr::Expr;
use gpebo::observer::Structure;

/// A W with 1 where `pattern` has `true`.
fn w(pattern: &[&[u8]]) -> Vec<Vec<Expr>> {
    pattern
        .iter()
        .map(|r| {
            r.iter()
                .map(|&b| if b == 1 { Expr::one() } else { Expr::zero() })
                .collect()
        })
        .collect()
}

/// Row 1 depends on row 2; row 2 of W is zero; rows 3 and 4 form a cycle.
fn example() -> Structure {
    Structure::from_w(
        2,
        &w(&[&[0, 1, 0, 0], &[0, 0, 0, 0], &[0, 0, 0, 1], &[0, 0, 1, 0]]),
    )
}

#[test]
fn zeros_and_ones_follow_reachability() {
    let s = example();
    // Φ_ij can become non-zero only if j is reachable from i.
    assert_eq!(s.phi_constant(0, 1), None);
    for j in [2, 3] {
        assert_eq!(s.phi_constant(0, j), Some(0.0));
        assert_eq!(s.phi_constant(1, j), Some(0.0));
    }
    assert_eq!(s.phi_constant(2, 3), None);
    assert_eq!(s.phi_constant(3, 2), None);
    assert_eq!(s.phi_constant(2, 0), Some(0.0));
    // Diagonal: 1 off cycles, varying on the cycle.
    assert_eq!(s.phi_constant(0, 0), Some(1.0));
    assert_eq!(s.phi_constant(1, 1), Some(1.0));
    assert_eq!(s.phi_constant(2, 2), None);
    assert_eq!(s.phi_constant(3, 3), None);
    assert_eq!(s.constant_rows, vec![1]);
    assert_eq!(s.varying_entries(), 5);
}

#[test]
fn rows_to_integrate_are_the_dependencies_minus_constant_rows() {
    let s = example();
    // Row 1 needs row 2 (through W), which is constant: only row 1.
    assert_eq!(s.rows_to_integrate(&[0]), vec![0]);
    // Row 3 needs row 4 and back.
    assert_eq!(s.rows_to_integrate(&[2]), vec![2, 3]);
    assert_eq!(s.rows_to_integrate(&[1]), Vec::<usize>::new());
    assert_eq!(s.rows_to_integrate(&[]), Vec::<usize>::new());
    // A chain 1 → 2 → 3: asking for row 1 brings rows 2 and 3, asking for 3 brings only 3.
    let chain = Structure::from_w(3, &w(&[&[0, 1, 0], &[0, 0, 1], &[0, 0, 1]]));
    assert_eq!(chain.rows_to_integrate(&[0]), vec![0, 1, 2]);
    assert_eq!(chain.rows_to_integrate(&[2]), vec![2]);
    assert_eq!(chain.phi_constant(2, 2), None, "a self-loop is a cycle");
    assert_eq!(chain.phi_constant(1, 1), Some(1.0));
}

#[test]
fn rows_for_state_are_what_x_hat_needs() {
    let s = example();
    // x = D(ξ − Φθ) reads rows 1 and 2 of Φ; row 2 is constant, row 1 varies.
    assert_eq!(s.rows_for_state, vec![0]);
    // θ entries x̂ depends on: Φ_11 = 1, Φ_12 varies, Φ_22 = 1 → θ1, θ2.
    assert_eq!(s.theta_for_state, vec![0, 1]);
}
