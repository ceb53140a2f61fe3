//! Which entries of `Φ` are structurally constant (see the module documentation of
//! [`crate::observer`]).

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
    /// Pairs `(a, b)`, `a < b`, whose block of `Φ` is a rotation `[[C, S], [−S, C]]`.
    pub rotations: Vec<(usize, usize)>,
    /// Homogeneous rows `S`: `L_S ≡ 0` and rows `S` of `W` only reach `S`, so
    /// `ξ_S(t) = Φ_SS(t) ξ_S(0)` exactly. Set by [`Structure::with_l`].
    pub homogeneous: Vec<usize>,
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
            rotations: rotation_blocks(w),
            homogeneous: Vec::new(),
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

    /// Adds what `L` tells: the homogeneous rows (`L_S ≡ 0`, closed under `W`), where
    /// `ξ_S = Φ_SS ξ_S(0)` for all time.
    pub fn with_l(mut self, l: &[Expr]) -> Self {
        let mut s: Vec<bool> = l.iter().map(Expr::is_zero).collect();
        loop {
            let next: Vec<bool> = (0..self.nz)
                .map(|i| s[i] && (0..self.nz).all(|j| !self.w_nonzero[i][j] || s[j]))
                .collect();
            if next == s {
                break;
            }
            s = next;
        }
        self.homogeneous = (0..self.nz).filter(|&i| s[i]).collect();
        self
    }

    /// `Some((a, b))` when row `i` belongs to a rotation block.
    pub fn rotation_of(&self, i: usize) -> Option<(usize, usize)> {
        self.rotations
            .iter()
            .copied()
            .find(|&(a, b)| a == i || b == i)
    }

    /// Number of entries of `Φ` that are not structurally constant.
    pub fn varying_entries(&self) -> usize {
        (0..self.nz)
            .flat_map(|i| (0..self.nz).map(move |j| (i, j)))
            .filter(|&(i, j)| self.phi_constant(i, j).is_none())
            .count()
    }
}

/// Pairs of rows of `W` that form a closed skew-symmetric 2×2 block: rows `a` and `b` have
/// non-zero entries only at `W_ab = c` and `W_ba = −c`. Then `Φ̇` on that block is
/// `[[0, c], [−c, 0]] Φ`, with `Φ(0) = I`, so the block stays a rotation.
fn rotation_blocks(w: &[Vec<Expr>]) -> Vec<(usize, usize)> {
    let nz = w.len();
    let only = |i: usize, j: usize| (0..nz).all(|k| k == j || w[i][k].is_zero());
    let mut out = Vec::new();
    for (a, row) in w.iter().enumerate() {
        for (b, wab) in row.iter().enumerate().skip(a + 1) {
            if !wab.is_zero() && w[b][a] == wab.neg() && only(a, b) && only(b, a) {
                out.push((a, b));
            }
        }
    }
    out
}
