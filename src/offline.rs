//! Estimation from logged data, in batch: `θ` is a constant, so the whole log constrains one
//! vector.
//!
//! 1. [`fit`] (pass 1): the GPEBO's `ξ`, `Φ` run over the log (an [`Observer`] with the
//!    [`Fixed`](crate::estimation::Fixed) estimator: the regression `Y`, `ψ` depends on
//!    measured signals only, not on any estimate) and every sample inside the window adds
//!    `Y = ψ η` to the [`NormalEquations`] (weight 1 per sample); the solve gives `η̂` (the
//!    estimate of `G(θ)`), its covariance and the unexcited directions. Memory: `O(m²)`.
//! 2. [`Reconstructor`] (pass 2, over the log again, or over the [`Spill`] that
//!    [`fit_spilling`] wrote in pass 1, which spares parsing and integrating the log a second
//!    time): the same GPEBO with `η` fixed at `η̂`
//!    gives `x̂(t)` from the first sample, by the one reconstruction code the online observer
//!    runs (`θ̂` from `η̂` as the runtime does: the θ entries of `G`, initial values, the
//!    entries recovered from products), and the `±2σ` band of each state: `x̂` is a function
//!    of `η`, so `σ²_x̂i = a_iᵀ cov(η̂) a_i` with `a_i = ∂x̂_i/∂η` by forward differences
//!    through [`Gpebo::estimate_at_eta`] (`m + 1` evaluations of the reconstruction per
//!    sample; exact up to rounding where `x̂_i` is affine in `η`, the theta route of a linear
//!    regression). Where every state takes the theta route
//!    ([`Gpebo::x_hat_affine_in_theta`]), only the first sample does that; after it
//!    `a_i = −Φ_i ∂θ̂/∂η` by the chain rule (`∂θ̂/∂η` is constant).
//!
//! A separable regression `Y = ψ G(θ)` is solved for the over-parameterised `G` the same way,
//! then `θ` from it as the runtime does, then refined by [`gauss_newton`] on `θ` itself: the
//! sum of squares over the whole log is `S(θ) = RSS(η̂) + (G(θ) − η̂)ᵀ A (G(θ) − η̂)` with
//! `A = Σ ψᵀψ` (pass 1's normal equations), so every Gauss–Newton step is exact for the
//! whole log without reading it again, and `cov(θ̂) = σ̂² (J_Gᵀ A J_G)⁻¹` with
//! `J_G = ∂G/∂θ` and `σ̂² = S(θ̂)/(N − rank)`. [`GaussNewton::as_fit`] pushes it forward to
//! `η = G(θ̂)` so that the [`Reconstructor`] gives `x̂(t)` and its bands from `θ̂`. A
//! non-separable regression is refused ([`OfflineError::NotSupported`]).
//!
//! ```
//! use gpebo::{design, Model, Options};
//! use gpebo::offline::{fit, BatchConfig, Reconstructor, Samples};
//!
//! // x1' = x2, x2' = 0, y = x1: x2 is a constant slope, estimated from the whole log.
//! let model = Model::from_toml_str(r#"
//!     name = "ramp"
//!     states = ["x1", "x2"]
//!     outputs = ["y"]
//!     [dynamics]
//!     x1 = "x2"
//!     x2 = "0"
//!     [output]
//!     y = "x1"
//! "#, "ramp.toml")?;
//! let d = design(&model, &Options::default())?;
//! let t: Vec<f64> = (0..=100).map(|k| 0.01 * k as f64).collect();
//! let y: Vec<f64> = t.iter().map(|t| 1.0 + 2.0 * t).collect();
//! let xi0 = vec![0.0; d.immersion.nz()];
//! let cfg = BatchConfig::default();
//! let f = fit(&d, &xi0, &cfg, &mut Samples::new(&t, &[], &y))?;
//! let mut rec = Reconstructor::new(&d, &xi0, &cfg, &f.fit)?;
//! let mut src = Samples::new(&t, &[], &y);
//! let (mut u, mut yk) = (vec![], vec![0.0]);
//! use gpebo::offline::SampleSource;
//! let t0 = src.next_sample(&mut u, &mut yk)?.unwrap();
//! rec.update(t0, &u, &yk)?;
//! assert!((rec.x_hat()[1] - 2.0).abs() < 1e-9, "{:?}", rec.x_hat());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::data::LogReader;
use crate::design::Design;
use crate::diagnostics::InputError;
use crate::estimation::{
    BatchError, BatchFit, BatchOptions, EstimatorConfig, NormalEquations, ResidualPass,
};
use crate::observer::{Gpebo, Observer, ObserverError, OnlineConfig, StateObserver, UpdateError};
use crate::regression::Kind;

/// Where samples come from: a log being read, or samples in memory.
pub trait SampleSource {
    /// The next sample into `u`, `y`, and its time; `Ok(None)` at the end.
    ///
    /// # Errors
    ///
    /// Bad data, located ([`InputError`]).
    fn next_sample(&mut self, u: &mut [f64], y: &mut [f64]) -> Result<Option<f64>, InputError>;
}

impl<R: std::io::Read> SampleSource for LogReader<R> {
    fn next_sample(&mut self, u: &mut [f64], y: &mut [f64]) -> Result<Option<f64>, InputError> {
        self.next_into(u, y)
    }
}

/// Samples held in memory: times `t`, inputs `u` and outputs `y` row-major (`t.len()` rows).
#[derive(Debug, Clone)]
pub struct Samples<'a> {
    t: &'a [f64],
    u: &'a [f64],
    y: &'a [f64],
    k: usize,
}

impl<'a> Samples<'a> {
    /// The samples `(t[k], u[k·nu..], y[k·ny..])`.
    pub fn new(t: &'a [f64], u: &'a [f64], y: &'a [f64]) -> Self {
        Samples { t, u, y, k: 0 }
    }
}

impl SampleSource for Samples<'_> {
    fn next_sample(&mut self, u: &mut [f64], y: &mut [f64]) -> Result<Option<f64>, InputError> {
        let Some(&t) = self.t.get(self.k) else {
            return Ok(None);
        };
        let (nu, ny) = (u.len(), y.len());
        u.copy_from_slice(&self.u[self.k * nu..(self.k + 1) * nu]);
        y.copy_from_slice(&self.y[self.k * ny..(self.k + 1) * ny]);
        self.k += 1;
        Ok(Some(t))
    }
}

/// Why an estimation from data failed.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum OfflineError {
    /// Bad data (located in the log).
    #[error("{}", .0.message)]
    Input(InputError),
    /// The observer could not be built (a wrong `ξ(0)`).
    #[error("observer: {0}")]
    Observer(#[from] ObserverError),
    /// An update failed (the observer's state became non-finite).
    #[error("at the sample t = {t}: {source}")]
    Update {
        /// The sample's time.
        t: f64,
        /// Why.
        source: UpdateError,
    },
    /// The fit failed (no sample in the window).
    #[error("batch fit: {0}")]
    Batch(#[from] BatchError),
    /// The design's regression does not allow a batch fit.
    #[error("{0}")]
    NotSupported(String),
}

impl From<InputError> for OfflineError {
    fn from(e: InputError) -> Self {
        OfflineError::Input(e)
    }
}

/// Settings of a batch fit.
#[derive(Debug, Clone, Default)]
#[non_exhaustive]
pub struct BatchConfig {
    /// How the observer integrates between samples (hold, step).
    pub online: OnlineConfig,
    /// Only samples with `t0 ≤ t ≤ t1` enter the fit (the observer still runs from the first
    /// sample of the log). `None`: every sample.
    pub window: Option<(f64, f64)>,
    /// Options of the solve.
    pub options: BatchOptions,
}

impl BatchConfig {
    /// With `online`.
    pub fn online(mut self, online: OnlineConfig) -> Self {
        self.online = online;
        self
    }

    /// With a window.
    pub fn window(mut self, window: Option<(f64, f64)>) -> Self {
        self.window = window;
        self
    }
}

/// The outcome of [`fit`].
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct Fit {
    /// The fit of `η = G(θ)`.
    pub fit: BatchFit,
    /// The normal equations it solved (what [`gauss_newton`] refines `θ` on).
    pub normal_equations: NormalEquations,
    /// Rows read.
    pub rows: u64,
    /// Rows inside the window (that entered the fit).
    pub used: u64,
}

/// Whether a batch fit is possible for `design`: `Ok` for a linear or separable regression.
///
/// # Errors
///
/// [`OfflineError::NotSupported`], saying why.
pub fn check_batch(design: &Design) -> Result<(), OfflineError> {
    match design.regression.kind {
        Kind::Linear | Kind::Separable => Ok(()),
        Kind::NonSeparable => Err(OfflineError::NotSupported(
            "the regression of this design is non-separable (Y = φ(t, θ) is transcendental in θ): there is no least-squares problem linear in G(θ) to solve over the log, and a nonlinear fit on θ is not implemented; run without --batch for the online estimate".into(),
        )),
        Kind::None => Err(OfflineError::NotSupported(
            "the design has no regression equation (no output or relation to regress on): nothing determines θ".into(),
        )),
    }
}

fn gpebo_of(obs: &mut Observer) -> &mut Gpebo {
    obs.inner()
        .as_gpebo()
        .unwrap_or_else(|| unreachable!("the observer was built as a GPEBO"))
}

fn observer(
    d: &Design,
    xi0: &[f64],
    online: &OnlineConfig,
    eta: Vec<f64>,
) -> Result<Observer, OfflineError> {
    let g = Gpebo::new(d, &EstimatorConfig::Fixed(eta), xi0)?;
    Ok(Observer::from_observer(
        Box::new(g),
        d.model.inputs.len(),
        d.model.outputs.len(),
        online.clone(),
    ))
}

/// Pass 1: the normal equations of `Y = ψ η` over the samples of `src` inside the window, and
/// their solution (see the module documentation).
///
/// # Errors
///
/// [`OfflineError`]: not a linear or separable regression, a bad `ξ(0)`, bad data, a failed
/// update, no sample in the window.
pub fn fit(
    d: &Design,
    xi0: &[f64],
    cfg: &BatchConfig,
    src: &mut dyn SampleSource,
) -> Result<Fit, OfflineError> {
    fit_spilling(d, xi0, cfg, src, None)
}

/// As [`fit`], also writing every sample and the GPEBO's state after it into `spill`, so
/// that the reconstruction ([`Reconstructor::update_at_state`]) reads them back instead of
/// reading and integrating the log a second time.
///
/// # Errors
///
/// As [`fit`]; a failed write to the spill only abandons it ([`Spill::abandoned`]).
pub fn fit_spilling(
    d: &Design,
    xi0: &[f64],
    cfg: &BatchConfig,
    src: &mut dyn SampleSource,
    mut spill: Option<&mut Spill>,
) -> Result<Fit, OfflineError> {
    check_batch(d)?;
    let m = d.regression.g.len();
    let mut obs = observer(d, xi0, &cfg.online, vec![0.0; m])?;
    let (p, m) = gpebo_of(&mut obs).regression_size();
    let (mut yv, mut psi) = (vec![0.0; p], vec![0.0; p * m]);
    let (mut u, mut y) = (
        vec![0.0; d.model.inputs.len()],
        vec![0.0; d.model.outputs.len()],
    );
    let mut ne = NormalEquations::new(m);
    let (mut rows, mut used) = (0, 0);
    while let Some(t) = src.next_sample(&mut u, &mut y)? {
        obs.update(t, &u, &y)
            .map_err(|source| OfflineError::Update { t, source })?;
        if let Some(sp) = spill.as_deref_mut() {
            sp.push(t, &u, &y, obs.state());
        }
        rows += 1;
        if cfg.window.map_or(true, |(a, b)| a <= t && t <= b) {
            gpebo_of(&mut obs).regression(&mut yv, &mut psi);
            ne.add(&yv, &psi, 1.0)?;
            used += 1;
        }
    }
    let fit = ne.solve_with(&cfg.options)?;
    Ok(Fit {
        fit,
        normal_equations: ne,
        rows,
        used,
    })
}

/// Pass 2: `x̂(t)` with `η` fixed at a fit's `η̂`, and its `±2σ` band, sample by sample
/// (allocation-free per update).
#[derive(Debug)]
pub struct Reconstructor {
    obs: Observer,
    n: usize,
    nz: usize,
    m: usize,
    eta: Vec<f64>,
    eta_k: Vec<f64>,
    step: Vec<f64>,
    cov: Option<Vec<f64>>,
    undetermined: Vec<bool>,
    s: Vec<f64>,
    x0: Vec<f64>,
    theta0: Vec<f64>,
    a: Vec<f64>,
    half: Vec<f64>,
    theta_jac: Option<Vec<f64>>,
    dep: Vec<bool>,
    /// `x̂` affine in `θ̂` ([`Gpebo::x_hat_affine_in_theta`]): after the first sample the
    /// sensitivity is `−Φ J` by the chain rule instead of `m` more reconstructions.
    affine: bool,
    /// `∂x̂/∂θ̂` at the last sample (`n × n_z`), for the affine case.
    sx: Vec<f64>,
    /// Whether `sx` is that of the last sample (not at the first, done by differences).
    sx_current: bool,
    /// `cov(θ̂)` (`n_z × n_z`), for the affine case, once known.
    cov_theta: Option<Vec<f64>>,
    /// The residuals `Y − ψ η̂` of the fit's samples, in time order (their correlation).
    residuals: ResidualPass,
    window: Option<(f64, f64)>,
    y_reg: Vec<f64>,
    psi_reg: Vec<f64>,
}

impl Reconstructor {
    /// The GPEBO of `d` with `ξ(0) = xi0` and `η = fit.eta`, integrated as `cfg.online` says
    /// (use the settings of the fit).
    ///
    /// # Errors
    ///
    /// [`OfflineError::Observer`] for a bad `ξ(0)` or an `η` of the wrong length.
    pub fn new(
        d: &Design,
        xi0: &[f64],
        cfg: &BatchConfig,
        fit: &BatchFit,
    ) -> Result<Reconstructor, OfflineError> {
        let mut obs = observer(d, xi0, &cfg.online, fit.eta.clone())?;
        let affine = gpebo_of(&mut obs).x_hat_affine_in_theta();
        let (n, nz, m) = (d.model.n(), d.immersion.nz(), fit.eta.len());
        let mut undetermined = vec![false; m];
        for &k in &fit.undetermined {
            undetermined[k] = true;
        }
        let step = fit.eta.iter().map(|e| 1e-6 * e.abs().max(1.0)).collect();
        let (p, _) = gpebo_of(&mut obs).regression_size();
        Ok(Reconstructor {
            residuals: fit.residual_pass(),
            window: cfg.window,
            y_reg: vec![0.0; p],
            psi_reg: vec![0.0; p * m],
            n,
            nz,
            m,
            eta: fit.eta.clone(),
            eta_k: fit.eta.clone(),
            step,
            cov: fit.cov.clone(),
            undetermined,
            s: vec![0.0; obs.state().len()],
            x0: vec![0.0; n],
            theta0: vec![0.0; nz],
            a: vec![0.0; n * m],
            half: vec![f64::NAN; n],
            theta_jac: None,
            dep: vec![false; n * m],
            affine,
            sx: vec![0.0; n * nz],
            sx_current: false,
            cov_theta: None,
            obs,
        })
    }

    /// Takes in the sample `(t, u, y)` (see [`Observer::update`]) and computes `x̂(t)` and
    /// its band.
    ///
    /// # Errors
    ///
    /// [`OfflineError::Update`].
    pub fn update(&mut self, t: f64, u: &[f64], y: &[f64]) -> Result<(), OfflineError> {
        self.obs
            .update(t, u, y)
            .map_err(|source| OfflineError::Update { t, source })?;
        self.s.copy_from_slice(self.obs.state());
        self.after_update(t, u, y)
    }

    /// As [`Reconstructor::update`] at a sample whose GPEBO state `s` (`ξ`, the varying
    /// entries of `Φ`) is already known: a [`Spill`] of the fit's pass gives them, so nothing
    /// is integrated again. The estimates are bit for bit those of [`Reconstructor::update`]
    /// fed the same samples.
    ///
    /// # Errors
    ///
    /// [`OfflineError::Update`] when `s` has the wrong length.
    pub fn update_at_state(
        &mut self,
        t: f64,
        u: &[f64],
        y: &[f64],
        s: &[f64],
    ) -> Result<(), OfflineError> {
        if s.len() != self.s.len() {
            return Err(OfflineError::Update {
                t,
                source: UpdateError::Length {
                    what: "the GPEBO state",
                    got: s.len(),
                    expected: self.s.len(),
                },
            });
        }
        self.s.copy_from_slice(s);
        self.obs.inner().estimate(t, u, y, s);
        self.after_update(t, u, y)
    }

    fn after_update(&mut self, t: f64, u: &[f64], y: &[f64]) -> Result<(), OfflineError> {
        if self.window.map_or(true, |(a, b)| a <= t && t <= b) {
            // The regression at this sample (before η is perturbed below), as the fit saw it.
            let g = gpebo_of(&mut self.obs);
            g.regression(&mut self.y_reg, &mut self.psi_reg);
            self.residuals.add(&self.y_reg, &self.psi_reg, 1.0)?;
        }
        self.x0.copy_from_slice(self.obs.x_hat());
        self.theta0.copy_from_slice(self.obs.theta_hat());
        let (n, m, nz) = (self.n, self.m, self.nz);
        let first = self.theta_jac.is_none();
        let mut jac = if first { vec![0.0; nz * m] } else { Vec::new() };
        let g = self
            .obs
            .inner()
            .as_gpebo()
            .unwrap_or_else(|| unreachable!("built as a GPEBO"));
        if !first && self.affine {
            // x̂ = ξ − Φ θ̂(η): ∂x̂/∂η = (∂x̂/∂θ̂) J, J = ∂θ̂/∂η (constant: θ̂ depends on η̂ only).
            g.x_hat_theta_sensitivity(&mut self.sx);
            self.sx_current = true;
            let j = self.theta_jac.as_deref().unwrap_or_default();
            for i in 0..n {
                let sx = &self.sx[i * nz..(i + 1) * nz];
                for k in 0..m {
                    let mut acc = 0.0;
                    for (q, &s) in sx.iter().enumerate() {
                        acc += s * j[q * m + k];
                    }
                    self.a[i * m + k] = acc;
                    let dx = acc * self.step[k];
                    if self.undetermined[k] && dx.abs() > 1e-10 * self.x0[i].abs() {
                        self.dep[i * m + k] = true;
                    }
                }
            }
            self.bands();
            return Ok(());
        }
        for k in 0..m {
            let h = self.step[k];
            self.eta_k[k] = self.eta[k] + h;
            g.estimate_at_eta(t, u, y, &self.s, &self.eta_k);
            self.eta_k[k] = self.eta[k];
            let x = g.x_hat();
            for (i, (xi, x0)) in x.iter().zip(&self.x0).enumerate() {
                let dx = xi - x0;
                self.a[i * m + k] = dx / h;
                if self.undetermined[k] && dx.abs() > 1e-10 * x0.abs() {
                    self.dep[i * m + k] = true;
                }
            }
            if first {
                let th = g.theta_hat();
                for j in 0..nz {
                    jac[j * m + k] = (th[j] - self.theta0[j]) / h;
                }
            }
        }
        // Back to η̂ (the same values the update computed).
        g.estimate_at_eta(t, u, y, &self.s, &self.eta);
        if first {
            self.theta_jac = Some(jac);
        }
        self.bands();
        Ok(())
    }

    /// The half-widths from the sensitivities `a` at the last sample.
    /// In the affine case `σ²_x̂i = sx_i cov(θ̂) sx_iᵀ` (`n_z²` instead of `m²` operations;
    /// the same number up to rounding, `cov(θ̂) = J cov(η̂) Jᵀ`).
    fn bands(&mut self) {
        let (n, m, nz) = (self.n, self.m, self.nz);
        if self.affine && self.cov_theta.is_none() {
            self.cov_theta = self.theta_covariance().map(|(c, _)| c);
        }
        for i in 0..n {
            let a = &self.a[i * m..(i + 1) * m];
            let blind = (0..m).any(|k| {
                self.undetermined[k] && (a[k] * self.step[k]).abs() > 1e-10 * self.x0[i].abs()
            });
            self.half[i] = if blind {
                f64::INFINITY
            } else {
                match (&self.cov_theta, &self.cov) {
                    (Some(c), _) if self.affine && self.sx_current => {
                        2.0 * quad(&self.sx[i * nz..(i + 1) * nz], c, nz).max(0.0).sqrt()
                    }
                    (_, Some(c)) => 2.0 * quad(a, c, m).max(0.0).sqrt(),
                    _ => f64::NAN,
                }
            };
        }
    }

    /// The residuals of the fit's samples seen so far, in time order: their lag-1
    /// autocorrelation says whether the bands' assumption of independent residuals holds
    /// ([`ResidualPass::lag1_autocorrelation`], [`ResidualPass::band_inflation`]).
    pub fn residuals(&self) -> &ResidualPass {
        &self.residuals
    }

    /// `x̂` at the last sample.
    pub fn x_hat(&self) -> &[f64] {
        self.obs.x_hat()
    }

    /// Entries of the GPEBO state ([`Reconstructor::update_at_state`]).
    pub fn state_len(&self) -> usize {
        self.s.len()
    }

    /// `θ̂` (from the fixed `η̂`, as the runtime maps it).
    pub fn theta_hat(&self) -> &[f64] {
        self.obs.theta_hat()
    }

    /// `2σ` of each state's estimate at the last sample: infinite where the estimate depends
    /// on an entry of `η` the log does not determine, NaN when the fit has no degree of
    /// freedom for `σ̂²`.
    pub fn half_width(&self) -> &[f64] {
        &self.half
    }

    /// `∂x̂_i/∂η_k` at the last sample, row-major `n × m`.
    pub fn sensitivity(&self) -> &[f64] {
        &self.a
    }

    /// `∂θ̂_j/∂η_k`, row-major `n_z × m` (after the first update).
    pub fn theta_jacobian(&self) -> Option<&[f64]> {
        self.theta_jac.as_deref()
    }

    /// `cov(θ̂) = J cov(η̂) Jᵀ` (row-major `n_z × n_z`) and `2σ` per entry (infinite for an
    /// entry that depends on an undetermined entry of `η`), after the first update; `None`
    /// before or when the fit has no covariance.
    pub fn theta_covariance(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        let (j, c) = (self.theta_jac.as_ref()?, self.cov.as_ref()?);
        let (nz, m) = (self.nz, self.m);
        let mut cov = vec![0.0; nz * nz];
        for p in 0..nz {
            for q in 0..nz {
                let mut acc = 0.0;
                for k in 0..m {
                    for l in 0..m {
                        acc += j[p * m + k] * c[k * m + l] * j[q * m + l];
                    }
                }
                cov[p * nz + q] = acc;
            }
        }
        let half = (0..nz)
            .map(|p| {
                let blind = (0..m).any(|k| self.undetermined[k] && j[p * m + k].abs() > 1e-9);
                if blind {
                    f64::INFINITY
                } else {
                    2.0 * cov[p * nz + p].max(0.0).sqrt()
                }
            })
            .collect();
        Some((cov, half))
    }

    /// For each state, the undetermined entries of `η` its estimate depended on at some
    /// sample so far (0-based, increasing).
    pub fn undetermined_dependence(&self) -> Vec<Vec<usize>> {
        (0..self.n)
            .map(|i| (0..self.m).filter(|&k| self.dep[i * self.m + k]).collect())
            .collect()
    }
}

fn quad(a: &[f64], c: &[f64], m: usize) -> f64 {
    let mut acc = 0.0;
    for k in 0..m {
        for l in 0..m {
            acc += a[k] * c[k * m + l] * a[l];
        }
    }
    acc
}

/// The name of entry `k` of `G` for a person: `theta3`, or the product it is
/// (`theta1*theta2`).
pub fn g_entry_name(d: &Design, k: usize) -> String {
    let reg = &d.regression;
    reg.g
        .get(k)
        .map_or_else(|| format!("G{}", k + 1), |e| e.to_text(&reg.symbols))
}

/// What the log does not determine, in words: for each state whose estimate depends on an
/// undetermined entry of `η` ("x3 is not determined by this log: it needs theta3, which no
/// sample excites"), then each undetermined entry no state depends on.
pub fn undetermined_statements(
    d: &Design,
    fit: &BatchFit,
    dependence: &[Vec<usize>],
) -> Vec<String> {
    let m = &d.model;
    let mut out = Vec::new();
    let mut used = vec![false; fit.eta.len()];
    for (i, deps) in dependence.iter().enumerate() {
        if deps.is_empty() {
            continue;
        }
        let names: Vec<String> = deps.iter().map(|&k| g_entry_name(d, k)).collect();
        for &k in deps {
            used[k] = true;
        }
        let verb = if names.len() == 1 {
            "which no sample excites"
        } else {
            "which the samples do not excite (not all of them, or not independently)"
        };
        out.push(format!(
            "{} is not determined by this log: it needs {}, {verb}",
            m.name_of(m.states[i]),
            names.join(", ")
        ));
    }
    for &k in &fit.undetermined {
        if !used[k] {
            out.push(format!(
                "{} is not determined by this log (no sample excites it); no delivered state depends on it",
                g_entry_name(d, k)
            ));
        }
    }
    out
}

/// The samples of a fit's pass and the GPEBO state after each, in a temporary file (removed
/// when dropped; on Linux it has no name at all), so that the reconstruction needs neither a
/// second read of the log nor a second integration. Process memory stays one buffer
/// (64 KiB) whatever the log's length; the file takes `8 (1 + n_u + n_y + dim)` bytes per
/// row (maglev: 104 B, 104 MB for 10⁶ rows). Past `limit` bytes, or at a failed write, the
/// spill is abandoned (the caller then reads the log again).
#[derive(Debug)]
pub struct Spill {
    w: Option<std::io::BufWriter<std::fs::File>>,
    rec: Vec<f64>,
    bytes: u64,
    limit: u64,
    rows: u64,
}

/// Default size limit of a [`Spill`]: 2 GiB (2·10⁷ maglev rows).
pub const SPILL_LIMIT: u64 = 2 << 30;

impl Spill {
    /// A spill in the system's temporary folder for samples of `n_u` inputs, `n_y` outputs
    /// and a GPEBO state of `dim` entries, abandoned past `limit` bytes.
    ///
    /// # Errors
    ///
    /// The temporary file could not be created.
    pub fn new(n_u: usize, n_y: usize, dim: usize, limit: u64) -> std::io::Result<Spill> {
        let f = tempfile::tempfile()?;
        Ok(Spill {
            w: Some(std::io::BufWriter::with_capacity(1 << 16, f)),
            rec: vec![0.0; 1 + n_u + n_y + dim],
            bytes: 0,
            limit,
            rows: 0,
        })
    }

    /// The spill for the GPEBO of `d` started at `xi0`: see [`Spill::new`].
    ///
    /// # Errors
    ///
    /// As [`Spill::new`].
    pub fn for_design(d: &Design, xi0: &[f64], limit: u64) -> Result<Spill, OfflineError> {
        let g = Gpebo::new(
            d,
            &EstimatorConfig::Fixed(vec![0.0; d.regression.g.len()]),
            xi0,
        )?;
        let dim = g.state_dim();
        Spill::new(d.model.inputs.len(), d.model.outputs.len(), dim, limit)
            .map_err(|e| OfflineError::NotSupported(format!("cannot create a temporary file: {e}")))
    }

    fn push(&mut self, t: f64, u: &[f64], y: &[f64], s: &[f64]) {
        let Some(w) = self.w.as_mut() else {
            return;
        };
        let n = self.rec.len();
        if 1 + u.len() + y.len() + s.len() != n || self.bytes + 8 * n as u64 > self.limit {
            self.w = None;
            return;
        }
        self.rec[0] = t;
        let (a, rest) = self.rec[1..].split_at_mut(u.len());
        a.copy_from_slice(u);
        let (b, c) = rest.split_at_mut(y.len());
        b.copy_from_slice(y);
        c.copy_from_slice(s);
        let mut buf = [0u8; 8];
        for v in &self.rec {
            buf.copy_from_slice(&v.to_le_bytes());
            if std::io::Write::write_all(w, &buf).is_err() {
                self.w = None;
                return;
            }
        }
        self.bytes += 8 * n as u64;
        self.rows += 1;
    }

    /// Whether the spill was given up (too large, or a write failed).
    pub fn abandoned(&self) -> bool {
        self.w.is_none()
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The spill to read back from its start; `None` if it was abandoned or cannot be
    /// reread (then read the log again).
    pub fn into_reader(self) -> Option<SpillReader> {
        use std::io::Seek;
        let w = self.w?;
        let mut f = w.into_inner().ok()?;
        f.rewind().ok()?;
        Some(SpillReader {
            r: std::io::BufReader::with_capacity(1 << 16, f),
            rec: self.rec,
            rows: self.rows,
        })
    }
}

/// Reads back a [`Spill`], row by row.
#[derive(Debug)]
pub struct SpillReader {
    r: std::io::BufReader<std::fs::File>,
    rec: Vec<f64>,
    rows: u64,
}

impl SpillReader {
    /// The next row: its time, and `u`, `y`, the GPEBO state `s` filled in; `Ok(None)` at the
    /// end.
    ///
    /// # Errors
    ///
    /// A failed read or a truncated file.
    pub fn next_row(
        &mut self,
        u: &mut [f64],
        y: &mut [f64],
        s: &mut [f64],
    ) -> std::io::Result<Option<f64>> {
        use std::io::Read;
        if self.rows == 0 {
            return Ok(None);
        }
        let mut buf = [0u8; 8];
        for v in &mut self.rec {
            self.r.read_exact(&mut buf)?;
            *v = f64::from_le_bytes(buf);
        }
        self.rows -= 1;
        let (nu, ny) = (u.len(), y.len());
        u.copy_from_slice(&self.rec[1..1 + nu]);
        y.copy_from_slice(&self.rec[1 + nu..1 + nu + ny]);
        s.copy_from_slice(&self.rec[1 + nu + ny..]);
        Ok(Some(self.rec[0]))
    }
}

/// The outcome of [`gauss_newton`].
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct GaussNewton {
    /// `θ̂` (length `n_z`; entries that `G` does not contain stay as they started).
    pub theta: Vec<f64>,
    /// The entries of `θ` that `G` contains (the unknowns of the refinement), increasing.
    pub params: Vec<usize>,
    /// The fit of the linearised problem at `θ̂`, in the coordinates of `params`: its
    /// `cov` is `cov(θ̂)`, its `undetermined` the entries of `params` the log does not
    /// determine, its `rss` is `S(θ̂)`.
    pub fit: BatchFit,
    /// `J_G = ∂G/∂θ` at `θ̂`, row-major `m × params.len()`.
    pub jacobian: Vec<f64>,
    /// `S(θ)` at the start (the over-parameterised `θ`).
    pub rss_start: f64,
    /// `S(θ̂)`.
    pub rss: f64,
    /// Steps taken.
    pub iterations: usize,
    /// Whether the last step was below the tolerance (otherwise the iteration stopped at
    /// its cap, or where no step along the Gauss–Newton direction decreased `S`).
    pub converged: bool,
}

/// `G(θ)` and `∂G/∂θ` of a design, numerically.
struct GMap {
    g: Vec<crate::expr::Expr>,
    /// `∂G_m/∂θ_j` (total: through `z_j(0) = ξ_j(0) − θ_j` too), for `j` in `params`.
    dg: Vec<Vec<crate::expr::Expr>>,
    params: Vec<usize>,
    values: Vec<f64>,
    theta_syms: Vec<usize>,
    initial: Vec<Option<usize>>,
    xi0: Vec<f64>,
}

impl GMap {
    fn new(d: &Design, xi0: &[f64]) -> Result<GMap, OfflineError> {
        let reg = &d.regression;
        let nz = reg.theta.len();
        let syms = crate::observer::RuntimeSymbols::of(d);
        let mut values = vec![f64::NAN; syms.table.len().max(reg.symbols.len())];
        let pv = d.model.parameter_values();
        for (sym, _) in &d.model.parameters {
            values[sym.index()] = pv.get(sym.index()).copied().unwrap_or(f64::NAN);
        }
        for (sym, v) in reg.xi0.iter().zip(xi0) {
            values[sym.index()] = *v;
        }
        let bad = |e: crate::expr::SymError| {
            OfflineError::NotSupported(format!("Gauss–Newton: ∂G/∂θ: {e}"))
        };
        let mut params = Vec::new();
        let mut dg = Vec::new();
        for j in 0..nz {
            let mut col = Vec::with_capacity(reg.g.len());
            let mut any = false;
            for g in &reg.g {
                let mut e = g.diff(reg.theta[j]).map_err(bad)?;
                if let Some(c) = reg.initial[j] {
                    let dc = g.diff(c).map_err(bad)?;
                    e = e.sub(&dc);
                }
                any |= !e.is_zero();
                col.push(e);
            }
            if any {
                params.push(j);
                dg.push(col);
            }
        }
        Ok(GMap {
            g: reg.g.clone(),
            dg,
            params,
            values,
            theta_syms: reg.theta.iter().map(|s| s.index()).collect(),
            initial: reg.initial.iter().map(|c| c.map(|c| c.index())).collect(),
            xi0: xi0.to_vec(),
        })
    }

    fn load(&mut self, theta: &[f64]) {
        for (j, &sym) in self.theta_syms.iter().enumerate() {
            self.values[sym] = theta[j];
            if let Some(c) = self.initial[j] {
                self.values[c] = self.xi0[j] - theta[j];
            }
        }
    }

    fn g(&mut self, theta: &[f64], out: &mut [f64]) {
        self.load(theta);
        for (o, e) in out.iter_mut().zip(&self.g) {
            *o = e.eval(&self.values);
        }
    }

    /// Row-major `m × params.len()`.
    fn jacobian(&mut self, theta: &[f64], out: &mut [f64]) {
        self.load(theta);
        let q = self.params.len();
        for (k, col) in self.dg.iter().enumerate() {
            for (mi, e) in col.iter().enumerate() {
                out[mi * q + k] = e.eval(&self.values);
            }
        }
    }
}

/// Gauss–Newton on `θ` itself for a separable regression `Y = ψ G(θ)`, from `theta0` (the
/// over-parameterised fit's `θ`, as the runtime maps `η̂`), on the sums of pass 1 (see the
/// module documentation): no further pass over the log. Each step solves the linearised
/// problem with the same solver as the fit (equilibration, excited subspace, the threshold of
/// `cfg.options`) and is halved until `S` does not increase.
///
/// # Errors
///
/// [`OfflineError::NotSupported`] for a design whose regression is not separable or whose
/// `G` cannot be differentiated; [`OfflineError::Batch`] if a linearised problem cannot be
/// solved.
pub fn gauss_newton(
    d: &Design,
    xi0: &[f64],
    cfg: &BatchConfig,
    f: &Fit,
    theta0: &[f64],
) -> Result<GaussNewton, OfflineError> {
    if d.regression.kind != Kind::Separable {
        return Err(OfflineError::NotSupported(
            "Gauss–Newton refines θ of a separable regression only".into(),
        ));
    }
    let ne = &f.normal_equations;
    let m = ne.dim();
    let mut a = vec![0.0; m * m];
    ne.information(&mut a);
    let eta_ls = &f.fit.eta;
    let rss_min = f.fit.rss;
    let mut map = GMap::new(d, xi0)?;
    let q = map.params.len();
    if q == 0 {
        return Err(OfflineError::NotSupported(
            "Gauss–Newton: G does not depend on θ".into(),
        ));
    }
    let (mut g, mut r, mut ar) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
    let mut jac = vec![0.0; m * q];
    // S(θ) = RSS(η̂) + (G − η̂)ᵀ A (G − η̂): no cancellation of large sums.
    let s_of = |map: &mut GMap, th: &[f64], g: &mut [f64]| -> f64 {
        map.g(th, g);
        let mut acc = 0.0;
        for i in 0..m {
            let di = g[i] - eta_ls[i];
            let mut row = 0.0;
            for k in 0..m {
                row += a[i * m + k] * (g[k] - eta_ls[k]);
            }
            acc += di * row;
        }
        rss_min + acc.max(0.0)
    };
    let mut theta = theta0.to_vec();
    let rss_start = s_of(&mut map, &theta, &mut g);
    let mut s = rss_start;
    let (mut iterations, mut converged) = (0, false);
    let mut trial = theta.clone();
    // The linearised problem at θ: A' = JᵀAJ, b' = Jᵀ A (η̂ − G) (= Jᵀ(b − A G)).
    let linearised = |map: &mut GMap,
                      th: &[f64],
                      s: f64,
                      g: &mut [f64],
                      r: &mut [f64],
                      ar: &mut [f64],
                      jac: &mut [f64]|
     -> Result<BatchFit, OfflineError> {
        map.g(th, g);
        map.jacobian(th, jac);
        for i in 0..m {
            r[i] = eta_ls[i] - g[i];
        }
        for i in 0..m {
            ar[i] = (0..m).map(|k| a[i * m + k] * r[k]).sum();
        }
        let mut aq = vec![0.0; q * q];
        let mut bq = vec![0.0; q];
        let mut aj = vec![0.0; m * q];
        for i in 0..m {
            for l in 0..q {
                aj[i * q + l] = (0..m).map(|k| a[i * m + k] * jac[k * q + l]).sum();
            }
        }
        for k in 0..q {
            for l in 0..q {
                aq[k * q + l] = (0..m).map(|i| jac[i * q + k] * aj[i * q + l]).sum();
            }
            bq[k] = (0..m).map(|i| jac[i * q + k] * ar[i]).sum();
        }
        let lin =
            NormalEquations::from_sums(&aq, &bq, s, ne.equations(), ne.samples(), ne.weight_sum());
        Ok(lin.solve_with(&cfg.options)?)
    };
    for _ in 0..50 {
        let step = linearised(&mut map, &theta, s, &mut g, &mut r, &mut ar, &mut jac)?;
        let mut h = 1.0;
        let mut accepted = false;
        for _ in 0..30 {
            for (k, &j) in map.params.iter().enumerate() {
                trial[j] = theta[j] + h * step.eta[k];
            }
            let st = s_of(&mut map, &trial, &mut g);
            if st <= s {
                accepted = true;
                s = st;
                break;
            }
            h *= 0.5;
        }
        if !accepted {
            // No decrease along the direction: θ is at the minimum to rounding.
            converged = true;
            break;
        }
        iterations += 1;
        let small = map.params.iter().enumerate().all(|(k, &j)| {
            (h * step.eta[k]).abs() <= 1e-12 * theta[j].abs().max(trial[j].abs()).max(1e-300)
                || h * step.eta[k] == 0.0
        });
        theta.copy_from_slice(&trial);
        if small {
            converged = true;
            break;
        }
    }
    let mut fit = linearised(&mut map, &theta, s, &mut g, &mut r, &mut ar, &mut jac)?;
    // The linearised problem's own RSS at its step is S minus a rounding-level decrease:
    // report S(θ̂) itself.
    fit.rss = s;
    Ok(GaussNewton {
        theta,
        params: map.params.clone(),
        fit,
        jacobian: jac,
        rss_start,
        rss: s,
        iterations,
        converged,
    })
}

impl GaussNewton {
    /// The refined `θ̂` as a fit of `η`: `η = G(θ̂)`, `cov(η) = J_G cov(θ̂) J_Gᵀ`, and the
    /// entries of `η` that depend on an undetermined entry of `θ` as undetermined; the rest
    /// (residual, condition, unexcited directions of `η`) from the over-parameterised fit
    /// `ls`. A [`Reconstructor`] built from it delivers this `θ̂` (the runtime's map from
    /// `η` inverts `G` on its image) and bands from `cov(θ̂)`.
    pub fn as_fit(&self, d: &Design, xi0: &[f64], ls: &BatchFit) -> BatchFit {
        let m = ls.eta.len();
        let q = self.params.len();
        let mut out = ls.clone();
        if let Ok(mut map) = GMap::new(d, xi0) {
            map.g(&self.theta, &mut out.eta);
        }
        let j = &self.jacobian;
        let und_theta: Vec<bool> = (0..q).map(|k| self.fit.undetermined.contains(&k)).collect();
        out.undetermined = (0..m)
            .filter(|&i| (0..q).any(|k| und_theta[k] && j[i * q + k] != 0.0))
            .collect();
        out.cov = self.fit.cov.as_ref().map(|c| {
            let mut cov = vec![0.0; m * m];
            for i in 0..m {
                for l in 0..m {
                    let mut acc = 0.0;
                    for k in 0..q {
                        for r in 0..q {
                            acc += j[i * q + k] * c[k * q + r] * j[l * q + r];
                        }
                    }
                    cov[i * m + l] = acc;
                }
            }
            cov
        });
        out.half_width = out.cov.as_ref().map(|c| {
            (0..m)
                .map(|i| {
                    if out.undetermined.contains(&i) {
                        f64::INFINITY
                    } else {
                        2.0 * c[i * m + i].max(0.0).sqrt()
                    }
                })
                .collect()
        });
        out.sigma2 = self.fit.sigma2;
        out.dof = self.fit.dof;
        out.rss = self.rss;
        out
    }
}

/// `θ̂` from a fixed `η`, as the runtime maps it (the θ entries of `G`, the initial values,
/// the entries recovered from products; 0 for entries the regression does not estimate).
///
/// # Errors
///
/// [`OfflineError::Observer`] for a bad `ξ(0)` or an `η` of the wrong length.
pub fn theta_of_eta(d: &Design, xi0: &[f64], eta: &[f64]) -> Result<Vec<f64>, OfflineError> {
    let mut g = Gpebo::new(d, &EstimatorConfig::Fixed(eta.to_vec()), xi0)?;
    let mut s = vec![0.0; g.state_dim()];
    g.init(&mut s);
    let (u, y) = (
        vec![0.0; d.model.inputs.len()],
        vec![0.0; d.model.outputs.len()],
    );
    g.estimate_at_eta(0.0, &u, &y, &s, eta);
    Ok(g.theta_hat().to_vec())
}
