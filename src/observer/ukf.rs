//! The continuous–discrete unscented Kalman filter, as a [`StateObserver`] beside the GPEBO
//! and the [`super::Ekf`].
//!
//! Between measurements the mean `m` and covariance `P` follow the ODEs of Särkkä (2007,
//! *On Unscented Kalman Filtering for State Estimation of Continuous-Time Nonlinear
//! Systems*, IEEE TAC 52(9), eq. (33)–(34)): with the sigma points
//! `χ_0 = m`, `χ_i = m ± √c Aᵢ` (`c = α²(n + κ)`),
//! `ṁ = Σ wᵐᵢ f(χᵢ, u)` and `Ṗ = Σ wᶜᵢ [(χᵢ − m)(fᵢ − f̄)ᵀ + (fᵢ − f̄)(χᵢ − m)ᵀ] + Q`,
//! integrated in the square-root form of the same paper (Sec. 4): the state holds the lower
//! triangular factor `A` of `P = AAᵀ`, and `Ȧ = A Φ(A⁻¹ Ṗ A⁻ᵀ)`, `Φ` taking the lower
//! triangle with half the diagonal. `P = AAᵀ` is positive semi-definite at every stage of the
//! integration whatever the step, where the covariance form's explicit stages can leave the
//! cone (and then have no sigma points). On a linear model these are exactly
//! `ṁ = A m + B u` and `Ṗ = A P + P Aᵀ + Q`, the Kalman–Bucy prediction.
//!
//! At each measurement the standard unscented update: `Yᵢ = h(χᵢ)`, `μ = Σ wᵐᵢ Yᵢ`,
//! `S = Σ wᶜᵢ (Yᵢ − μ)(Yᵢ − μ)ᵀ + R`, `C = Σ wᶜᵢ (χᵢ − m)(Yᵢ − μ)ᵀ`, `K = C S⁻¹`,
//! `m ← m + K (y − μ)`. The covariance `P − K S Kᵀ` is formed in Joseph form with the
//! statistical linearisation `H̃ = Cᵀ P⁻¹`: `P ← (I − KH̃) P (I − KH̃)ᵀ + K (S − H̃ C) Kᵀ`,
//! algebraically the same, a sum of two positive semi-definite terms under rounding (and
//! the EKF's Joseph form when `h` is linear).
//!
//! After the update `A` is the Cholesky factor of the new `P`. A `P` that stops being
//! positive definite (a singular `A`, or a failed factorisation after an update) makes the
//! filter's state NaN and [`StateObserver::failure`] say so; the runner reports it with the
//! time.

// Matrix arithmetic on flat row-major slices reads as the formulas with explicit indices.
#![allow(clippy::needless_range_loop)]

use super::kalman::{
    chol_solve, cholesky, model_functions, sized, sized_n, Joseph, KalmanConfig, Loads, Sparse,
};
use super::{ObserverError, StateObserver};
use crate::compile::{Registers, Tape};
use crate::model::Model;

/// The scaling of the unscented transform's sigma points (Julier's scaled points, as in
/// Wan and van der Merwe): `λ = α²(n + κ) − n`, weights `wᵐ₀ = λ/(n + λ)`,
/// `wᶜ₀ = wᵐ₀ + 1 − α² + β`, `wᵢ = 1/(2(n + λ))`.
///
/// Defaults: `α = 1`, `β = 2`, `κ = 0` (sigma points at `±√n` standard deviations, no
/// negative weight, which keeps `Ṗ`'s sum well conditioned; `β = 2` is optimal for a
/// Gaussian prior).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SigmaPoints {
    /// Spread `α > 0`.
    pub alpha: f64,
    /// Prior knowledge `β ≥ 0` (2 for Gaussian).
    pub beta: f64,
    /// Secondary scaling `κ`, with `n + κ > 0`.
    pub kappa: f64,
}

impl Default for SigmaPoints {
    fn default() -> Self {
        SigmaPoints {
            alpha: 1.0,
            beta: 2.0,
            kappa: 0.0,
        }
    }
}

impl SigmaPoints {
    /// `c = α²(n + κ)` and the weights `(wᵐ₀, wᶜ₀, wᵢ)` for `n` states.
    fn weights(&self, n: usize) -> Result<(f64, f64, f64, f64), ObserverError> {
        let nk = n as f64 + self.kappa;
        let bad = |what, value, need| Err(ObserverError::Sign { what, value, need });
        if !(self.alpha.is_finite() && self.beta.is_finite() && self.kappa.is_finite()) {
            let value = [self.alpha, self.beta, self.kappa]
                .into_iter()
                .find(|x| !x.is_finite())
                .unwrap_or(f64::NAN);
            return Err(ObserverError::NonFinite {
                what: "sigma point scaling",
                value,
            });
        }
        if self.alpha <= 0.0 {
            return bad("alpha", self.alpha, "positive");
        }
        if self.beta < 0.0 {
            return bad("beta", self.beta, "non-negative");
        }
        if nk <= 0.0 {
            return bad("n + kappa", nk, "positive");
        }
        let c = self.alpha * self.alpha * nk;
        let lambda = c - n as f64;
        let wm0 = lambda / c;
        let wc0 = wm0 + 1.0 - self.alpha * self.alpha + self.beta;
        Ok((c, wm0, wc0, 0.5 / c))
    }
}

/// The unscented Kalman filter of a model. Its state is `m` (n) then `P` row-major (n²).
pub struct Ukf {
    n: usize,
    p: usize,
    f: Tape,
    h: Tape,
    f_regs: Registers,
    h_regs: Registers,
    /// Where the tapes' inputs come from (a sigma point, the input vector).
    f_loads: Loads,
    h_loads: Loads,
    cfg: KalmanConfig,
    points: SigmaPoints,
    /// `√c`, and the weights of the mean and the covariance (entry 0, then the others).
    sqrt_c: f64,
    wm: Vec<f64>,
    wc: Vec<f64>,
    x_hat: Vec<f64>,
    // Scratch: the factor of P, the sigma points (2n + 1 rows of n), f or h at each.
    l: Vec<f64>,
    chi: Vec<f64>,
    fx: Vec<f64>,
    hy: Vec<f64>,
    /// Differences of `f` (or `h`) at the pairs of points (n rows).
    df: Vec<f64>,
    mean: Vec<f64>,
    mu: Vec<f64>,
    s: Vec<f64>,
    s_chol: Vec<f64>,
    c: Vec<f64>,
    k: Vec<f64>,
    ht: Vec<f64>,
    tmp: Vec<f64>,
    /// `G = wᶜ √c A⁻¹ DFᵀ` in the square-root flow; `P = AAᵀ` in the update.
    sq: Vec<f64>,
    /// `B = A⁻¹ diag(√q)` in the square-root flow.
    sq2: Vec<f64>,
    /// `√qᵢ`, the square roots of the process noise intensities.
    sqrt_q: Vec<f64>,
    /// `H̃` (p × n), from its transpose.
    h_lin: Vec<f64>,
    /// `Cᵀ` (p × n).
    ct: Vec<f64>,
    /// Every entry of `H̃` (it is dense).
    h_dense: Sparse,
    joseph: Joseph,
    rt: Vec<f64>,
    failure: Option<&'static str>,
}

impl std::fmt::Debug for Ukf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ukf")
            .field("n", &self.n)
            .field("outputs", &self.p)
            .field("config", &self.cfg)
            .field("sigma_points", &self.points)
            .finish_non_exhaustive()
    }
}

impl Ukf {
    /// The UKF of `model` with its parameter values `parameters` (by symbol, as
    /// [`Model::parameter_values`] gives them).
    ///
    /// # Errors
    ///
    /// A wrong length, a non-finite value, a `P(0)` or `R` entry that is not positive, a `Q`
    /// entry that is negative, or a bad scaling (`α ≤ 0`, `β < 0`, `n + κ ≤ 0`).
    pub fn new(
        model: &Model,
        parameters: &[f64],
        cfg: KalmanConfig,
        points: SigmaPoints,
    ) -> Result<Ukf, ObserverError> {
        let (n, p) = (model.n(), model.outputs.len());
        cfg.check(n, p)?;
        let (c, wm0, wc0, wi) = points.weights(n)?;
        let nsym = model.symbols.len();
        let (f, h, consts) = model_functions(model, parameters);
        let f = Tape::compile(&f, nsym, &consts);
        let h = Tape::compile(&h, nsym, &consts);
        let (mut f_regs, mut h_regs) = (f.registers(), h.registers());
        let mut values = vec![f64::NAN; nsym];
        for (s, v) in &consts {
            values[s.index()] = *v;
        }
        let x_syms: Vec<usize> = model.states.iter().map(|s| s.index()).collect();
        let u_syms: Vec<usize> = model.inputs.iter().map(|s| s.index()).collect();
        let f_loads = Loads::new(&f, &mut f_regs, &x_syms, &u_syms, &values);
        let h_loads = Loads::new(&h, &mut h_regs, &x_syms, &u_syms, &values);
        let np = 2 * n + 1;
        let mut wm = vec![wi; np];
        let mut wc = vec![wi; np];
        wm[0] = wm0;
        wc[0] = wc0;
        let sqrt_q = cfg.q.iter().map(|q| q.sqrt()).collect();
        Ok(Ukf {
            n,
            p,
            f,
            h,
            f_regs,
            h_regs,
            f_loads,
            h_loads,
            x_hat: cfg.x0_hat.clone(),
            cfg,
            points,
            sqrt_c: c.sqrt(),
            wm,
            wc,
            l: vec![0.0; n * n],
            chi: vec![0.0; np * n],
            fx: vec![0.0; np * n],
            hy: vec![0.0; np * p],
            df: vec![0.0; n * n.max(p)],
            mean: vec![0.0; n],
            mu: vec![0.0; p],
            s: vec![0.0; p * p],
            s_chol: vec![0.0; p * p],
            c: vec![0.0; n * p],
            k: vec![0.0; n * p],
            ht: vec![0.0; n * p],
            tmp: vec![0.0; n * n],
            sq: vec![0.0; n * n],
            sq2: vec![0.0; n * n],
            sqrt_q,
            h_lin: vec![0.0; p * n],
            ct: vec![0.0; p * n],
            h_dense: Sparse::dense(p, n),
            joseph: Joseph::new(n, p),
            rt: vec![0.0; p * p],
            failure: None,
        })
    }

    /// The sigma points of `(m, P = AAᵀ)` into `chi`, the factor `A` (lower triangular)
    /// into `l`; `false` (and the failure set) when `A` is singular or not finite.
    #[inline(always)]
    fn sigma_points(&mut self, n: usize, m: &[f64], a: &[f64]) -> bool {
        self.l.copy_from_slice(&a[..n * n]);
        // The sign of a column of A does not matter (P = AAᵀ); a zero or non-finite diagonal
        // entry is a P that is no longer positive definite.
        if (0..n).any(|i| {
            let d = self.l[i * n + i];
            d == 0.0 || !d.is_finite()
        }) || self.l.iter().any(|v| !v.is_finite())
        {
            self.failure = Some("the UKF's covariance P stopped being positive definite");
            return false;
        }
        self.chi[..n].copy_from_slice(m);
        for j in 0..n {
            for i in 0..n {
                let d = self.sqrt_c * self.l[i * n + j];
                self.chi[(1 + j) * n + i] = m[i] + d;
                self.chi[(1 + n + j) * n + i] = m[i] - d;
            }
        }
        true
    }

    /// `tape` at every sigma point, with input `u`, into `out` (one row of `dim` per point).
    #[inline(always)]
    fn at_points(&mut self, n: usize, u: &[f64], which_h: bool) {
        for k in 0..2 * n + 1 {
            let point = &self.chi[k * n..(k + 1) * n];
            if which_h {
                let p = self.p;
                self.h_loads.write(&mut self.h_regs, point, u);
                self.h
                    .eval_loaded(&mut self.h_regs, &mut self.hy[k * p..(k + 1) * p]);
            } else {
                self.f_loads.write(&mut self.f_regs, point, u);
                self.f
                    .eval_loaded(&mut self.f_regs, &mut self.fx[k * n..(k + 1) * n]);
            }
        }
    }
}

impl Ukf {
    /// [`StateObserver::derivative`] for `n` states (a constant inside [`sized_n!`]).
    #[inline(always)]
    fn flow(&mut self, n: usize, u: &[f64], s: &[f64], ds: &mut [f64]) {
        let (m, a) = s.split_at(n);
        if !self.sigma_points(n, m, a) {
            // At an integration stage: the step, not the filter, is usually what is too coarse.
            self.failure = Some(
                "in an integration step too coarse for it (try a smaller dt), the UKF's covariance P stopped being positive definite",
            );
            ds.fill(f64::NAN);
            return;
        }
        self.at_points(n, u, false);
        // f̄ = Σ wᵐ fᵢ is ṁ.
        let (dm, dp) = ds.split_at_mut(n);
        dm.fill(0.0);
        for (f_row, w) in self.fx.chunks_exact(n).zip(&self.wm) {
            for (d, f) in dm.iter_mut().zip(f_row) {
                *d += w * f;
            }
        }
        // Σ wᶜ (χ − m)(f − f̄)ᵀ, then its symmetric part. χ₀ = m adds nothing, and the other
        // points come in pairs χ = m ± √c Lⱼ with the same weight, so the sum is
        // `wᶜ √c Σⱼ Lⱼ (f₊ⱼ − f₋ⱼ)ᵀ` (f̄ cancels), and `L` is lower triangular.
        // The square-root form (Särkkä 2007, Sec. 4): with P = AAᵀ, Ȧ = A Φ(M),
        // M = A⁻¹ Ṗ A⁻ᵀ, Φ the lower triangle with half the diagonal; P = AAᵀ is positive
        // semi-definite at every stage of the integration, whatever the step. Ṗ's sum is
        // N + Nᵀ + Q with N = wᶜ √c A DF (DF's rows f(χ₊ⱼ) − f(χ₋ⱼ): the points come in
        // pairs χ = m ± √c Aⱼ, and f̄ cancels), so M = G + Gᵀ + BBᵀ with G = wᶜ √c A⁻¹ DFᵀ
        // and B = A⁻¹ diag(√q): two triangular solves, no product with A before them.
        let scale = self.wc[1] * self.sqrt_c;
        {
            let (plus, minus) = self.fx[n..].split_at(n * n);
            for j in 0..n {
                for i in 0..n {
                    self.sq[i * n + j] = scale * (plus[j * n + i] - minus[j * n + i]);
                }
            }
        }
        lower_solve(&self.l, n, &mut self.sq);
        self.sq2.fill(0.0);
        for i in 0..n {
            self.sq2[i * n + i] = self.sqrt_q[i];
        }
        lower_solve(&self.l, n, &mut self.sq2);
        let (l, g, b) = (&self.l, &self.sq, &self.sq2);
        // Φ(M) into `tmp` (lower triangle, half diagonal), then Ȧ = A Φ(M).
        // (Exclusive ranges: an inclusive range's iterator costs a test per step here.)
        let phi = &mut self.tmp[..n * n];
        for k in 0..n {
            let (bk, gk) = (&b[k * n..k * n + n], &g[k * n..k * n + n]);
            for j in 0..k + 1 {
                let bj = &b[j * n..j * n + n];
                let mut m = gk[j] + g[j * n + k];
                for r in 0..j + 1 {
                    m += bk[r] * bj[r];
                }
                phi[k * n + j] = if k == j { 0.5 * m } else { m };
            }
        }
        let dp = &mut dp[..n * n];
        for i in 0..n {
            let li = &l[i * n..i * n + n];
            for j in 0..n {
                let mut acc = 0.0;
                for k in j..i + 1 {
                    acc += li[k] * phi[k * n + j];
                }
                dp[i * n + j] = acc;
            }
        }
    }

    /// [`StateObserver::at_sample`] for `n` states and `p` outputs (constants inside
    /// [`sized!`]).
    #[inline(always)]
    fn correct(&mut self, n: usize, p: usize, u: &[f64], y: &[f64], s: &mut [f64]) {
        let (m, a) = s.split_at_mut(n);
        if !self.sigma_points(n, m, a) {
            m.fill(f64::NAN);
            a.fill(f64::NAN);
            return;
        }
        // P = AAᵀ: the update is written for P, and A is its factor again afterwards.
        {
            let (l, pm) = (&self.l[..n * n], &mut self.sq[..n * n]);
            for i in 0..n {
                for j in 0..i + 1 {
                    let mut acc = 0.0;
                    for k in 0..j + 1 {
                        acc += l[i * n + k] * l[j * n + k];
                    }
                    pm[i * n + j] = acc;
                    pm[j * n + i] = acc;
                }
            }
        }
        self.at_points(n, u, true);
        let np = 2 * n + 1;
        self.mu.fill(0.0);
        for k in 0..np {
            for j in 0..p {
                self.mu[j] += self.wm[k] * self.hy[k * p + j];
            }
        }
        // S = Σ wᶜ (Y − μ)(Y − μ)ᵀ + R; C = Σ wᶜ (χ − m)(Y − μ)ᵀ, as Ṗ's sum: from the pairs of
        // points.
        self.s.fill(0.0);
        for (y_row, w) in self.hy.chunks_exact(p).zip(&self.wc) {
            for (a, (ya, ma)) in y_row.iter().zip(&self.mu).enumerate() {
                let da = w * (ya - ma);
                for ((sv, yb), mb) in self.s[a * p..(a + 1) * p]
                    .iter_mut()
                    .zip(y_row)
                    .zip(&self.mu)
                {
                    *sv += da * (yb - mb);
                }
            }
        }
        self.cross_c(n, p);
        for j in 0..p {
            self.s[j * p + j] += self.cfg.r[j];
        }
        if !cholesky(&self.s, p, &mut self.s_chol) {
            self.failure = Some("the UKF's innovation covariance S is not positive definite");
            m.fill(f64::NAN);
            a.fill(f64::NAN);
            return;
        }
        // K = C S⁻¹ (row by row: S Kᵢᵀ = Cᵢᵀ).
        for i in 0..n {
            let row = &mut self.k[i * p..(i + 1) * p];
            row.copy_from_slice(&self.c[i * p..(i + 1) * p]);
            chol_solve(&self.s_chol, p, row);
        }
        // H̃ᵀ = P⁻¹ C, column by column (the factor of P is in `l`).
        for a in 0..p {
            for i in 0..n {
                self.mean[i] = self.c[i * p + a];
            }
            chol_solve(&self.l, n, &mut self.mean);
            for i in 0..n {
                self.ht[i * p + a] = self.mean[i];
            }
        }
        // R̃ = S − H̃ C (p × p), symmetric positive semi-definite in exact arithmetic.
        for a in 0..p {
            for b in 0..p {
                let hc: f64 = (0..n).map(|i| self.ht[i * p + a] * self.c[i * p + b]).sum();
                self.rt[a * p + b] = self.s[a * p + b] - hc;
            }
        }
        for (i, mi) in m.iter_mut().enumerate() {
            let dx: f64 = (0..p)
                .map(|j| self.k[i * p + j] * (y[j] - self.mu[j]))
                .sum();
            *mi += dx;
        }
        // P ← (I − K H̃) P (I − K H̃)ᵀ + K R̃ Kᵀ, H̃ = (H̃ᵀ)ᵀ.
        for a in 0..p {
            for i in 0..n {
                self.h_lin[a * n + i] = self.ht[i * p + a];
            }
        }
        // P H̃ᵀ = C: its transpose into `h_lin`'s twin.
        for (i, c_row) in self.c.chunks_exact(p).enumerate() {
            for (a, cv) in c_row.iter().enumerate() {
                self.ct[a * n + i] = *cv;
            }
        }
        self.joseph.update_sized(
            n,
            p,
            &mut self.sq,
            &self.k,
            &self.ct,
            &self.h_dense,
            &self.h_lin,
            &self.rt,
        );
        if !cholesky(&self.sq, n, &mut self.l) {
            self.failure = Some("the UKF's covariance P stopped being positive definite");
            m.fill(f64::NAN);
            a.fill(f64::NAN);
            return;
        }
        a[..n * n].copy_from_slice(&self.l);
        self.x_hat.copy_from_slice(m);
    }

    /// `c = wᶜ √c Σⱼ Lⱼ (h(χ₁₊ⱼ) − h(χ₁₊ₙ₊ⱼ))ᵀ` (n × p): the cross-covariance of the
    /// points and `h` at them (`Σ wᶜᵢ (χᵢ − m)(hᵢ − h̄)ᵀ` for the symmetric points).
    #[inline(always)]
    fn cross_c(&mut self, n: usize, p: usize) {
        let (plus, minus) = self.hy[p..].split_at(n * p);
        let dy = &mut self.df[..n * p];
        for ((d, a), b) in dy.iter_mut().zip(plus).zip(minus) {
            *d = a - b;
        }
        let scale = self.wc[1] * self.sqrt_c;
        for (i, (c_row, l_row)) in self
            .c
            .chunks_exact_mut(p)
            .zip(self.l.chunks_exact(n))
            .enumerate()
        {
            c_row.fill(0.0);
            for (lv, d_row) in l_row[..=i].iter().zip(dy.chunks_exact(p)) {
                let a = scale * lv;
                for (c, d) in c_row.iter_mut().zip(d_row) {
                    *c += a * d;
                }
            }
        }
    }
}

impl StateObserver for Ukf {
    fn name(&self) -> &'static str {
        "ukf"
    }

    fn state_dim(&self) -> usize {
        self.n + self.n * self.n
    }

    fn init(&mut self, s: &mut [f64]) {
        let n = self.n;
        self.failure = None;
        self.x_hat.copy_from_slice(&self.cfg.x0_hat[..n]);
        self.cfg.initial_state(s);
        // The state holds A, P = AAᵀ: P(0) is diagonal.
        for i in 0..n {
            let d = &mut s[n + i * n + i];
            *d = d.sqrt();
        }
    }

    fn estimate(&mut self, _t: f64, _u: &[f64], _y: &[f64], s: &[f64]) {
        self.x_hat.copy_from_slice(&s[..self.n]);
    }

    /// The flow reads the state itself, not the estimate: nothing to do.
    fn prepare(&mut self, _t: f64, _u: &[f64], _y: &[f64], _s: &[f64]) {}

    fn prepares(&self) -> bool {
        false
    }

    fn derivative(&mut self, _t: f64, u: &[f64], _y: &[f64], s: &[f64], ds: &mut [f64]) {
        let n = self.n;
        sized_n!(n, self.flow(n, u, s, ds))
    }

    fn at_sample(&mut self, _t: f64, u: &[f64], y: &[f64], s: &mut [f64]) {
        let (n, p) = (self.n, self.p);
        if p == 0 {
            return;
        }
        sized!(n, p, self.correct(n, p, u, y, s))
    }

    fn updates_at_samples(&self) -> bool {
        true
    }

    fn x_hat(&self) -> &[f64] {
        &self.x_hat
    }

    fn entry_name(&self, k: usize) -> String {
        let n = self.n;
        if k < n {
            super::kalman::entry_name("UKF", n, k)
        } else {
            let (i, j) = ((k - n) / n + 1, (k - n) % n + 1);
            format!("A{i}_{j} (entry ({i}, {j}) of the UKF's factor A of its covariance P = AAᵀ)")
        }
    }

    fn failure(&self) -> Option<&'static str> {
        self.failure
    }
}

/// `B ← L⁻¹ B` for a lower-triangular `L` and an `n × n` row-major `B` (forward
/// substitution on whole rows).
#[inline(always)]
fn lower_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let (done, rest) = b.split_at_mut(i * n);
        let row = &mut rest[..n];
        for k in 0..i {
            let lik = l[i * n + k];
            for (x, y) in row.iter_mut().zip(&done[k * n..(k + 1) * n]) {
                *x -= lik * y;
            }
        }
        let d = l[i * n + i];
        for x in row.iter_mut() {
            *x /= d;
        }
    }
}
