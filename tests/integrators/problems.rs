//! Test problems with closed-form solutions.

use gpebo::integrators::OdeSystem;

/// x' = -x, x(0) = 1: x(t) = exp(-t).
pub struct Decay;
impl OdeSystem for Decay {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&mut self, _t: f64, x: &[f64], dx: &mut [f64]) {
        dx[0] = -x[0];
    }
}

/// x'' = -x as (x, v), x(0) = (1, 0): (cos t, -sin t).
pub struct Harmonic;
impl OdeSystem for Harmonic {
    fn dim(&self) -> usize {
        2
    }
    fn rhs(&mut self, _t: f64, x: &[f64], dx: &mut [f64]) {
        dx[0] = x[1];
        dx[1] = -x[0];
    }
}

/// x' = t^k, x(0) = 0: x(t) = t^(k+1)/(k+1). Records the largest time the
/// right-hand side was evaluated at, to check that no step overshoots.
pub struct Power {
    pub k: i32,
    pub max_t: f64,
    pub times: Vec<f64>,
    pub record: bool,
}
impl Power {
    pub fn new(k: i32) -> Self {
        Self {
            k,
            max_t: f64::NEG_INFINITY,
            times: Vec::new(),
            record: false,
        }
    }
    pub fn exact(&self, t: f64) -> f64 {
        t.powi(self.k + 1) / f64::from(self.k + 1)
    }
}
impl OdeSystem for Power {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&mut self, t: f64, _x: &[f64], dx: &mut [f64]) {
        self.max_t = self.max_t.max(t);
        if self.record {
            self.times.push(t);
        }
        dx[0] = t.powi(self.k);
    }
}

/// x' = x², x(0) = 1: x = 1/(1-t), blows up at t = 1.
pub struct BlowUp;
impl OdeSystem for BlowUp {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&mut self, _t: f64, x: &[f64], dx: &mut [f64]) {
        dx[0] = x[0] * x[0];
    }
}

/// Three decoupled decays; component `bad` gets a NaN derivative once t > 0.5.
pub struct NanAfterHalf {
    pub bad: usize,
}
impl OdeSystem for NanAfterHalf {
    fn dim(&self) -> usize {
        3
    }
    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) {
        for i in 0..3 {
            dx[i] = -x[i];
        }
        if t > 0.5 {
            dx[self.bad] = f64::NAN;
        }
    }
}
