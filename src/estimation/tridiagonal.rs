//! Householder reduction of a small symmetric matrix to tridiagonal form, and what the
//! least-squares estimators need of it: the largest eigenvalue (a warm-started Laguerre
//! iteration on the characteristic polynomial) and, for `I − cT`, the determinant and the
//! adjugate applied to a vector, by continuants and without any division.
//!
//! Why not the Jacobi solver ([`super::JacobiEigen`]) here: LS needs only `λ_max(F)`, and
//! DREM only `det(I − c F)` and `adj(I − c F) v`, never the eigenvectors. The reduction
//! `F = Q T Qᵀ` costs a fixed ≈ (4/3) m³ flops with no iteration; everything after it is
//! O(m) per Laguerre step. On the magnetic levitation (m = 8) the warm-started Jacobi solver
//! needed 1.5 sweeps and 22 rotations per call, 2–3 times that arithmetic, and its
//! rotations are a chain of divisions and square roots.
//!
//! Why the adjugate stays division-free: DREM needs `adj(A)` where `A` is singular (at
//! t = 0, `I − z f0 F = 0`). With `A = Q Ã Qᵀ`, `adj(A) = Q adj(Ã) Qᵀ` and `det A = det Ã`;
//! for the tridiagonal `Ã` the entries of the adjugate are products of off-diagonal
//! entries and of leading and trailing principal minors (the continuants, Usmani 1994),
//! polynomials in the entries that exist whatever the rank.
//!
//! Accuracy: the reduction is backward stable (the computed `T` is exactly that of a
//! matrix within O(m ε ‖F‖) of `F`), and so is the continuant recurrence for the
//! determinant of a tridiagonal matrix, so `det` and `adj` carry absolute errors of the
//! order ε ‖A‖, as the eigenvalue route does. `tests/reference_loop.rs` checks the
//! estimators built on them against an independent dense implementation.

/// Inputs whose largest entry lies outside `[SCALE_LOW, SCALE_HIGH]` are scaled (exactly)
/// before the reduction.
pub const SCALE_LOW: f64 = 3.8725919148493183e-121; // 2^-400
/// See [`SCALE_LOW`].
pub const SCALE_HIGH: f64 = 2.5822498780869086e120; // 2^400

/// Laguerre steps at most per largest-eigenvalue computation (a cold start from the
/// Gershgorin bound on a matrix with clustered eigenvalues takes tens).
pub const MAX_STEPS: u32 = 100;

/// The smallest warm-start margin, as a fraction of `‖T‖∞` (see
/// [`Tridiagonal::max_eigenvalue`]).
pub const MIN_MARGIN: f64 = 16.0 * f64::EPSILON;

/// Work counters of a [`Tridiagonal`]; a benchmark reads them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TridiagonalStats {
    /// Reductions made.
    pub reductions: u64,
    /// Largest-eigenvalue computations.
    pub eigenvalue_calls: u64,
    /// Laguerre steps (characteristic-polynomial evaluations), summed over calls.
    pub laguerre_steps: u64,
    /// Calls that started from the Gershgorin bound (no usable warm start).
    pub cold_starts: u64,
}

/// Allocation-free Householder tridiagonalisation `F = Q T Qᵀ` of a symmetric `m × m`
/// matrix, with `λ_max(T)`, `det(I − cT)` and `adj(I − cT) w` on top.
///
/// `Q = H_0 H_1 ⋯ H_{m−3}` is kept as its Householder vectors; [`Tridiagonal::apply_qt`]
/// and [`Tridiagonal::apply_q`] apply it to vectors.
///
/// ```
/// use gpebo::estimation::Tridiagonal;
/// // A symmetric 3 × 3 matrix with eigenvalues 1, 3, 4.
/// let f = [2.0, 1.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 4.0];
/// let mut tri = Tridiagonal::new(3);
/// tri.reduce(&f);
/// assert!((tri.max_eigenvalue() - 4.0).abs() < 1e-14);
/// // A = I − F/4 is singular (det 0); its adjugate is still defined: 3/16 e₃e₃ᵀ.
/// let (mut w, mut y) = ([0.0, 0.0, 1.0], [0.0; 3]);
/// tri.apply_qt(&mut w);
/// let det = tri.shifted_adjugate(0.25, &w, &mut y);
/// tri.apply_q(&mut y);
/// assert!(det.abs() < 1e-15);
/// assert!((y[2] - 0.1875).abs() < 1e-15 && y[0].abs() < 1e-15);
/// ```
#[derive(Debug, Clone)]
pub struct Tridiagonal {
    m: usize,
    /// Working copy, full row-major.
    a: Vec<f64>,
    /// Diagonal of `T` (m).
    alpha: Vec<f64>,
    /// Off-diagonal of `T` (m − 1 used).
    beta: Vec<f64>,
    /// Row `k`: Householder vector `k` on entries `k+1..m` (`v_{k+1} = 1`).
    hv: Vec<f64>,
    /// `τ_k = 2 / vᵀv` (0: `H_k = I`).
    tau: Vec<f64>,
    p: Vec<f64>,
    /// Leading principal minors θ_0..θ_m of `I − cT`.
    theta: Vec<f64>,
    /// Trailing principal minors φ_0..φ_m (φ_m = 1).
    phi: Vec<f64>,
    /// Suffix sums of the adjugate product.
    sfx: Vec<f64>,
    /// `α_i / s` and `(β_i / s)²` for the Laguerre iteration.
    sal: Vec<f64>,
    sb2: Vec<f64>,
    /// The last `λ_max` (NaN: none, start cold).
    last_max: f64,
    /// The warm start's margin above `last_max`, relative to `‖T‖∞`.
    margin: f64,
    warm_start: bool,
    stats: TridiagonalStats,
}

impl Tridiagonal {
    /// Workspace for `m × m` matrices.
    pub fn new(m: usize) -> Self {
        Self {
            m,
            a: vec![0.0; m * m],
            alpha: vec![0.0; m],
            beta: vec![0.0; m],
            hv: vec![0.0; m * m],
            tau: vec![0.0; m],
            p: vec![0.0; m],
            theta: vec![0.0; m + 1],
            phi: vec![0.0; m + 1],
            sfx: vec![0.0; m + 1],
            sal: vec![0.0; m],
            sb2: vec![0.0; m],
            last_max: f64::NAN,
            margin: MIN_MARGIN,
            warm_start: true,
            stats: TridiagonalStats::default(),
        }
    }

    /// Matrix dimension.
    pub fn dim(&self) -> usize {
        self.m
    }

    /// Appends the warm-start memory (the last `λ_max` and margin) to `out`, so that a
    /// resumed run iterates exactly as the original would.
    pub fn memory(&self, out: &mut Vec<f64>) {
        out.push(self.last_max);
        out.push(self.margin);
    }

    /// Restores what [`Tridiagonal::memory`] gave; returns the entries it used.
    pub fn set_memory(&mut self, m: &[f64]) -> usize {
        if let [last, margin, ..] = m {
            self.last_max = *last;
            self.margin = *margin;
        }
        2
    }

    /// Enable or disable the warm start (disabled: every call starts from the Gershgorin
    /// bound).
    pub fn set_warm_start(&mut self, on: bool) {
        self.warm_start = on;
    }

    /// Forget the warm start: the next [`Tridiagonal::max_eigenvalue`] starts cold.
    pub fn forget(&mut self) {
        self.last_max = f64::NAN;
        self.margin = MIN_MARGIN;
    }

    /// Accumulated work counters.
    pub fn stats(&self) -> TridiagonalStats {
        self.stats
    }

    /// Zero the work counters.
    pub fn reset_stats(&mut self) {
        self.stats = TridiagonalStats::default();
    }

    /// Diagonal of the last `T`.
    pub fn diagonal(&self) -> &[f64] {
        &self.alpha
    }

    /// Off-diagonal of the last `T` (length `m − 1`).
    pub fn off_diagonal(&self) -> &[f64] {
        &self.beta[..self.m.saturating_sub(1)]
    }

    /// Reduce a full row-major symmetric `m × m` matrix (only its upper triangle is read).
    ///
    /// Golub & Van Loan, *Matrix Computations* (4th ed.), Alg. 8.3.1 with the reflector of
    /// Alg. 5.1.1 (`v₀` formed without cancellation).
    pub fn reduce(&mut self, full: &[f64]) {
        debug_assert_eq!(full.len(), self.m * self.m);
        self.stats.reductions += 1;
        // One copy per common size: constant bounds let the compiler unroll the short loops
        // and drop the bounds checks. The order of operations is the same in every copy.
        match self.m {
            3 => self.reduce_sized(3, full),
            4 => self.reduce_sized(4, full),
            5 => self.reduce_sized(5, full),
            6 => self.reduce_sized(6, full),
            7 => self.reduce_sized(7, full),
            8 => self.reduce_sized(8, full),
            m => self.reduce_sized(m, full),
        }
    }

    #[inline(always)]
    fn reduce_sized(&mut self, m: usize, full: &[f64]) {
        let a = &mut self.a[..m * m];
        let full = &full[..m * m];
        // The largest |entry| in four independent chains (max is exact in any order).
        let mut amax = [0.0_f64; 4];
        let mut lane = 0;
        for i in 0..m {
            for j in i..m {
                let v = full[i * m + j];
                a[i * m + j] = v;
                a[j * m + i] = v;
                amax[lane] = amax[lane].max(v.abs());
                lane = (lane + 1) & 3;
            }
        }
        let amax = amax[0].max(amax[1]).max(amax[2].max(amax[3]));
        // Far from 1 (where Σx² of a column could underflow or overflow), scale by a power
        // of two, exactly; in between, scaling changes no bit, so it is not done.
        let mut up = 1.0;
        if amax.is_finite() && amax > 0.0 && !(SCALE_LOW..=SCALE_HIGH).contains(&amax) {
            up = pow2_above(amax);
            let down = 1.0 / up;
            for x in a.iter_mut() {
                *x *= down;
            }
        }
        for k in 0..m.saturating_sub(2) {
            let n0 = k + 1;
            let x0 = a[k * m + n0];
            let sigma = dot2(
                &a[k * m + n0 + 1..(k + 1) * m],
                &a[k * m + n0 + 1..(k + 1) * m],
            );
            let hv = &mut self.hv[k * m..(k + 1) * m];
            if sigma == 0.0 {
                // Column already reduced: H_k = I.
                self.tau[k] = 0.0;
                self.beta[k] = x0;
                continue;
            }
            // v = x + sign(x0) μ e₁ (no cancellation), τ = 2/vᵀv = 1/(μ(μ + |x0|)),
            // H x = −sign(x0) μ e₁ (LAPACK's dlarfg without the scaling of v).
            let mu = (x0 * x0 + sigma).sqrt();
            let (v0, beta) = if x0 < 0.0 {
                (x0 - mu, mu)
            } else {
                (x0 + mu, -mu)
            };
            let tau = 1.0 / (mu * (mu + x0.abs()));
            hv[n0] = v0;
            hv[n0 + 1..m].copy_from_slice(&a[k * m + n0 + 1..(k + 1) * m]);
            self.tau[k] = tau;
            self.beta[k] = beta;
            let v = &hv[n0..m];
            // p = τ S v on the trailing block S = a[n0.., n0..].
            let p = &mut self.p[n0..m];
            for (pi, row) in p.iter_mut().zip(a[n0 * m..].chunks_exact(m)) {
                *pi = tau * dot2(&row[n0..], v);
            }
            // w = p − (τ/2)(pᵀv) v, stored over p.
            let pv = dot2(p, v);
            let kk = 0.5 * tau * pv;
            for (pi, &vi) in p.iter_mut().zip(v) {
                *pi -= kk * vi;
            }
            // S ← S − v wᵀ − w vᵀ (both triangles: p = S v reads whole rows).
            for ((row, &vi), &wi) in a[n0 * m..].chunks_exact_mut(m).zip(v).zip(p.iter()) {
                for ((x, &vj), &wj) in row[n0..].iter_mut().zip(v).zip(p.iter()) {
                    *x -= vi * wj + wi * vj;
                }
            }
        }
        for i in 0..m {
            self.alpha[i] = a[i * m + i] * up;
        }
        if m >= 2 {
            self.beta[m - 2] = a[(m - 2) * m + m - 1];
        }
        for b in &mut self.beta[..m.saturating_sub(1)] {
            *b *= up;
        }
    }

    /// `x ← Qᵀ x` (from the original basis to the tridiagonal one).
    pub fn apply_qt(&self, x: &mut [f64]) {
        match self.m {
            3 => self.apply_sized(3, x, false),
            4 => self.apply_sized(4, x, false),
            5 => self.apply_sized(5, x, false),
            6 => self.apply_sized(6, x, false),
            8 => self.apply_sized(8, x, false),
            m => self.apply_sized(m, x, false),
        }
    }

    /// `x ← Q x` (from the tridiagonal basis back to the original one).
    pub fn apply_q(&self, x: &mut [f64]) {
        match self.m {
            3 => self.apply_sized(3, x, true),
            4 => self.apply_sized(4, x, true),
            5 => self.apply_sized(5, x, true),
            6 => self.apply_sized(6, x, true),
            8 => self.apply_sized(8, x, true),
            m => self.apply_sized(m, x, true),
        }
    }

    /// `Q x` (`back`) or `Qᵀ x`: the reflections `x ← H_k x = x − τ_k v (vᵀ x)` in
    /// decreasing or increasing k.
    #[inline(always)]
    fn apply_sized(&self, m: usize, x: &mut [f64], back: bool) {
        let x = &mut x[..m];
        let nr = m.saturating_sub(2);
        for kk in 0..nr {
            let k = if back { nr - 1 - kk } else { kk };
            let tau = self.tau[k];
            if tau == 0.0 {
                continue;
            }
            let v = &self.hv[k * m + k + 1..(k + 1) * m];
            let xs = &mut x[k + 1..];
            let mut d = 0.0;
            for (a, b) in v.iter().zip(xs.iter()) {
                d += a * b;
            }
            let d = tau * d;
            for (xi, &vi) in xs.iter_mut().zip(v) {
                *xi -= d * vi;
            }
        }
    }

    /// The largest eigenvalue of the last reduced matrix.
    ///
    /// Laguerre's iteration on `p(x) = det(T − x I)` from above (Press et al., *Numerical
    /// Recipes*, 3rd ed., §9.5): for a polynomial with real roots it decreases
    /// monotonically to the largest root, cubically for a simple one (Newton's iteration
    /// would be linear, ratio (r−1)/r, on the clusters of r eigenvalues that unexcited
    /// directions of `F` form). The start is the last call's value raised by a margin, when
    /// the signs of the leading minors prove it above every eigenvalue (else the margin is
    /// quadrupled, up to the Gershgorin bound). The margin follows the changes between
    /// calls: twice the last change, or half the last margin, at least
    /// [`MIN_MARGIN`]`·‖T‖∞`. Stops when a step is under `4ε‖T‖∞`, after at most
    /// [`MAX_STEPS`] evaluations. `T` is scaled by a power of two (exactly) so the minors
    /// neither overflow nor underflow for the sizes estimators use.
    pub fn max_eigenvalue(&mut self) -> f64 {
        let m = self.m;
        self.stats.eigenvalue_calls += 1;
        if m == 0 {
            return f64::NAN;
        }
        let (al, be) = (&self.alpha, &self.beta);
        let off = |i: usize| if i + 1 < m { be[i].abs() } else { 0.0 };
        let mut norm = 0.0_f64;
        let mut gersh = f64::NEG_INFINITY;
        for (i, &a) in al[..m].iter().enumerate() {
            let r = off(i) + if i > 0 { off(i - 1) } else { 0.0 };
            norm = norm.max(a.abs() + r);
            gersh = gersh.max(a + r);
        }
        let finite = al.iter().chain(&be[..m - 1]).all(|x| x.is_finite());
        if !finite {
            self.last_max = f64::NAN;
            return f64::NAN;
        }
        if m == 1 || norm == 0.0 {
            self.last_max = gersh;
            return gersh;
        }
        // Exact power-of-two scale with ‖T‖∞ / s in [0.5, 1).
        let s = pow2_above(norm);
        let inv = 1.0 / s;
        for i in 0..m {
            self.sal[i] = al[i] * inv;
            let b = if i + 1 < m { be[i] * inv } else { 0.0 };
            self.sb2[i] = b * b;
        }
        let scaled_norm = norm * inv;
        let tol = 4.0 * f64::EPSILON * scaled_norm;
        let gersh = gersh * inv;
        let last = self.last_max * inv;
        let mut margin = self.margin.max(MIN_MARGIN);
        let mut x = gersh;
        // Whether x is a warm start still to be proved above every eigenvalue.
        let mut warm = false;
        if self.warm_start && last.is_finite() {
            let xw = last + margin * scaled_norm;
            if xw < gersh {
                x = xw;
                warm = true;
            }
        } else {
            self.stats.cold_starts += 1;
        }
        let n = m as f64;
        for _ in 0..MAX_STEPS {
            self.stats.laguerre_steps += 1;
            let (p, q, r, above) = char_poly(&self.sal[..m], &self.sb2[..m], x);
            if !above {
                if warm {
                    // The warm start is below an eigenvalue: widen the margin.
                    margin *= 4.0;
                    x = last + margin * scaled_norm;
                    if x >= gersh {
                        x = gersh;
                        warm = false;
                        self.stats.cold_starts += 1;
                    }
                    continue;
                }
                // At the root to rounding: x is λ_max.
                break;
            }
            warm = false;
            // Laguerre: G = p'/p = Σ 1/(x − λ_i), H = G² − p''/p = Σ 1/(x − λ_i)².
            let g = q / p;
            let h = g * g - r / p;
            let spread = (n * h - g * g).max(0.0);
            let step = n / (g + ((n - 1.0) * spread).sqrt());
            if !(step > tol && step.is_finite()) {
                if step > 0.0 && step.is_finite() {
                    x -= step;
                }
                break;
            }
            x -= step;
        }
        if last.is_finite() {
            self.margin = (2.0 * (x - last).abs() / scaled_norm).max(0.5 * margin);
        }
        let lmax = x * s;
        self.last_max = lmax;
        lmax
    }

    /// For `Ã = I − c T`: returns `det Ã` and writes `adj(Ã) w` into `out` (both vectors in
    /// the tridiagonal basis: see [`Tridiagonal::apply_qt`]). O(m), no division.
    ///
    /// With `a_i = 1 − c α_i`, `e_i = c β_i`, θ and φ the leading and trailing principal
    /// minors, `adj(Ã)_ij = e_i ⋯ e_{j−1} θ_i φ_{j+1}` for `i ≤ j` (0-based, θ_i of the
    /// leading i × i block); the products are accumulated as suffix and prefix sums.
    pub fn shifted_adjugate(&mut self, c: f64, w: &[f64], out: &mut [f64]) -> f64 {
        let m = self.m;
        debug_assert!(w.len() >= m && out.len() >= m);
        if m == 0 {
            return 1.0;
        }
        let (al, be) = (&self.alpha, &self.beta);
        let (th, ph, sf) = (&mut self.theta, &mut self.phi, &mut self.sfx);
        th[0] = 1.0;
        th[1] = 1.0 - c * al[0];
        for i in 1..m {
            let e = c * be[i - 1];
            th[i + 1] = (1.0 - c * al[i]) * th[i] - e * e * th[i - 1];
        }
        ph[m] = 1.0;
        ph[m - 1] = 1.0 - c * al[m - 1];
        for i in (0..m - 1).rev() {
            let e = c * be[i];
            ph[i] = (1.0 - c * al[i]) * ph[i + 1] - e * e * ph[i + 2];
        }
        // S_i = φ_{i+1} w_i + e_i S_{i+1}.
        sf[m - 1] = w[m - 1];
        for i in (0..m - 1).rev() {
            sf[i] = ph[i + 1] * w[i] + c * be[i] * sf[i + 1];
        }
        // R_i = e_{i−1} (R_{i−1} + θ_{i−1} w_{i−1}); out_i = θ_i S_i + φ_{i+1} R_i.
        let mut r = 0.0;
        out[0] = sf[0];
        for i in 1..m {
            r = c * be[i - 1] * (r + th[i - 1] * w[i - 1]);
            out[i] = th[i] * sf[i] + ph[i + 1] * r;
        }
        th[m]
    }
}

/// The smallest power of two above `x` (a positive finite number): exact, so scaling by it
/// rounds nothing.
fn pow2_above(x: f64) -> f64 {
    let biased = ((x.to_bits() >> 52) & 0x7ff) as i64;
    // Subnormal x: 2^-1022 is above it.
    let e = if biased == 0 {
        -1022
    } else {
        biased - 1023 + 1
    };
    let e = e.clamp(-1022, 1023);
    f64::from_bits(((e + 1023) as u64) << 52)
}

/// `p(x) = det(T/s − x I)`, `p'(x)` and `p''(x)` by the continuant recurrences (`sal`,
/// `sb2`: the scaled diagonal and squared off-diagonal), and whether `x` is above every
/// eigenvalue (the leading minors alternate strictly in sign: `T/s − x I` is negative
/// definite).
#[inline]
fn char_poly(sal: &[f64], sb2: &[f64], x: f64) -> (f64, f64, f64, bool) {
    let (mut p0, mut p1) = (1.0, sal[0] - x);
    let (mut q0, mut q1) = (0.0, -1.0);
    let (mut r0, mut r1) = (0.0, 0.0);
    let mut above = p1 < 0.0;
    for (&a, &b2) in sal[1..].iter().zip(sb2) {
        let d = a - x;
        let p2 = d * p1 - b2 * p0;
        let q2 = d * q1 - p1 - b2 * q0;
        let r2 = d * r1 - 2.0 * q1 - b2 * r0;
        above &= p2 * p1 < 0.0;
        (p0, p1, q0, q1, r0, r1) = (p1, p2, q1, q2, r1, r2);
    }
    (p1, q1, r1, above)
}

/// `Σ x_i y_i` in two chains (even and odd i), added at the end: half the latency of one
/// chain. The generated code sums in the same order.
#[inline(always)]
fn dot2(x: &[f64], y: &[f64]) -> f64 {
    let (mut e, mut o) = (0.0, 0.0);
    let mut it = x.iter().zip(y);
    while let Some((a, b)) = it.next() {
        e += a * b;
        match it.next() {
            Some((a, b)) => o += a * b,
            None => break,
        }
    }
    e + o
}
