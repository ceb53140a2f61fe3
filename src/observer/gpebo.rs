//! The GPEBO at run time: `ξ̇ = W(y,u) ξ + L(y,u)`, the varying entries of `Φ̇ = W Φ`, the
//! estimator of `θ` on the regression `Y = ψ G(θ)`, and the reconstruction
//! `x̂ = D(ξ − Φθ̂)` (or the design's other route per state), driven by measured `(t, u, y)`
//! only. Every expression is compiled into a tape once; an update evaluates tapes and small
//! loops only (no allocation, no tree-walking).

use super::{StateObserver, Via};
use crate::compile::{Registers, Tape};
use crate::design::Design;
use crate::estimation::{Estimator, EstimatorConfig, EstimatorConfigError};
use crate::expr::{Expr, SymId, SymbolKind, SymbolTable};

/// Where an entry of `Φ` comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Slot {
    /// Structurally constant.
    Const(f64),
    /// Integrated, at this offset of the observer's state.
    State(usize),
}

/// The symbols an observer's expressions are written in: the regression's, plus `t`, the
/// estimates `x_i_hat` (reconstruction maps read other states' estimates) and the estimates
/// of the extra coordinates (`phi1_hat` and a readable alias such as `sin_x1_hat`).
///
/// A scenario extends this table (controller constants), so its symbols keep these ids.
#[derive(Clone, Debug)]
pub struct RuntimeSymbols {
    /// The table.
    pub table: SymbolTable,
    /// `t`.
    pub t: SymId,
    /// `x1_hat`, ... in state order.
    pub x_hat: Vec<SymId>,
    /// Estimates of the extra coordinates: `(row k of z, symbol)`, `phiK_hat` and an alias.
    pub z_hat: Vec<(usize, SymId)>,
}

impl RuntimeSymbols {
    /// The runtime symbols of a design.
    pub fn of(design: &Design) -> Self {
        let model = &design.model;
        let n = model.n();
        let mut table = design.regression.symbols.clone();
        let t = table.add_fresh("t", SymbolKind::Signal(0));
        let x_hat = model
            .states
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let id = table.add_fresh(
                    &format!("{}_hat", model.name_of(*s)),
                    SymbolKind::Signal(1 + i),
                );
                table.set_latex(id, format!("\\hat{{{}}}", model.symbols.latex(*s)));
                id
            })
            .collect();
        let mut z_hat = Vec::new();
        for k in estimated_extra(design) {
            let c = &design.immersion.phi[k - n];
            let id = table.add_fresh(&format!("phi{}_hat", k - n + 1), SymbolKind::Signal(0));
            table.set_latex(id, format!("\\hat{{\\phi}}_{{{}}}", k - n + 1));
            z_hat.push((k, id));
            if let Some(alias) = coordinate_alias(&c.monomial.to_expr().to_text(&model.symbols)) {
                if let Some(id) = table.try_add(&alias, SymbolKind::Signal(0)) {
                    z_hat.push((k, id));
                }
            }
        }
        RuntimeSymbols {
            table,
            t,
            x_hat,
            z_hat,
        }
    }
}

/// The rows `k ≥ n` of `z` (extra coordinates) whose estimate the design delivers.
pub fn estimated_extra(d: &Design) -> impl Iterator<Item = usize> + '_ {
    let n = d.model.n();
    d.reconstruction
        .estimated_coordinates
        .iter()
        .copied()
        .filter(move |&k| k >= n)
}

/// A readable identifier for the estimate of a coordinate: `sin(x1)` → `sin_x1_hat`,
/// `x5^2` → `x5_pow2_hat`, `x1*x2` → `x1_x2_hat`; `None` when the text does not make a short
/// identifier.
pub fn coordinate_alias(monomial: &str) -> Option<String> {
    let mut s = String::new();
    for c in monomial.chars() {
        match c {
            'a'..='z' | 'A'..='Z' | '0'..='9' | '_' => s.push(c),
            '^' => s.push_str("_pow"),
            '*' | '(' | ',' => s.push('_'),
            ')' | ' ' => {}
            _ => return None,
        }
    }
    let s = format!("{}_hat", s.trim_end_matches('_'));
    (s.len() <= 40 && s.starts_with(|c: char| c.is_ascii_alphabetic())).then_some(s)
}

/// Why an observer could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ObserverError {
    /// The design has no separable regression equation, so nothing estimates `θ`.
    #[error("the design has no separable regression equation to estimate from")]
    NoRegression,
    /// DREM was asked for but no entry of `G` is one it can estimate.
    #[error("no entry of G is a θ entry: DREM has nothing to estimate")]
    NothingForDrem,
    /// A vector has the wrong length.
    #[error("{what} has {got} entries, expected {expected}")]
    Length {
        /// Which vector.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length needed.
        expected: usize,
    },
    /// A value is NaN or infinite.
    #[error("{what} contains {value}")]
    NonFinite {
        /// Which vector.
        what: &'static str,
        /// The value.
        value: f64,
    },
    /// A value has the wrong sign.
    #[error("{what} must be {need}, got {value}")]
    Sign {
        /// Which vector.
        what: &'static str,
        /// The value.
        value: f64,
        /// "positive" or "non-negative".
        need: &'static str,
    },
    /// A model's `f` or `h` has no derivative (an EKF needs its Jacobians).
    #[error("the model's dynamics or outputs are not differentiable (min, max or clamp): an EKF needs their Jacobians")]
    NoDerivative,
    /// An observer needs settings the caller did not give.
    #[error("the {observer} needs {what}")]
    MissingSettings {
        /// Which observer.
        observer: &'static str,
        /// What it needs.
        what: &'static str,
    },
    /// The controller reads an estimate this observer does not give.
    #[error("the controller reads `{name}`, an estimate only the GPEBO gives (the {observer} estimates x)")]
    ReadsExtra {
        /// Which observer.
        observer: &'static str,
        /// The estimate read.
        name: String,
    },
    /// Bad estimator settings.
    #[error("estimator: {0}")]
    Estimator(#[from] EstimatorConfigError),
}

/// The runtime form of one state's reconstruction map.
#[derive(Clone, Debug)]
struct Route {
    state: usize,
    /// `None`: `x̂_i = ẑ_i` (the theta route, and the observer's value of a state it does not
    /// deliver); otherwise a one-output tape.
    tape: Option<Tape>,
    /// Period of an angle from `atan2`, kept continuous across evaluations.
    period: Option<f64>,
    /// The last value of the angle, the reference for unwrapping.
    last: f64,
    /// Its value at the start (to reset).
    first: f64,
}

/// The entries of `G` DREM estimates: the θ entries, the initial values of homogeneous rows
/// and the entries θ entries are recovered from.
pub fn drem_indices(design: &Design) -> Vec<usize> {
    let reg = &design.regression;
    let mut indices: Vec<usize> = reg.theta_in_g.iter().flatten().copied().collect();
    for m in reg.initial_in_g.iter().flatten().copied().chain(
        reg.recovery
            .iter()
            .flat_map(|r| r.entries.iter().map(|e| e.0)),
    ) {
        if !indices.contains(&m) {
            indices.push(m);
        }
    }
    indices
}

/// The GPEBO of a design, ready to run: its state is `ξ`, the varying entries of `Φ` and the
/// estimator's state, in that order ([`StateObserver::state_dim`] entries).
///
/// Build it with [`Gpebo::new`]; drive it through [`StateObserver`], or sample by sample
/// through [`super::Observer`].
pub struct Gpebo {
    n: usize,
    nz: usize,
    p: usize,
    m: usize,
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
    /// W's non-zero entries, L, Y, ψ.
    tape: Tape,
    tape_out: Vec<f64>,
    /// W's non-zero entries and L only, when the estimator has no state (see `build`).
    flow_tape: Option<Tape>,
    scratch: Vec<f64>,
    /// Registers of `tape` and of `flow_tape`, their constants written once (the tapes
    /// evaluated at every stage).
    tape_regs: Registers,
    flow_regs: Option<Registers>,
    values: Vec<f64>,
    phi_now: Vec<f64>,
    eta: Vec<f64>,
    theta_hat: Vec<f64>,
    x_hat: Vec<f64>,
    estimator: Box<dyn Estimator + Send>,
    estimator_kind: &'static str,
    theta_in_g: Vec<Option<usize>>,
    t_sym: usize,
    y_syms: Vec<usize>,
    u_syms: Vec<usize>,
    xi_syms: Vec<usize>,
    phi_syms: Vec<usize>,
    x_hat_syms: Vec<usize>,
    theta_syms: Vec<usize>,
    /// `ẑ = ξ − Φθ̂` (rows nobody reads are not computed).
    z_hat: Vec<f64>,
    /// The rows of `ẑ` that are read, each with its structurally non-zero columns of `Φ`.
    z_hat_rows: Vec<(usize, Vec<usize>)>,
    /// Symbols of the coordinates `z_k` the reconstruction maps read (standing for `ẑ_k`).
    z_syms: Vec<usize>,
    /// Estimates of the extra coordinates, in the order of [`estimated_extra`].
    extra_rows: Vec<usize>,
    extra: Vec<f64>,
    /// Estimates of the extra coordinates as symbols: (row of z, symbol).
    z_hat_syms: Vec<(usize, usize)>,
    /// How each state is delivered, in evaluation order.
    routes: Vec<Route>,
    /// Period of each state's angle, if it is one.
    periods: Vec<Option<f64>>,
    /// θ entries recovered from products: `(j, [(m, output index of q_m)])`; the tape
    /// gives `q_m, r_m` in pairs.
    recovery: Vec<(usize, Vec<(usize, usize)>)>,
    recovery_tape: Tape,
    recovery_out: Vec<f64>,
    /// Homogeneous rows estimated through their initial value: `(k, entry of G, symbol of
    /// z_k(0), ξ_k(0))`, so `θ̂_k = ξ_k(0) − ẑ_k(0)`.
    initial: Vec<(usize, usize, usize, f64)>,
    xi0: Vec<f64>,
}

impl std::fmt::Debug for Gpebo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpebo")
            .field("n", &self.n)
            .field("nz", &self.nz)
            .field("equations", &self.p)
            .field("unknowns", &self.m)
            .field("varying_phi", &self.phi_var)
            .field("estimator", &self.estimator_kind)
            .field("state_dim", &self.dim)
            .finish_non_exhaustive()
    }
}

fn idx(v: &[SymId]) -> Vec<usize> {
    v.iter().map(|s| s.index()).collect()
}

/// The expressions of the observer's one tape, in its order: `W`'s non-zero entries (row by
/// row), `L`, the regression's `Y`, then its `ψ` row by row; and the positions `(i, k)` of
/// those entries of `W`. Code generation writes the same tape.
pub(crate) fn observer_exprs(d: &Design) -> (Vec<(usize, usize)>, Vec<Expr>) {
    let nz = d.immersion.nz();
    let reg = &d.regression;
    let mut w_entries = Vec::new();
    let mut exprs = Vec::new();
    for i in 0..nz {
        for k in 0..nz {
            if !d.immersion.w[i][k].is_zero() {
                w_entries.push((i, k));
                exprs.push(d.immersion.w[i][k].clone());
            }
        }
    }
    exprs.extend(d.immersion.l.iter().cloned());
    exprs.extend(reg.equations.iter().map(|e| e.y.clone()));
    for e in &reg.equations {
        exprs.extend(e.psi.iter().cloned());
    }
    (w_entries, exprs)
}

/// A reconstruction map with every state replaced by its estimate (`x1` → `x1_hat`): other
/// states in a map stand for their estimates.
pub(crate) fn with_estimates(d: &Design, syms: &RuntimeSymbols, e: &Expr) -> Expr {
    e.substitute(&mut |s| {
        d.model
            .states
            .iter()
            .position(|x| *x == s)
            .map(|j| Expr::sym(syms.x_hat[j]))
    })
    .unwrap_or_else(|_| e.clone())
}

impl Gpebo {
    /// The GPEBO of `design` with the model's parameter values, `ξ(0) = xi0` and the
    /// estimator `estimator` (DREM's index set defaults to [`drem_indices`]).
    ///
    /// # Errors
    ///
    /// [`ObserverError`]: no regression, a wrong length or non-finite `ξ(0)`, bad gains.
    pub fn new(
        design: &Design,
        estimator: &EstimatorConfig,
        xi0: &[f64],
    ) -> Result<Gpebo, ObserverError> {
        let values = design.model.parameter_values();
        Self::with_parameters(design, estimator, xi0, &values)
    }

    /// As [`Gpebo::new`], with the model's parameters taken from `parameters` (indexed by
    /// the model's symbols, as [`crate::model::Model::parameter_values`] gives them).
    ///
    /// # Errors
    ///
    /// As [`Gpebo::new`].
    pub fn with_parameters(
        design: &Design,
        estimator: &EstimatorConfig,
        xi0: &[f64],
        parameters: &[f64],
    ) -> Result<Gpebo, ObserverError> {
        let syms = RuntimeSymbols::of(design);
        let reg = &design.regression;
        let nz = design.immersion.nz();
        if reg.equations.is_empty() {
            return Err(ObserverError::NoRegression);
        }
        if xi0.len() != nz {
            return Err(ObserverError::Length {
                what: "xi0",
                got: xi0.len(),
                expected: nz,
            });
        }
        if let Some(v) = xi0.iter().find(|v| !v.is_finite()) {
            return Err(ObserverError::NonFinite {
                what: "xi0",
                value: *v,
            });
        }
        let indices = drem_indices(design);
        if matches!(
            estimator.kind(),
            crate::estimation::EstimatorKind::LsDrem
                | crate::estimation::EstimatorKind::KreisselmeierDrem
        ) && indices.is_empty()
        {
            return Err(ObserverError::NothingForDrem);
        }
        if let EstimatorConfig::Fixed(eta) = estimator {
            if eta.len() != reg.g.len() {
                return Err(ObserverError::Length {
                    what: "the fixed η",
                    got: eta.len(),
                    expected: reg.g.len(),
                });
            }
        }
        let cfg = estimator.clone().with_default_indices(&indices);
        let built = cfg.build(reg.equations.len())?;
        // Parameter values and ξ(0) (homogeneous rows of nonlinear equations use it) are the
        // constants of the tapes.
        let mut values = vec![f64::NAN; syms.table.len()];
        let model = &design.model;
        for (s, _) in &model.parameters {
            values[s.index()] = parameters.get(s.index()).copied().unwrap_or(f64::NAN);
        }
        for (s, v) in reg.xi0.iter().zip(xi0) {
            values[s.index()] = *v;
        }
        Ok(Self::build(
            design,
            &syms,
            built,
            cfg.kind().name(),
            xi0,
            values,
        ))
    }

    /// Builds the runtime over `syms` (a scenario's table extends it) with the constant
    /// `values` (NaN where not constant).
    pub(crate) fn build(
        d: &Design,
        syms: &RuntimeSymbols,
        estimator: Box<dyn Estimator + Send>,
        estimator_kind: &'static str,
        xi0: &[f64],
        values: Vec<f64>,
    ) -> Gpebo {
        let model = &d.model;
        let reg = &d.regression;
        let (n, nz) = (model.n(), d.immersion.nz());
        let p = reg.equations.len();
        let m = reg.g.len();
        let nsym = syms.table.len();
        let consts: Vec<(SymId, f64)> = values
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .map(|(i, v)| (SymId(i as u32), *v))
            .collect();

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
            .chain(estimated_extra(d))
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
        let off_phi = nz;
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
        let off_est = off_phi + phi_var.len();
        let dim = off_est + estimator.state_dim();

        let (w_entries, exprs) = observer_exprs(d);
        let w_rows = (0..nz)
            .map(|i| {
                let start = w_entries.iter().position(|e| e.0 == i).unwrap_or(0);
                let len = w_entries.iter().filter(|e| e.0 == i).count();
                start..start + len
            })
            .collect();
        let tape = Tape::compile(&exprs, nsym, &consts);
        // An estimator without a state (a fixed η: the batch fit's passes) does not read Y, ψ
        // in the flow: W and L alone, a third of the work for maglev.
        let flow_tape = (estimator.state_dim() == 0)
            .then(|| Tape::compile(&exprs[..w_entries.len() + nz], nsym, &consts));
        let x_hat_of = |e: &Expr| with_estimates(d, syms, e);
        let mut routes = Vec::new();
        let mut periods = vec![None; n];
        for &i in rc.order.iter().chain(&rc.not_delivered()) {
            let map = &rc.states[i];
            let tape = match (&map.via, &map.expr) {
                (Via::Theta | Via::None, _) | (_, None) => None,
                (_, Some(e)) => Some(Tape::compile(&[x_hat_of(e)], nsym, &consts)),
            };
            let period = map
                .angle_factor
                .as_ref()
                .map(|a| 2.0 * std::f64::consts::PI / a.eval(&values).abs());
            periods[i] = period;
            routes.push(Route {
                state: i,
                tape,
                period,
                last: xi0[i],
                first: xi0[i],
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
        let recovery_tape = Tape::compile(&rec_exprs, nsym, &consts);
        let (tape_regs, flow_regs) = (tape.registers(), flow_tape.as_ref().map(Tape::registers));
        let scratch_len = [&tape, &recovery_tape]
            .into_iter()
            .chain(flow_tape.as_ref())
            .chain(routes.iter().filter_map(|r| r.tape.as_ref()))
            .map(|t| t.scratch_len())
            .max()
            .unwrap_or(0);
        // Read by: the theta route and undelivered states (ẑ_i), the maps (z_k), the
        // estimates of the extra coordinates.
        let mut rows: Vec<usize> = self_rows.clone();
        rows.extend(rc.coordinates_read.iter().copied());
        rows.extend(syms.z_hat.iter().map(|(k, _)| *k));
        rows.sort_unstable();
        rows.dedup();
        let z_hat_rows = rows
            .into_iter()
            .map(|k| {
                (
                    k,
                    (0..nz).filter(|&j| !d.structure.phi_zero[k][j]).collect(),
                )
            })
            .collect();
        let extra_rows: Vec<usize> = estimated_extra(d).collect();
        Gpebo {
            n,
            nz,
            p,
            m,
            off_phi,
            off_est,
            dim,
            phi_var,
            phi_slot,
            w_entries,
            w_rows,
            tape_out: vec![0.0; tape.n_outputs()],
            flow_tape,
            tape,
            scratch: vec![0.0; scratch_len],
            tape_regs,
            flow_regs,
            values,
            phi_now: vec![0.0; nz * nz],
            eta: vec![0.0; m],
            theta_hat: vec![0.0; nz],
            x_hat: vec![0.0; n],
            estimator,
            estimator_kind,
            theta_in_g: reg.theta_in_g.clone(),
            t_sym: syms.t.index(),
            y_syms: idx(&model.outputs),
            u_syms: idx(&model.inputs),
            xi_syms: idx(&reg.xi),
            phi_syms: reg
                .phi
                .iter()
                .flat_map(|r| r.iter().map(|s| s.index()))
                .collect(),
            x_hat_syms: idx(&syms.x_hat),
            theta_syms: idx(&reg.theta),
            z_hat: vec![f64::NAN; nz],
            z_hat_rows,
            z_syms: idx(&reg.z),
            extra: vec![f64::NAN; extra_rows.len()],
            extra_rows,
            z_hat_syms: syms.z_hat.iter().map(|(k, s)| (*k, s.index())).collect(),
            routes,
            periods,
            recovery,
            recovery_out: vec![0.0; recovery_tape.n_outputs()],
            recovery_tape,
            initial: (0..nz)
                .filter_map(|k| {
                    let c = reg.initial[k]?;
                    let g = reg.initial_in_g[k]?;
                    Some((k, g, c.index(), xi0[k]))
                })
                .collect(),
            xi0: xi0.to_vec(),
        }
    }

    /// The current `θ̂` (length `n_z`; entries the design does not estimate are 0).
    pub fn theta_hat(&self) -> &[f64] {
        &self.theta_hat
    }

    /// The current `Φ` (after an update), row-major `n_z × n_z`; entries of rows nobody
    /// reads are NaN.
    pub fn phi(&self) -> &[f64] {
        &self.phi_now
    }

    /// The current regression `Y` (length `p`) and `ψ` (`p × m`, row-major) at the point of
    /// the last [`StateObserver::estimate`] (for excitation analysis and batch fits).
    pub fn regression(&mut self, y: &mut [f64], psi: &mut [f64]) {
        self.tape
            .eval_with(&self.values, &mut self.tape_regs, &mut self.tape_out);
        let base = self.w_entries.len() + self.nz;
        y.copy_from_slice(&self.tape_out[base..base + self.p]);
        psi.copy_from_slice(&self.tape_out[base + self.p..base + self.p + self.p * self.m]);
    }

    /// Number of regression equations `p` and unknowns `m` (entries of `G`).
    pub fn regression_size(&self) -> (usize, usize) {
        (self.p, self.m)
    }

    /// Offsets of the parts of the state: `ξ` at 0, the varying entries of `Φ` at the first,
    /// the estimator's at the second.
    pub fn offsets(&self) -> (usize, usize) {
        (self.off_phi, self.off_est)
    }

    /// The varying entries `(i, j)` of `Φ`, in state order.
    pub fn varying_phi(&self) -> &[(usize, usize)] {
        &self.phi_var
    }

    /// Operations per evaluation of the observer's tapes (for the benchmark report).
    pub fn tape_ops(&self) -> usize {
        self.tape.len()
    }

    /// The estimates at the loaded point from `self.eta`: `θ̂` (the θ entries of `G`, the
    /// initial values, the recovered entries), `ẑ = ξ − Φθ̂`, the routes.
    fn reconstruct(&mut self, s: &[f64]) {
        let v = &mut self.values;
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
        // ẑ_k = ξ_k − Σ_j Φ_kj θ̂_j, for the rows someone reads, over the entries of Φ that
        // are not structurally zero.
        for (k, cols) in &self.z_hat_rows {
            let mut z = s[*k];
            for &j in cols {
                z -= self.phi_now[k * nz + j] * self.theta_hat[j];
            }
            self.z_hat[*k] = z;
            v[self.z_syms[*k]] = z;
        }
        for &(k, sym) in &self.z_hat_syms {
            v[sym] = self.z_hat[k];
        }
        for (e, &k) in self.extra.iter_mut().zip(&self.extra_rows) {
            *e = self.z_hat[k];
        }
        for r in &mut self.routes {
            let mut x = match &r.tape {
                None => self.z_hat[r.state],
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
            self.x_hat[r.state] = x;
            v[self.x_hat_syms[r.state]] = x;
        }
    }

    /// The estimates at `(t, u, y, s)` with `η̂ = eta` instead of the estimator's (what a
    /// state's estimate would be with another `η`: the batch fit's error band propagates
    /// through this). Allocation-free; afterwards [`StateObserver::x_hat`] and
    /// [`Gpebo::theta_hat`] are those of `eta` (call it again with the estimator's `η̂`, or
    /// [`StateObserver::estimate`], to go back).
    ///
    /// # Panics
    ///
    /// If `eta` does not have the `m` entries of `G`.
    pub fn estimate_at_eta(&mut self, t: f64, u: &[f64], y: &[f64], s: &[f64], eta: &[f64]) {
        self.load(t, u, y, s);
        self.eta.copy_from_slice(eta);
        self.reconstruct(s);
    }

    /// Whether every estimate is `x̂_i = ẑ_i = ξ_i − Φ_i θ̂` (the theta route for every state,
    /// no reconstruction map, no angle): `x̂` is then affine in `θ̂`, with the coefficients
    /// of [`Gpebo::x_hat_theta_sensitivity`].
    pub fn x_hat_affine_in_theta(&self) -> bool {
        self.routes
            .iter()
            .all(|r| r.tape.is_none() && r.period.is_none())
    }

    /// `∂x̂_i/∂θ̂_j = −Φ_ij` at the last point, row-major `n × n_z` into `out` (the rows of
    /// states the observer does not estimate are NaN). Meaningful when
    /// [`Gpebo::x_hat_affine_in_theta`].
    ///
    /// # Panics
    ///
    /// If `out` does not have `n · n_z` entries.
    pub fn x_hat_theta_sensitivity(&self, out: &mut [f64]) {
        let nz = self.nz;
        assert_eq!(
            out.len(),
            self.n * nz,
            "x_hat_theta_sensitivity: n·n_z entries"
        );
        out.fill(f64::NAN);
        for r in &self.routes {
            if r.state >= self.n {
                continue;
            }
            let row = &mut out[r.state * nz..(r.state + 1) * nz];
            row.fill(0.0);
            if let Some((_, cols)) = self.z_hat_rows.iter().find(|(k, _)| *k == r.state) {
                for &j in cols {
                    row[j] = -self.phi_now[r.state * nz + j];
                }
            }
        }
    }

    /// The current `η̂` (the estimate of `G(θ)`, length `m`).
    pub fn eta(&self) -> &[f64] {
        &self.eta
    }

    /// Sets the values of the symbols the tapes read (the observer's own values and the
    /// estimates), from `t, u, y` and the state.
    fn load(&mut self, t: f64, u: &[f64], y: &[f64], s: &[f64]) {
        let v = &mut self.values;
        v[self.t_sym] = t;
        for (j, &sym) in self.y_syms.iter().enumerate() {
            v[sym] = y[j];
        }
        for (j, &sym) in self.u_syms.iter().enumerate() {
            v[sym] = u[j];
        }
        for (i, &sym) in self.xi_syms.iter().enumerate() {
            v[sym] = s[i];
        }
        for (q, slot) in self.phi_slot.iter().enumerate() {
            let x = match slot {
                Slot::Const(c) => *c,
                Slot::State(o) => s[*o],
            };
            self.phi_now[q] = x;
            v[self.phi_syms[q]] = x;
        }
    }
}

impl StateObserver for Gpebo {
    fn name(&self) -> &'static str {
        "gpebo"
    }

    fn state_dim(&self) -> usize {
        self.dim
    }

    fn init(&mut self, s: &mut [f64]) {
        s[..self.nz].copy_from_slice(&self.xi0);
        for (k, (i, j)) in self.phi_var.iter().enumerate() {
            s[self.off_phi + k] = if i == j { 1.0 } else { 0.0 };
        }
        self.estimator.init(&mut s[self.off_est..]);
        for r in &mut self.routes {
            r.last = r.first;
        }
    }

    fn estimate(&mut self, t: f64, u: &[f64], y: &[f64], s: &[f64]) {
        self.load(t, u, y, s);
        self.estimator.estimate(&s[self.off_est..], &mut self.eta);
        self.reconstruct(s);
    }

    /// `ξ̇`, `Φ̇` and the estimator's flow read `ξ`, `Φ`, `y`, `u` and the estimator's own
    /// state, never `x̂` or `θ̂`: loading the point is enough (the reconstruction is skipped).
    /// Except with an angle delivered through `atan2`: its unwrapping remembers the last
    /// value of every evaluation, so skipping the stages' would pick other branches than the
    /// closed loop's observer (which evaluates the estimates at every stage).
    fn prepare(&mut self, t: f64, u: &[f64], y: &[f64], s: &[f64]) {
        if self.routes.iter().any(|r| r.period.is_some()) {
            self.estimate(t, u, y, s);
        } else {
            self.load(t, u, y, s);
        }
    }

    fn derivative(&mut self, _t: f64, u: &[f64], _y: &[f64], s: &[f64], ds: &mut [f64]) {
        // W, L depend on u: the value of this call (a controller may have just changed it).
        for (j, &sym) in self.u_syms.iter().enumerate() {
            self.values[sym] = u[j];
        }
        let nz = self.nz;
        let nw = self.w_entries.len();
        match (&self.flow_tape, &mut self.flow_regs) {
            // Y, ψ in tape_out stay as they were: a stateless estimator ignores them.
            (Some(ft), Some(regs)) => {
                ft.eval_with(&self.values, regs, &mut self.tape_out[..nw + nz])
            }
            _ => self
                .tape
                .eval_with(&self.values, &mut self.tape_regs, &mut self.tape_out),
        }
        let out = &self.tape_out;
        // ξ̇ = W ξ + L
        ds[..nz].copy_from_slice(&out[nw..nw + nz]);
        for (q, &(i, k)) in self.w_entries.iter().enumerate() {
            ds[i] += out[q] * s[k];
        }
        // Φ̇ = W Φ, only the entries that vary.
        for (q, &(i, j)) in self.phi_var.iter().enumerate() {
            let mut acc = 0.0;
            for e in self.w_rows[i].clone() {
                let k = self.w_entries[e].1;
                acc += out[e] * self.phi_now[k * nz + j];
            }
            ds[self.off_phi + q] = acc;
        }
        let base = nw + nz;
        let (y, psi) = out[base..].split_at(self.p);
        self.estimator.derivative(
            &s[self.off_est..],
            y,
            &psi[..self.p * self.m],
            &mut ds[self.off_est..],
        );
    }

    fn x_hat(&self) -> &[f64] {
        &self.x_hat
    }

    fn parameters(&self) -> &[f64] {
        &self.theta_hat
    }

    fn extra(&self) -> &[f64] {
        &self.extra
    }

    fn angle_period(&self, state: usize) -> Option<f64> {
        self.periods.get(state).copied().flatten()
    }

    fn entry_name(&self, k: usize) -> String {
        if k < self.off_phi {
            format!("xi{} (entry {} of the observer state ξ)", k + 1, k + 1)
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

    fn memory(&self, out: &mut Vec<f64>) {
        out.extend(
            self.routes
                .iter()
                .filter(|r| r.period.is_some())
                .map(|r| r.last),
        );
        self.estimator.memory(out);
    }

    fn set_memory(&mut self, m: &[f64]) {
        let mut k = 0;
        for (r, v) in self.routes.iter_mut().filter(|r| r.period.is_some()).zip(m) {
            r.last = *v;
            k += 1;
        }
        self.estimator.set_memory(&m[k..]);
    }

    fn as_gpebo(&mut self) -> Option<&mut Gpebo> {
        Some(self)
    }
}

/// Where an entry of `Φ` comes from, for code generation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum PhiSource {
    /// Structurally constant (NaN in rows nobody reads).
    Const(f64),
    /// Integrated, at this offset of the observer's state.
    State(usize),
}

/// The layout of a built runtime, read by code generation ([`crate::codegen`]) so that the
/// generated step computes exactly what [`Gpebo`] computes. Nothing here is used at run time.
#[derive(Clone, Debug)]
pub(crate) struct GpeboLayout {
    pub n: usize,
    pub nz: usize,
    pub p: usize,
    pub m: usize,
    pub off_phi: usize,
    pub off_est: usize,
    pub dim: usize,
    pub phi_var: Vec<(usize, usize)>,
    pub phi_slot: Vec<PhiSource>,
    pub w_entries: Vec<(usize, usize)>,
    pub w_rows: Vec<std::ops::Range<usize>>,
    pub z_hat_rows: Vec<(usize, Vec<usize>)>,
    /// `(state, period, has a map)` in evaluation order.
    pub routes: Vec<(usize, Option<f64>, bool)>,
    pub recovery: Vec<(usize, Vec<(usize, usize)>)>,
    /// `(k, entry of G, symbol of z_k(0))`.
    pub initial: Vec<(usize, usize, usize)>,
    pub theta_in_g: Vec<Option<usize>>,
    pub t_sym: usize,
    pub y_syms: Vec<usize>,
    pub u_syms: Vec<usize>,
    pub xi_syms: Vec<usize>,
    pub phi_syms: Vec<usize>,
    pub x_hat_syms: Vec<usize>,
    pub theta_syms: Vec<usize>,
    pub z_syms: Vec<usize>,
    pub z_hat_syms: Vec<(usize, usize)>,
}

impl Gpebo {
    /// The layout code generation mirrors.
    pub(crate) fn layout(&self) -> GpeboLayout {
        GpeboLayout {
            n: self.n,
            nz: self.nz,
            p: self.p,
            m: self.m,
            off_phi: self.off_phi,
            off_est: self.off_est,
            dim: self.dim,
            phi_var: self.phi_var.clone(),
            phi_slot: self
                .phi_slot
                .iter()
                .map(|s| match s {
                    Slot::Const(c) => PhiSource::Const(*c),
                    Slot::State(o) => PhiSource::State(*o),
                })
                .collect(),
            w_entries: self.w_entries.clone(),
            w_rows: self.w_rows.clone(),
            z_hat_rows: self.z_hat_rows.clone(),
            routes: self
                .routes
                .iter()
                .map(|r| (r.state, r.period, r.tape.is_some()))
                .collect(),
            recovery: self.recovery.clone(),
            initial: self.initial.iter().map(|&(k, g, c, _)| (k, g, c)).collect(),
            theta_in_g: self.theta_in_g.clone(),
            t_sym: self.t_sym,
            y_syms: self.y_syms.clone(),
            u_syms: self.u_syms.clone(),
            xi_syms: self.xi_syms.clone(),
            phi_syms: self.phi_syms.clone(),
            x_hat_syms: self.x_hat_syms.clone(),
            theta_syms: self.theta_syms.clone(),
            z_syms: self.z_syms.clone(),
            z_hat_syms: self.z_hat_syms.clone(),
        }
    }
}
