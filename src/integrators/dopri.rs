//! Adaptive Dormand–Prince 5(4) with FSAL and a PI step-size controller.

use super::{
    check_interval, ensure_len, first_non_finite, IntegrationError, Integrator,
    IntegratorConfigError, OdeSystem, StepStats,
};

// Butcher tableau of Dormand & Prince (1980), as in Hairer–Nørsett–Wanner,
// "Solving ODEs I", Table 5.2.
const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
// Row 7 equals the 5th-order weights (that is what makes FSAL possible).
const A71: f64 = 35.0 / 384.0;
const A73: f64 = 500.0 / 1113.0;
const A74: f64 = 125.0 / 192.0;
const A75: f64 = -2187.0 / 6784.0;
const A76: f64 = 11.0 / 84.0;
// Differences between 5th- and 4th-order weights: the local error estimate.
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;

// Controller constants (Hairer's DOPRI5 defaults).
const SAFETY: f64 = 0.9;
/// Largest allowed shrink per step: h_new >= FAC_MIN * h.
const FAC_MIN: f64 = 0.2;
/// Largest allowed growth per step: h_new <= FAC_MAX * h.
const FAC_MAX: f64 = 10.0;
/// PI (Lund-stabilisation) exponent; 0 gives the classical controller.
const BETA: f64 = 0.04;

/// Default relative tolerance (also the scenario file's default `rtol`).
pub const DEFAULT_RTOL: f64 = 1e-8;
/// Default absolute tolerance (also the scenario file's default `atol`).
pub const DEFAULT_ATOL: f64 = 1e-10;

/// Settings of [`DormandPrince54`]. `Default` gives `rtol =` [`DEFAULT_RTOL`],
/// `atol =` [`DEFAULT_ATOL`], automatic initial step, default floor, no `h_max`,
/// `max_steps = 100_000`, no total bound, stiffness detection after 10 000 steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DormandPrince54Config {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Initial step; `None` uses Hairer's starting-step heuristic on the first `advance`.
    pub h_init: Option<f64>,
    /// Step-size floor; `None` means `1e-12 * max(1, |t|)`. A floor of at
    /// least `4 * f64::EPSILON * |t|` is always enforced, because below it
    /// `t + h == t` and the integration could not progress.
    pub h_min: Option<f64>,
    /// Largest step (use `f64::INFINITY` for no limit). The last step of an
    /// `advance` may exceed it by up to 1%, because a remainder of at most
    /// `1.01 h` is taken in one step rather than leaving a sliver step.
    pub h_max: f64,
    /// Maximal number of step attempts (accepted + rejected) in one `advance`.
    pub max_steps: u64,
    /// Maximal number of step attempts over the integrator's life (since `new` or
    /// [`DormandPrince54::reset`]): bounds the work of a whole run, not only of one call.
    pub max_total_steps: u64,
    /// Stiffness detection (Hairer's test): after this many accepted steps whose step size
    /// sits at the stability limit (`h·|λ| > 3.25`, with at most 5 other steps in between)
    /// the integration stops with [`IntegrationError::Stiff`]. `0` turns the test off.
    pub stiff_steps: u64,
}

impl Default for DormandPrince54Config {
    fn default() -> Self {
        Self {
            rtol: DEFAULT_RTOL,
            atol: DEFAULT_ATOL,
            h_init: None,
            h_min: None,
            h_max: f64::INFINITY,
            max_steps: 100_000,
            max_total_steps: u64::MAX,
            stiff_steps: 10_000,
        }
    }
}

/// Adaptive Dormand–Prince 5(4) integrator (local extrapolation, FSAL).
///
/// * Error norm: RMS of `err_i / (atol + rtol * max(|x_i|, |x_new_i|))`; a
///   step is accepted when the norm is `<= 1`.
/// * Controller: Hairer's PI controller (`safety = 0.9`, step ratio in
///   `[0.2, 10]`, no growth right after a rejection).
/// * The step size is carried over between `advance` calls, so sampling at
///   many output times does not restart the step-size selection. A step
///   that was shortened to hit `t_end` does not shrink the carried step.
/// * FSAL is used inside one `advance`. At the start of each `advance` the
///   first stage is re-evaluated (one extra `rhs` call per call), because the
///   caller may have changed the system in between (a zero-order-hold input,
///   an event reset of `x`), which a cached stage would silently ignore.
/// * A candidate step containing NaN/Inf is rejected and retried with a
///   five times smaller step (a too-large step can overflow where a smaller
///   one does not); if that drives the step below the floor, the result is
///   [`IntegrationError::NonFinite`] naming the first bad component,
///   otherwise a collapse gives [`IntegrationError::StepSizeCollapse`].
#[derive(Debug, Clone)]
pub struct DormandPrince54 {
    cfg: DormandPrince54Config,
    /// Step size carried to the next step / next `advance`; `None` before the first.
    h: Option<f64>,
    /// Previous accepted error norm, for the PI controller.
    facold: f64,
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    k5: Vec<f64>,
    k6: Vec<f64>,
    k7: Vec<f64>,
    y: Vec<f64>,
    y_new: Vec<f64>,
    /// Step attempts since `new`/`reset` (for `max_total_steps`).
    attempts_total: u64,
    /// `h·|λ|` estimate of the last attempt (Hairer's stiffness test).
    hlamb: f64,
    /// Accepted steps at the stability limit, and non-stiff ones since the last of them.
    stiff_count: u64,
    nonstiff_count: u64,
}

impl DormandPrince54 {
    /// New integrator with buffers preallocated for dimension `dim`
    /// (a different dimension at `advance` reallocates once).
    ///
    /// # Errors
    ///
    /// [`IntegratorConfigError`] if a tolerance or step setting is not finite
    /// and positive (`h_max` may be `+inf`), or `max_steps == 0`.
    pub fn new(dim: usize, cfg: DormandPrince54Config) -> Result<Self, IntegratorConfigError> {
        let pos = |name: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(IntegratorConfigError::NotPositive { name, value })
            }
        };
        pos("rtol", cfg.rtol)?;
        pos("atol", cfg.atol)?;
        if let Some(h) = cfg.h_init {
            pos("h_init", h)?;
        }
        if let Some(h) = cfg.h_min {
            pos("h_min", h)?;
        }
        if cfg.h_max.is_nan() || cfg.h_max <= 0.0 {
            // +inf is allowed and means "no limit".
            return Err(IntegratorConfigError::NotPositive {
                name: "h_max",
                value: cfg.h_max,
            });
        }
        if cfg.max_steps == 0 {
            return Err(IntegratorConfigError::ZeroMaxSteps);
        }
        let v = || vec![0.0; dim];
        Ok(Self {
            cfg,
            h: None,
            facold: 1e-4,
            k1: v(),
            k2: v(),
            k3: v(),
            k4: v(),
            k5: v(),
            k6: v(),
            k7: v(),
            y: v(),
            y_new: v(),
            attempts_total: 0,
            hlamb: 0.0,
            stiff_count: 0,
            nonstiff_count: 0,
        })
    }

    /// Shorthand for [`DormandPrince54::new`] with the given tolerances and
    /// defaults otherwise.
    ///
    /// # Errors
    ///
    /// As [`DormandPrince54::new`].
    pub fn with_tolerances(
        dim: usize,
        rtol: f64,
        atol: f64,
    ) -> Result<Self, IntegratorConfigError> {
        Self::new(
            dim,
            DormandPrince54Config {
                rtol,
                atol,
                ..Default::default()
            },
        )
    }

    /// The settings.
    pub fn config(&self) -> &DormandPrince54Config {
        &self.cfg
    }

    /// The step size the next step will try (`None` before the first `advance`).
    pub fn current_step(&self) -> Option<f64> {
        self.h
    }

    /// Forget the carried step size and controller history, e.g. before
    /// integrating an unrelated problem with the same instance.
    pub fn reset(&mut self) {
        self.h = None;
        self.facold = 1e-4;
        self.attempts_total = 0;
        self.stiff_count = 0;
        self.nonstiff_count = 0;
    }

    fn floor(&self, t: f64) -> f64 {
        let user = self.cfg.h_min.unwrap_or(1e-12 * t.abs().max(1.0));
        user.max(4.0 * f64::EPSILON * t.abs())
    }

    /// RMS of `e_i / (atol + rtol * max(|a_i|, |b_i|))`.
    fn norm(&self, e: &[f64], a: &[f64], b: &[f64]) -> f64 {
        let (rtol, atol) = (self.cfg.rtol, self.cfg.atol);
        let n = e.len().max(1) as f64;
        let sum: f64 = e
            .iter()
            .zip(a.iter().zip(b))
            .map(|(&ei, (&ai, &bi))| {
                let sk = atol + rtol * ai.abs().max(bi.abs());
                (ei / sk) * (ei / sk)
            })
            .sum();
        (sum / n).sqrt()
    }

    /// Hairer's starting step heuristic ("Solving ODEs I", II.4). Needs
    /// `k1 = f(t, x)`; uses `y`, `k2` as scratch and one `rhs` evaluation.
    // The stage kernels index up to eight buffers with the same `i`; indexed
    // loops keep them readable next to the Butcher tableau.
    #[allow(clippy::needless_range_loop)]
    fn initial_step<S: OdeSystem + ?Sized>(
        &mut self,
        sys: &mut S,
        t: f64,
        x: &[f64],
        stats: &mut StepStats,
    ) -> f64 {
        let d0 = self.norm(x, x, x);
        let d1 = self.norm(&self.k1, x, x);
        let mut h0 = if d0 < 1e-10 || d1 < 1e-10 {
            1e-6
        } else {
            0.01 * d0 / d1
        };
        h0 = h0.min(self.cfg.h_max);
        for i in 0..x.len() {
            self.y[i] = x[i] + h0 * self.k1[i];
        }
        sys.rhs(t + h0, &self.y, &mut self.k2);
        stats.rhs_evals += 1;
        for i in 0..x.len() {
            // Reuse y for f1 - f0 (y is no longer needed).
            self.y[i] = self.k2[i] - self.k1[i];
        }
        let d2 = self.norm(&self.y, x, x) / h0;
        let dmax = d1.max(d2);
        let h1 = if !dmax.is_finite() {
            // The probe blew up: start tiny and let the controller sort it out.
            h0 * 1e-3
        } else if dmax <= 1e-15 {
            (h0 * 1e-3).max(1e-6)
        } else {
            (0.01 / dmax).powf(1.0 / 5.0)
        };
        (100.0 * h0).min(h1).min(self.cfg.h_max)
    }

    /// One Dormand–Prince attempt of length `h` from `(t, x)` with
    /// `k1 = f(t, x)`. Leaves the candidate in `y_new`, `k7 = f(t+h, y_new)`,
    /// and the error estimate in `y`.
    // The stage kernels index up to eight buffers with the same `i`; indexed
    // loops keep them readable next to the Butcher tableau.
    #[allow(clippy::needless_range_loop)]
    fn attempt<S: OdeSystem + ?Sized>(&mut self, sys: &mut S, t: f64, h: f64, x: &[f64]) {
        let n = x.len();
        for i in 0..n {
            self.y[i] = x[i] + h * A21 * self.k1[i];
        }
        sys.rhs(t + C2 * h, &self.y, &mut self.k2);
        for i in 0..n {
            self.y[i] = x[i] + h * (A31 * self.k1[i] + A32 * self.k2[i]);
        }
        sys.rhs(t + C3 * h, &self.y, &mut self.k3);
        for i in 0..n {
            self.y[i] = x[i] + h * (A41 * self.k1[i] + A42 * self.k2[i] + A43 * self.k3[i]);
        }
        sys.rhs(t + C4 * h, &self.y, &mut self.k4);
        for i in 0..n {
            self.y[i] = x[i]
                + h * (A51 * self.k1[i] + A52 * self.k2[i] + A53 * self.k3[i] + A54 * self.k4[i]);
        }
        sys.rhs(t + C5 * h, &self.y, &mut self.k5);
        for i in 0..n {
            self.y[i] = x[i]
                + h * (A61 * self.k1[i]
                    + A62 * self.k2[i]
                    + A63 * self.k3[i]
                    + A64 * self.k4[i]
                    + A65 * self.k5[i]);
        }
        sys.rhs(t + h, &self.y, &mut self.k6);
        for i in 0..n {
            self.y_new[i] = x[i]
                + h * (A71 * self.k1[i]
                    + A73 * self.k3[i]
                    + A74 * self.k4[i]
                    + A75 * self.k5[i]
                    + A76 * self.k6[i]);
        }
        sys.rhs(t + h, &self.y_new, &mut self.k7);
        // Stiffness estimate: both k6 and k7 are slopes at t + h, at y (stage 6) and y_new.
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..n {
            num += (self.k7[i] - self.k6[i]) * (self.k7[i] - self.k6[i]);
            den += (self.y_new[i] - self.y[i]) * (self.y_new[i] - self.y[i]);
        }
        self.hlamb = if den > 0.0 {
            h * (num / den).sqrt()
        } else {
            0.0
        };
        for i in 0..n {
            self.y[i] = h
                * (E1 * self.k1[i]
                    + E3 * self.k3[i]
                    + E4 * self.k4[i]
                    + E5 * self.k5[i]
                    + E6 * self.k6[i]
                    + E7 * self.k7[i]);
        }
    }
}

impl Integrator for DormandPrince54 {
    fn advance<S: OdeSystem + ?Sized>(
        &mut self,
        sys: &mut S,
        t: f64,
        x: &mut [f64],
        t_end: f64,
        stats: &mut StepStats,
    ) -> Result<(), IntegrationError> {
        let n = sys.dim();
        assert_eq!(x.len(), n, "state length does not match OdeSystem::dim");
        if !check_interval(t, t_end)? {
            return Ok(());
        }
        for buf in [
            &mut self.k1,
            &mut self.k2,
            &mut self.k3,
            &mut self.k4,
            &mut self.k5,
            &mut self.k6,
            &mut self.k7,
            &mut self.y,
            &mut self.y_new,
        ] {
            ensure_len(buf, n);
        }

        sys.rhs(t, x, &mut self.k1);
        stats.rhs_evals += 1;
        let mut h = match self.h {
            Some(h) => h,
            None => match self.cfg.h_init {
                Some(h) => h,
                None => self.initial_step(sys, t, x, stats),
            },
        }
        .min(self.cfg.h_max);

        let expo1 = 0.2 - BETA * 0.75;
        let mut t = t;
        let mut attempts = 0u64;
        let mut just_rejected = false;
        loop {
            if attempts >= self.cfg.max_steps {
                self.h = Some(h);
                return Err(IntegrationError::TooManySteps {
                    t,
                    limit: self.cfg.max_steps,
                });
            }
            if self.attempts_total >= self.cfg.max_total_steps {
                self.h = Some(h);
                return Err(IntegrationError::TooManyTotalSteps {
                    t,
                    limit: self.cfg.max_total_steps,
                });
            }
            attempts += 1;
            self.attempts_total += 1;
            // Take the rest of the interval in one go if it is at most 1% longer
            // than h: avoids a sliver final step.
            let last = t + 1.01 * h >= t_end;
            let h_step = if last { t_end - t } else { h };
            let t_new = if last { t_end } else { t + h_step };

            self.attempt(sys, t, h_step, x);
            stats.rhs_evals += 6;

            let bad = first_non_finite(&self.y_new);
            let err = if bad.is_some() {
                f64::NAN
            } else {
                self.norm(&self.y, x, &self.y_new)
            };

            if !err.is_finite() {
                // Overflow/NaN: shrink hard and retry.
                stats.rejected += 1;
                just_rejected = true;
                h = h_step * FAC_MIN;
                if h < self.floor(t) {
                    self.h = Some(h);
                    return Err(match bad {
                        Some((index, value)) => IntegrationError::NonFinite {
                            index,
                            t: t_new,
                            value,
                        },
                        None => IntegrationError::StepSizeCollapse { t, h },
                    });
                }
                continue;
            }

            let fac11 = err.powf(expo1);
            // PI controller: fac = err^expo1 / errold^beta, then bounded.
            let fac = (fac11 / self.facold.powf(BETA) / SAFETY).clamp(1.0 / FAC_MAX, 1.0 / FAC_MIN);
            let mut h_new = h_step / fac;

            if err <= 1.0 {
                // Hairer's test: h·|λ| beyond the stability boundary (3.3 for DOPRI5) on
                // nearly every step means the step size is set by stability, not accuracy.
                if self.cfg.stiff_steps > 0 && self.hlamb.is_finite() && self.hlamb > 3.25 {
                    self.nonstiff_count = 0;
                    self.stiff_count += 1;
                    if self.stiff_count >= self.cfg.stiff_steps {
                        self.h = Some(h_step);
                        return Err(IntegrationError::Stiff {
                            t,
                            h: h_step,
                            steps: self.stiff_count,
                        });
                    }
                } else {
                    self.nonstiff_count += 1;
                    if self.nonstiff_count >= 6 {
                        self.stiff_count = 0;
                    }
                }
                self.facold = err.max(1e-4);
                x.copy_from_slice(&self.y_new);
                std::mem::swap(&mut self.k1, &mut self.k7);
                t = t_new;
                stats.steps += 1;
                if just_rejected {
                    h_new = h_new.min(h_step);
                }
                just_rejected = false;
                h_new = h_new.min(self.cfg.h_max);
                if last {
                    // A step shortened to land on t_end says little about the
                    // step size the solution needs: keep the unshortened one
                    // unless this step's error asks for less.
                    self.h = Some(if h_new >= h_step { h_new.max(h) } else { h_new });
                    return Ok(());
                }
                h = h_new;
            } else {
                stats.rejected += 1;
                just_rejected = true;
                h_new = h_step / (fac11 / SAFETY).min(1.0 / FAC_MIN);
                if h_new < self.floor(t) {
                    self.h = Some(h_new);
                    return Err(IntegrationError::StepSizeCollapse { t, h: h_new });
                }
                h = h_new;
            }
        }
    }
}
