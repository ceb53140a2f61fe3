//! The closed loop as one ODE: plant `x`, observer `ξ` and the varying entries of `Φ`, and the
//! estimator's state, with the controller in between. Every expression is compiled into a
//! tape once; the right-hand side evaluates tapes and small loops only (no allocation, no
//! tree-walking).

use super::setup::Scenario;
use crate::compile::Tape;
use crate::estimation::Estimator;
use crate::expr::{Expr, SymId};
use crate::integrators::OdeSystem;
use crate::observer::Via;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// Where an entry of `Φ` comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Slot {
    /// Structurally constant.
    Const(f64),
    /// Integrated, at this offset of the state.
    State(usize),
}

/// The closed-loop system.
pub struct ClosedLoop {
    n: usize,
    nz: usize,
    p: usize,
    m: usize,
    off_xi: usize,
    off_phi: usize,
    off_est: usize,
    dim: usize,
    /// Varying entries of Φ, in state order.
    phi_var: Vec<(usize, usize)>,
    /// All entries of Φ, row-major.
    phi_slot: Vec<Slot>,
    /// Non-zero entries of W, in the order of the observer tape's outputs.
    w_entries: Vec<(usize, usize)>,
    /// Range of `w_entries` of each row of W.
    w_rows: Vec<std::ops::Range<usize>>,
    h_tape: Tape,
    ctrl_tape: Tape,
    f_tape: Tape,
    obs_tape: Tape,
    scratch: Vec<f64>,
    values: Vec<f64>,
    y_true: Vec<f64>,
    u: Vec<f64>,
    obs_out: Vec<f64>,
    phi_now: Vec<f64>,
    eta: Vec<f64>,
    theta_hat: Vec<f64>,
    xhat: Vec<f64>,
    estimator: Box<dyn Estimator>,
    theta_in_g: Vec<Option<usize>>,
    noise: Vec<f64>,
    sample: f64,
    t_sym: usize,
    x_syms: Vec<usize>,
    y_syms: Vec<usize>,
    u_syms: Vec<usize>,
    xi_syms: Vec<usize>,
    phi_syms: Vec<usize>,
    xhat_syms: Vec<usize>,
    /// `ẑ = ξ − Φθ̂`, all rows (rows nobody reads are NaN).
    zhat: Vec<f64>,
    /// Symbols of the coordinates `z_k` the reconstruction maps read (standing for `ẑ_k`).
    z_syms: Vec<usize>,
    /// Rows of z recorded as `phi…_hat` columns.
    zhat_cols: Vec<usize>,
    /// Estimates of the extra coordinates visible to the controller: (row of z, symbol).
    zhat_syms: Vec<(usize, usize)>,
    /// How each state is delivered, in evaluation order.
    routes: Vec<Route>,
    /// θ entries recovered from products: `(j, [(m, output index of q_m)])`; the tape
    /// gives `q_m, r_m` in pairs.
    recovery: Vec<(usize, Vec<(usize, usize)>)>,
    recovery_tape: Tape,
    recovery_out: Vec<f64>,
    theta_syms: Vec<usize>,
    /// Homogeneous rows estimated through their initial value: `(k, entry of G, symbol of
    /// z_k(0), ξ_k(0))`, so `θ̂_k = ξ_k(0) − ẑ_k(0)`.
    initial: Vec<(usize, usize, usize, f64)>,
}

/// The runtime form of one state's reconstruction map.
struct Route {
    state: usize,
    /// `None`: `x̂_i = ẑ_i` (the theta route, and the observer's value of a state it does not
    /// deliver); otherwise a one-output tape.
    tape: Option<Tape>,
    /// Period of an angle from `atan2`, kept continuous across evaluations.
    period: Option<f64>,
    /// The last value of the angle, the reference for unwrapping.
    last: f64,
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
    /// Builds the closed loop of a scenario.
    pub fn new(sc: &Scenario) -> Self {
        let d = &sc.design;
        let m_ = &d.model;
        let reg = &d.regression;
        let (n, nz) = (m_.n(), d.immersion.nz());
        let p = reg.equations.len();
        let m = reg.g.len();
        let nsym = sc.symbols.len();

        // Φ layout from the structure: only the varying entries of the rows that x̂ or the
        // regression need (with their dependencies through W) are integrated. Rows nobody
        // reads are NaN, so a use of one would show at once.
        let rc = &d.reconstruction;
        let self_rows: Vec<usize> = rc
            .not_delivered()
            .into_iter()
            .chain(
                rc.states
                    .iter()
                    .enumerate()
                    .filter(|(_, m)| m.via == Via::Theta)
                    .map(|(i, _)| i),
            )
            .chain(super::estimated_phi(d))
            .collect();
        let needed: Vec<usize> = d
            .structure
            .rows_to_integrate(&self_rows)
            .iter()
            .chain(&rc.rows)
            .chain(&reg.rows_for_regression)
            .copied()
            .collect();
        let mut phi_var = Vec::new();
        let mut phi_slot = Vec::with_capacity(nz * nz);
        let off_phi = n + nz;
        for i in 0..nz {
            for j in 0..nz {
                match d.structure.phi_constant(i, j) {
                    Some(c) => phi_slot.push(Slot::Const(c)),
                    None if !needed.contains(&i) => phi_slot.push(Slot::Const(f64::NAN)),
                    None => {
                        phi_slot.push(Slot::State(off_phi + phi_var.len()));
                        phi_var.push((i, j));
                    }
                }
            }
        }
        let estimator = sc.build_estimator();
        let off_est = off_phi + phi_var.len();
        let dim = off_est + estimator.state_dim();

        // The plant uses the true y inside f (y := h(x, u)) and the plant's parameters.
        let to_states = |e: &Expr| {
            crate::immersion::verify::outputs_to_states(m_, e).unwrap_or_else(|_| e.clone())
        };
        let f_plant: Vec<Expr> = m_.dynamics.iter().map(to_states).collect();
        let plant_consts = constants(&sc.plant_values);
        let model_consts = constants(&sc.model_values);
        let h_tape = Tape::compile(&m_.output_maps, nsym, &plant_consts);
        let f_tape = Tape::compile(&f_plant, nsym, &plant_consts);
        let ctrl_tape = Tape::compile(&sc.controller, nsym, &model_consts);
        let mut w_entries = Vec::new();
        let mut obs_exprs = Vec::new();
        for i in 0..nz {
            for k in 0..nz {
                if !d.immersion.w[i][k].is_zero() {
                    w_entries.push((i, k));
                    obs_exprs.push(d.immersion.w[i][k].clone());
                }
            }
        }
        let w_rows = (0..nz)
            .map(|i| {
                let start = w_entries.iter().position(|e| e.0 == i).unwrap_or(0);
                let len = w_entries.iter().filter(|e| e.0 == i).count();
                start..start + len
            })
            .collect();
        obs_exprs.extend(d.immersion.l.iter().cloned());
        for e in &reg.equations {
            obs_exprs.push(e.y.clone());
        }
        for e in &reg.equations {
            obs_exprs.extend(e.psi.iter().cloned());
        }
        let obs_tape = Tape::compile(&obs_exprs, nsym, &model_consts);
        // Reconstruction maps: other states in a map stand for their estimates.
        let xhat_of = |e: &Expr| {
            e.substitute(&mut |s| {
                m_.states
                    .iter()
                    .position(|x| *x == s)
                    .map(|j| Expr::sym(sc.xhat_syms[j]))
            })
            .unwrap_or_else(|_| e.clone())
        };
        let mut routes = Vec::new();
        for &i in rc.order.iter().chain(&rc.not_delivered()) {
            let map = &rc.states[i];
            let tape = match (&map.via, &map.expr) {
                (Via::Theta | Via::None, _) | (_, None) => None,
                (_, Some(e)) => Some(Tape::compile(&[xhat_of(e)], nsym, &model_consts)),
            };
            let period = map
                .angle_factor
                .as_ref()
                .map(|a| 2.0 * std::f64::consts::PI / a.eval(&sc.model_values).abs());
            routes.push(Route {
                state: i,
                tape,
                period,
                last: sc.xi0[i],
            });
        }
        let mut recovery = Vec::new();
        let mut rec_exprs = Vec::new();
        for r in &reg.recovery {
            let mut entries = Vec::new();
            for (m, q, rr) in &r.entries {
                entries.push((*m, rec_exprs.len()));
                rec_exprs.push(q.clone());
                rec_exprs.push(rr.clone());
            }
            recovery.push((r.theta, entries));
        }
        let recovery_tape = Tape::compile(&rec_exprs, nsym, &model_consts);
        let scratch_len = [&h_tape, &f_tape, &ctrl_tape, &obs_tape, &recovery_tape]
            .into_iter()
            .chain(routes.iter().filter_map(|r| r.tape.as_ref()))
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

        ClosedLoop {
            n,
            nz,
            p,
            m,
            off_xi: n,
            off_phi,
            off_est,
            dim,
            phi_var,
            phi_slot,
            w_entries,
            w_rows,
            obs_out: vec![0.0; obs_tape.n_outputs()],
            h_tape,
            ctrl_tape,
            f_tape,
            obs_tape,
            scratch: vec![0.0; scratch_len],
            values: {
                let mut v = vec![f64::NAN; nsym];
                for (s, x) in &model_consts {
                    v[s.index()] = *x;
                }
                v
            },
            y_true: vec![0.0; m_.outputs.len()],
            u: vec![0.0; m_.inputs.len()],
            phi_now: vec![0.0; nz * nz],
            eta: vec![0.0; m],
            theta_hat: vec![0.0; nz],
            xhat: vec![0.0; n],
            estimator,
            theta_in_g: reg.theta_in_g.clone(),
            noise,
            sample: sc.sample,
            t_sym: sc.t_sym.index(),
            x_syms: idx(&m_.states),
            y_syms: idx(&m_.outputs),
            u_syms: idx(&m_.inputs),
            xi_syms: idx(&reg.xi),
            phi_syms: reg
                .phi
                .iter()
                .flat_map(|r| r.iter().map(|s| s.index()))
                .collect(),
            xhat_syms: idx(&sc.xhat_syms),
            zhat: vec![0.0; nz],
            zhat_cols: super::estimated_phi(d).collect(),
            z_syms: idx(&reg.z),
            zhat_syms: sc.zhat_syms.iter().map(|(k, s)| (*k, s.index())).collect(),
            routes,
            recovery,
            recovery_out: vec![0.0; recovery_tape.n_outputs()],
            recovery_tape,
            theta_syms: idx(&reg.theta),
            initial: (0..nz)
                .filter_map(|k| {
                    let c = reg.initial[k]?;
                    let g = reg.initial_in_g[k]?;
                    Some((k, g, c.index(), sc.xi0[k]))
                })
                .collect(),
        }
    }

    /// The initial state: `x(0)`, `ξ(0)`, `Φ(0) = I` (its varying entries), the estimator's.
    pub fn initial_state(&self, sc: &Scenario) -> Vec<f64> {
        let mut s = vec![0.0; self.dim];
        s[..self.n].copy_from_slice(&sc.x0);
        s[self.off_xi..self.off_xi + self.nz].copy_from_slice(&sc.xi0);
        for (k, (i, j)) in self.phi_var.iter().enumerate() {
            s[self.off_phi + k] = if i == j { 1.0 } else { 0.0 };
        }
        self.estimator.init(&mut s[self.off_est..]);
        s
    }

    /// Name of a state component (for error messages).
    pub fn state_name(&self, sc: &Scenario, k: usize) -> String {
        let d = &sc.design;
        if k < self.n {
            d.model.name_of(d.model.states[k]).to_string()
        } else if k < self.off_phi {
            format!(
                "xi{} (entry {} of the observer state ξ)",
                k - self.n + 1,
                k - self.n + 1
            )
        } else if k < self.off_est {
            let (i, j) = self.phi_var[k - self.off_phi];
            format!("Phi{}_{} (entry ({}, {}) of Φ)", i + 1, j + 1, i + 1, j + 1)
        } else {
            format!(
                "{} estimator's {}",
                self.estimator.name(),
                self.estimator.entry_name(k - self.off_est)
            )
        }
    }

    /// Evaluates every signal at `(t, s)`: measured outputs, Φ, estimates, `x̂`, `u`.
    fn signals(&mut self, t: f64, s: &[f64]) {
        let v = &mut self.values;
        v[self.t_sym] = t;
        for (k, &sym) in self.x_syms.iter().enumerate() {
            v[sym] = s[k];
        }
        self.h_tape.eval(v, &mut self.scratch, &mut self.y_true);
        let py = self.y_syms.len();
        let k = if self.noise.is_empty() {
            0
        } else {
            ((t / self.sample).floor() as usize).min(self.noise.len() / py.max(1) - 1)
        };
        for (j, &sym) in self.y_syms.iter().enumerate() {
            let e = if self.noise.is_empty() {
                0.0
            } else {
                self.noise[k * py + j]
            };
            v[sym] = self.y_true[j] + e;
        }
        for (i, &sym) in self.xi_syms.iter().enumerate() {
            v[sym] = s[self.off_xi + i];
        }
        for (q, slot) in self.phi_slot.iter().enumerate() {
            let x = match slot {
                Slot::Const(c) => *c,
                Slot::State(o) => s[*o],
            };
            self.phi_now[q] = x;
            v[self.phi_syms[q]] = x;
        }
        self.estimator.estimate(&s[self.off_est..], &mut self.eta);
        for (j, g) in self.theta_in_g.iter().enumerate() {
            self.theta_hat[j] = g.map_or(0.0, |g| self.eta[g]);
            v[self.theta_syms[j]] = self.theta_hat[j];
        }
        for &(k, g, c, xi0) in &self.initial {
            v[c] = self.eta[g];
            self.theta_hat[k] = xi0 - self.eta[g];
            v[self.theta_syms[k]] = self.theta_hat[k];
        }
        // θ entries that only enter products: least squares over their entries of G.
        if !self.recovery.is_empty() {
            self.recovery_tape
                .eval(v, &mut self.scratch, &mut self.recovery_out);
            for (j, entries) in &self.recovery {
                let (mut num, mut den) = (0.0, 0.0);
                for &(m, o) in entries {
                    let (q, r) = (self.recovery_out[o], self.recovery_out[o + 1]);
                    num += q * (self.eta[m] - r);
                    den += q * q;
                }
                self.theta_hat[*j] = if den > 0.0 { num / den } else { 0.0 };
            }
        }
        let nz = self.nz;
        for k in 0..nz {
            let mut z = s[self.off_xi + k];
            for j in 0..nz {
                z -= self.phi_now[k * nz + j] * self.theta_hat[j];
            }
            self.zhat[k] = z;
            v[self.z_syms[k]] = z;
        }
        for &(k, sym) in &self.zhat_syms {
            v[sym] = self.zhat[k];
        }
        for r in &mut self.routes {
            let mut x = match &r.tape {
                None => self.zhat[r.state],
                Some(tape) => {
                    let mut out = [0.0];
                    tape.eval(v, &mut self.scratch, &mut out);
                    out[0]
                }
            };
            // An angle from atan2 jumps by a period where the true angle winds past ±π/α:
            // take the branch nearest the last value, so x̂ is continuous in time.
            if let Some(p) = r.period {
                if x.is_finite() && r.last.is_finite() {
                    x += p * ((r.last - x) / p).round();
                }
                r.last = x;
            }
            self.xhat[r.state] = x;
            v[self.xhat_syms[r.state]] = x;
        }
        self.ctrl_tape.eval(v, &mut self.scratch, &mut self.u);
        for (j, &sym) in self.u_syms.iter().enumerate() {
            v[sym] = self.u[j];
        }
    }

    /// Fills one output row: t, x, x̂, x̃, θ̂, θ̃, y (measured), u.
    pub fn row(&mut self, t: f64, s: &[f64], theta: &[f64], row: &mut Vec<f64>) {
        self.signals(t, s);
        row.clear();
        row.push(t);
        row.extend_from_slice(&s[..self.n]);
        row.extend_from_slice(&self.xhat);
        row.extend(self.xhat.iter().zip(&s[..self.n]).map(|(a, b)| a - b));
        // An angle is delivered modulo its period: its error is too.
        for r in &self.routes {
            if let Some(p) = r.period {
                let e = &mut row[1 + 2 * self.n + r.state];
                *e -= p * (*e / p).round();
            }
        }
        row.extend_from_slice(&self.theta_hat);
        row.extend(self.theta_hat.iter().zip(theta).map(|(a, b)| a - b));
        row.extend(self.y_syms.iter().map(|&sym| self.values[sym]));
        row.extend_from_slice(&self.u);
        row.extend(self.zhat_cols.iter().map(|&k| self.zhat[k]));
    }

    /// The current regression `Y`, `ψ` at `(t, s)` (for excitation analysis).
    pub fn regression(&mut self, t: f64, s: &[f64], y: &mut [f64], psi: &mut [f64]) {
        self.signals(t, s);
        self.obs_tape
            .eval(&self.values, &mut self.scratch, &mut self.obs_out);
        let base = self.w_entries.len() + self.nz;
        y.copy_from_slice(&self.obs_out[base..base + self.p]);
        psi.copy_from_slice(&self.obs_out[base + self.p..base + self.p + self.p * self.m]);
    }

    /// The current `Φ` (after a call that evaluated the signals), row-major.
    pub fn phi(&self) -> &[f64] {
        &self.phi_now
    }

    /// Operations per right-hand side evaluation in the tapes (for the benchmark report).
    pub fn tape_ops(&self) -> usize {
        self.h_tape.len() + self.ctrl_tape.len() + self.f_tape.len() + self.obs_tape.len()
    }
}

impl OdeSystem for ClosedLoop {
    fn dim(&self) -> usize {
        self.dim
    }

    fn rhs(&mut self, t: f64, s: &[f64], ds: &mut [f64]) {
        self.signals(t, s);
        self.f_tape
            .eval(&self.values, &mut self.scratch, &mut ds[..self.n]);
        self.obs_tape
            .eval(&self.values, &mut self.scratch, &mut self.obs_out);
        let nz = self.nz;
        let nw = self.w_entries.len();
        // ξ̇ = W ξ + L
        for i in 0..nz {
            ds[self.off_xi + i] = self.obs_out[nw + i];
        }
        for (q, &(i, k)) in self.w_entries.iter().enumerate() {
            ds[self.off_xi + i] += self.obs_out[q] * s[self.off_xi + k];
        }
        // Φ̇ = W Φ, only the entries that vary.
        for (q, &(i, j)) in self.phi_var.iter().enumerate() {
            let mut acc = 0.0;
            for e in self.w_rows[i].clone() {
                let k = self.w_entries[e].1;
                acc += self.obs_out[e] * self.phi_now[k * nz + j];
            }
            ds[self.off_phi + q] = acc;
        }
        let base = nw + nz;
        let (y, psi) = self.obs_out[base..].split_at(self.p);
        self.estimator.derivative(
            &s[self.off_est..],
            y,
            &psi[..self.p * self.m],
            &mut ds[self.off_est..],
        );
    }
}
