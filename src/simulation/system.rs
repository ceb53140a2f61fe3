//! The closed loop as one ODE: the plant `x`, the observer's state, with the controller in
//! between. Each part is its own: the plant is two tapes (`f`, `h`), the observer any
//! [`StateObserver`], the controller one tape over the measurements and the estimates. The
//! right-hand side evaluates tapes and small loops only (no allocation, no tree-walking).

use super::setup::Scenario;
use crate::compile::Tape;
use crate::expr::{Expr, SymId};
use crate::integrators::OdeSystem;
use crate::observer::StateObserver;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// The plant: `ẋ = f(x, u)` and `y = h(x)` with its own parameter values, and the measurement
/// noise (sample-and-hold, one value per output per sample).
struct Plant {
    f: Tape,
    h: Tape,
    noise: Vec<f64>,
    sample: f64,
}

/// The closed loop: plant, observer, controller.
pub struct ClosedLoop {
    n: usize,
    dim: usize,
    plant: Plant,
    observer: Box<dyn StateObserver>,
    controller: Tape,
    scratch: Vec<f64>,
    /// Values of every symbol of the scenario the plant and the controller read.
    values: Vec<f64>,
    y_true: Vec<f64>,
    y: Vec<f64>,
    u: Vec<f64>,
    /// With sampled measurements: the last sample's `y` and `u`, which the observer reads
    /// until the next sample. `None`: the observer reads `y`, `u`.
    held: Option<(Vec<f64>, Vec<f64>)>,
    t_sym: usize,
    x_syms: Vec<usize>,
    y_syms: Vec<usize>,
    u_syms: Vec<usize>,
    x_hat_syms: Vec<usize>,
    /// The estimates of the extra coordinates the controller may read: (index into the
    /// observer's `extra()`, symbol).
    extra_syms: Vec<(usize, usize)>,
}

fn idx(v: &[SymId]) -> Vec<usize> {
    v.iter().map(|s| s.index()).collect()
}

fn constants(values: &[f64]) -> Vec<(SymId, f64)> {
    values
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .map(|(i, v)| (SymId(i as u32), *v))
        .collect()
}

impl ClosedLoop {
    /// Builds the closed loop of a scenario, with the scenario's observer.
    pub fn new(sc: &Scenario) -> Self {
        Self::with_observer(sc, sc.build_observer())
    }

    /// Builds the closed loop of a scenario around `observer`.
    pub fn with_observer(sc: &Scenario, observer: Box<dyn StateObserver>) -> Self {
        let m_ = &sc.design.model;
        let n = m_.n();
        let nsym = sc.symbols.len();
        // The plant uses the true y inside f (y := h(x, u)) and the plant's parameters.
        let to_states = |e: &Expr| {
            crate::immersion::verify::outputs_to_states(m_, e).unwrap_or_else(|_| e.clone())
        };
        let f_plant: Vec<Expr> = m_.dynamics.iter().map(to_states).collect();
        let plant_consts = constants(&sc.plant_values);
        let model_consts = constants(&sc.model_values);
        let h = Tape::compile(&m_.output_maps, nsym, &plant_consts);
        let f = Tape::compile(&f_plant, nsym, &plant_consts);
        let controller = Tape::compile(&sc.controller, nsym, &model_consts);
        let scratch_len = [&h, &f, &controller]
            .into_iter()
            .map(|t| t.scratch_len())
            .max()
            .unwrap_or(0);

        // Sample-and-hold Gaussian measurement noise, one value per output per sample.
        let (std, seed) = &sc.noise;
        let samples = (sc.t_end / sc.sample).ceil() as usize + 2;
        let mut noise = vec![
            0.0;
            if std.iter().any(|s| *s > 0.0) {
                samples * std.len()
            } else {
                0
            }
        ];
        if !noise.is_empty() {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(*seed);
            for k in 0..samples {
                for (j, sd) in std.iter().enumerate() {
                    if *sd > 0.0 {
                        noise[k * std.len() + j] =
                            Normal::new(0.0, *sd).map_or(0.0, |d| d.sample(&mut rng));
                    }
                }
            }
        }
        let extra_rows: Vec<usize> = crate::observer::gpebo::estimated_extra(&sc.design).collect();
        let extra_syms = sc
            .zhat_syms
            .iter()
            .filter_map(|(k, s)| Some((extra_rows.iter().position(|r| r == k)?, s.index())))
            .collect();
        ClosedLoop {
            n,
            dim: n + observer.state_dim(),
            plant: Plant {
                f,
                h,
                noise,
                sample: sc.sample,
            },
            observer,
            controller,
            scratch: vec![0.0; scratch_len],
            values: {
                let mut v = vec![f64::NAN; nsym];
                for (s, x) in &model_consts {
                    v[s.index()] = *x;
                }
                v
            },
            y_true: vec![0.0; m_.outputs.len()],
            y: vec![0.0; m_.outputs.len()],
            u: vec![0.0; m_.inputs.len()],
            held: (sc.measurements == super::Measurements::Sampled)
                .then(|| (vec![0.0; m_.outputs.len()], vec![0.0; m_.inputs.len()])),
            t_sym: sc.t_sym.index(),
            x_syms: idx(&m_.states),
            y_syms: idx(&m_.outputs),
            u_syms: idx(&m_.inputs),
            x_hat_syms: idx(&sc.xhat_syms),
            extra_syms,
        }
    }

    /// The initial state: `x(0)`, then the observer's.
    pub fn initial_state(&mut self, sc: &Scenario) -> Vec<f64> {
        let mut s = vec![0.0; self.dim];
        s[..self.n].copy_from_slice(&sc.x0);
        self.observer.init(&mut s[self.n..]);
        s
    }

    /// Name of a state component (for error messages).
    pub fn state_name(&self, sc: &Scenario, k: usize) -> String {
        let d = &sc.design;
        if k < self.n {
            d.model.name_of(d.model.states[k]).to_string()
        } else {
            self.observer.entry_name(k - self.n)
        }
    }

    /// The observer.
    pub fn observer(&mut self) -> &mut dyn StateObserver {
        self.observer.as_mut()
    }

    /// Evaluates every signal at `(t, s)`: measured outputs, the observer's estimates, `u`.
    fn signals(&mut self, t: f64, s: &[f64]) {
        self.measure(t, s);
        self.estimate_and_control(t, s);
    }

    /// The measured outputs at `(t, s)` (noise included), into `y` and the output symbols.
    fn measure(&mut self, t: f64, s: &[f64]) {
        let v = &mut self.values;
        v[self.t_sym] = t;
        for (k, &sym) in self.x_syms.iter().enumerate() {
            v[sym] = s[k];
        }
        self.plant.h.eval(v, &mut self.scratch, &mut self.y_true);
        let py = self.y_syms.len();
        let noise = &self.plant.noise;
        let k = if noise.is_empty() {
            0
        } else {
            sample_index(t, self.plant.sample).min(noise.len() / py.max(1) - 1)
        };
        for (j, &sym) in self.y_syms.iter().enumerate() {
            let e = if noise.is_empty() {
                0.0
            } else {
                noise[k * py + j]
            };
            self.y[j] = self.y_true[j] + e;
            v[sym] = self.y[j];
        }
    }

    /// The observer's estimates at `(t, s)` from what it is fed, then the controller's `u`.
    fn estimate_and_control(&mut self, t: f64, s: &[f64]) {
        // The estimates read the input of the last evaluation (no map of the design depends
        // on u in a closed loop: an output map with u is refused).
        let obs = &s[self.n..];
        match &self.held {
            Some((y, u)) => self.observer.estimate(t, u, y, obs),
            None => self.observer.estimate(t, &self.u, &self.y, obs),
        }
        self.eval_controller();
    }

    /// The controller's law at the values of `self.values` (t, y set) and the observer's
    /// current estimates, into `self.u` and the input symbols.
    fn eval_controller(&mut self) {
        let v = &mut self.values;
        for (&sym, &x) in self.x_hat_syms.iter().zip(self.observer.x_hat()) {
            v[sym] = x;
        }
        // An observer without these estimates (a Kalman filter) leaves them NaN: a law that
        // reads one is refused when the scenario is set up.
        let extra = self.observer.extra();
        for &(i, sym) in &self.extra_syms {
            v[sym] = extra.get(i).copied().unwrap_or(f64::NAN);
        }
        self.controller.eval(v, &mut self.scratch, &mut self.u);
        for (j, &sym) in self.u_syms.iter().enumerate() {
            v[sym] = self.u[j];
        }
    }

    /// The controller's output for the measured `y` at time `t` and the estimates `x̂` and
    /// `extra` (those of [`StateObserver::x_hat`] and [`StateObserver::extra`]), as the
    /// closed loop computes it (a law that reads true states reads NaN here). For checking
    /// a deployed controller (`gpebo codegen --with-controller`) against the runtime.
    pub fn control(&mut self, t: f64, y: &[f64], x_hat: &[f64], extra: &[f64]) -> &[f64] {
        let v = &mut self.values;
        v[self.t_sym] = t;
        for &sym in &self.x_syms {
            v[sym] = f64::NAN;
        }
        for (&sym, &yj) in self.y_syms.iter().zip(y) {
            v[sym] = yj;
        }
        for (&sym, &x) in self.x_hat_syms.iter().zip(x_hat) {
            v[sym] = x;
        }
        for &(i, sym) in &self.extra_syms {
            v[sym] = extra.get(i).copied().unwrap_or(f64::NAN);
        }
        self.controller.eval(v, &mut self.scratch, &mut self.u);
        &self.u
    }

    /// Fills one output row as [`super::Columns`] lays it out: t, x, x̂, x̃, θ̂, θ̃, y
    /// (measured), u, φ̂.
    pub fn row(&mut self, t: f64, s: &[f64], theta: &[f64], row: &mut Vec<f64>) {
        self.signals(t, s);
        let n = self.n;
        row.clear();
        row.push(t);
        row.extend_from_slice(&s[..n]);
        let x_hat = self.observer.x_hat();
        row.extend_from_slice(x_hat);
        row.extend(x_hat.iter().zip(&s[..n]).map(|(a, b)| a - b));
        // An angle is delivered modulo its period: its error is too.
        for i in 0..n {
            if let Some(p) = self.observer.angle_period(i) {
                let e = &mut row[1 + 2 * n + i];
                *e -= p * (*e / p).round();
            }
        }
        let theta_hat = self.observer.parameters();
        row.extend_from_slice(theta_hat);
        row.extend(theta_hat.iter().zip(theta).map(|(a, b)| a - b));
        row.extend_from_slice(&self.y);
        row.extend_from_slice(&self.u);
        row.extend_from_slice(self.observer.extra());
    }

    /// The observer's update at the measurement taken at `t` (a Kalman filter's
    /// correction): the outputs are measured at `(t, s)`, the controller's `u` computed from
    /// the estimates before the update. Nothing for an observer without one.
    ///
    /// With sampled measurements this is also where the observer takes in the sample: `y`
    /// measured at `(t, s)` is held from here to the next sample, with the controller's `u`
    /// at the estimates from it.
    pub fn at_sample(&mut self, t: f64, s: &mut [f64]) {
        if self.held.is_some() {
            self.measure(t, s);
            if let Some((y, _)) = &mut self.held {
                y.copy_from_slice(&self.y);
            }
            self.estimate_and_control(t, s);
            if let Some((_, u)) = &mut self.held {
                u.copy_from_slice(&self.u);
            }
        }
        if !self.observer.updates_at_samples() {
            return;
        }
        self.signals(t, s);
        let n = self.n;
        match &self.held {
            Some((y, u)) => self.observer.at_sample(t, u, y, &mut s[n..]),
            None => self.observer.at_sample(t, &self.u, &self.y, &mut s[n..]),
        }
    }

    /// Why the observer's state stopped being meaningful, if it did.
    pub fn observer_failure(&self) -> Option<&'static str> {
        self.observer.failure()
    }

    /// The measured outputs and the input of the last evaluation.
    pub fn measured(&self) -> (&[f64], &[f64]) {
        (&self.y, &self.u)
    }

    /// Operations per right-hand side evaluation in the tapes (for the benchmark report).
    pub fn tape_ops(&mut self) -> usize {
        let obs = self.observer.as_gpebo().map_or(0, |g| g.tape_ops());
        self.plant.h.len() + self.controller.len() + self.plant.f.len() + obs
    }
}

/// The sample whose noise value holds at `t`: `⌊t / sample⌋`, with a sample instant
/// `k · sample` computed in floating point (`0.6 / 0.1 = 5.999…`) counted as sample `k`.
fn sample_index(t: f64, sample: f64) -> usize {
    let q = t / sample;
    let r = q.round();
    if (q - r).abs() <= 1e-9 * r.max(1.0) {
        r as usize
    } else {
        q.floor() as usize
    }
}

impl OdeSystem for ClosedLoop {
    fn dim(&self) -> usize {
        self.dim
    }

    fn rhs(&mut self, t: f64, s: &[f64], ds: &mut [f64]) {
        self.signals(t, s);
        let n = self.n;
        let (dx, dobs) = ds.split_at_mut(n);
        self.plant.f.eval(&self.values, &mut self.scratch, dx);
        match &self.held {
            Some((y, u)) => self.observer.derivative(t, u, y, &s[n..], dobs),
            None => self.observer.derivative(t, &self.u, &self.y, &s[n..], dobs),
        }
    }
}

impl std::fmt::Debug for ClosedLoop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClosedLoop")
            .field("states", &self.n)
            .field("dim", &self.dim)
            .field("observer", &self.observer.name())
            .finish_non_exhaustive()
    }
}
