//! The GPEBO (step S1): `ξ̇ = Wξ + L`, `Φ̇ = WΦ`, `Φ(0) = I`, so that `z = ξ − Φθ` with
//! `θ = ξ(0) − z(0)`, and `x = D(ξ − Φθ)` with `D = [I_n 0]`.
//!
//! The structure of `W` tells which entries of `Φ` stay 0 or 1 for all time: `Φ_ij` can
//! only become non-zero when `j` is reachable from `i` in the graph of `W`'s non-zero
//! entries, and `Φ_ii` stays 1 when `i` lies on no cycle. A row of `W` that is zero keeps
//! that row of `Φ` at `e_iᵀ`. The runtime integrates only what is not constant, and the
//! regression drops what is identically zero.

use crate::expr::Expr;

/// Which entries of `Φ` are structurally constant, and which rows are needed for what.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Structure {
    /// `n`.
    pub n: usize,
    /// `n_z`.
    pub nz: usize,
    /// `W_ij` is not identically zero.
    pub w_nonzero: Vec<Vec<bool>>,
    /// `Φ_ij ≡ 0` for all time.
    pub phi_zero: Vec<Vec<bool>>,
    /// `Φ_ii ≡ 1` for all time.
    pub phi_one: Vec<bool>,
    /// Rows of `Φ` that stay `e_iᵀ` (rows of `W` that are zero).
    pub constant_rows: Vec<usize>,
    /// Rows of `Φ` that must be integrated to form `x̂ = D(ξ − Φθ̂)`.
    pub rows_for_state: Vec<usize>,
    /// Entries of `θ` that `x̂` depends on.
    pub theta_for_state: Vec<usize>,
}

impl Structure {
    /// Derives the structure from `W`.
    pub fn from_w(n: usize, w: &[Vec<Expr>]) -> Self {
        let nz = w.len();
        let w_nonzero: Vec<Vec<bool>> = w
            .iter()
            .map(|r| r.iter().map(|e| !e.is_zero()).collect())
            .collect();
        // reach[i][j]: a path of length ≥ 1 from i to j.
        let mut reach = w_nonzero.clone();
        for k in 0..nz {
            let via = reach[k].clone();
            for row in reach.iter_mut() {
                if row[k] {
                    for (r, v) in row.iter_mut().zip(&via) {
                        *r |= *v;
                    }
                }
            }
        }
        let phi_zero: Vec<Vec<bool>> = (0..nz)
            .map(|i| (0..nz).map(|j| i != j && !reach[i][j]).collect())
            .collect();
        let phi_one: Vec<bool> = (0..nz).map(|i| !reach[i][i]).collect();
        let constant_rows: Vec<usize> = (0..nz)
            .filter(|&i| !w_nonzero[i].iter().any(|&b| b))
            .collect();
        let mut s = Structure {
            n,
            nz,
            w_nonzero,
            phi_zero,
            phi_one,
            constant_rows,
            rows_for_state: Vec::new(),
            theta_for_state: Vec::new(),
        };
        s.rows_for_state = s.rows_to_integrate(&(0..n).collect::<Vec<_>>());
        s.theta_for_state = (0..nz)
            .filter(|&j| (0..n).any(|i| !s.phi_zero[i][j]))
            .collect();
        s
    }

    /// The rows of `Φ` that must be integrated to know rows `wanted`: their dependencies
    /// through `W`, minus the constant ones.
    pub fn rows_to_integrate(&self, wanted: &[usize]) -> Vec<usize> {
        let mut need = vec![false; self.nz];
        let mut stack: Vec<usize> = wanted.to_vec();
        while let Some(i) = stack.pop() {
            if need[i] {
                continue;
            }
            need[i] = true;
            stack.extend((0..self.nz).filter(|&k| self.w_nonzero[i][k] && !need[k]));
        }
        (0..self.nz)
            .filter(|&i| need[i] && !self.constant_rows.contains(&i))
            .collect()
    }

    /// `Φ_ij` as known structurally: `Some(0.0)`, `Some(1.0)`, or `None` when it varies.
    pub fn phi_constant(&self, i: usize, j: usize) -> Option<f64> {
        if self.phi_zero[i][j] {
            Some(0.0)
        } else if i == j && self.phi_one[i] {
            Some(1.0)
        } else {
            None
        }
    }

    /// Number of entries of `Φ` that are not structurally constant.
    pub fn varying_entries(&self) -> usize {
        (0..self.nz)
            .flat_map(|i| (0..self.nz).map(move |j| (i, j)))
            .filter(|&(i, j)| self.phi_constant(i, j).is_none())
            .count()
    }
}
