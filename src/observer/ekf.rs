//! The continuous–discrete extended Kalman filter, as a [`StateObserver`] beside the GPEBO:
//! between measurements `x̂' = f(x̂, u)` and `Ṗ = A P + P Aᵀ + Q` with `A = ∂f/∂x` at `x̂`; at
//! each measurement the update with `H = ∂h/∂x`, `K = P Hᵀ (H P Hᵀ + R)⁻¹`,
//! `x̂ ← x̂ + K (y − h(x̂))` and the Joseph form `P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ`, which keeps
//! `P` symmetric positive semi-definite under rounding.
//!
//! The Jacobians are the symbolic derivatives of the model's `f` and `h`, compiled into tapes
//! once (exact, not finite differences); an update allocates nothing.

use super::kalman::{chol_solve, cholesky, model_functions, mul, mul_bt, Joseph, KalmanConfig};
use super::{ObserverError, StateObserver};
use crate::compile::Tape;
use crate::expr::Expr;
use crate::model::Model;

/// Settings of an [`Ekf`] (the same as a [`super::Ukf`]'s, without the sigma points).
pub type EkfConfig = KalmanConfig;

/// The extended Kalman filter of a model. Its state is `x̂` (n) then `P` row-major (n²).
pub struct Ekf {
    n: usize,
    p: usize,
    f: Tape,
    a: Tape,
    h: Tape,
    hx: Tape,
    values: Vec<f64>,
    scratch: Vec<f64>,
    x_syms: Vec<usize>,
    u_syms: Vec<usize>,
    cfg: EkfConfig,
    x_hat: Vec<f64>,
    a_now: Vec<f64>,
    h_now: Vec<f64>,
    hx_now: Vec<f64>,
    // Scratch of the update.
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
        let jac = |v: &[Expr]| -> Result<Vec<Expr>, ObserverError> {
            let mut out = Vec::with_capacity(v.len() * n);
            for e in v {
                for x in &model.states {
                    out.push(e.diff(*x).map_err(|_| ObserverError::NoDerivative)?);
                }
            }
            Ok(out)
        };
        let (a, hx) = (jac(&f)?, jac(&h)?);
        let tapes = [
            Tape::compile(&f, nsym, &consts),
            Tape::compile(&a, nsym, &consts),
            Tape::compile(&h, nsym, &consts),
            Tape::compile(&hx, nsym, &consts),
        ];
        let scratch = tapes.iter().map(Tape::scratch_len).max().unwrap_or(0);
        let [f, a, h, hx] = tapes;
        let mut r_full = vec![0.0; p * p];
        for (i, v) in cfg.r.iter().enumerate() {
            r_full[i * p + i] = *v;
        }
        let mut values = vec![f64::NAN; nsym];
        for (s, v) in &consts {
            values[s.index()] = *v;
        }
        Ok(Ekf {
            n,
            p,
            f,
            a,
            h,
            hx,
            values,
            scratch: vec![0.0; scratch],
            x_syms: model.states.iter().map(|s| s.index()).collect(),
            u_syms: model.inputs.iter().map(|s| s.index()).collect(),
            x_hat: cfg.x0_hat.clone(),
            cfg,
            a_now: vec![0.0; n * n],
            h_now: vec![0.0; p],
            hx_now: vec![0.0; p * n],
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

    fn load(&mut self, u: &[f64], x: &[f64]) {
        for (&sym, v) in self.x_syms.iter().zip(x) {
            self.values[sym] = *v;
        }
        for (&sym, v) in self.u_syms.iter().zip(u) {
            self.values[sym] = *v;
        }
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

    fn derivative(&mut self, _t: f64, u: &[f64], _y: &[f64], s: &[f64], ds: &mut [f64]) {
        let n = self.n;
        let (x, pm) = s.split_at(n);
        self.load(u, x);
        let (dx, dp) = ds.split_at_mut(n);
        self.f.eval(&self.values, &mut self.scratch, dx);
        self.a
            .eval(&self.values, &mut self.scratch, &mut self.a_now);
        // Ṗ = A P + P Aᵀ + Q (P symmetric: (A P)ᵀ = P Aᵀ).
        mul(&self.a_now, pm, &mut self.tmp, n, n);
        for (i, dp_row) in dp.chunks_exact_mut(n).enumerate() {
            for (j, d) in dp_row.iter_mut().enumerate() {
                *d = self.tmp[i * n + j] + self.tmp[j * n + i];
            }
            dp_row[i] += self.cfg.q[i];
        }
    }

    fn at_sample(&mut self, _t: f64, u: &[f64], y: &[f64], s: &mut [f64]) {
        let (n, p) = (self.n, self.p);
        if p == 0 {
            return;
        }
        let (x, pm) = s.split_at_mut(n);
        self.load(u, x);
        self.h
            .eval(&self.values, &mut self.scratch, &mut self.h_now);
        self.hx
            .eval(&self.values, &mut self.scratch, &mut self.hx_now);
        let hx = &self.hx_now;
        // PHᵀ (n × p), S = H P Hᵀ + R (p × p).
        mul_bt(pm, hx, &mut self.ph, n, p);
        mul(hx, &self.ph, &mut self.s, n, p);
        for (i, r) in self.cfg.r.iter().enumerate() {
            self.s[i * p + i] += r;
        }
        // Cholesky of S; a S that is not positive definite poisons the state, so the runner
        // reports the covariance with the time.
        if !cholesky(&self.s, p, &mut self.s_chol) {
            self.failure =
                Some("the EKF's innovation covariance H P Hᵀ + R is not positive definite");
            pm.fill(f64::NAN);
            return;
        }
        // K = P Hᵀ S⁻¹: solve S Kᵀ = H P for each column.
        for i in 0..n {
            let row = &mut self.k[i * p..(i + 1) * p];
            row.copy_from_slice(&self.ph[i * p..(i + 1) * p]);
            chol_solve(&self.s_chol, p, row);
        }
        for (i, xi) in x.iter_mut().enumerate() {
            let dx: f64 = (0..p)
                .map(|j| self.k[i * p + j] * (y[j] - self.h_now[j]))
                .sum();
            *xi += dx;
        }
        // Joseph form: P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ.
        self.joseph.update(pm, &self.k, hx, &self.r_full);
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
