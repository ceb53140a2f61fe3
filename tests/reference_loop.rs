//! A slow, obviously-correct reference of the closed loop, and the fast runtime compared
//! with it.
//!
//! The reference uses none of the runtime's tricks: `Φ` dense (all `n_z²` entries
//! integrated, whatever the structure says), `W`, `L`, `Y`, `ψ`, `h`, `f` and the controller
//! evaluated by walking the expression trees ([`Expr::eval`]), every estimator written as its
//! textbook formula on full matrices, `nalgebra` for the eigenvalues (`‖F‖₂`), determinants
//! and adjugates (as `Σ_j Π_{k≠j} λ_k v_j v_jᵀ` of a fresh symmetric eigendecomposition, no
//! warm start), and its own RK4 taking the same steps as the runtime's. It is the independent
//! evidence for "Sec. 5 reproduced" and for the structure of `Φ`, the skipped rows, the
//! tapes, the packed triangles and the warm-started Jacobi solver.
//!
//! The runtime must match it to 1e-9, relative to each signal's peak over the run.

use gpebo::estimation::EstimatorConfig as EstimatorSpec;
use gpebo::estimation::{Gain, LeastSquaresConfig, MatrixNorm};
use gpebo::observer::Via;
use gpebo::simulation::setup::Method;
use gpebo::simulation::{run, Recorder, Scenario, ScenarioFile};
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use std::path::Path;

/// The estimator's state, in full matrices.
#[derive(Clone)]
enum EstState {
    Gradient {
        eta: DVector<f64>,
    },
    Ls {
        eta: DVector<f64>,
        f: DMatrix<f64>,
        z: f64,
        /// DREM's θ for the indices (empty for LS alone).
        theta: DVector<f64>,
    },
    Kreisselmeier {
        omega: DMatrix<f64>,
        q: DVector<f64>,
        theta: DVector<f64>,
    },
    /// Least squares over the growing window: `∫ψᵀψ`, `∫ψᵀY`.
    FiniteTime {
        omega: DMatrix<f64>,
        b: DVector<f64>,
    },
}

/// The whole closed-loop state.
#[derive(Clone)]
struct State {
    x: DVector<f64>,
    xi: DVector<f64>,
    phi: DMatrix<f64>,
    est: EstState,
}

impl State {
    fn axpy(&self, h: f64, d: &State) -> State {
        let est = match (&self.est, &d.est) {
            (EstState::Gradient { eta }, EstState::Gradient { eta: de }) => {
                EstState::Gradient { eta: eta + de * h }
            }
            (
                EstState::Ls { eta, f, z, theta },
                EstState::Ls {
                    eta: de,
                    f: df,
                    z: dz,
                    theta: dt,
                },
            ) => EstState::Ls {
                eta: eta + de * h,
                f: f + df * h,
                z: z + dz * h,
                theta: theta + dt * h,
            },
            (
                EstState::Kreisselmeier { omega, q, theta },
                EstState::Kreisselmeier {
                    omega: dom,
                    q: dq,
                    theta: dt,
                },
            ) => EstState::Kreisselmeier {
                omega: omega + dom * h,
                q: q + dq * h,
                theta: theta + dt * h,
            },
            (EstState::FiniteTime { omega, b }, EstState::FiniteTime { omega: dom, b: db }) => {
                EstState::FiniteTime {
                    omega: omega + dom * h,
                    b: b + db * h,
                }
            }
            _ => unreachable!(),
        };
        State {
            x: &self.x + &d.x * h,
            xi: &self.xi + &d.xi * h,
            phi: &self.phi + &d.phi * h,
            est,
        }
    }
}

/// `det A` and `adj A` of a symmetric matrix from its eigendecomposition.
fn det_adj(a: &DMatrix<f64>) -> (f64, DMatrix<f64>) {
    let e = SymmetricEigen::new(a.clone());
    let lambda: Vec<f64> = e.eigenvalues.iter().copied().collect();
    det_adj_from(&lambda, &e.eigenvectors)
}

/// `Π λ_k` and `Σ_j (Π_{k≠j} λ_k) v_j v_jᵀ`: the determinant and the adjugate of
/// `V diag(λ) Vᵀ`, with no division (the matrix may be singular: at t = 0 it is 0).
fn det_adj_from(lambda: &[f64], v: &DMatrix<f64>) -> (f64, DMatrix<f64>) {
    let m = lambda.len();
    let det: f64 = lambda.iter().product();
    let mut adj = DMatrix::zeros(m, m);
    for j in 0..m {
        let c: f64 = (0..m).filter(|&k| k != j).map(|k| lambda[k]).product();
        let vj = v.column(j);
        adj += vj * vj.transpose() * c;
    }
    (det, adj)
}

/// What the controller and the output need at one instant.
struct Signals {
    theta_hat: DVector<f64>,
    xhat: DVector<f64>,
    y: Vec<f64>,
    u: Vec<f64>,
}

struct Reference<'a> {
    sc: &'a Scenario,
    nz: usize,
    m: usize,
    /// The last value of each state's estimate, the reference for unwrapping an angle.
    last: std::cell::RefCell<Vec<f64>>,
}

impl<'a> Reference<'a> {
    fn new(sc: &'a Scenario) -> Self {
        assert!(
            sc.noise.0.iter().all(|s| *s == 0.0),
            "the reference has no noise"
        );
        Reference {
            sc,
            nz: sc.design.immersion.nz(),
            m: sc.design.regression.g.len(),
            last: std::cell::RefCell::new(sc.xi0[..sc.design.model.n()].to_vec()),
        }
    }

    fn initial(&self) -> State {
        let (nz, m) = (self.nz, self.m);
        let est = match &self.sc.estimator {
            EstimatorSpec::Gradient { eta0, .. } => EstState::Gradient {
                eta: DVector::from_column_slice(eta0),
            },
            EstimatorSpec::LeastSquares(c) => EstState::Ls {
                eta: DVector::from_column_slice(&c.eta0),
                f: DMatrix::identity(m, m) / c.f0,
                z: 1.0,
                theta: DVector::zeros(0),
            },
            EstimatorSpec::LsDrem(c, d) => {
                let idx = indices(&d.indices, m);
                EstState::Ls {
                    eta: DVector::from_column_slice(&c.eta0),
                    f: DMatrix::identity(m, m) / c.f0,
                    z: 1.0,
                    theta: DVector::from_iterator(idx.len(), idx.iter().map(|&i| c.eta0[i])),
                }
            }
            EstimatorSpec::KreisselmeierDrem(c) => {
                let idx = indices(&c.indices, m);
                EstState::Kreisselmeier {
                    omega: DMatrix::zeros(m, m),
                    q: DVector::zeros(m),
                    theta: DVector::from_iterator(idx.len(), idx.iter().map(|&i| c.eta0[i])),
                }
            }
            EstimatorSpec::FiniteTime(_) => EstState::FiniteTime {
                omega: DMatrix::zeros(m, m),
                b: DVector::zeros(m),
            },
            other => panic!("the reference has no {:?}", other.kind()),
        };
        State {
            x: DVector::from_column_slice(&self.sc.x0),
            xi: DVector::from_column_slice(&self.sc.xi0),
            phi: DMatrix::identity(nz, nz),
            est,
        }
    }

    /// The estimate of η, by the estimator's own definition.
    fn eta(&self, s: &State) -> DVector<f64> {
        let m = self.m;
        match (&s.est, &self.sc.estimator) {
            (EstState::Gradient { eta }, _) => eta.clone(),
            (EstState::Ls { eta, .. }, EstimatorSpec::LeastSquares(_)) => eta.clone(),
            (EstState::Ls { eta, theta, .. }, EstimatorSpec::LsDrem(_, d)) => {
                let mut e = eta.clone();
                for (k, &i) in indices(&d.indices, m).iter().enumerate() {
                    e[i] = theta[k];
                }
                e
            }
            (EstState::Kreisselmeier { theta, .. }, EstimatorSpec::KreisselmeierDrem(c)) => {
                let mut e = DVector::from_column_slice(&c.eta0);
                for (k, &i) in indices(&c.indices, m).iter().enumerate() {
                    e[i] = theta[k];
                }
                e
            }
            // η0 + the least-squares solution in the directions with λ > δ λmax.
            (EstState::FiniteTime { omega, b }, EstimatorSpec::FiniteTime(c)) => {
                // η0 + D (the least-squares solution of the equilibrated D Ω D in the
                // directions with λ > δ λmax), D = diag(Ω)^(-1/2).
                let eta0 = DVector::from_column_slice(&c.eta0);
                let d = DVector::from_iterator(
                    m,
                    omega
                        .diagonal()
                        .iter()
                        .map(|v| if *v > 0.0 { 1.0 / v.sqrt() } else { 0.0 }),
                );
                let r = DVector::from_fn(m, |i, _| d[i]).component_mul(&(b - omega * &eta0));
                let scaled = DMatrix::from_fn(m, m, |i, j| d[i] * omega[(i, j)] * d[j]);
                let e = SymmetricEigen::new(scaled.clone());
                let lmax = e.eigenvalues.iter().copied().fold(0.0, f64::max);
                // Every direction excited: the plain solve, by Cholesky.
                if lmax > 0.0 && e.eigenvalues.iter().all(|&l| l > c.delta * lmax) {
                    if let Some(ch) = scaled.cholesky() {
                        return eta0 + d.component_mul(&ch.solve(&r));
                    }
                }
                let mut x = DVector::zeros(m);
                for (j, &l) in e.eigenvalues.iter().enumerate() {
                    if lmax > 0.0 && l > c.delta * lmax {
                        let v = e.eigenvectors.column(j);
                        x += v * (v.dot(&r) / l);
                    }
                }
                eta0 + d.component_mul(&x)
            }
            _ => unreachable!(),
        }
    }

    /// Sets every signal into `values` (by the scenario's symbols) and returns them.
    fn signals(&self, t: f64, s: &State, values: &mut Vec<f64>) -> Signals {
        let sc = self.sc;
        let d = &sc.design;
        let model = &d.model;
        let reg = &d.regression;
        let nz = self.nz;
        // The plant's outputs, with the plant's parameters.
        let mut plant = sc.plant_values.clone();
        plant.resize(sc.symbols.len(), f64::NAN);
        for (i, x) in model.states.iter().enumerate() {
            plant[x.index()] = s.x[i];
        }
        let y: Vec<f64> = model.output_maps.iter().map(|h| h.eval(&plant)).collect();
        values.clear();
        values.extend_from_slice(&sc.model_values);
        values.resize(sc.symbols.len(), f64::NAN);
        values[sc.t_sym.index()] = t;
        for (j, s_) in model.outputs.iter().enumerate() {
            values[s_.index()] = y[j];
        }
        for i in 0..nz {
            values[reg.xi[i].index()] = s.xi[i];
            for j in 0..nz {
                values[reg.phi[i][j].index()] = s.phi[(i, j)];
            }
        }
        let eta = self.eta(s);
        let mut theta_hat =
            DVector::from_iterator(nz, reg.theta_in_g.iter().map(|g| g.map_or(0.0, |g| eta[g])));
        // Homogeneous rows estimated through z_k(0): θ_k = ξ_k(0) − z_k(0).
        for k in 0..nz {
            if let (Some(c), Some(g)) = (reg.initial[k], reg.initial_in_g[k]) {
                theta_hat[k] = sc.xi0[k] - eta[g];
                values[c.index()] = eta[g];
            }
        }
        for (j, t) in reg.theta.iter().enumerate() {
            values[t.index()] = theta_hat[j];
        }
        // θ entries only in products: θ_j = Σ q (η − r) / Σ q², q and r evaluated directly.
        for r in &reg.recovery {
            let (mut num, mut den) = (0.0, 0.0);
            for (m_, q, rr) in &r.entries {
                let (q, rr) = (q.eval(values), rr.eval(values));
                num += q * (eta[*m_] - rr);
                den += q * q;
            }
            theta_hat[r.theta] = if den > 0.0 { num / den } else { 0.0 };
        }
        // ẑ = ξ − Φθ̂, dense; each state from its reconstruction map, evaluated directly.
        let zhat = &s.xi - &s.phi * &theta_hat;
        for (k, z) in reg.z.iter().enumerate() {
            values[z.index()] = zhat[k];
        }
        for (k, sym) in &sc.zhat_syms {
            values[sym.index()] = zhat[*k];
        }
        let rc = &d.reconstruction;
        let mut xhat = DVector::from_iterator(model.n(), zhat.iter().take(model.n()).copied());
        // In a map, another state stands for its estimate; the true states are not read.
        let mut route_values = values.clone();
        for x in &model.states {
            route_values[x.index()] = f64::NAN;
        }
        let mut last = self.last.borrow_mut();
        for &i in &rc.order {
            let map = &rc.states[i];
            let mut v = match (map.via, &map.expr) {
                (Via::Theta, _) | (_, None) => zhat[i],
                (_, Some(e)) => e.eval(&route_values),
            };
            if let Some(a) = &map.angle_factor {
                let p = 2.0 * std::f64::consts::PI / a.eval(&sc.model_values).abs();
                v += p * ((last[i] - v) / p).round();
                last[i] = v;
            }
            xhat[i] = v;
            route_values[model.states[i].index()] = v;
        }
        for (i, sym) in sc.xhat_syms.iter().enumerate() {
            values[sym.index()] = xhat[i];
        }
        let u: Vec<f64> = sc.controller.iter().map(|e| e.eval(values)).collect();
        for (j, sym) in model.inputs.iter().enumerate() {
            values[sym.index()] = u[j];
        }
        Signals {
            theta_hat,
            xhat,
            y,
            u,
        }
    }

    fn rhs(&self, t: f64, s: &State, values: &mut Vec<f64>) -> State {
        let sc = self.sc;
        let d = &sc.design;
        let model = &d.model;
        let reg = &d.regression;
        let (nz, m) = (self.nz, self.m);
        let sig = self.signals(t, s, values);
        // Plant: f(x, u) with y = h(x, u), the plant's parameters.
        let mut plant = sc.plant_values.clone();
        plant.resize(sc.symbols.len(), f64::NAN);
        for (i, x) in model.states.iter().enumerate() {
            plant[x.index()] = s.x[i];
        }
        for (j, y) in model.outputs.iter().enumerate() {
            plant[y.index()] = sig.y[j];
        }
        for (j, u) in model.inputs.iter().enumerate() {
            plant[u.index()] = sig.u[j];
        }
        let dx = DVector::from_iterator(model.n(), model.dynamics.iter().map(|f| f.eval(&plant)));
        // Observer: ξ̇ = Wξ + L, Φ̇ = WΦ, all entries.
        let w = DMatrix::from_fn(nz, nz, |i, j| d.immersion.w[i][j].eval(values));
        let l = DVector::from_iterator(nz, d.immersion.l.iter().map(|e| e.eval(values)));
        let dxi = &w * &s.xi + l;
        let dphi = &w * &s.phi;
        // Regression.
        let p = reg.equations.len();
        let yv = DVector::from_iterator(p, reg.equations.iter().map(|e| e.y.eval(values)));
        let psi = DMatrix::from_fn(p, m, |r, c| reg.equations[r].psi[c].eval(values));
        let est = match (&s.est, &sc.estimator) {
            (EstState::Gradient { eta }, EstimatorSpec::Gradient { gamma, .. }) => {
                let g = DMatrix::from_diagonal(&DVector::from_vec(expand(gamma, m)));
                EstState::Gradient {
                    eta: g * psi.transpose() * (&yv - &psi * eta),
                }
            }
            (EstState::Ls { eta, f, z, theta }, EstimatorSpec::LeastSquares(c)) => {
                let (de, df, dz) = ls_rhs(c, &psi, &yv, eta, f, *z);
                EstState::Ls {
                    eta: de,
                    f: df,
                    z: dz,
                    theta: DVector::zeros(theta.len()),
                }
            }
            (EstState::Ls { eta, f, z, theta }, EstimatorSpec::LsDrem(c, dc)) => {
                let (de, df, dz) = ls_rhs(c, &psi, &yv, eta, f, *z);
                // Δ = det(I − z f0 F), 𝒴 = adj(I − z f0 F)(η̂ − z f0 F η0).
                let zf0 = z * c.f0;
                // The eigenvectors of A are those of F and its eigenvalues 1 − z f0 μ: taken
                // from F's decomposition. (Decomposing A itself loses the small z f0 μ to
                // rounding next to 1: it moves θ̂ by up to 5e-5 of θ on Bernard 7.1.)
                let e = SymmetricEigen::new(f.clone());
                let lambda: Vec<f64> = e.eigenvalues.iter().map(|mu| 1.0 - zf0 * mu).collect();
                let (delta, adj) = det_adj_from(&lambda, &e.eigenvectors);
                let eta0 = DVector::from_column_slice(&c.eta0);
                let ycal = adj * (eta - f * &eta0 * zf0);
                let idx = indices(&dc.indices, m);
                let gam = expand(&dc.gamma, idx.len());
                let dt = DVector::from_iterator(
                    idx.len(),
                    idx.iter()
                        .enumerate()
                        .map(|(k, &i)| gam[k] * delta * (ycal[i] - delta * theta[k])),
                );
                EstState::Ls {
                    eta: de,
                    f: df,
                    z: dz,
                    theta: dt,
                }
            }
            (EstState::Kreisselmeier { omega, q, theta }, EstimatorSpec::KreisselmeierDrem(c)) => {
                let dom = -omega * c.a + psi.transpose() * &psi;
                let dq = -q * c.a + psi.transpose() * &yv;
                let (delta, adj) = det_adj(omega);
                let ycal = adj * q;
                let idx = indices(&c.indices, m);
                let gam = expand(&c.gamma, idx.len());
                let dt = DVector::from_iterator(
                    idx.len(),
                    idx.iter()
                        .enumerate()
                        .map(|(k, &i)| gam[k] * delta * (ycal[i] - delta * theta[k])),
                );
                EstState::Kreisselmeier {
                    omega: dom,
                    q: dq,
                    theta: dt,
                }
            }
            (EstState::FiniteTime { .. }, EstimatorSpec::FiniteTime(_)) => EstState::FiniteTime {
                omega: psi.transpose() * &psi,
                b: psi.transpose() * &yv,
            },
            _ => unreachable!(),
        };
        State {
            x: dx,
            xi: dxi,
            phi: dphi,
            est,
        }
    }

    /// The condition number of the least-squares problem the finite-time estimator solves
    /// (`λmax/λmin` of the equilibrated `DΩD`); 1 for the others, whose estimates are ODE
    /// states and not solutions of a linear system. Infinite while some direction is not yet
    /// excited: the estimate is then a projection on the directions above the threshold, and
    /// which directions those are is decided by rounding for an eigenvalue near it, so the
    /// two implementations need not agree there.
    fn conditioning(&self, s: &State) -> f64 {
        let (EstState::FiniteTime { omega, .. }, EstimatorSpec::FiniteTime(c)) =
            (&s.est, &self.sc.estimator)
        else {
            return 1.0;
        };
        let m = self.m;
        let d: Vec<f64> = (0..m)
            .map(|i| {
                let v = omega[(i, i)];
                if v > 0.0 {
                    1.0 / v.sqrt()
                } else {
                    0.0
                }
            })
            .collect();
        let scaled = DMatrix::from_fn(m, m, |i, j| d[i] * omega[(i, j)] * d[j]);
        let e = SymmetricEigen::new(scaled);
        let lmax = e.eigenvalues.iter().copied().fold(0.0, f64::max);
        let lmin = e.eigenvalues.iter().copied().fold(f64::INFINITY, f64::min);
        if lmax > 0.0 && lmin > c.delta * lmax {
            lmax / lmin
        } else {
            f64::INFINITY
        }
    }

    /// Classical RK4 from `t0` to `t1` with the runtime's step rule (steps of `dt`, a
    /// remainder below `1e-9 dt` merged into the last step).
    fn advance(&self, s: &mut State, t0: f64, t1: f64, dt: f64, values: &mut Vec<f64>) {
        let span = t1 - t0;
        let mut steps = (span / dt).ceil().max(1.0) as u64;
        if steps > 1 && span - (steps - 1) as f64 * dt <= 1e-9 * dt {
            steps -= 1;
        }
        for k in 0..steps {
            let ta = t0 + k as f64 * dt;
            let tb = if k + 1 == steps {
                t1
            } else {
                t0 + (k + 1) as f64 * dt
            };
            let h = tb - ta;
            let k1 = self.rhs(ta, s, values);
            let k2 = self.rhs(ta + h / 2.0, &s.axpy(h / 2.0, &k1), values);
            let k3 = self.rhs(ta + h / 2.0, &s.axpy(h / 2.0, &k2), values);
            let k4 = self.rhs(ta + h, &s.axpy(h, &k3), values);
            *s = s
                .axpy(h / 6.0, &k1)
                .axpy(h / 3.0, &k2)
                .axpy(h / 3.0, &k3)
                .axpy(h / 6.0, &k4);
        }
    }
}

fn ls_rhs(
    c: &LeastSquaresConfig,
    psi: &DMatrix<f64>,
    yv: &DVector<f64>,
    eta: &DVector<f64>,
    f: &DMatrix<f64>,
    z: f64,
) -> (DVector<f64>, DMatrix<f64>, f64) {
    let m = eta.len();
    // χ = χ0 (1 − ‖F‖/k), with the norm and the default k = ‖I/f0‖.
    let (norm, k0) = match c.norm {
        MatrixNorm::Spectral => (
            SymmetricEigen::new(f.clone())
                .eigenvalues
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max),
            1.0 / c.f0,
        ),
        MatrixNorm::Frobenius => (f.norm(), (m as f64).sqrt() / c.f0),
    };
    let chi = c.chi0 * (1.0 - norm / c.k.unwrap_or(k0));
    let de = f * psi.transpose() * (yv - psi * eta) * c.gamma;
    let df = -(f * psi.transpose() * psi * f) * c.gamma + f * chi;
    // F is symmetric by definition; keep its derivative so in floating point too.
    let df = (&df + df.transpose()) * 0.5;
    (de, df, -chi * z)
}

fn indices(idx: &Option<Vec<usize>>, m: usize) -> Vec<usize> {
    idx.clone().unwrap_or_else(|| (0..m).collect())
}

fn expand(g: &Gain, n: usize) -> Vec<f64> {
    g.expand("gamma", n).unwrap()
}

/// The states whose `x̂` is compared: all of them (the reference forms each from the design's
/// reconstruction map, evaluated directly; a state not delivered is `ẑ_i`, as the runtime
/// records it).
fn states_from_theta(sc: &Scenario) -> Vec<usize> {
    (0..sc.design.model.n()).collect()
}

/// Largest deviation, relative to each signal's peak over the run.
#[derive(Default, Debug)]
struct Deviation {
    x: f64,
    theta: f64,
    xhat: f64,
}

fn compare(path: &str, horizon: Option<f64>) -> Deviation {
    compare_with_last(path, horizon).0
}

/// The deviation over the run, and at its last sample (each relative to the run's peak).
fn compare_with_last(path: &str, horizon: Option<f64>) -> (Deviation, Deviation) {
    let file = ScenarioFile::read(Path::new(path)).unwrap();
    let mut sc = Scenario::resolve(file).unwrap_or_else(|e| panic!("{path}: {e}"));
    // The reference checks the arithmetic of the loop: the comparison scenarios' measurement
    // noise is left out of both.
    sc.noise.0.fill(0.0);
    compare_scenario(path, sc, horizon)
}

/// As [`compare_with_last`], for a scenario already resolved (a variant of a bundled one).
fn compare_scenario(path: &str, mut sc: Scenario, horizon: Option<f64>) -> (Deviation, Deviation) {
    if let Some(h) = horizon {
        sc.t_end = sc.t_end.min(h);
    }
    let Method::Rk4 { dt } = sc.method else {
        panic!("{path}: the reference integrates with RK4 only")
    };
    let mut rec = Recorder::default();
    // A run that stops (maglev_paper's unstable loop) is compared up to where it stopped.
    let (_, _result) = run(&sc, &mut [&mut rec]);
    let (n, nz) = (sc.design.model.n(), sc.design.immersion.nz());
    let rf = Reference::new(&sc);
    let mut s = rf.initial();
    let mut values = Vec::new();
    let compared = states_from_theta(&sc);
    let rows: Vec<&[f64]> = rec.data.chunks(rec.width).collect();
    // (fast, reference) per sample, per group.
    let mut xs = Vec::new();
    let mut thetas = Vec::new();
    let mut xhats = Vec::new();
    let mut weights = Vec::new();
    let mut t = 0.0;
    for (k, row) in rows.iter().enumerate() {
        let t_row = row[0];
        if k > 0 {
            rf.advance(&mut s, t, t_row, dt, &mut values);
            t = t_row;
        }
        let sig = rf.signals(t, &s, &mut values);
        // A solve with condition number κ is only determined to about c m κ ε (the forward
        // error bound of a backward-stable solve, c a small constant; Ω is integrated in
        // another order here): the comparison allows 4 m κ ε above its 1e-9 (finite-time
        // estimator; κ = 1 for the others). Measured on the SMIB scenario: 1.2 m κ ε.
        let m = sc.design.regression.g.len() as f64;
        weights.push((rf.conditioning(&s) * 4.0 * m * f64::EPSILON / 1e-9).max(1.0));
        xs.push((row[1..1 + n].to_vec(), s.x.as_slice().to_vec()));
        thetas.push((
            row[1 + 3 * n..1 + 3 * n + nz].to_vec(),
            sig.theta_hat.as_slice().to_vec(),
        ));
        xhats.push((
            compared.iter().map(|&i| row[1 + n + i]).collect::<Vec<_>>(),
            compared.iter().map(|&i| sig.xhat[i]).collect::<Vec<_>>(),
        ));
    }
    let theta_size = sc.theta.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    let last = |v: &[(Vec<f64>, Vec<f64>)], floor: f64| {
        let peak = v
            .iter()
            .flat_map(|s| s.1.iter().map(|x| x.abs()))
            .fold(floor, f64::max);
        let (a, b) = v.last().unwrap();
        a.iter()
            .zip(b)
            .map(|(a, b)| (a - b).abs() / peak.max(1e-300))
            .fold(0.0, f64::max)
    };
    (
        Deviation {
            x: deviation(&xs, 0.0, &weights),
            theta: deviation(&thetas, theta_size, &weights),
            xhat: deviation(&xhats, 0.0, &weights),
        },
        Deviation {
            x: last(&xs, 0.0),
            theta: last(&thetas, theta_size),
            xhat: last(&xhats, 0.0),
        },
    )
}

/// `max |fast − ref|` over the run, relative to the peak of `|ref|` over the run and over
/// the group's components, and at least `floor` (for θ̂: the size of the true θ, so that
/// an estimate still at round-off level while DREM's Δ is tiny is measured against what it
/// estimates, not against its own round-off).
fn deviation(samples: &[(Vec<f64>, Vec<f64>)], floor: f64, weights: &[f64]) -> f64 {
    let peak = samples
        .iter()
        .flat_map(|s| s.1.iter().map(|v| v.abs()))
        .fold(floor, f64::max)
        .max(1e-300);
    let mut worst = 0.0f64;
    for ((fast, reference), w) in samples.iter().zip(weights) {
        for (a, b) in fast.iter().zip(reference) {
            let d = (a - b).abs() / peak / w;
            worst = worst.max(if d.is_nan() { f64::INFINITY } else { d });
        }
    }
    worst
}

fn assert_matches(path: &str, horizon: Option<f64>) {
    let d = compare(path, horizon);
    eprintln!("{path}: {d:?}");
    for (what, v) in [("x", d.x), ("theta_hat", d.theta), ("x_hat", d.xhat)] {
        assert!(
            v <= 1e-9,
            "{path}: {what} deviates from the reference by {v:.3e}"
        );
    }
}

/// Every bundled scenario over its whole horizon (maglev: see below), Sec. 5.2's prismatic
/// robot (40 s) among them.
#[test]
fn every_bundled_scenario_matches_the_reference() {
    let mut paths: Vec<_> = std::fs::read_dir("scenarios")
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    paths.sort();
    assert!(paths.len() >= 10);
    for p in paths {
        let path = p.to_str().unwrap();
        if path.ends_with("/prismatic_robot_compare.toml") {
            // The finite-time estimator switches a direction in when its eigenvalue passes
            // δ = 1e-10 of the largest: the estimate there is exact to about ε/δ = 2e-6 of
            // its size, so two correct implementations part by up to that at the switch and
            // agree again as data accumulate (measured: θ̂ 1.7e-8 at most, 1.7e-12 at the end;
            // x̂ 1e-12 throughout).
            let (whole, last) = compare_with_last(path, None);
            eprintln!("{path}: {whole:?}, at the end {last:?}");
            assert!(
                whole.x <= 1e-9 && whole.theta <= 2e-6 && whole.xhat <= 1e-9,
                "{whole:?}"
            );
            assert!(last.theta <= 1e-9 && last.xhat <= 1e-9, "{last:?}");
            continue;
        }
        // maglev_compare is the same loop from another estimate (and without its noise here).
        let horizon = (path.ends_with("/maglev.toml") || path.ends_with("/maglev_compare.toml"))
            .then_some(MAGLEV_AGREEMENT);
        assert_matches(path, horizon);
    }
}

/// Up to where the corrected maglev loop agrees with the reference to 1e-9.
///
/// From about 0.6 s (DREM's Δ rising through 0.05 while `‖F‖` sits at its bound `k = 1000`,
/// with the eigenvalues of `F` spread from 1e3 to 2e-6) the runtime and the reference part by
/// up to 4e-6 of the peak of `x` and 4e-5 of the peak of θ̂ before both converge again; see
/// docs/testing.md.
const MAGLEV_AGREEMENT: f64 = 0.55;

/// Sec. 5.1 (corrected), up to [`MAGLEV_AGREEMENT`].
#[test]
fn maglev_matches_the_reference_until_drem_takes_over() {
    assert_matches("scenarios/maglev.toml", Some(MAGLEV_AGREEMENT));
}

/// The whole maglev run: the deviation stays within 1e-5 of the peak of `x` and 1e-4 of θ̂
/// (the ill-conditioned stretch, documented above), and θ̂ agrees to 1e-9 at the end.
#[test]
fn maglev_whole_run_agrees_at_the_end() {
    let (d, last) = compare_with_last("scenarios/maglev.toml", None);
    assert!(d.x < 1e-5 && d.xhat < 1e-5 && d.theta < 1e-4, "{d:?}");
    assert!(last.theta < 1e-9, "{last:?}");
}

/// A bundled scenario with its `[estimator]` block replaced.
fn with_estimator(base: &str, block: &str) -> Scenario {
    let text = std::fs::read_to_string(format!("scenarios/{base}")).unwrap();
    let start = text.find("[estimator]").unwrap();
    let end = start + text[start + 1..].find("\n[").unwrap() + 1;
    let text = format!("{}{}{}", &text[..start], block, &text[end..]);
    let file = ScenarioFile::parse(
        base,
        std::sync::Arc::new(text),
        Some(Path::new("scenarios")),
    )
    .unwrap();
    Scenario::resolve(file).unwrap()
}

/// The estimators no bundled scenario uses, and the Frobenius norm: gradient (PMSM, 2 s),
/// Kreisselmeier+DREM (Bernard 7.1, 6 s), LS+DREM with `norm = "frobenius"` (Remark 4, 8 s).
#[test]
fn other_estimators_match_the_reference() {
    for (base, block, horizon) in [
        ("pmsm.toml", "[estimator]\nkind = \"gradient\"\ngamma = 30.0\n", 2.0),
        (
            "bernard_7_1.toml",
            "[estimator]\nkind = \"kreisselmeier+drem\"\na = 1.0\ngamma_i = 1e3\n",
            // Until DREM has converged (≈ 6 s); later the two part by up to 3.6e-9 of θ at
            // 8 s, as the conditioning of Ω (θ* = Ω⁻¹q, Ω graded) allows.
            6.0,
        ),
        (
            "remark4.toml",
            "[estimator]\nkind = \"ls+drem\"\ngamma = 100.0\nchi0 = 5.0\nf0 = 10.0\nk = 100.0\nnorm = \"frobenius\"\neta0 = 0.0\ngamma_i = 100.0\n",
            8.0,
        ),
    ] {
        let sc = with_estimator(base, block);
        let (d, _) = compare_scenario(base, sc, Some(horizon));
        eprintln!("{base} ({}): {d:?}", block.lines().nth(1).unwrap());
        for (what, v) in [("x", d.x), ("theta_hat", d.theta), ("x_hat", d.xhat)] {
            assert!(v <= 1e-9, "{base}: {what} deviates from the reference by {v:.3e}");
        }
    }
}

/// Every bundled scenario over its whole horizon: prints the deviations (the figures of
/// docs/testing.md); run by hand with `--ignored --nocapture`.
#[test]
#[ignore]
fn every_bundled_scenario_whole_run_deviations() {
    let mut paths: Vec<_> = std::fs::read_dir("scenarios")
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    paths.sort();
    for p in paths {
        let path = p.to_str().unwrap();
        let (d, last) = compare_with_last(path, None);
        eprintln!("{path}: whole run {d:?}, at the end {last:?}");
    }
}
