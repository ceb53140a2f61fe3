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
}

/// A step whose change of a component exceeds this multiple of the previous step's change
/// is checked by step doubling.
const JUMP: f64 = 10.0;
/// Two half steps that differ from the full step by more than this fraction of the step's
/// change mean the step did not resolve the solution (a singularity, a discontinuity).
const DISAGREE: f64 = 0.1;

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
            prev_dx: vec![0.0; dim],
            full: vec![0.0; dim],
            mid: vec![0.0; dim],
        })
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
            &mut self.prev_dx,
            &mut self.full,
            &mut self.mid,
        ] {
            ensure_len(buf, n);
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
            if let Some(index) = self.jump(x) {
                if let Some(change) = self.doubling_disagrees(sys, t0, t1 - t0, x, index, stats) {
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
    /// The first component whose change in this step (`x` → `tmp`) is far beyond its change
    /// in the previous step: cheap, and silent on smooth solutions (near a turning point
    /// the changes are tiny, hence the floor relative to the component's size).
    fn jump(&self, x: &[f64]) -> Option<usize> {
        (0..x.len()).find(|&i| {
            let d = (self.tmp[i] - x[i]).abs();
            let floor = 1e-6 * (1.0 + x[i].abs());
            d > floor && d > JUMP * self.prev_dx[i].max(floor)
        })
    }

    /// Takes the step again as two half steps; `Some(change)` when they disagree with the
    /// full step in component `index` by more than [`DISAGREE`] of its change. Leaves the
    /// full step in `tmp` either way.
    fn doubling_disagrees<S: OdeSystem + ?Sized>(
        &mut self,
        sys: &mut S,
        t: f64,
        h: f64,
        x: &[f64],
        index: usize,
        stats: &mut StepStats,
    ) -> Option<f64> {
        self.full.copy_from_slice(&self.tmp);
        self.step(sys, t, 0.5 * h, x);
        self.mid.copy_from_slice(&self.tmp);
        let mid = std::mem::take(&mut self.mid);
        self.step(sys, t + 0.5 * h, 0.5 * h, &mid);
        self.mid = mid;
        stats.rhs_evals += 8;
        let change = (self.full[index] - x[index]).abs();
        let bad = (0..x.len()).any(|i| {
            let d = (self.full[i] - x[i]).abs();
            let diff = (self.tmp[i] - self.full[i]).abs();
            !(diff <= DISAGREE * d + 1e-9 * (1.0 + x[i].abs()))
        });
        self.tmp.copy_from_slice(&self.full);
        bad.then_some(change)
    }
}
