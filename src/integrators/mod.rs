//! ODE integrators behind one trait, allocation-free per step.
//!
//! An observer simulation integrates plant, observer and estimator together
//! and samples the state at many output times, so every integrator here:
//!
//! * owns all its stage buffers (allocated once, on construction or on the
//!   first call with a given dimension) and never allocates inside a step;
//! * hits every requested `t_end` exactly (the last step is clamped), so
//!   sampled outputs line up with the caller's time grid;
//! * checks the state for NaN/Inf after every accepted step and reports the
//!   first bad component instead of silently propagating garbage.
//!
//! # Why a generic method instead of `dyn`
//!
//! [`Integrator::advance`] is generic over the system type `S`. The hot loop
//! calls [`OdeSystem::rhs`] 4–7 times per step; static dispatch lets the
//! compiler inline the right-hand side into the stage loop, which matters for
//! the small (tens of states) systems GPEBO produces. The `?Sized` bound keeps
//! the dynamic option open: `&mut dyn OdeSystem` is accepted as well, costing
//! one indirect call per `rhs` evaluation. The price is that `Integrator`
//! itself is not object-safe; code that must choose an integrator at run time
//! can wrap the concrete types in an enum.

mod dopri;
mod method;
mod rk4;

pub use dopri::{DormandPrince54, DormandPrince54Config, DEFAULT_ATOL, DEFAULT_RTOL};
pub use method::{AnyIntegrator, Method};
pub use rk4::Rk4;

/// A first-order ODE system dx/dt = f(t, x). Implementations must not allocate in `rhs`.
pub trait OdeSystem {
    /// Number of state components; `x` and `dx` passed to [`OdeSystem::rhs`] have this length.
    fn dim(&self) -> usize;
    /// Write f(t, x) into `dx`. `dx` holds stale data on entry: every entry must be written.
    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]);
}

/// Forward everything through a mutable reference, so `&mut S` (and
/// `&mut dyn OdeSystem`) can be handed to code that takes a system by value.
impl<S: OdeSystem + ?Sized> OdeSystem for &mut S {
    fn dim(&self) -> usize {
        (**self).dim()
    }
    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) {
        (**self).rhs(t, x, dx)
    }
}

/// Work counters accumulated across [`Integrator::advance`] calls.
///
/// The counters are added to, never reset, by the integrators, so one value
/// can collect the cost of a whole simulation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepStats {
    /// Accepted steps.
    pub steps: u64,
    /// Rejected step attempts (adaptive integrators only).
    pub rejected: u64,
    /// Evaluations of [`OdeSystem::rhs`].
    pub rhs_evals: u64,
}

/// Why an [`Integrator::advance`] call failed.
///
/// On every error the state slice holds the last accepted, finite state (the
/// failing candidate is never written back), so the caller can inspect it.
#[derive(thiserror::Error, Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum IntegrationError {
    /// a state component became NaN/Inf; `index` is the component, `t` the time of the step that produced it
    #[error("state component {index} became non-finite ({value}) in the step ending at t = {t}")]
    NonFinite {
        /// First non-finite component.
        index: usize,
        /// End time of the step that produced it.
        t: f64,
        /// The offending value (NaN or ±Inf).
        value: f64,
    },
    /// adaptive step size fell below the floor
    #[error("step size collapsed to h = {h:e} at t = {t}")]
    StepSizeCollapse {
        /// Time reached when the step size fell below the floor.
        t: f64,
        /// The rejected step size.
        h: f64,
    },
    /// max steps exceeded inside one advance
    #[error("more than {limit} step attempts inside one advance (reached t = {t})")]
    TooManySteps {
        /// Time reached when the limit was hit.
        t: f64,
        /// The configured limit.
        limit: u64,
    },
    /// A fixed step did not resolve the solution: component `index` changed far more than in
    /// the step before, and two half steps disagree with the full step (a singularity such
    /// as a division by a component that crosses zero, or a discontinuity).
    #[error("the step from t = {t} did not resolve the solution: state component {index} changed by {change:e}, and two half steps disagree")]
    Unresolved {
        /// The component.
        index: usize,
        /// Start of the step.
        t: f64,
        /// Its change in the step.
        change: f64,
    },
    /// More step attempts than `max_total_steps` over the integrator's life.
    #[error("more than {limit} step attempts in total (reached t = {t})")]
    TooManyTotalSteps {
        /// Time reached when the limit was hit.
        t: f64,
        /// The configured limit.
        limit: u64,
    },
    /// The problem is stiff: the step size stayed at the explicit method's stability
    /// limit for `steps` accepted steps.
    #[error("the problem is stiff at t = {t}: the step size stayed at the stability limit (h = {h:e}) for {steps} steps")]
    Stiff {
        /// Time reached.
        t: f64,
        /// The step size.
        h: f64,
        /// Accepted steps at the stability limit.
        steps: u64,
    },
    /// `t_end` is not after `t`, or one of them is not finite.
    #[error("invalid integration interval: t = {t}, t_end = {t_end}")]
    InvalidInterval {
        /// Start time passed to `advance`.
        t: f64,
        /// End time passed to `advance`.
        t_end: f64,
    },
}

/// Invalid integrator settings, detected at construction.
#[derive(thiserror::Error, Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum IntegratorConfigError {
    /// A setting that must be finite and strictly positive is not.
    #[error("integrator setting `{name}` must be finite and > 0, got {value}")]
    NotPositive {
        /// Name of the setting.
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// `max_steps` must be at least 1.
    #[error("max_steps must be >= 1")]
    ZeroMaxSteps,
}

/// A time-stepping scheme for [`OdeSystem`]s.
pub trait Integrator {
    /// Advance `x` from `t` to exactly `t_end` (t_end > t). Accumulates statistics into `stats`.
    ///
    /// `t_end == t` is accepted and does nothing, because sampling loops often
    /// ask for the initial time. `t_end < t` or non-finite times return
    /// [`IntegrationError::InvalidInterval`].
    ///
    /// # Panics
    ///
    /// If `x.len() != sys.dim()` (a programming error, not a numerical one).
    fn advance<S: OdeSystem + ?Sized>(
        &mut self,
        sys: &mut S,
        t: f64,
        x: &mut [f64],
        t_end: f64,
        stats: &mut StepStats,
    ) -> Result<(), IntegrationError>;
}

/// Shared interval validation: `Ok(false)` means "nothing to do".
fn check_interval(t: f64, t_end: f64) -> Result<bool, IntegrationError> {
    if !t.is_finite() || !t_end.is_finite() || t_end < t {
        return Err(IntegrationError::InvalidInterval { t, t_end });
    }
    Ok(t_end > t)
}

/// Index and value of the first non-finite entry, if any.
fn first_non_finite(x: &[f64]) -> Option<(usize, f64)> {
    x.iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
        .map(|(i, v)| (i, *v))
}

/// Resize a scratch buffer only when the dimension changes, so repeated
/// calls with the same system never allocate.
fn ensure_len(buf: &mut Vec<f64>, n: usize) {
    if buf.len() != n {
        buf.clear();
        buf.resize(n, 0.0);
    }
}
