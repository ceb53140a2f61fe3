//! Small dense symmetric linear algebra: packed storage, a warm-started
//! cyclic Jacobi eigen-solver, and division-free determinants/adjugates.
//!
//! Why Jacobi: the matrices are small (m ≤ ~16), the solver is a few dozen
//! lines with no allocation, it delivers eigenvectors that are orthogonal to
//! working precision, and — decisive here — it can be warm-started. Along an
//! ODE solution the matrix `F(t)` (or `Ω(t)`) changes by O(h) between calls,
//! so after rotating it into the previous call's eigenbasis it is already
//! nearly diagonal and, Jacobi converging quadratically, one sweep is
//! typically enough instead of the 6–10 of a cold start.
//!
//! Why eigen-based adjugates: DREM needs `adj(A)` exactly when `A` is
//! singular (at t = 0, `I − z f0 F = 0`). `det(A)·A⁻¹` is undefined there;
//! with `A = Q diag(λ) Qᵀ`, `adj(A) = Q diag(Π_{k≠j} λ_k) Qᵀ`, and those
//! products are formed from prefix/suffix products without any division.

/// Length of the packed upper triangle of an `m × m` symmetric matrix.
pub fn packed_len(m: usize) -> usize {
    m * (m + 1) / 2
}

/// Position of entry `(i, j)` (either order) of an `m × m` symmetric matrix
/// in its packed row-major upper triangle `[a00, a01, …, a0m, a11, …]`.
pub fn packed_index(m: usize, i: usize, j: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    // Rows 0..i hold m + (m-1) + … + (m-i+1) = i*m - i*(i-1)/2 entries.
    i * m - i * (i.saturating_sub(1)) / 2 + (j - i)
}

/// Expand a packed upper triangle into a full row-major symmetric matrix.
#[inline]
pub fn unpack_symmetric(m: usize, packed: &[f64], full: &mut [f64]) {
    debug_assert_eq!(packed.len(), packed_len(m));
    debug_assert_eq!(full.len(), m * m);
    let mut k = 0;
    for i in 0..m {
        for j in i..m {
            full[i * m + j] = packed[k];
            full[j * m + i] = packed[k];
            k += 1;
        }
    }
}

/// Pack the upper triangle of a full row-major `m × m` matrix.
pub fn pack_upper(m: usize, full: &[f64], packed: &mut [f64]) {
    debug_assert_eq!(packed.len(), packed_len(m));
    debug_assert_eq!(full.len(), m * m);
    let mut k = 0;
    for i in 0..m {
        for j in i..m {
            packed[k] = full[i * m + j];
            k += 1;
        }
    }
}

/// Given the eigenvalues `λ` of a symmetric `A`, write the cofactor weights
/// `cof_j = Π_{k≠j} λ_k` and return `det A = Π λ_k`, using prefix and suffix
/// products (no division, so exact zeros stay harmless).
pub fn eigen_cofactors(lambda: &[f64], cof: &mut [f64]) -> f64 {
    debug_assert_eq!(lambda.len(), cof.len());
    let mut prefix = 1.0;
    for (c, &l) in cof.iter_mut().zip(lambda) {
        *c = prefix;
        prefix *= l;
    }
    let mut suffix = 1.0;
    for (c, &l) in cof.iter_mut().zip(lambda).rev() {
        *c *= suffix;
        suffix *= l;
    }
    prefix
}

/// `adj(A) = Q diag(cof) Qᵀ` (row-major `m × m`), where the columns of `q`
/// are the eigenvectors of `A` and `cof` comes from [`eigen_cofactors`].
pub fn adjugate_from_eigen(m: usize, q: &[f64], cof: &[f64], adj: &mut [f64]) {
    debug_assert_eq!(q.len(), m * m);
    debug_assert_eq!(adj.len(), m * m);
    for i in 0..m {
        for j in i..m {
            let mut s = 0.0;
            for (k, &c) in cof.iter().enumerate() {
                s += q[i * m + k] * c * q[j * m + k];
            }
            adj[i * m + j] = s;
            adj[j * m + i] = s;
        }
    }
}

/// `out = adj(A) v = Q diag(cof) Qᵀ v` in O(m²), without forming `adj(A)`;
/// `work` is scratch of length `m`.
pub fn adjugate_apply(
    m: usize,
    q: &[f64],
    cof: &[f64],
    v: &[f64],
    work: &mut [f64],
    out: &mut [f64],
) {
    debug_assert_eq!(q.len(), m * m);
    for (k, w) in work.iter_mut().enumerate() {
        let mut s = 0.0;
        for (i, &vi) in v.iter().enumerate() {
            s += q[i * m + k] * vi;
        }
        *w = s * cof[k];
    }
    for (i, o) in out.iter_mut().enumerate() {
        let row = &q[i * m..(i + 1) * m];
        *o = row.iter().zip(work.iter()).map(|(a, b)| a * b).sum();
    }
}

/// Work counters of a [`JacobiEigen`]; a benchmark reads them to show the
/// effect of warm starting.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct JacobiStats {
    /// Number of decompositions.
    pub calls: u64,
    /// Sweeps that performed at least one rotation, summed over calls (the
    /// final sweep that only confirms convergence is not counted).
    pub sweeps: u64,
    /// Jacobi rotations, summed over calls.
    pub rotations: u64,
    /// Largest number of sweeps needed by a single call.
    pub max_sweeps: u64,
}

/// Hard cap on sweeps per decomposition; cyclic Jacobi converges
/// quadratically, so this is only reached for non-finite input.
const MAX_SWEEPS: u64 = 60;
/// Re-orthonormalise the carried basis after this many warm starts, so
/// rounding drift in `Q` cannot accumulate over millions of calls.
const REORTHO_EVERY: u32 = 64;

/// When an off-diagonal entry `a_pr` counts as negligible.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum JacobiThreshold {
    /// `|a_pr| ≤ ε·sqrt(|a_pp a_rr|)` (Demmel–Veselić): keeps the relative
    /// accuracy of tiny eigenvalues of definite matrices (needed for
    /// `det Ω` in Kreisselmeier+DREM and for rank decisions), at the price
    /// of rotating entries that are far below the matrix's rounding level.
    #[default]
    Relative,
    /// `|a_pr| ≤ ε·max_k |a_kk|`: the entries left behind are below the
    /// backward error of the warm-start transform itself, so eigenvalues are
    /// accurate to `O(ε‖A‖)` absolutely — all LS+DREM needs (`‖F‖₂` and
    /// `a_j = 1 − z f0 μ_j`) — and the last, almost empty sweeps vanish.
    Absolute,
}

/// Allocation-free cyclic Jacobi eigen-solver for small symmetric matrices,
/// warm-started from the previous call's eigenvectors.
///
/// After [`JacobiEigen::decompose`], `A = Q diag(λ) Qᵀ` with `Q` orthogonal
/// (columns of [`JacobiEigen::eigenvectors`]) and `λ` in
/// [`JacobiEigen::eigenvalues`]. Eigenvalues are **not sorted**: sorting
/// would permute the basis between calls and spoil the warm start.
///
/// Convergence test: see [`JacobiThreshold`]; the default
/// ([`JacobiThreshold::Relative`]) preserves the relative accuracy of small
/// eigenvalues of definite matrices.
///
/// Layout, chosen for the inner loops: only the upper triangle (and the
/// diagonal) of the working matrix is kept up to date, which halves the
/// stores of a rotation; the eigenvectors are carried as the *rows* of
/// `V = Qᵀ`, so rotating two of them, the warm-start transform `V A Vᵀ` and
/// the re-orthonormalisation all run over contiguous memory. `Q` itself is
/// written once per call, for [`JacobiEigen::eigenvectors`].
#[derive(Debug, Clone)]
pub struct JacobiEigen {
    m: usize,
    /// Working matrix (row-major); only `a[i*m + j]`, `i ≤ j`, is meaningful
    /// during the sweeps; its diagonal holds the eigenvalues after a call.
    a: Vec<f64>,
    /// `V = Qᵀ`, row-major: row `j` is the eigenvector of eigenvalue `j`.
    v: Vec<f64>,
    /// Eigenvectors, row-major, column `j` belongs to eigenvalue `j`.
    q: Vec<f64>,
    /// Scratch for the warm-start similarity transform.
    tmp: Vec<f64>,
    lambda: Vec<f64>,
    cof: Vec<f64>,
    /// Pivot pairs of one sweep, in round-robin order (see [`round_robin_pairs`]).
    pairs: Vec<(usize, usize)>,
    threshold: JacobiThreshold,
    warm_start: bool,
    have_basis: bool,
    warm_since_ortho: u32,
    stats: JacobiStats,
}

impl JacobiEigen {
    /// Solver for `m × m` matrices, warm start enabled, relative threshold.
    pub fn new(m: usize) -> Self {
        let mut q = vec![0.0; m * m];
        for i in 0..m {
            q[i * m + i] = 1.0;
        }
        Self {
            m,
            a: vec![0.0; m * m],
            v: q.clone(),
            q,
            tmp: vec![0.0; m * m],
            lambda: vec![0.0; m],
            cof: vec![0.0; m],
            pairs: round_robin_pairs(m),
            threshold: JacobiThreshold::Relative,
            warm_start: true,
            have_basis: false,
            warm_since_ortho: 0,
            stats: JacobiStats::default(),
        }
    }

    /// Appends the warm-start memory (the last basis and its age) to `out`, so that a
    /// resumed run decomposes exactly as the original would.
    pub fn memory(&self, out: &mut Vec<f64>) {
        out.push(if self.have_basis { 1.0 } else { 0.0 });
        out.push(self.warm_since_ortho as f64);
        out.extend_from_slice(&self.v);
    }

    /// Restores what [`JacobiEigen::memory`] gave; returns the entries it used.
    pub fn set_memory(&mut self, m: &[f64]) -> usize {
        let len = 2 + self.v.len();
        if m.len() >= len {
            self.have_basis = m[0] != 0.0;
            self.warm_since_ortho = m[1] as u32;
            self.v.copy_from_slice(&m[2..len]);
        }
        len
    }

    /// Matrix dimension.
    pub fn dim(&self) -> usize {
        self.m
    }

    /// Enable or disable warm starting (disabled: every call starts from `Q = I`).
    pub fn set_warm_start(&mut self, on: bool) {
        self.warm_start = on;
    }

    /// Whether warm starting is enabled.
    pub fn warm_start(&self) -> bool {
        self.warm_start
    }

    /// Choose the convergence test (see [`JacobiThreshold`]).
    pub fn set_threshold(&mut self, threshold: JacobiThreshold) {
        self.threshold = threshold;
    }

    /// The convergence test in use.
    pub fn threshold(&self) -> JacobiThreshold {
        self.threshold
    }

    /// Forget the carried basis: the next call starts cold.
    pub fn forget_basis(&mut self) {
        self.have_basis = false;
    }

    /// Accumulated work counters.
    pub fn stats(&self) -> JacobiStats {
        self.stats
    }

    /// Zero the work counters.
    pub fn reset_stats(&mut self) {
        self.stats = JacobiStats::default();
    }

    /// Eigenvalues of the last decomposed matrix (unsorted).
    pub fn eigenvalues(&self) -> &[f64] {
        &self.lambda
    }

    /// Eigenvectors of the last decomposed matrix: row-major `m × m`, column
    /// `j` is the unit eigenvector of `eigenvalues()[j]`.
    pub fn eigenvectors(&self) -> &[f64] {
        &self.q
    }

    /// Largest eigenvalue of the last decomposed matrix (for an SPD matrix,
    /// its induced 2-norm).
    pub fn max_eigenvalue(&self) -> f64 {
        self.lambda
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Decompose a full row-major symmetric `m × m` matrix. Only the upper
    /// triangle is read, so a slightly asymmetric input is treated as
    /// symmetric.
    pub fn decompose(&mut self, full: &[f64]) {
        debug_assert_eq!(full.len(), self.m * self.m);
        let m = self.m;
        for i in 0..m {
            for j in i..m {
                let v = full[i * m + j];
                self.a[i * m + j] = v;
                self.a[j * m + i] = v;
            }
        }
        self.run();
    }

    /// Decompose a symmetric matrix given as its packed upper triangle.
    pub fn decompose_packed(&mut self, packed: &[f64]) {
        unpack_symmetric(self.m, packed, &mut self.a);
        self.run();
    }

    /// `det A` and `adj A` (row-major into `adj`) of a symmetric matrix,
    /// valid for singular `A`.
    pub fn det_adjugate(&mut self, full: &[f64], adj: &mut [f64]) -> f64 {
        self.decompose(full);
        let det = eigen_cofactors(&self.lambda, &mut self.cof);
        adjugate_from_eigen(self.m, &self.q, &self.cof, adj);
        det
    }

    /// `a` holds the full symmetric input matrix; diagonalise it and
    /// accumulate the rotations into `v`.
    fn run(&mut self) {
        let m = self.m;
        self.stats.calls += 1;
        if self.warm_start && self.have_basis {
            self.warm_since_ortho += 1;
            if self.warm_since_ortho >= REORTHO_EVERY {
                self.warm_since_ortho = 0;
                self.reorthonormalize();
            }
            self.transform_into_basis();
        } else {
            self.v.fill(0.0);
            for i in 0..m {
                self.v[i * m + i] = 1.0;
            }
        }

        let mut sweeps = 0;
        while sweeps < MAX_SWEEPS {
            let rotations = self.sweep();
            if rotations == 0 {
                break;
            }
            sweeps += 1;
            self.stats.rotations += rotations;
        }
        self.stats.sweeps += sweeps;
        self.stats.max_sweeps = self.stats.max_sweeps.max(sweeps);
        for i in 0..m {
            self.lambda[i] = self.a[i * m + i];
            for j in 0..m {
                self.q[i * m + j] = self.v[j * m + i];
            }
        }
        // A basis built from non-finite input is garbage: do not warm-start from it.
        self.have_basis = self.lambda.iter().all(|l| l.is_finite());
    }

    /// `a ← V a Vᵀ` (upper triangle only): the input expressed in the
    /// previous eigenbasis, where it is nearly diagonal.
    ///
    /// `T = V A` is built row by row as axpys of rows of `A` (contiguous),
    /// then `(V A Vᵀ)_ij = T_i · V_j` is a dot product of two rows, and only
    /// `j ≥ i` is needed: 1.5 m³ multiply-adds instead of the 2 m³ of two
    /// general products, all on contiguous slices.
    fn transform_into_basis(&mut self) {
        let m = self.m;
        let (a, v, t) = (&mut self.a, &self.v, &mut self.tmp);
        for (ti, vi) in t.chunks_exact_mut(m).zip(v.chunks_exact(m)) {
            ti.fill(0.0);
            for (&vik, ak) in vi.iter().zip(a.chunks_exact(m)) {
                for (x, &y) in ti.iter_mut().zip(ak) {
                    *x += vik * y;
                }
            }
        }
        for i in 0..m {
            let ti = &t[i * m..(i + 1) * m];
            for j in i..m {
                let vj = &v[j * m..(j + 1) * m];
                a[i * m + j] = ti.iter().zip(vj).map(|(x, y)| x * y).sum();
            }
        }
    }

    /// One sweep over all pairs; returns the number of rotations.
    fn sweep(&mut self) -> u64 {
        let m = self.m;
        let a = &mut self.a[..m * m];
        let v = &mut self.v[..m * m];
        // Absolute threshold: recomputed per sweep (the diagonal settles
        // after the first one), m operations against m²/2 tests.
        let tol = match self.threshold {
            JacobiThreshold::Relative => 0.0,
            JacobiThreshold::Absolute => {
                f64::EPSILON * (0..m).map(|k| a[k * m + k].abs()).fold(0.0, f64::max)
            }
        };
        let mut rotations = 0;
        for &(p, r) in &self.pairs {
            debug_assert!(p < r && r < m);
            let apr = a[p * m + r];
            let app = a[p * m + p];
            let arr = a[r * m + r];
            let rotate = match self.threshold {
                JacobiThreshold::Relative => needs_rotation(apr, app, arr),
                // NaN compares false: never triggers a rotation.
                JacobiThreshold::Absolute => apr.abs() > tol,
            };
            if !rotate {
                continue;
            }
            // Rotation annihilating a_pr (Golub & Van Loan, Alg. 8.5.2,
            // in the stable form of Numerical Recipes §11.1).
            // θ = (a_rr − a_pp) / (2 a_pr); tested without dividing, since
            // the tiny-angle branch needs only one division.
            let d = arr - app;
            let (t, c, s) = if d * d * f64::EPSILON > 4.0 * apr * apr {
                // Tiny angle, θ² > 1/ε (the common case in a warm-started
                // solve): t = 1/(2θ) = a_pr/d is exact to O(θ⁻³) and
                // c = 1/sqrt(1+t²) rounds to 1, so skip both square roots
                // and the second division (each division or square root is
                // a long serial latency in a rotation of only ~2m entries).
                let t = apr / d;
                (t, 1.0, t)
            } else {
                let theta = d / (2.0 * apr);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                (t, c, t * c)
            };
            a[p * m + p] = app - t * apr;
            a[r * m + r] = arr + t * apr;
            a[p * m + r] = 0.0;
            // Upper triangle only, in three index ranges so that no branch
            // sits in the loops: k < p (columns p, r), p < k < r (row p,
            // column r), k > r (rows p, r, contiguous).
            for k in 0..p {
                let akp = a[k * m + p];
                let akr = a[k * m + r];
                a[k * m + p] = c * akp - s * akr;
                a[k * m + r] = s * akp + c * akr;
            }
            for k in p + 1..r {
                let akp = a[p * m + k];
                let akr = a[k * m + r];
                a[p * m + k] = c * akp - s * akr;
                a[k * m + r] = s * akp + c * akr;
            }
            {
                let (head, tail) = a.split_at_mut(r * m);
                let rowp = &mut head[p * m + r + 1..(p + 1) * m];
                let rowr = &mut tail[r + 1..m];
                for (x, y) in rowp.iter_mut().zip(rowr.iter_mut()) {
                    let (akp, akr) = (*x, *y);
                    *x = c * akp - s * akr;
                    *y = s * akp + c * akr;
                }
            }
            // Eigenvectors p and r are rows of V: a contiguous rotation.
            {
                let (head, tail) = v.split_at_mut(r * m);
                let vp = &mut head[p * m..(p + 1) * m];
                let vr = &mut tail[..m];
                for (x, y) in vp.iter_mut().zip(vr.iter_mut()) {
                    let (qkp, qkr) = (*x, *y);
                    *x = c * qkp - s * qkr;
                    *y = s * qkp + c * qkr;
                }
            }
            rotations += 1;
        }
        rotations
    }

    /// Modified Gram–Schmidt on the eigenvectors (rows of `v`).
    fn reorthonormalize(&mut self) {
        let m = self.m;
        let v = &mut self.v;
        for j in 0..m {
            let (done, rest) = v.split_at_mut(j * m);
            let vj = &mut rest[..m];
            for vi in done.chunks_exact(m) {
                let d: f64 = vi.iter().zip(vj.iter()).map(|(x, y)| x * y).sum();
                for (y, &x) in vj.iter_mut().zip(vi) {
                    *y -= d * x;
                }
            }
            let n = vj.iter().map(|x| x * x).sum::<f64>().sqrt();
            if n > 0.0 {
                for y in vj.iter_mut() {
                    *y /= n;
                }
            }
        }
    }
}

/// Whether `a_pr` is too large to neglect: `|a_pr| > ε·sqrt(|a_pp a_rr|)`,
/// tested on squares to avoid a square root per pair (this test runs m²/2
/// times per sweep, including the final sweep that only confirms
/// convergence). Written so that NaN never triggers a rotation.
#[inline]
fn needs_rotation(apr: f64, app: f64, arr: f64) -> bool {
    let lhs = apr * apr;
    let rhs = f64::EPSILON * f64::EPSILON * (app * arr).abs();
    if lhs >= f64::MIN_POSITIVE {
        // An overflowing lhs (= inf) correctly asks for a rotation.
        lhs > rhs
    } else {
        // a_pr² underflows: decide without squaring so that matrices scaled
        // near the bottom of the exponent range are still diagonalised.
        apr != 0.0 && apr.abs() > f64::EPSILON * (app * arr).abs().sqrt()
    }
}

/// All `m(m−1)/2` pivot pairs, grouped in rounds of disjoint pairs (the
/// round-robin "circle" schedule of parallel Jacobi, Brent & Luk 1985).
///
/// Why not the row-cyclic order: consecutive row-cyclic pairs (0,1), (0,2),
/// … share an index, so each rotation's serial div/sqrt chain must wait for
/// the previous rotation. Within a round-robin round the pairs are disjoint,
/// so the CPU overlaps their chains; convergence stays quadratic.
pub(crate) fn round_robin_pairs(m: usize) -> Vec<(usize, usize)> {
    // Pad to an even count with a dummy player `m` whose games are skipped.
    let n = m + (m % 2);
    let mut pairs = Vec::with_capacity(m * m.saturating_sub(1) / 2);
    if n < 2 {
        return pairs;
    }
    let mut ring: Vec<usize> = (1..n).collect();
    for _ in 0..n - 1 {
        let mut round = vec![(0, ring[0])];
        for k in 1..n / 2 {
            round.push((ring[k], ring[n - 1 - k]));
        }
        for (a, b) in round {
            if a < m && b < m {
                pairs.push((a.min(b), a.max(b)));
            }
        }
        ring.rotate_right(1);
    }
    pairs
}
