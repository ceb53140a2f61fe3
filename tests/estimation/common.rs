//! Shared harness: an estimator driven by a synthetic linear regression,
//! integrated with RK4.

use gpebo::estimation::Estimator;
use gpebo::integrators::{Integrator, OdeSystem, Rk4, StepStats};

/// The regressor of the brief: m = 3, p = 1, ψ(t) = [sin t, cos 2t, 1].
pub fn psi3(t: f64, psi: &mut [f64]) {
    psi[0] = t.sin();
    psi[1] = (2.0 * t).cos();
    psi[2] = 1.0;
}

pub const ETA3: [f64; 3] = [1.0, -2.0, 0.5];

/// Estimator + regression Y = ψ(t) η_true as one ODE system.
pub struct RegressionSim<E, F> {
    pub est: E,
    pub eta_true: Vec<f64>,
    pub p: usize,
    pub regressor: F,
    y: Vec<f64>,
    psi: Vec<f64>,
}

impl<E: Estimator, F: FnMut(f64, &mut [f64])> RegressionSim<E, F> {
    pub fn new(est: E, eta_true: &[f64], p: usize, regressor: F) -> Self {
        let m = eta_true.len();
        Self {
            est,
            eta_true: eta_true.to_vec(),
            p,
            regressor,
            y: vec![0.0; p],
            psi: vec![0.0; p * m],
        }
    }

    pub fn initial_state(&self) -> Vec<f64> {
        let mut s = vec![0.0; self.est.state_dim()];
        self.est.init(&mut s);
        s
    }

    pub fn estimate(&mut self, s: &[f64]) -> Vec<f64> {
        let mut eta = vec![0.0; self.eta_true.len()];
        self.est.estimate(s, &mut eta);
        eta
    }

    pub fn error(&mut self, s: &[f64]) -> f64 {
        let eta = self.estimate(s);
        eta.iter()
            .zip(&self.eta_true)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }

    /// Integrate with RK4 from 0 to `t_end`, calling `probe(t, sim, s)` at
    /// every multiple of `sample`.
    pub fn run(
        &mut self,
        dt: f64,
        t_end: f64,
        sample: f64,
        mut probe: impl FnMut(f64, &mut Self, &[f64]),
    ) -> Vec<f64> {
        let mut s = self.initial_state();
        let mut rk = Rk4::with_dim(dt, s.len()).unwrap();
        let mut stats = StepStats::default();
        let n = (t_end / sample).round() as usize;
        probe(0.0, self, &s);
        for k in 0..n {
            let (t0, t1) = (k as f64 * sample, (k + 1) as f64 * sample);
            rk.advance(self, t0, &mut s, t1, &mut stats).unwrap();
            probe(t1, self, &s);
        }
        s
    }
}

impl<E: Estimator, F: FnMut(f64, &mut [f64])> OdeSystem for RegressionSim<E, F> {
    fn dim(&self) -> usize {
        self.est.state_dim()
    }
    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) {
        let m = self.eta_true.len();
        (self.regressor)(t, &mut self.psi);
        for r in 0..self.p {
            self.y[r] = (0..m).map(|j| self.psi[r * m + j] * self.eta_true[j]).sum();
        }
        self.est.derivative(x, &self.y, &self.psi, dx);
    }
}

/// Small deterministic generator (the tests must not depend on a RNG crate).
pub struct Lcg(pub u64);
impl Lcg {
    /// Uniform in [−1, 1).
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// A random symmetric `m × m` matrix (row-major), entries in [−1, 1).
pub fn random_symmetric(m: usize, rng: &mut Lcg) -> Vec<f64> {
    let mut a = vec![0.0; m * m];
    for i in 0..m {
        for j in i..m {
            let v = rng.next();
            a[i * m + j] = v;
            a[j * m + i] = v;
        }
    }
    a
}

/// A random orthogonal matrix (nalgebra's QR of a random matrix).
pub fn random_orthogonal(m: usize, rng: &mut Lcg) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_fn(m, m, |_, _| rng.next()).qr().q()
}
