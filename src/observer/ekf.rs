//! The continuous–discrete extended Kalman filter, as a [`StateObserver`] beside the GPEBO:
//! between measurements `x̂' = f(x̂, u)` and `Ṗ = A P + P Aᵀ + Q` with `A = ∂f/∂x` at `x̂`; at
//! each measurement the update with `H = ∂h/∂x`, `K = P Hᵀ (H P Hᵀ + R)⁻¹`,
//! `x̂ ← x̂ + K (y − h(x̂))` and the Joseph form `P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ`, which keeps
//! `P` symmetric positive semi-definite under rounding.
//!
//! The Jacobians are the symbolic derivatives of the model's `f` and `h`, compiled into tapes
//! once (exact, not finite differences); an update allocates nothing.
//!
//! The structural zeros of the Jacobians are known symbolically, so `f` and the non-zero
//! entries of `A` are one tape (sharing their sub-expressions), `h` and the non-zero entries
//! of `H` another, and the products with `A` and `H` only visit those entries (skipping a
//! zero term of a sum changes no bit of it).

use super::kalman::{
    chol_solve, cholesky, model_functions, sized, sized_n, symmetric_flow, Joseph, KalmanConfig,
    Loads, Sparse,
};
use super::{ObserverError, StateObserver};
use crate::compile::{Registers, Tape};
use crate::expr::Expr;
use crate::model::Model;

/// Settings of an [`Ekf`] (the same as a [`super::Ukf`]'s, without the sigma points).
pub type EkfConfig = KalmanConfig;

/// The extended Kalman filter of a model. Its state is `x̂` (n) then `P` row-major (n²).
pub struct Ekf {
    n: usize,
    p: usize,
    /// `f`, then the non-zero entries of `A = ∂f/∂x` (row-major order).
    fa: Tape,
    /// `h`, then the non-zero entries of `H = ∂h/∂x`.
    hh: Tape,
    a_sp: Sparse,
    h_sp: Sparse,
    fa_now: Vec<f64>,
    hh_now: Vec<f64>,
    fa_regs: Registers,
    hh_regs: Registers,
    /// Where the tapes' inputs come from (the state, the input vector).
    fa_loads: Loads,
    hh_loads: Loads,
    cfg: EkfConfig,
    x_hat: Vec<f64>,
    // Scratch of the update: `ph` is `Gᵀ = H P` (p × n).
    ph: Vec<f64>,
    s: Vec<f64>,
    s_chol: Vec<f64>,
    k: Vec<f64>,
    tmp: Vec<f64>,
    joseph: Joseph,
    /// `R` as a full matrix (the Joseph update's argument).
    r_full: Vec<f64>,
    failure: Option<&'static str>,
}

impl std::fmt::Debug for Ekf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ekf")
            .field("n", &self.n)
            .field("outputs", &self.p)
            .field("config", &self.cfg)
            .finish_non_exhaustive()
    }
}

impl Ekf {
    /// The EKF of `model` with its parameter values `parameters` (by symbol, as
    /// [`Model::parameter_values`] gives them).
    ///
    /// # Errors
    ///
    /// A wrong length, a non-finite value, a `P(0)` or `R` entry that is not positive, a `Q`
    /// entry that is negative, or a model whose `f` or `h` has no derivative.
    pub fn new(model: &Model, parameters: &[f64], cfg: EkfConfig) -> Result<Ekf, ObserverError> {
        let (n, p) = (model.n(), model.outputs.len());
        cfg.check(n, p)?;
        let nsym = model.symbols.len();
        let (f, h, consts) = model_functions(model, parameters);
        // The functions, then the non-zero entries of their Jacobians, and where those are.
        let with_jac = |v: Vec<Expr>| -> Result<(Vec<Expr>, Sparse), ObserverError> {
            let mut out = v.clone();
            let mut at = Vec::new();
            for (i, e) in v.iter().enumerate() {
                for (k, x) in model.states.iter().enumerate() {
                    let d = e.diff(*x).map_err(|_| ObserverError::NoDerivative)?;
                    if !d.is_zero() {
                        out.push(d);
                        at.push((i, k));
                    }
                }
            }
            Ok((out, Sparse::new(at)))
        };
        let ((fa, a_sp), (hh, h_sp)) = (with_jac(f)?, with_jac(h)?);
        let (fa_now, hh_now) = (vec![0.0; fa.len()], vec![0.0; hh.len()]);
        let (fa, hh) = (
            Tape::compile(&fa, nsym, &consts),
            Tape::compile(&hh, nsym, &consts),
        );
        let (mut fa_regs, mut hh_regs) = (fa.registers(), hh.registers());
        let mut values = vec![f64::NAN; nsym];
        for (s, v) in &consts {
            values[s.index()] = *v;
        }
        let x_syms: Vec<usize> = model.states.iter().map(|s| s.index()).collect();
        let u_syms: Vec<usize> = model.inputs.iter().map(|s| s.index()).collect();
        let fa_loads = Loads::new(&fa, &mut fa_regs, &x_syms, &u_syms, &values);
        let hh_loads = Loads::new(&hh, &mut hh_regs, &x_syms, &u_syms, &values);
        let mut r_full = vec![0.0; p * p];
        for (i, v) in cfg.r.iter().enumerate() {
            r_full[i * p + i] = *v;
        }
        Ok(Ekf {
            n,
            p,
            fa,
            hh,
            a_sp,
            h_sp,
            fa_now,
            hh_now,
            fa_regs,
            hh_regs,
            fa_loads,
            hh_loads,
            x_hat: cfg.x0_hat.clone(),
            cfg,
            ph: vec![0.0; n * p],
            s: vec![0.0; p * p],
            s_chol: vec![0.0; p * p],
            k: vec![0.0; n * p],
            tmp: vec![0.0; n * n],
            joseph: Joseph::new(n, p),
            r_full,
            failure: None,
        })
    }

    /// The correction at a sample, after `h` and `H` are evaluated (`hh_now`): the gain, `x̂`
    /// and the Joseph update; `false` when `S` is not positive definite.
    #[inline(always)]
    fn correct(&mut self, n: usize, p: usize, x: &mut [f64], pm: &mut [f64], y: &[f64]) -> bool {
        let (h_now, hx) = self.hh_now.split_at(p);
        // Every buffer cut to its size: inside `sized!` the loops' trip counts are constants.
        let (h_now, x, pm, y) = (&h_now[..p], &mut x[..n], &mut pm[..n * n], &y[..p]);
        let (ph, s, s_chol, k) = (
            &mut self.ph[..p * n],
            &mut self.s[..p * p],
            &mut self.s_chol[..p * p],
            &mut self.k[..n * p],
        );
        // Gᵀ = H P (p × n, the rows of P H ᵀ's transpose) and S = H P Hᵀ + R = Gᵀ Hᵀ + R
        // (p × p), over H's non-zero entries.
        self.h_sp.mul(hx, pm, ph, n);
        self.h_sp.mul_bt(ph, hx, s, n, p);
        for (i, r) in self.cfg.r[..p].iter().enumerate() {
            s[i * p + i] += r;
        }
        // Cholesky of S; a S that is not positive definite poisons the state, so the runner
        // reports the covariance with the time.
        if !cholesky(s, p, s_chol) {
            return false;
        }
        // K = P Hᵀ S⁻¹: solve S Kᵀ = H P for each column. (Indexed loops over buffers of
        // constant length: inside `sized!` they unroll completely.)
        for i in 0..n {
            let row = &mut k[i * p..(i + 1) * p];
            for a in 0..p {
                row[a] = ph[a * n + i];
            }
            chol_solve(s_chol, p, row);
        }
        let (ph, k) = (&*ph, &*k);
        for i in 0..n {
            let dx: f64 = (0..p).map(|a| k[i * p + a] * (y[a] - h_now[a])).sum();
            x[i] += dx;
        }
        // Joseph form: P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ.
        self.joseph
            .update_sized(n, p, pm, k, ph, &self.h_sp, hx, &self.r_full);
        true
    }
}

impl StateObserver for Ekf {
    fn name(&self) -> &'static str {
        "ekf"
    }

    fn state_dim(&self) -> usize {
        self.n + self.n * self.n
    }

    fn init(&mut self, s: &mut [f64]) {
        let n = self.n;
        self.failure = None;
        self.x_hat.copy_from_slice(&self.cfg.x0_hat[..n]);
        self.cfg.initial_state(s);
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
        let (x, pm) = s.split_at(n);
        self.fa_loads.write(&mut self.fa_regs, x, u);
        let (dx, dp) = ds.split_at_mut(n);
        self.fa.eval_loaded(&mut self.fa_regs, &mut self.fa_now);
        let (f_now, a_now) = self.fa_now.split_at(n);
        // Ṗ = A P + P Aᵀ + Q (P symmetric: (A P)ᵀ = P Aᵀ), A P over A's non-zero entries.
        let (a_sp, tmp, q) = (&self.a_sp, &mut self.tmp, &self.cfg.q);
        sized_n!(n, {
            dx[..n].copy_from_slice(&f_now[..n]);
            let tmp = &mut tmp[..n * n];
            a_sp.mul(a_now, &pm[..n * n], tmp, n);
            symmetric_flow(tmp, dp, &q[..n], n)
        });
    }

    fn at_sample(&mut self, _t: f64, u: &[f64], y: &[f64], s: &mut [f64]) {
        let (n, p) = (self.n, self.p);
        if p == 0 {
            return;
        }
        let (x, pm) = s.split_at_mut(n);
        self.hh_loads.write(&mut self.hh_regs, x, u);
        self.hh.eval_loaded(&mut self.hh_regs, &mut self.hh_now);
        if !sized!(n, p, self.correct(n, p, x, pm, y)) {
            self.failure =
                Some("the EKF's innovation covariance H P Hᵀ + R is not positive definite");
            pm.fill(f64::NAN);
            return;
        }
        self.x_hat.copy_from_slice(x);
    }

    fn updates_at_samples(&self) -> bool {
        true
    }

    fn x_hat(&self) -> &[f64] {
        &self.x_hat
    }

    fn entry_name(&self, k: usize) -> String {
        super::kalman::entry_name("EKF", self.n, k)
    }

    fn failure(&self) -> Option<&'static str> {
        self.failure
    }
}
