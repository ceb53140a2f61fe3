//! The choice of integrator as a value: what a scenario names, built into a ready
//! integrator in one place.

use super::{
    DormandPrince54, DormandPrince54Config, IntegrationError, Integrator, IntegratorConfigError,
    OdeSystem, Rk4, StepStats, DEFAULT_ATOL, DEFAULT_RTOL,
};

/// How to integrate.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Method {
    /// Classical RK4 with a fixed step.
    Rk4 {
        /// The step.
        dt: f64,
    },
    /// Adaptive Dormand–Prince 5(4).
    DormandPrince {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance.
        atol: f64,
    },
}

impl Default for Method {
    /// Dormand–Prince with [`DEFAULT_RTOL`] and [`DEFAULT_ATOL`].
    fn default() -> Self {
        Method::DormandPrince {
            rtol: DEFAULT_RTOL,
            atol: DEFAULT_ATOL,
        }
    }
}

impl Method {
    /// The name in scenario files (`"rk4"`, `"dopri5"`).
    pub fn name(&self) -> &'static str {
        match self {
            Method::Rk4 { .. } => "rk4",
            Method::DormandPrince { .. } => "dopri5",
        }
    }

    /// Builds the integrator for a state of `dim` entries, for a whole run of at most
    /// `max_total_steps` steps: RK4 checks that each step resolves the solution (a run must
    /// not step through a singularity and report success); Dormand–Prince has no step
    /// bound and at most ten million steps between two samples.
    ///
    /// # Errors
    ///
    /// A bad step or tolerance.
    pub fn integrator(
        &self,
        dim: usize,
        max_total_steps: u64,
    ) -> Result<AnyIntegrator, IntegratorConfigError> {
        Ok(match self {
            Method::Rk4 { dt } => {
                AnyIntegrator::Rk4(Rk4::with_dim(*dt, dim)?.with_resolution_check(true))
            }
            Method::DormandPrince { rtol, atol } => {
                let cfg = DormandPrince54Config {
                    rtol: *rtol,
                    atol: *atol,
                    h_max: f64::INFINITY,
                    max_steps: 10_000_000,
                    max_total_steps,
                    ..DormandPrince54Config::default()
                };
                AnyIntegrator::DormandPrince(Box::new(DormandPrince54::new(dim, cfg)?))
            }
        })
    }
}

/// One of the integrators, chosen at run time.
#[derive(Debug)]
pub enum AnyIntegrator {
    /// RK4.
    Rk4(Rk4),
    /// Dormand–Prince 5(4).
    DormandPrince(Box<DormandPrince54>),
}

impl Integrator for AnyIntegrator {
    fn advance<S: OdeSystem + ?Sized>(
        &mut self,
        sys: &mut S,
        t: f64,
        x: &mut [f64],
        t_end: f64,
        stats: &mut StepStats,
    ) -> Result<(), IntegrationError> {
        match self {
            AnyIntegrator::Rk4(i) => i.advance(sys, t, x, t_end, stats),
            AnyIntegrator::DormandPrince(i) => i.advance(sys, t, x, t_end, stats),
        }
    }
}
