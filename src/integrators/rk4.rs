//! Classical fixed-step fourth-order Runge–Kutta.

use super::{
    check_interval, ensure_len, first_non_finite, IntegrationError, Integrator,
    IntegratorConfigError, OdeSystem, StepStats,
};

/// Classical fixed-step RK4.
///
/// Inside one [`Integrator::advance`] call the step times are
/// `t0 + k*dt` (computed by multiplication, never by repeated addition, so
/// long runs do not drift off the grid), and the last step is shortened (or
/// stretched by at most a relative `1e-9`, to avoid a sliver step caused by
/// rounding of `(t_end - t0)/dt`) so that `t_end` is hit exactly.
#[derive(Debug, Clone)]
pub struct Rk4 {
    dt: f64,
    // Stage buffers; sized on construction or on the first call with a new dimension.
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    tmp: Vec<f64>,
    // Step-doubling check: |change| of each component in the previous step, and the full
    // step and midpoint kept while the two half steps are taken.
    prev_dx: Vec<f64>,
    full: Vec<f64>,
    mid: Vec<f64>,
    check: bool,
}

/// A step whose change of a component exceeds this multiple of the previous step's change
/// is checked by step doubling.
const JUMP: f64 = 10.0;
/// Two half steps that differ from the full step by more than this fraction of the step's
/// change mean the step did not resolve the solution. A resolved RK4 step agrees to far
/// better than 1 %; the right-hand sides gpebo builds are continuous (`min`, `max`, `clamp`
/// have kinks, not jumps), so a step that jumps and disagrees is a singularity.
const DISAGREE: f64 = 0.01;
/// ... and by more than this fraction of the component's size: a small change of a large
/// component (an observer state under sampled noise) may be inaccurate in itself without
/// the solution being unresolved.
const SCALE_TOL: f64 = 1e-3;

impl Rk4 {
    /// RK4 with step `dt`; buffers are allocated on the first `advance`.
    ///
    /// # Errors
    ///
    /// [`IntegratorConfigError::NotPositive`] if `dt` is not finite and > 0.
    pub fn new(dt: f64) -> Result<Self, IntegratorConfigError> {
        Self::with_dim(dt, 0)
    }

    /// RK4 with step `dt` and buffers preallocated for systems of dimension `dim`.
    ///
    /// # Errors
    ///
    /// [`IntegratorConfigError::NotPositive`] if `dt` is not finite and > 0.
    pub fn with_dim(dt: f64, dim: usize) -> Result<Self, IntegratorConfigError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(IntegratorConfigError::NotPositive {
                name: "dt",
                value: dt,
            });
        }
        Ok(Self {
            dt,
            k1: vec![0.0; dim],
            k2: vec![0.0; dim],
            k3: vec![0.0; dim],
            k4: vec![0.0; dim],
            tmp: vec![0.0; dim],
            prev_dx: vec![f64::INFINITY; dim],
            full: vec![0.0; dim],
            mid: vec![0.0; dim],
            check: false,
        })
    }

    /// Turns on the resolution check: a step in which a component changes more than 10
    /// times as much as in the step before is taken again as two half steps, and if they
    /// disagree with it by more than 1 % of that change, `advance` returns
    /// [`IntegrationError::Unresolved`] instead of stepping through a singularity. Costs
    /// nothing on smooth solutions (a comparison per component and step). Off by default,
    /// so the integrator alone does exactly four evaluations per step.
    pub fn with_resolution_check(mut self, on: bool) -> Self {
        self.check = on;
        self
    }

    /// The nominal step size.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// One RK4 step of length `h` from `(t, x)`, result in `self.tmp`.
    fn step<S: OdeSystem + ?Sized>(&mut self, sys: &mut S, t: f64, h: f64, x: &[f64]) {
        let half = 0.5 * h;
        sys.rhs(t, x, &mut self.k1);
        for ((y, &xi), &k) in self.tmp.iter_mut().zip(x).zip(&self.k1) {
            *y = xi + half * k;
        }
        sys.rhs(t + half, &self.tmp, &mut self.k2);
        for ((y, &xi), &k) in self.tmp.iter_mut().zip(x).zip(&self.k2) {
            *y = xi + half * k;
        }
        sys.rhs(t + half, &self.tmp, &mut self.k3);
        for ((y, &xi), &k) in self.tmp.iter_mut().zip(x).zip(&self.k3) {
            *y = xi + h * k;
        }
        sys.rhs(t + h, &self.tmp, &mut self.k4);
        let h6 = h / 6.0;
        for (i, y) in self.tmp.iter_mut().enumerate() {
            *y = x[i] + h6 * (self.k1[i] + 2.0 * (self.k2[i] + self.k3[i]) + self.k4[i]);
        }
    }
}

impl Integrator for Rk4 {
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
            &mut self.tmp,
            &mut self.full,
            &mut self.mid,
        ] {
            ensure_len(buf, n);
        }
        if self.prev_dx.len() != n {
            // No previous step yet: nothing to compare the first one with.
            self.prev_dx.clear();
            self.prev_dx.resize(n, f64::INFINITY);
        }
        // Number of steps: a remainder below 1e-9*dt is merged into the last
        // step, so that rounding in e.g. 1.0/0.1 never yields a sliver step of
        // length 1e-16 (whose rounding error would dominate).
        let span = t_end - t;
        let mut steps = (span / self.dt).ceil().max(1.0) as u64;
        if steps > 1 && span - (steps - 1) as f64 * self.dt <= 1e-9 * self.dt {
            steps -= 1;
        }
        for k in 0..steps {
            let t0 = t + k as f64 * self.dt;
            let t1 = if k + 1 == steps {
                t_end
            } else {
                t + (k + 1) as f64 * self.dt
            };
            self.step(sys, t0, t1 - t0, x);
            stats.rhs_evals += 4;
            if let Some((index, value)) = first_non_finite(&self.tmp) {
                return Err(IntegrationError::NonFinite {
                    index,
                    t: t1,
                    value,
                });
            }
            if self.check && self.jump(x).is_some() {
                if let Some((index, change)) = self.doubling_disagrees(sys, t0, t1 - t0, x, stats) {
                    return Err(IntegrationError::Unresolved {
                        index,
                        t: t0,
                        change,
                    });
                }
            }
            for ((p, &a), &b) in self.prev_dx.iter_mut().zip(x.iter()).zip(&self.tmp) {
                *p = (b - a).abs();
            }
            x.copy_from_slice(&self.tmp);
            stats.steps += 1;
        }
        Ok(())
    }
}

impl Rk4 {
    /// Whether component `i` changes in this step (`x` → `full`) far beyond its change in
    /// the previous step: cheap, and silent on smooth solutions (near a turning point the
    /// changes are tiny, hence the floor relative to the component's size).
    fn jumps(&self, x: &[f64], full: &[f64], i: usize) -> bool {
        let d = (full[i] - x[i]).abs();
        let floor = 1e-6 * (1.0 + x[i].abs());
        d > floor && d > JUMP * self.prev_dx[i].max(floor)
    }

    /// The first component that jumps in the step just taken (in `tmp`).
    fn jump(&self, x: &[f64]) -> Option<usize> {
        (0..x.len()).find(|&i| self.jumps(x, &self.tmp, i))
    }

    /// Takes the step again as two half steps; `Some((component, change))` for the first
    /// jumping component where they disagree with the full step by more than [`DISAGREE`]
    /// of its change. Leaves the full step in `tmp` either way.
    fn doubling_disagrees<S: OdeSystem + ?Sized>(
        &mut self,
        sys: &mut S,
        t: f64,
        h: f64,
        x: &[f64],
        stats: &mut StepStats,
    ) -> Option<(usize, f64)> {
        self.full.copy_from_slice(&self.tmp);
        self.step(sys, t, 0.5 * h, x);
        self.mid.copy_from_slice(&self.tmp);
        let mid = std::mem::take(&mut self.mid);
        self.step(sys, t + 0.5 * h, 0.5 * h, &mid);
        self.mid = mid;
        stats.rhs_evals += 8;
        // Only the components that jumped are judged: another may legitimately be less
        // accurate (a discontinuous input) without any singularity.
        let full = std::mem::take(&mut self.full);
        let bad = (0..x.len()).find(|&i| {
            let change = (full[i] - x[i]).abs();
            let diff = (self.tmp[i] - full[i]).abs();
            self.jumps(x, &full, i)
                // Written so that a NaN difference counts as a disagreement.
                && !matches!(
                    diff.partial_cmp(&(DISAGREE * change).max(SCALE_TOL * (1.0 + x[i].abs()))),
                    Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
                )
        });
        self.tmp.copy_from_slice(&full);
        self.full = full;
        bad.map(|i| (i, (self.tmp[i] - x[i]).abs()))
    }
}
