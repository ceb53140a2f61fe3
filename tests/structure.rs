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

/// A W from integer entries (0 is an exact zero).
fn w_int(entries: &[&[i64]]) -> Vec<Vec<Expr>> {
    entries
        .iter()
        .map(|r| r.iter().map(|&c| Expr::int(c)).collect())
        .collect()
}

#[test]
fn homogeneous_rows_are_the_largest_set_with_zero_l_closed_under_w() {
    let l = |zero: &[bool]| -> Vec<Expr> {
        zero.iter()
            .map(|&z| if z { Expr::zero() } else { Expr::one() })
            .collect()
    };
    // W = 0: exactly the rows with L = 0.
    let s = Structure::from_w(3, &w(&[&[0, 0, 0], &[0, 0, 0], &[0, 0, 0]]));
    assert_eq!(
        s.clone().with_l(&l(&[false, true, true])).homogeneous,
        vec![1, 2]
    );
    assert_eq!(s.with_l(&l(&[true, false, false])).homogeneous, vec![0]);
    // Row 2 reads row 1 (L_1 ≠ 0): not homogeneous although L_2 = 0; row 1 never is.
    let s = Structure::from_w(2, &w(&[&[0, 0], &[1, 0]]));
    assert_eq!(
        s.with_l(&l(&[false, true])).homogeneous,
        Vec::<usize>::new()
    );
    // A chain 3 → 2 → 1 → 4 with L_4 ≠ 0: removing row 1 removes row 2, then row 3, one
    // pass at a time; row 5 (L_5 = 0, reads itself only) stays.
    let s = Structure::from_w(
        5,
        &w(&[
            &[0, 0, 0, 1, 0],
            &[1, 0, 0, 0, 0],
            &[0, 1, 0, 0, 0],
            &[0, 0, 0, 0, 0],
            &[0, 0, 0, 0, 1],
        ]),
    );
    assert_eq!(
        s.clone()
            .with_l(&l(&[true, true, true, false, true]))
            .homogeneous,
        vec![4]
    );
    // With L_4 = 0 too, the whole chain is homogeneous.
    assert_eq!(
        s.with_l(&l(&[true, true, true, true, true])).homogeneous,
        vec![0, 1, 2, 3, 4]
    );
}

#[test]
fn rotation_blocks_are_closed_skew_symmetric_pairs() {
    // Rows 2 and 4: W_24 = 3, W_42 = −3 and nothing else: a rotation. Row 1 has a self-loop,
    // row 3 reads row 2 (that does not open the block: only rows 2 and 4 must be closed).
    let s = Structure::from_w(
        2,
        &w_int(&[&[1, 0, 0, 0], &[0, 0, 0, 3], &[0, 1, 0, 0], &[0, -3, 0, 0]]),
    );
    assert_eq!(s.rotations, vec![(1, 3)]);
    assert_eq!(s.rotation_of(0), None);
    assert_eq!(s.rotation_of(1), Some((1, 3)));
    assert_eq!(s.rotation_of(2), None);
    assert_eq!(s.rotation_of(3), Some((1, 3)));
    // Not rotations: a symmetric pair, a skew pair with an extra entry in its first row or in
    // its second, a skew pair with unequal sizes, and a pair of zero rows.
    for (name, wm) in [
        ("symmetric", w_int(&[&[0, 2], &[2, 0]])),
        ("extra in a", w_int(&[&[1, 2], &[-2, 0]])),
        ("extra in b", w_int(&[&[0, 2], &[-2, 1]])),
        ("unequal", w_int(&[&[0, 2], &[-1, 0]])),
        ("zero rows", w_int(&[&[0, 0], &[0, 0]])),
        (
            "zero and skew",
            w_int(&[&[0, 0, 0], &[0, 0, 5], &[0, -5, 1]]),
        ),
    ] {
        let s = Structure::from_w(2, &wm);
        assert_eq!(s.rotations, Vec::<(usize, usize)>::new(), "{name}");
        assert!((0..wm.len()).all(|i| s.rotation_of(i).is_none()), "{name}");
    }
    // Two blocks, (1, 2) and (3, 4): each row names its own.
    let s = Structure::from_w(
        4,
        &w_int(&[&[0, 1, 0, 0], &[-1, 0, 0, 0], &[0, 0, 0, 7], &[0, 0, -7, 0]]),
    );
    assert_eq!(s.rotations, vec![(0, 1), (2, 3)]);
    let of: Vec<_> = (0..4).map(|i| s.rotation_of(i)).collect();
    assert_eq!(
        of,
        vec![Some((0, 1)), Some((0, 1)), Some((2, 3)), Some((2, 3))]
    );
}
