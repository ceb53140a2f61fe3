//! An observer fed sample by sample, as on a live rig or from a log: between two samples the
//! measured `u`, `y` are held (or interpolated) and the observer's state is integrated with a
//! fixed-step method; every update is allocation-free.

use super::{Gpebo, ObserverError, StateObserver};
use crate::design::Design;
use crate::estimation::EstimatorConfig;

/// How the measured signals are taken between two samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Hold {
    /// The value of the earlier sample, up to the next (what a sampled rig does). Default.
    #[default]
    ZeroOrder,
    /// Linear interpolation between the two samples (the update then needs the later sample,
    /// which it has: it integrates up to it).
    Linear,
}

/// The fixed-step method of an update.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepMethod {
    /// Classical Runge–Kutta of order 4. Default.
    #[default]
    Rk4,
    /// Explicit Euler (one evaluation per step; what the simplest embedded loop does).
    Euler,
}

/// How an [`Observer`] integrates between samples.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub struct OnlineConfig {
    /// The method (default RK4).
    pub method: StepMethod,
    /// The hold between samples (default zero-order).
    pub hold: Hold,
    /// The longest step: an interval between samples longer than this is split into equal
    /// steps. `None` (default): one step per interval, what a real-time loop at the sample
    /// rate does.
    pub max_step: Option<f64>,
}

impl OnlineConfig {
    /// With `method`.
    pub fn method(mut self, method: StepMethod) -> Self {
        self.method = method;
        self
    }

    /// With `hold`.
    pub fn hold(mut self, hold: Hold) -> Self {
        self.hold = hold;
        self
    }

    /// With a longest step (`None`: one step per interval).
    pub fn max_step(mut self, h: Option<f64>) -> Self {
        self.max_step = h;
        self
    }
}

/// Why an update was refused or failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UpdateError {
    /// `u` or `y` has the wrong length.
    #[error("{what} has {got} entries, expected {expected}")]
    Length {
        /// `"u"` or `"y"`.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The model's.
        expected: usize,
    },
    /// A measurement is NaN or infinite.
    #[error("{what}{index} is {value} at t = {t}")]
    BadSample {
        /// `"u"` or `"y"`.
        what: &'static str,
        /// 1-based entry.
        index: usize,
        /// The value.
        value: f64,
        /// The time of the sample.
        t: f64,
    },
    /// The time does not advance.
    #[error("time does not advance: t = {t} after t = {last}")]
    Time {
        /// The sample's time.
        t: f64,
        /// The last time.
        last: f64,
    },
    /// The observer's state became NaN or infinite.
    #[error("{signal} became {value} between t = {from} and t = {t}")]
    NonFinite {
        /// Which entry, for a person.
        signal: String,
        /// Its value.
        value: f64,
        /// Start of the interval.
        from: f64,
        /// The sample's time.
        t: f64,
    },
}

/// A resumable snapshot of an [`Observer`] (serde: write it as JSON, read it back, and
/// [`Observer::resume`] continues bit for bit).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Checkpoint {
    /// The observer's name (a checkpoint only resumes the same kind).
    pub observer: String,
    /// Time of the last sample (`None` before the first).
    pub t: Option<f64>,
    /// The observer's state.
    pub state: Vec<f64>,
    /// The last sample's `u` and `y`.
    pub u: Vec<f64>,
    /// See `u`.
    pub y: Vec<f64>,
    /// What the observer keeps outside its state, as it was before the estimates at `t`
    /// (the last value of each unwrapped angle, a warm-started solver's basis).
    pub memory: Vec<f64>,
}

/// An observer driven by samples: `update(t, u, y)` advances it to `t` and takes in the
/// sample; `x_hat()` is then the estimate at `t`.
///
/// ```
/// use gpebo::{design, EstimatorConfig, Model, Observer, Options};
///
/// // A pendulum with measured angle; the velocity is estimated.
/// let model = Model::from_toml_str(r#"
///     name = "pendulum"
///     states = ["x1", "x2"]
///     outputs = ["y"]
///     [dynamics]
///     x1 = "x2"
///     x2 = "-sin(x1)"
///     [output]
///     y = "x1"
/// "#, "pendulum.toml")?;
/// let design = design(&model, &Options::default())?;
/// let m = design.regression.g.len();
/// let mut obs = Observer::new(&design, &EstimatorConfig::finite_time(m))?;
/// for k in 0..=2000 {
///     let t = k as f64 * 1e-3;
///     let y = [0.5 * (t).cos()]; // a logged angle
///     obs.update(t, &[], &y)?;
/// }
/// assert_eq!(obs.x_hat().len(), 2);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Observer {
    inner: Box<dyn StateObserver>,
    cfg: OnlineConfig,
    t: Option<f64>,
    s: Vec<f64>,
    u: Vec<f64>,
    y: Vec<f64>,
    u_next: Vec<f64>,
    y_next: Vec<f64>,
    /// [`StateObserver::prepares`] of `inner`, asked once.
    prepares: bool,
    u_at: Vec<f64>,
    y_at: Vec<f64>,
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
    memory: Vec<f64>,
}

impl std::fmt::Debug for Observer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Observer")
            .field("observer", &self.inner.name())
            .field("config", &self.cfg)
            .field("t", &self.t)
            .field("state_dim", &self.s.len())
            .finish_non_exhaustive()
    }
}

impl Observer {
    /// The GPEBO of `design` with `estimator`, `ξ(0) = 0`, the model's parameter values and
    /// the default [`OnlineConfig`] (RK4, zero-order hold, one step per sample interval).
    ///
    /// # Errors
    ///
    /// As [`Gpebo::new`].
    pub fn new(design: &Design, estimator: &EstimatorConfig) -> Result<Observer, ObserverError> {
        let xi0 = vec![0.0; design.immersion.nz()];
        Self::with_xi0(design, estimator, &xi0)
    }

    /// As [`Observer::new`] with `ξ(0) = xi0`.
    ///
    /// # Errors
    ///
    /// As [`Gpebo::new`].
    pub fn with_xi0(
        design: &Design,
        estimator: &EstimatorConfig,
        xi0: &[f64],
    ) -> Result<Observer, ObserverError> {
        let g = Gpebo::new(design, estimator, xi0)?;
        Ok(Self::from_observer(
            Box::new(g),
            design.model.inputs.len(),
            design.model.outputs.len(),
            OnlineConfig::default(),
        ))
    }

    /// Any [`StateObserver`] with `n_u` inputs and `n_y` outputs, integrated as `cfg` says.
    pub fn from_observer(
        mut inner: Box<dyn StateObserver>,
        n_u: usize,
        n_y: usize,
        cfg: OnlineConfig,
    ) -> Observer {
        let dim = inner.state_dim();
        let mut s = vec![0.0; dim];
        inner.init(&mut s);
        let mut memory = Vec::new();
        inner.memory(&mut memory);
        Observer {
            prepares: inner.prepares(),
            inner,
            cfg,
            t: None,
            s,
            u: vec![0.0; n_u],
            y: vec![0.0; n_y],
            u_next: vec![0.0; n_u],
            y_next: vec![0.0; n_y],
            u_at: vec![0.0; n_u],
            y_at: vec![0.0; n_y],
            k: std::array::from_fn(|_| vec![0.0; dim]),
            tmp: vec![0.0; dim],
            memory,
        }
    }

    /// With integration settings `cfg`.
    pub fn with_config(mut self, cfg: OnlineConfig) -> Observer {
        self.cfg = cfg;
        self
    }

    /// Takes in the sample `(t, u, y)`: integrates from the last sample's time to `t` (the
    /// signals held or interpolated as [`OnlineConfig::hold`] says), applies the observer's
    /// update at a measurement, and computes the estimates at `t`. The first sample only
    /// sets the time and the estimates.
    ///
    /// # Errors
    ///
    /// [`UpdateError`]: a wrong length, a non-finite sample, a time that does not advance
    /// (nothing changes then), or a state that became non-finite (the observer is then left
    /// at the failed state; [`Observer::resume`] a checkpoint to go on).
    pub fn update(&mut self, t: f64, u: &[f64], y: &[f64]) -> Result<(), UpdateError> {
        check("u", u, self.u.len(), t)?;
        check("y", y, self.y.len(), t)?;
        if !t.is_finite() {
            return Err(UpdateError::Time {
                t,
                last: self.t.unwrap_or(f64::NAN),
            });
        }
        if let Some(t0) = self.t {
            if t <= t0 {
                return Err(UpdateError::Time { t, last: t0 });
            }
            // Only an interpolating hold reads the next sample inside the interval.
            if self.cfg.hold == Hold::Linear {
                self.u_next.copy_from_slice(u);
                self.y_next.copy_from_slice(y);
            }
            let steps = match self.cfg.max_step {
                Some(h) if h > 0.0 && h.is_finite() => ((t - t0) / h).ceil().max(1.0) as usize,
                _ => 1,
            };
            let h = (t - t0) / steps as f64;
            for k in 0..steps {
                let a = t0 + k as f64 * h;
                match self.cfg.method {
                    StepMethod::Rk4 => self.rk4(t0, t, a, h),
                    StepMethod::Euler => self.euler(t0, t, a, h),
                }
            }
            if let Some((i, v)) = first_non_finite(&self.s) {
                return Err(UpdateError::NonFinite {
                    signal: self.inner.entry_name(i),
                    value: v,
                    from: t0,
                    t,
                });
            }
        }
        self.u.copy_from_slice(u);
        self.y.copy_from_slice(y);
        if self.inner.updates_at_samples() {
            self.inner.at_sample(t, &self.u, &self.y, &mut self.s);
            if let Some((i, v)) = first_non_finite(&self.s) {
                return Err(UpdateError::NonFinite {
                    signal: self.inner.entry_name(i),
                    value: v,
                    from: self.t.unwrap_or(t),
                    t,
                });
            }
        }
        // What the estimates at t start from: a checkpoint keeps it, so that a resumed run
        // computes these estimates, and all after them, exactly (a warm-started solver).
        self.memory.clear();
        self.inner.memory(&mut self.memory);
        self.inner.estimate(t, &self.u, &self.y, &self.s);
        self.t = Some(t);
        Ok(())
    }

    /// The signals at time `a` of the interval `[t0, t1]`, into `u_at`, `y_at`.
    fn signals_at(&mut self, t0: f64, t1: f64, a: f64) {
        match self.cfg.hold {
            Hold::ZeroOrder => {
                self.u_at.copy_from_slice(&self.u);
                self.y_at.copy_from_slice(&self.y);
            }
            Hold::Linear => {
                let w = ((a - t0) / (t1 - t0)).clamp(0.0, 1.0);
                for (o, (p, q)) in self.u_at.iter_mut().zip(self.u.iter().zip(&self.u_next)) {
                    *o = p + w * (q - p);
                }
                for (o, (p, q)) in self.y_at.iter_mut().zip(self.y.iter().zip(&self.y_next)) {
                    *o = p + w * (q - p);
                }
            }
        }
    }

    /// `k_i = f(a, s + c·k_{i−1})` into `self.k[i]`.
    fn stage(&mut self, t0: f64, t1: f64, a: f64, from: Option<(usize, f64)>, i: usize) {
        // A zero-order hold reads the last sample's signals where they are.
        let (u, y) = match self.cfg.hold {
            Hold::ZeroOrder => (&self.u, &self.y),
            Hold::Linear => {
                self.signals_at(t0, t1, a);
                (&self.u_at, &self.y_at)
            }
        };
        let (k, rest) = self.k.split_at_mut(i);
        let out = &mut rest[0];
        let s: &[f64] = match from {
            None => &self.s,
            Some((j, c)) => {
                // Indexed over slices of one length, so that the loop is vectorised.
                let m = self.s.len();
                let (x, s, kj) = (&mut self.tmp[..m], &self.s[..m], &k[j][..m]);
                for i in 0..m {
                    x[i] = s[i] + c * kj[i];
                }
                &self.tmp
            }
        };
        // No controller reads the estimates of an inner stage: only what the flow needs.
        if self.prepares {
            self.inner.prepare(a, u, y, s);
        }
        self.inner.derivative(a, u, y, s, out);
    }

    fn rk4(&mut self, t0: f64, t1: f64, a: f64, h: f64) {
        self.stage(t0, t1, a, None, 0);
        self.stage(t0, t1, a + 0.5 * h, Some((0, 0.5 * h)), 1);
        self.stage(t0, t1, a + 0.5 * h, Some((1, 0.5 * h)), 2);
        self.stage(t0, t1, a + h, Some((2, h)), 3);
        let [k1, k2, k3, k4] = &self.k;
        let m = self.s.len();
        let (s, k1, k2, k3, k4) = (&mut self.s[..m], &k1[..m], &k2[..m], &k3[..m], &k4[..m]);
        for i in 0..m {
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }

    fn euler(&mut self, t0: f64, t1: f64, a: f64, h: f64) {
        self.stage(t0, t1, a, None, 0);
        for (s, k) in self.s.iter_mut().zip(&self.k[0]) {
            *s += h * k;
        }
    }

    /// The estimate of the state at the last sample.
    pub fn x_hat(&self) -> &[f64] {
        self.inner.x_hat()
    }

    /// The estimate of the observer's parameters (the GPEBO's `θ̂`).
    pub fn theta_hat(&self) -> &[f64] {
        self.inner.parameters()
    }

    /// The time of the last sample.
    pub fn time(&self) -> Option<f64> {
        self.t
    }

    /// The observer's state.
    pub fn state(&self) -> &[f64] {
        &self.s
    }

    /// The observer being driven.
    pub fn inner(&mut self) -> &mut dyn StateObserver {
        self.inner.as_mut()
    }

    /// A snapshot to resume from.
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            observer: self.inner.name().to_string(),
            t: self.t,
            state: self.s.clone(),
            u: self.u.clone(),
            y: self.y.clone(),
            memory: self.memory.clone(),
        }
    }

    /// Continues from `c` (taken from an observer built the same way).
    ///
    /// # Errors
    ///
    /// [`UpdateError::Length`] when `c` does not fit this observer.
    pub fn resume(&mut self, c: &Checkpoint) -> Result<(), UpdateError> {
        let fits = |what, got: usize, expected: usize| {
            if got == expected {
                Ok(())
            } else {
                Err(UpdateError::Length {
                    what,
                    got,
                    expected,
                })
            }
        };
        fits("the checkpoint's state", c.state.len(), self.s.len())?;
        fits("the checkpoint's u", c.u.len(), self.u.len())?;
        fits("the checkpoint's y", c.y.len(), self.y.len())?;
        fits("the checkpoint's memory", c.memory.len(), self.memory.len())?;
        self.s.copy_from_slice(&c.state);
        self.u.copy_from_slice(&c.u);
        self.y.copy_from_slice(&c.y);
        self.t = c.t;
        self.memory.copy_from_slice(&c.memory);
        self.inner.set_memory(&c.memory);
        if let Some(t) = self.t {
            // The estimates at the last sample, from the memory they were computed from.
            self.inner.estimate(t, &self.u, &self.y, &self.s);
        }
        Ok(())
    }
}

fn check(what: &'static str, v: &[f64], n: usize, t: f64) -> Result<(), UpdateError> {
    if v.len() != n {
        return Err(UpdateError::Length {
            what,
            got: v.len(),
            expected: n,
        });
    }
    if let Some((i, x)) = first_non_finite(v) {
        return Err(UpdateError::BadSample {
            what,
            index: i + 1,
            value: x,
            t,
        });
    }
    Ok(())
}

/// The first entry of `v` that is NaN or infinite, with its index. The common case (none)
/// is one pass without an early exit, which the compiler vectorises; only a failure
/// searches.
fn first_non_finite(v: &[f64]) -> Option<(usize, f64)> {
    let any = v.iter().fold(false, |any, x| any | !x.is_finite());
    if !any {
        return None;
    }
    v.iter().copied().enumerate().find(|(_, x)| !x.is_finite())
}
