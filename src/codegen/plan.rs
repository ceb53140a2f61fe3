//! What is generated, worked out once from a design: the runtime's layout, the tapes compiled
//! as the runtime compiles them (parameters folded or read from the state), where each symbol
//! a tape reads lives, and the bodies of `estimate`, `derivative`, `step` and `init` written
//! once for both languages.

use super::emit::{Em, V};
use super::estimators::Est;
use super::{tape, CodegenError, CodegenOptions, Float, Lang};
use crate::compile::Tape;
use crate::design::Design;
use crate::estimation::EstimatorConfig;
use crate::expr::{Expr, SymId};
use crate::observer::gpebo::{GpeboLayout, PhiSource};
use crate::observer::{drem_indices, Gpebo, RuntimeSymbols, StepMethod, Via};
use crate::regression::Kind;

/// Where the value of a symbol a tape reads lives.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Src {
    None,
    T,
    Y(usize),
    U(usize),
    Xi(usize),
    Phi(usize),
    XHat(usize),
    Theta(usize),
    /// A θ entry recovered from products: tapes read the value before the recovery.
    ThetaPre(usize),
    Z(usize),
    Eta(usize),
    Param(usize),
    Xi0(usize),
}

/// A route of the reconstruction, as generated.
pub(crate) struct Route {
    pub state: usize,
    pub tape: Option<Tape>,
    /// Index into the angle memory, when the state is an unwrapped angle.
    pub angle: Option<usize>,
    /// The period folded (parameters folded) or its factor's tape (computed at init).
    pub period: Option<f64>,
    pub factor: Option<Tape>,
}

/// Everything the writers need.
pub(crate) struct Plan<'a> {
    pub design: &'a Design,
    pub opts: CodegenOptions,
    pub lay: GpeboLayout,
    pub est: Est,
    pub xi0: Vec<f64>,
    pub tape: Tape,
    pub recovery_tape: Tape,
    /// The controller's laws (`--with-controller`), constants and (folded) parameters folded.
    pub controller: Option<Tape>,
    pub routes: Vec<Route>,
    pub n_angles: usize,
    /// Model parameters read at run time: (field name, symbol, default value).
    pub params: Vec<(String, usize, f64)>,
    src: Vec<Src>,
    pub state_names: Vec<String>,
    pub input_names: Vec<String>,
    pub output_names: Vec<String>,
}

/// A C/Rust identifier for a model name.
pub(crate) fn ident(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if !s.starts_with(|c: char| c.is_ascii_alphabetic()) || super::emit::is_keyword(&s) {
        s = format!("p_{s}");
    }
    s
}

impl<'a> Plan<'a> {
    pub(crate) fn new(
        design: &'a Design,
        estimator: &EstimatorConfig,
        xi0: &[f64],
        opts: &CodegenOptions,
    ) -> Result<Plan<'a>, CodegenError> {
        let reg = &design.regression;
        match reg.kind {
            Kind::NonSeparable => return Err(CodegenError::NonSeparable),
            Kind::None => return Err(CodegenError::NoRegression),
            _ => {}
        }
        if reg.equations.is_empty() {
            return Err(CodegenError::NoRegression);
        }
        // Unsupported estimators fail before anything else is built.
        let cfg = estimator
            .clone()
            .with_default_indices(&drem_indices(design));
        let est = Est::of(&cfg)?;
        let gp = Gpebo::new(design, estimator, xi0)?;
        let lay = gp.layout();
        if lay.dim != lay.off_est + est.state_dim() {
            return Err(CodegenError::Unsupported(
                "the estimator's state does not match the runtime's".into(),
            ));
        }
        let model = &design.model;
        let syms = RuntimeSymbols::of(design);
        let nsym = syms.table.len();
        // The runtime's constants in both modes: with parameters given at run time, what
        // the tapes compute from them is their prologues, run by `init` (Tape::compile keeps
        // the instructions independent of the values, so the step rounds as the runtime).
        let consts: Vec<(SymId, f64)> = model
            .parameters
            .iter()
            .filter(|(_, v)| v.is_finite())
            .copied()
            .collect();
        let params: Vec<(String, usize, f64)> = if opts.fold_parameters {
            Vec::new()
        } else {
            model
                .parameters
                .iter()
                .map(|(s, v)| (ident(model.name_of(*s)), s.index(), *v))
                .collect()
        };
        // The runtime's expressions, in the runtime's order (the same function builds both).
        let (_, exprs) = crate::observer::gpebo::observer_exprs(design);
        let tape = Tape::compile(&exprs, nsym, &consts);
        let x_hat_of = |e: &Expr| crate::observer::gpebo::with_estimates(design, &syms, e);
        let rc = &design.reconstruction;
        let mut routes = Vec::new();
        let mut n_angles = 0;
        for (&i, lr) in rc.order.iter().chain(&rc.not_delivered()).zip(&lay.routes) {
            debug_assert_eq!(i, lr.0);
            let map = &rc.states[i];
            let t = match (&map.via, &map.expr) {
                (Via::Theta | Via::None, _) | (_, None) => None,
                (_, Some(e)) => Some(Tape::compile(&[x_hat_of(e)], nsym, &consts)),
            };
            let (angle, period, factor) = match (&map.angle_factor, lr.1) {
                (Some(a), Some(p)) => {
                    n_angles += 1;
                    if opts.fold_parameters {
                        (Some(n_angles - 1), Some(p), None)
                    } else {
                        let f = Tape::compile(std::slice::from_ref(a), nsym, &consts);
                        (Some(n_angles - 1), None, Some(f))
                    }
                }
                _ => (None, None, None),
            };
            routes.push(Route {
                state: i,
                tape: t,
                angle,
                period,
                factor,
            });
        }
        let mut rec_exprs = Vec::new();
        for r in &reg.recovery {
            for (_, q, rr) in &r.entries {
                rec_exprs.push(q.clone());
                rec_exprs.push(rr.clone());
            }
        }
        let recovery_tape = Tape::compile(&rec_exprs, nsym, &consts);
        let controller = opts.controller.as_ref().map(|c| {
            let mut k = consts.clone();
            k.extend(c.constants.iter().copied());
            Tape::compile(&c.laws, c.nsym, &k)
        });

        // Where each symbol lives.
        let mut src = vec![Src::None; nsym];
        src[lay.t_sym] = Src::T;
        for (j, &s) in lay.y_syms.iter().enumerate() {
            src[s] = Src::Y(j);
        }
        for (j, &s) in lay.u_syms.iter().enumerate() {
            src[s] = Src::U(j);
        }
        for (i, &s) in lay.xi_syms.iter().enumerate() {
            src[s] = Src::Xi(i);
        }
        for (q, &s) in lay.phi_syms.iter().enumerate() {
            src[s] = Src::Phi(q);
        }
        for (i, &s) in lay.x_hat_syms.iter().enumerate() {
            src[s] = Src::XHat(i);
        }
        let recovered: Vec<usize> = lay.recovery.iter().map(|r| r.0).collect();
        let initial_rows: Vec<usize> = lay.initial.iter().map(|r| r.0).collect();
        for (j, &s) in lay.theta_syms.iter().enumerate() {
            src[s] = if recovered.contains(&j) && !initial_rows.contains(&j) {
                Src::ThetaPre(j)
            } else {
                Src::Theta(j)
            };
        }
        for (k, &s) in lay.z_syms.iter().enumerate() {
            src[s] = Src::Z(k);
        }
        for &(k, s) in &lay.z_hat_syms {
            src[s] = Src::Z(k);
        }
        for &(_, g, c) in &lay.initial {
            src[c] = Src::Eta(g);
        }
        for (i, (_, s, _)) in params.iter().enumerate() {
            src[*s] = Src::Param(i);
        }
        for (i, s) in reg.xi0.iter().enumerate() {
            src[s.index()] = Src::Xi0(i);
        }
        let names = |v: &[SymId]| v.iter().map(|s| model.name_of(*s).to_string()).collect();
        Ok(Plan {
            design,
            opts: opts.clone(),
            est,
            xi0: xi0.to_vec(),
            tape,
            recovery_tape,
            controller,
            routes,
            n_angles,
            params,
            src,
            state_names: names(&model.states),
            input_names: names(&model.inputs),
            output_names: names(&model.outputs),
            lay,
        })
    }

    pub(crate) fn nu(&self) -> usize {
        self.lay.u_syms.len()
    }

    pub(crate) fn ny(&self) -> usize {
        self.lay.y_syms.len()
    }

    /// Whether the step reads the Jacobi basis.
    pub(crate) fn jacobi(&self) -> Option<usize> {
        self.est.jacobi_dim()
    }

    /// Whether any code calls a transcendental function (Rust: the `libm` dependency is
    /// needed anyway when a square root or a rounding is).
    pub(crate) fn needs_libm(&self) -> bool {
        let mut tapes: Vec<&Tape> = vec![&self.tape, &self.recovery_tape];
        tapes.extend(self.routes.iter().filter_map(|r| r.tape.as_ref()));
        tapes.extend(self.routes.iter().filter_map(|r| r.factor.as_ref()));
        tapes.extend(self.controller.as_ref());
        self.jacobi().is_some()
            || self.est.reduces()
            || self.n_angles > 0
            || tapes.iter().any(|t| !tape::calls(t).is_empty())
            || matches!(&self.est, super::estimators::Est::Ls(l) if l.norm == crate::estimation::MatrixNorm::Frobenius)
    }

    /// The value of input `k` of a tape, inside `estimate`/`derivative`/`init`.
    fn load(&self, em: &Em, k: usize) -> Result<V, CodegenError> {
        let lay = &self.lay;
        Ok(match self.src.get(k).copied().unwrap_or(Src::None) {
            Src::T => V::n("t"),
            Src::Y(j) => V::n(format!("y[{j}]")),
            Src::U(j) => V::n(format!("u[{j}]")),
            Src::Xi(i) => V::n(format!("s[{i}]")),
            Src::Phi(q) => match lay.phi_slot[q] {
                PhiSource::Const(c) => V::Lit(c),
                PhiSource::State(o) => V::n(format!("s[{o}]")),
            },
            Src::XHat(i) => V::n(em.st(&format!("x_hat[{i}]"))),
            Src::Theta(j) => V::n(em.st(&format!("theta_hat[{j}]"))),
            Src::ThetaPre(j) => match lay.theta_in_g[j] {
                Some(g) => V::n(em.st(&format!("eta[{g}]"))),
                None => V::Lit(0.0),
            },
            Src::Z(k) => V::n(em.st(&format!("z_hat[{k}]"))),
            Src::Eta(g) => V::n(em.st(&format!("eta[{g}]"))),
            Src::Param(i) => V::n(em.st(&format!("p.{}", self.params[i].0))),
            Src::Xi0(i) => V::n(em.st(&format!("xi0[{i}]"))),
            Src::None => {
                let name = self.design.regression.symbols.name(SymId(k as u32));
                let name = if k < self.design.regression.symbols.len() {
                    name.to_string()
                } else {
                    format!("#{k}")
                };
                return Err(CodegenError::Unsupported(format!(
                    "an observer expression reads `{name}`, which the generated step does not have"
                )));
            }
        })
    }

    fn emit_tape(&self, em: &mut Em, t: &Tape, prefix: &str) -> Result<Vec<V>, CodegenError> {
        // The loads are resolved against a snapshot of the emitter's language.
        let probe = Em::new(em.lang, em.float);
        let base = self.coef_base(t);
        tape::emit(em, t, prefix, &mut |k| self.load(&probe, k), &mut |i| {
            base.map(|b| V::n(probe.st(&format!("coef[{}]", b + i))))
        })
    }

    /// Every tape, in the order of their prologues' outputs in the state's `coef`.
    fn tapes(&self) -> Vec<&Tape> {
        let mut v = vec![&self.tape, &self.recovery_tape];
        for r in &self.routes {
            v.extend(r.tape.as_ref());
            v.extend(r.factor.as_ref());
        }
        v.extend(self.controller.as_ref());
        v
    }

    /// With parameters given at run time: where `t`'s prologue outputs start in `coef`.
    fn coef_base(&self, t: &Tape) -> Option<usize> {
        if self.opts.fold_parameters {
            return None;
        }
        let mut base = 0;
        for u in self.tapes() {
            if std::ptr::eq(u, t) {
                return Some(base);
            }
            base += u.prologue().map_or(0, |p| p.fills.len());
        }
        None
    }

    /// Number of entries of `coef`: the parameters' contributions, computed by `init`.
    pub(crate) fn n_coefs(&self) -> usize {
        if self.opts.fold_parameters {
            return 0;
        }
        self.tapes()
            .iter()
            .map(|t| t.prologue().map_or(0, |p| p.fills.len()))
            .sum()
    }

    /// `init`'s part that computes `coef` from the parameters (in `st.p`), each tape's
    /// prologue as the runtime's compiler wrote it.
    fn coef_body(&self, em: &mut Em) -> Result<(), CodegenError> {
        let probe = Em::new(em.lang, em.float);
        let mut base = 0;
        for (ti, t) in self.tapes().into_iter().enumerate() {
            let Some(pro) = t.prologue().filter(|_| !self.opts.fold_parameters) else {
                continue;
            };
            em.open("");
            let mut load = |k: usize| -> Result<V, CodegenError> {
                match self.src.get(k) {
                    Some(Src::Param(i)) => Ok(V::n(probe.st(&format!("p.{}", self.params[*i].0)))),
                    // Other constants (a controller's) are folded.
                    _ => pro
                        .values
                        .iter()
                        .find(|(s, _)| *s == k)
                        .map(|&(_, v)| V::Lit(v))
                        .ok_or_else(|| {
                            CodegenError::Unsupported(format!("a parameter #{k} has no value"))
                        }),
                }
            };
            let out = tape::emit(em, &pro.tape, &format!("k{ti}_"), &mut load, &mut |_| None)?;
            for (i, v) in out.iter().enumerate() {
                let v = em.v(v);
                em.set(&em.st(&format!("coef[{}]", base + i)), &v);
            }
            em.close();
            base += pro.fills.len();
        }
        Ok(())
    }

    /// The body of `estimate(st, t, u, y, s)`: `η̂`, `θ̂`, `ẑ` and `x̂` at the stage state `s`.
    pub(crate) fn estimate_body(&self, em: &mut Em) -> Result<(), CodegenError> {
        let lay = &self.lay;
        em.fold_gains = self.opts.fold_gains;
        em.unused(&["t", "u", "y", "s"]);
        let off = lay.off_est;
        let est_s = |k: usize| format!("s[{}]", off + k);
        let st = if em.c() { "st->" } else { "st." };
        let eta = |j: usize| format!("{st}eta[{j}]");
        self.est.estimate(em, &est_s, &eta);
        for j in 0..lay.nz {
            let rhs = match lay.theta_in_g[j] {
                Some(g) => em.st(&format!("eta[{g}]")),
                None => em.lit(0.0),
            };
            em.set(&em.st(&format!("theta_hat[{j}]")), &rhs);
        }
        for &(k, g, _) in &lay.initial {
            let rhs = format!(
                "{} - {}",
                em.st(&format!("xi0[{k}]")),
                em.st(&format!("eta[{g}]"))
            );
            em.set(&em.st(&format!("theta_hat[{k}]")), &rhs);
        }
        if !lay.recovery.is_empty() {
            let outs = self.emit_tape(em, &self.recovery_tape, "q")?;
            for (j, entries) in &lay.recovery {
                let mut num = Vec::new();
                let mut den = Vec::new();
                for &(m, o) in entries {
                    let (q, r) = (&outs[o], &outs[o + 1]);
                    let diff = V::N(format!(
                        "({} - {})",
                        em.st(&format!("eta[{m}]")),
                        em.atom(r)
                    ));
                    num.push(em.mul(q, &diff));
                    den.push(em.mul(q, q));
                }
                let num = em.sum(&num);
                let den = em.sum(&den);
                em.open("");
                let (nt, dt) = (em.v(&num), em.v(&den));
                em.decl("rec_num", &nt);
                em.decl("rec_den", &dt);
                let zero = em.lit(0.0);
                let rhs = if em.c() {
                    format!("(rec_den > {zero}) ? rec_num / rec_den : {zero}")
                } else {
                    format!("if rec_den > {zero} {{ rec_num / rec_den }} else {{ {zero} }}")
                };
                em.set(&em.st(&format!("theta_hat[{j}]")), &rhs);
                em.close();
            }
        }
        let nz = lay.nz;
        for (k, cols) in &lay.z_hat_rows {
            let terms: Vec<Option<V>> = cols
                .iter()
                .map(|&j| {
                    let phi = match lay.phi_slot[k * nz + j] {
                        PhiSource::Const(c) => V::Lit(c),
                        PhiSource::State(o) => V::n(format!("s[{o}]")),
                    };
                    em.mul(&phi, &V::n(em.st(&format!("theta_hat[{j}]"))))
                })
                .collect();
            let z = em.minus(&V::n(format!("s[{k}]")), &terms);
            let z = em.v(&z);
            em.set(&em.st(&format!("z_hat[{k}]")), &z);
        }
        for (ri, r) in self.routes.iter().enumerate() {
            em.open("");
            let x = match &r.tape {
                None => V::n(em.st(&format!("z_hat[{}]", r.state))),
                Some(t) => self.emit_tape(em, t, &format!("m{ri}_"))?[0].clone(),
            };
            let target = em.st(&format!("x_hat[{}]", r.state));
            match r.angle {
                None => {
                    let x = em.v(&x);
                    em.set(&target, &x);
                }
                Some(a) => {
                    let xv = em.v(&x);
                    em.decl_mut("xr", &xv);
                    let last = em.st(&format!("last[{a}]"));
                    let per = match r.period {
                        Some(p) => em.lit(p),
                        None => em.st(&format!("period[{a}]")),
                    };
                    let cond = format!("{} && {}", em.isfinite("xr"), em.isfinite(&last));
                    em.if_(&cond);
                    let rnd = em.call("round", &[&format!("({last} - xr) / {per}")]);
                    em.set("xr", &format!("xr + {per} * {rnd}"));
                    em.close();
                    em.set(&last, "xr");
                    em.set(&target, "xr");
                }
            }
            em.close();
        }
        Ok(())
    }

    /// The body of `control(st, u)` (with `t`, `y` bound to the last sample's): `u` from the
    /// controller's laws at the estimates of the last sample.
    pub(crate) fn control_body(&self, em: &mut Em) -> Result<(), CodegenError> {
        let Some(tape) = &self.controller else {
            return Ok(());
        };
        em.unused(&["t", "y"]);
        let out = self.emit_tape(em, tape, "c")?;
        for (j, v) in out.iter().enumerate() {
            let v = em.v(v);
            em.set(&format!("u[{j}]"), &v);
        }
        Ok(())
    }

    /// The body of `derivative(st, t, u, y, s, ds)`.
    pub(crate) fn derivative_body(&self, em: &mut Em) -> Result<(), CodegenError> {
        let lay = &self.lay;
        em.fold_gains = self.opts.fold_gains;
        em.unused(&["st", "t", "u", "y", "s"]);
        let out = self.emit_tape(em, &self.tape, "w")?;
        let nz = lay.nz;
        let nw = lay.w_entries.len();
        // ξ̇ = W ξ + L
        for i in 0..nz {
            let mut terms = vec![Some(out[nw + i].clone())];
            for q in lay.w_rows[i].clone() {
                let (ii, k) = lay.w_entries[q];
                if ii == i {
                    terms.push(em.mul(&out[q], &V::n(format!("s[{k}]"))));
                }
            }
            let v = em.sum(&terms);
            let v = em.v(&v);
            em.set(&format!("ds[{i}]"), &v);
        }
        // Φ̇ = W Φ, the varying entries only.
        for (q, &(i, j)) in lay.phi_var.iter().enumerate() {
            let mut terms = Vec::new();
            for e in lay.w_rows[i].clone() {
                let (ii, k) = lay.w_entries[e];
                if ii != i {
                    continue;
                }
                let phi = match lay.phi_slot[k * nz + j] {
                    PhiSource::Const(c) => V::Lit(c),
                    PhiSource::State(o) => V::n(format!("s[{o}]")),
                };
                terms.push(em.mul(&out[e], &phi));
            }
            let v = em.sum(&terms);
            let v = em.v(&v);
            em.set(&format!("ds[{}]", lay.off_phi + q), &v);
        }
        let base = nw + nz;
        let y = &out[base..base + lay.p];
        let psi = &out[base + lay.p..base + lay.p + lay.p * lay.m];
        let off = lay.off_est;
        let est_s = |k: usize| format!("s[{}]", off + k);
        let est_ds = |k: usize| format!("ds[{}]", off + k);
        self.est.derivative(em, &est_s, y, psi, &est_ds);
        Ok(())
    }

    /// The state struct's fields: (name, kind, length; 0 = scalar).
    pub(crate) fn fields(&self) -> Vec<(&'static str, FieldKind, usize)> {
        let lay = &self.lay;
        let mut f = vec![
            ("s", FieldKind::Float, lay.dim),
            ("u", FieldKind::Float, self.nu().max(1)),
            ("y", FieldKind::Float, self.ny().max(1)),
            ("t", FieldKind::Float, 0),
            ("x_hat", FieldKind::Float, lay.n),
            ("theta_hat", FieldKind::Float, lay.nz),
            ("z_hat", FieldKind::Float, lay.nz),
            ("eta", FieldKind::Float, lay.m),
            ("xi0", FieldKind::Float, lay.nz),
        ];
        if self.n_angles > 0 {
            f.push(("last", FieldKind::Float, self.n_angles));
            if !self.opts.fold_parameters {
                f.push(("period", FieldKind::Float, self.n_angles));
            }
        }
        if let Some(m) = self.jacobi() {
            f.push(("jv", FieldKind::Float, m * m));
            f.push(("jhave", FieldKind::Bool, 0));
            f.push(("jwarm", FieldKind::Count, 0));
        }
        if self.est.has_max_eigenvalue() {
            f.push(("tlast", FieldKind::Float, 0));
            f.push(("tmargin", FieldKind::Float, 0));
        }
        if !self.params.is_empty() {
            f.push(("p", FieldKind::Params, 0));
        }
        if self.n_coefs() > 0 {
            f.push(("coef", FieldKind::Float, self.n_coefs()));
        }
        if !self.opts.fold_gains {
            f.push(("g", FieldKind::Gains, 0));
        }
        f.push(("started", FieldKind::Bool, 0));
        f
    }

    /// The body of `init(st, p, xi0)` after the checks: every field set.
    pub(crate) fn init_body(&self, em: &mut Em) -> Result<(), CodegenError> {
        let lay = &self.lay;
        em.fold_gains = self.opts.fold_gains;
        let zero = em.lit(0.0);
        let nan = em.lit(f64::NAN);
        if !self.params.is_empty() {
            em.set(&em.st("p"), "*p");
        }
        if !self.opts.fold_gains {
            em.set(&em.st("g"), "*g");
        }
        self.coef_body(em)?;
        for i in 0..lay.nz {
            em.set(&em.st(&format!("xi0[{i}]")), &format!("xi0[{i}]"));
            em.set(&em.st(&format!("s[{i}]")), &format!("xi0[{i}]"));
            em.set(&em.st(&format!("theta_hat[{i}]")), &zero);
            em.set(&em.st(&format!("z_hat[{i}]")), &nan);
        }
        for (k, (i, j)) in lay.phi_var.iter().enumerate() {
            let v = em.lit(if i == j { 1.0 } else { 0.0 });
            em.set(&em.st(&format!("s[{}]", lay.off_phi + k)), &v);
        }
        for (k, v) in self.est.init_exprs(em).iter().enumerate() {
            em.set(&em.st(&format!("s[{}]", lay.off_est + k)), v);
        }
        for i in 0..lay.n {
            em.set(&em.st(&format!("x_hat[{i}]")), &zero);
        }
        for g in 0..lay.m {
            em.set(&em.st(&format!("eta[{g}]")), &zero);
        }
        for j in 0..self.nu().max(1) {
            em.set(&em.st(&format!("u[{j}]")), &zero);
        }
        for j in 0..self.ny().max(1) {
            em.set(&em.st(&format!("y[{j}]")), &zero);
        }
        em.set(&em.st("t"), &zero);
        for r in &self.routes {
            if let Some(a) = r.angle {
                em.set(&em.st(&format!("last[{a}]")), &format!("xi0[{}]", r.state));
                if let Some(t) = &r.factor {
                    em.open("");
                    let out = self.emit_tape(em, t, "pa")?;
                    let x = em.atom(&out[0]);
                    let rhs = format!(
                        "{} / {}",
                        em.lit(2.0 * std::f64::consts::PI),
                        em.call("fabs", &[&x])
                    );
                    em.set(&em.st(&format!("period[{a}]")), &rhs);
                    em.close();
                }
            }
        }
        if let Some(m) = self.jacobi() {
            for i in 0..m {
                for j in 0..m {
                    let v = em.lit(if i == j { 1.0 } else { 0.0 });
                    em.set(&em.st(&format!("jv[{}]", i * m + j)), &v);
                }
            }
            let f = if em.c() { "0" } else { "false" };
            em.set(&em.st("jhave"), f);
            em.set(&em.st("jwarm"), "0");
        }
        if self.est.has_max_eigenvalue() {
            // The tridiagonal reduction's warm start: none yet.
            em.set(&em.st("tlast"), &em.lit(f64::NAN));
            em.set(
                &em.st("tmargin"),
                &em.lit(crate::estimation::tridiagonal::MIN_MARGIN),
            );
        }
        let f = if em.c() { "0" } else { "false" };
        em.set(&em.st("started"), f);
        Ok(())
    }

    /// The gains of the generated `gains` struct (none when folded).
    pub(crate) fn gain_fields(&self) -> Vec<super::estimators::GainField> {
        if self.opts.fold_gains {
            Vec::new()
        } else {
            self.est.gain_fields()
        }
    }

    /// The conditions a valid `gains` argument `g` meets (the runtime constructor's checks),
    /// with the gain's name; `g` is `g->` (C) or `g.` (Rust).
    pub(crate) fn gain_checks(&self, em: &Em) -> Vec<(String, &'static str)> {
        use super::estimators::Check;
        let g = if em.c() { "g->" } else { "g." };
        let zero = em.lit(0.0);
        let mut out = Vec::new();
        for f in self.gain_fields() {
            for k in 0..f.values.len() {
                let x = if f.scalar {
                    format!("{g}{}", f.name)
                } else {
                    format!("{g}{}[{k}]", f.name)
                };
                let fin = em.isfinite(&x);
                let cond = match f.check {
                    Check::Finite => fin,
                    Check::Positive => format!("{fin} && {x} > {zero}"),
                    Check::NonNegative => format!("{fin} && {x} >= {zero}"),
                    Check::AtLeastOver(c, other) => {
                        format!("{fin} && {x} > {zero} && {x} >= {} / {g}{other}", em.lit(c))
                    }
                };
                out.push((cond, f.name));
            }
        }
        out
    }

    /// Literals of the step: `h`, `h/2`, `h/6` as the runtime computes them.
    pub(crate) fn step_consts(&self) -> (f64, f64, f64) {
        let h = self.opts.dt;
        (h, 0.5 * h, h / 6.0)
    }

    /// The one-line summary of the design for the header.
    pub(crate) fn header_lines(&self) -> Vec<String> {
        let d = self.design;
        let m = &d.model;
        let z: Vec<String> = d
            .immersion
            .z
            .iter()
            .map(|e| e.to_text(&m.symbols))
            .collect();
        let method = match self.opts.method {
            StepMethod::Rk4 => "rk4",
            StepMethod::Euler => "euler",
        };
        vec![
            format!("Generated by gpebo {} (gpebo codegen). Do not edit: regenerate.", env!("CARGO_PKG_VERSION")),
            format!("Model: {} ({})", m.name, m.path),
            format!(
                "Design: z = ({}), n_z = {}, {} regression equation(s) in {} unknown(s), regression {}",
                z.join(", "),
                d.immersion.nz(),
                self.lay.p,
                self.lay.m,
                d.regression.kind.as_str()
            ),
            format!(
                "Observer state: {} entries (xi: {}, varying entries of Phi: {}, estimator: {})",
                self.lay.dim,
                self.lay.nz,
                self.lay.phi_var.len(),
                self.lay.dim - self.lay.off_est
            ),
            format!("Estimator: {}", self.est.describe()),
            format!(
                "Step: {method}, dt = {:?} s, inputs held over the step (zero-order hold); {}, parameters {}",
                self.opts.dt,
                match self.opts.float {
                    Float::F64 => "double precision",
                    Float::F32 => "single precision",
                },
                if self.opts.fold_parameters { "folded" } else { "given to init" }
            ) + if self.opts.fold_gains { ", estimator gains folded" } else { ", estimator gains given to init" },
            format!(
                "Inputs u = ({}), outputs y = ({}), states x = ({})",
                self.input_names.join(", "),
                self.output_names.join(", "),
                self.state_names.join(", ")
            ),
            "SAMPLING CAVEAT: call step exactly once per sample, with samples exactly dt apart:"
                .to_string(),
            "dt is built into the code and must equal the sample period of the data; a different"
                .to_string(),
            "period (or a missed sample) integrates the observer with the wrong time and biases"
                .to_string(),
            "every estimate. Regenerate with --dt for another rate.".to_string(),
        ]
    }

    /// Operation counts of the generated code, by part.
    pub(crate) fn op_report(&self) -> String {
        let mut out = String::new();
        let count = |f: &dyn Fn(&mut Em) -> Result<(), CodegenError>| -> (usize, usize) {
            let mut em = Em::new(Lang::C, self.opts.float);
            let _ = f(&mut em);
            count_ops(&em.out)
        };
        let (est_a, est_c) = count(&|em| self.estimate_body(em));
        let (der_a, der_c) = count(&|em| self.derivative_body(em));
        let tape = self.tape.op_counts();
        out.push_str(&format!(
            "observer tape (W, L, Y, psi): {} ops per evaluation ({})\n",
            tape.arithmetic(),
            tape
        ));
        out.push_str(&format!(
            "estimate (theta, z_hat, x_hat): {est_a} arithmetic + {est_c} calls\n"
        ));
        let jacobi_in_estimate = matches!(self.est, Est::FiniteTime { .. });
        let (incl, note) = if self.est.reduces() {
            (
                " incl. the tridiagonal reduction",
                if self.est.has_max_eigenvalue() {
                    " (a Laguerre step for the largest eigenvalue counted once)"
                } else {
                    ""
                },
            )
        } else if self.jacobi().is_some() {
            if jacobi_in_estimate {
                (
                    "",
                    " (the finite-time estimator's Jacobi is in the estimate, a sweep counted once)",
                )
            } else {
                (" incl. Jacobi", " (a Jacobi sweep counted once)")
            }
        } else {
            ("", "")
        };
        out.push_str(&format!(
            "derivative (tape, xi', Phi', estimator{incl}): {der_a} arithmetic + {der_c} calls as written{note}\n"
        ));
        let evals = match self.opts.method {
            StepMethod::Rk4 => 4,
            StepMethod::Euler => 1,
        };
        let dim = self.lay.dim;
        let combine = match self.opts.method {
            StepMethod::Rk4 => dim * (3 * 2 + 7),
            StepMethod::Euler => dim * 2,
        };
        let total = evals * (est_a + est_c + der_a + der_c) + est_a + est_c + combine;
        if let Some(c) = &self.controller {
            out.push_str(&format!(
                "controller (control, once per sample, not in the step): {} ops ({})\n",
                c.op_counts().arithmetic(),
                c.op_counts()
            ));
        }
        out.push_str(&format!(
            "per step ({evals} evaluations + the estimate at the sample + the {} combination): about {total} operations\n",
            match self.opts.method {
                StepMethod::Rk4 => "RK4",
                StepMethod::Euler => "Euler",
            }
        ));
        out
    }
}

/// Kinds of state fields.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum FieldKind {
    Float,
    Bool,
    Count,
    Params,
    Gains,
}

/// Arithmetic operators and calls in generated C text (statements, not comments).
pub(crate) fn count_ops(text: &str) -> (usize, usize) {
    let mut arith = 0;
    let mut calls = 0;
    for line in text.lines() {
        let l = line.trim();
        if l.starts_with("/*") || l.starts_with("//") || l.starts_with("(void)") {
            continue;
        }
        // Only the right-hand side computes.
        let rhs = match l.find(" = ") {
            Some(i) => &l[i + 3..],
            None => l,
        };
        for op in [" + ", " - ", " * ", " / "] {
            arith += rhs.matches(op).count();
        }
        arith += rhs.matches("(-").count() + rhs.matches("= -").count();
        for f in [
            "sin(",
            "cos(",
            "tan(",
            "exp(",
            "log(",
            "sqrt(",
            "fabs(",
            "tanh(",
            "atan(",
            "atan2(",
            "fmin(",
            "fmax(",
            "round(",
            "copysign(",
        ] {
            calls += rhs.matches(f).count();
        }
        if l.starts_with("if (") {
            arith += 1;
        }
    }
    (arith, calls)
}
