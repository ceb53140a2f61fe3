//! Excitation (S3, D4): along a simulated trajectory, the Gramian `∫ψᵀψ` (from 0, and over a
//! sliding window), its smallest eigenvalue over time, the first time interval excitation
//! holds for a given δ, the rank of the stacked `ψ(tᵢ)` (identifiability), the directions of
//! `G(θ)` that are not excited, and whether `Φ` grows (D5).

mod growth;
pub use growth::{PhiGrowth, PHI_GROWTH_BLAME};

use crate::estimation::JacobiEigen;
use crate::simulation::system::ClosedLoop;
use crate::simulation::Monitor;
use serde::Serialize;

/// An unexcited direction of `G(θ)`.
#[derive(Clone, Debug, Serialize)]
pub struct Direction {
    /// Its eigenvalue in the final Gramian.
    pub eigenvalue: f64,
    /// Unit vector over the entries of `G` (entries below 1e-3 in magnitude omitted).
    pub components: Vec<(String, f64)>,
}

/// The result of the analysis.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Entries of `G`.
    pub g: Vec<String>,
    /// δ of the IE test.
    pub delta: f64,
    /// Window of the sliding Gramian, seconds.
    pub window: f64,
    /// First time `λ_min(∫_0^t ψᵀψ) > δ` (None: not within the horizon).
    pub ie_time: Option<f64>,
    /// `λ_min` of the final Gramian from 0.
    pub lambda_min: f64,
    /// `λ_max` of the final Gramian from 0.
    pub lambda_max: f64,
    /// Rank of the stacked regressors: the largest numerical rank (eigenvalues above 1e-9 of
    /// the largest) the Gramian from 0 reached. Stacking more rows never lowers the rank; late
    /// in a run a growing λ_max can hide small eigenvalues in roundoff, so the maximum is
    /// the honest number.
    pub rank: usize,
    /// Numerical rank of the final Gramian.
    pub final_rank: usize,
    /// First sample time at which the stacked rank is full.
    pub full_rank_time: Option<f64>,
    /// Directions whose eigenvalue is below δ at the end.
    pub unexcited: Vec<Direction>,
    /// Largest `|Φ_ij|` at the end, over the rows the regression uses (all rows when it uses
    /// none).
    pub phi_max: f64,
    /// The regression uses rows of `Φ` (so growth of `Φ` makes `ψ` unbounded).
    #[serde(skip)]
    pub phi_rows: Vec<usize>,
    /// A warning when `Φ` grows (D5: W(t) is not stable, ψ unbounded).
    pub phi_warning: Option<String>,
    /// Sample times.
    #[serde(skip)]
    pub time: Vec<f64>,
    /// `λ_min` of the Gramian from 0, per sample.
    #[serde(skip)]
    pub lambda_min_cumulative: Vec<f64>,
    /// `λ_min` of the windowed Gramian, per sample.
    #[serde(skip)]
    pub lambda_min_window: Vec<f64>,
}

/// The monitor that accumulates the Gramians during a run.
#[derive(Debug)]
pub struct Excitation {
    m: usize,
    p: usize,
    dt: f64,
    window_samples: usize,
    y: Vec<f64>,
    psi: Vec<f64>,
    gram: Vec<f64>,
    win: Vec<f64>,
    ring: std::collections::VecDeque<Vec<f64>>,
    contrib: Vec<f64>,
    eig: JacobiEigen,
    rep: Report,
}

impl Excitation {
    /// An analysis for a regression of `p` equations and `m` entries, sampled every `dt`;
    /// `phi_rows` are the rows of `Φ` the regression uses.
    pub fn new(
        g: Vec<String>,
        p: usize,
        dt: f64,
        window: f64,
        delta: f64,
        phi_rows: Vec<usize>,
    ) -> Self {
        let m = g.len();
        Excitation {
            m,
            p,
            dt,
            window_samples: ((window / dt).round() as usize).max(1),
            y: vec![0.0; p],
            psi: vec![0.0; p * m],
            gram: vec![0.0; m * m],
            win: vec![0.0; m * m],
            ring: std::collections::VecDeque::new(),
            contrib: vec![0.0; m * m],
            eig: JacobiEigen::new(m.max(1)),
            rep: Report {
                phi_rows,
                g,
                delta,
                window,
                ie_time: None,
                lambda_min: 0.0,
                lambda_max: 0.0,
                rank: 0,
                final_rank: 0,
                full_rank_time: None,
                unexcited: Vec::new(),
                phi_max: 0.0,
                phi_warning: None,
                time: Vec::new(),
                lambda_min_cumulative: Vec::new(),
                lambda_min_window: Vec::new(),
            },
        }
    }

    fn eigen(&mut self, which: bool) -> (f64, f64) {
        let mat = if which { &self.gram } else { &self.win };
        self.eig.decompose(mat);
        let ev = self.eig.eigenvalues();
        let lo = ev.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ev.iter().copied().fold(0.0, f64::max);
        (lo, hi)
    }

    /// The report, after the run.
    pub fn report(mut self) -> Report {
        let m = self.m;
        self.eig.forget_basis();
        let (lo, hi) = self.eigen(true);
        self.rep.lambda_min = lo;
        self.rep.lambda_max = hi;
        let ev = self.eig.eigenvalues().to_vec();
        let vecs = self.eig.eigenvectors().to_vec();
        self.rep.final_rank = ev.iter().filter(|l| **l > 1e-9 * hi.max(1e-300)).count();
        self.rep.rank = self.rep.rank.max(self.rep.final_rank);
        let mut dirs: Vec<Direction> = (0..m)
            .filter(|&j| ev[j] <= self.rep.delta)
            .map(|j| Direction {
                eigenvalue: ev[j],
                components: (0..m)
                    .filter(|&i| vecs[i * m + j].abs() > 1e-3)
                    .map(|i| (self.rep.g[i].clone(), vecs[i * m + j]))
                    .collect(),
            })
            .collect();
        dirs.sort_by(|a, b| a.eigenvalue.total_cmp(&b.eigenvalue));
        self.rep.unexcited = dirs;
        if self.rep.phi_max > 10.0 {
            self.rep.phi_warning = Some(if self.rep.phi_rows.is_empty() {
                format!(
                    "Phi grows (max |Phi_ij| = {:.3e} at the end): W(y(t), u(t)) is not stable; the regression uses no row of Phi, so psi stays bounded, but x_hat = D(xi - Phi theta_hat) amplifies estimation errors (D5)",
                    self.rep.phi_max
                )
            } else {
                format!(
                    "Phi grows (max |Phi_ij| = {:.3e} at the end, rows the regression uses): W(y(t), u(t)) is not stable, so psi is unbounded (D5; Prop. 3 assumes it bounded)",
                    self.rep.phi_max
                )
            });
        }
        self.rep
    }
}

impl Monitor for Excitation {
    fn sample(&mut self, _t: f64, _row: &[f64]) {}

    fn state(&mut self, t: f64, _s: &[f64], sys: &mut ClosedLoop) {
        // The runner evaluated the loop at this sample just before: the regression is current.
        let Some(g) = sys.observer().as_gpebo() else {
            return;
        };
        g.regression(&mut self.y, &mut self.psi);
        let psi = std::mem::take(&mut self.psi);
        self.push(t, &psi, g.phi());
        self.psi = psi;
    }
}

impl Excitation {
    /// Adds one sample: `ψ(t)` (`p × m`, row-major) and `Φ(t)` (`n_z × n_z`, row-major).
    /// [`Monitor::state`] calls it with the closed loop's values; tests call it with
    /// synthetic regressors whose Gramians are known.
    pub fn push(&mut self, t: f64, psi: &[f64], phi: &[f64]) {
        let (m, p) = (self.m, self.p);
        debug_assert_eq!(psi.len(), p * m);
        let nz = (phi.len() as f64).sqrt() as usize;
        self.rep.phi_max = if self.rep.phi_rows.is_empty() {
            phi.iter().fold(0.0, |a, v| a.max(v.abs()))
        } else {
            self.rep
                .phi_rows
                .iter()
                .flat_map(|&i| phi[i * nz..(i + 1) * nz].iter())
                .fold(0.0, |a, v| a.max(v.abs()))
        };
        // ψᵀψ·dt of this sample (rectangle rule at the sample period).
        // Reuse the oldest window entry's buffer once the window is full.
        let mut contrib = if self.ring.len() >= self.window_samples {
            let old = self.ring.pop_front().unwrap_or_default();
            for (w, c) in self.win.iter_mut().zip(&old) {
                *w -= c;
            }
            old
        } else {
            std::mem::take(&mut self.contrib)
        };
        contrib.clear();
        contrib.resize(m * m, 0.0);
        for e in 0..p {
            let row = &psi[e * m..(e + 1) * m];
            for i in 0..m {
                for j in 0..m {
                    contrib[i * m + j] += row[i] * row[j] * self.dt;
                }
            }
        }
        for (g, c) in self.gram.iter_mut().zip(&contrib) {
            *g += c;
        }
        for (w, c) in self.win.iter_mut().zip(&contrib) {
            *w += c;
        }
        self.ring.push_back(contrib);
        let (lo_c, hi_c) = self.eigen(true);
        let rank = self
            .eig
            .eigenvalues()
            .iter()
            .filter(|l| **l > 1e-9 * hi_c.max(1e-300))
            .count();
        if hi_c > 0.0 {
            self.rep.rank = self.rep.rank.max(rank);
        }
        if rank == m && self.rep.full_rank_time.is_none() && hi_c > 0.0 {
            self.rep.full_rank_time = Some(t);
        }
        let (lo_w, _) = self.eigen(false);
        if lo_c > self.rep.delta && self.rep.ie_time.is_none() {
            self.rep.ie_time = Some(t);
        }
        self.rep.time.push(t);
        self.rep.lambda_min_cumulative.push(lo_c);
        self.rep.lambda_min_window.push(lo_w);
    }
}

impl Report {
    /// Text for the terminal.
    pub fn text(&self) -> String {
        let t = |x: Option<f64>| {
            x.map_or("not within the horizon".to_string(), |v| {
                format!("t = {v:.4} s")
            })
        };
        let mut s = format!(
            "regression with {} entries: G = [{}]\n",
            self.g.len(),
            self.g.join(", ")
        );
        s.push_str(&format!(
            "interval excitation with delta = {:e}: {}\n",
            self.delta,
            t(self.ie_time)
        ));
        s.push_str(&format!(
            "stacked regressors: rank {} of {} (full rank {}; numerical rank of the final Gramian {}, counting eigenvalues above 1e-9 of the largest)\n",
            self.rank,
            self.g.len(),
            t(self.full_rank_time),
            self.final_rank
        ));
        s.push_str(&format!(
            "final Gramian int_0^T psi^T psi: lambda_min = {:.4e}, lambda_max = {:.4e}\n",
            self.lambda_min, self.lambda_max
        ));
        for d in &self.unexcited {
            let comps: Vec<String> = d
                .components
                .iter()
                .map(|(n, v)| format!("{v:+.3}*{n}"))
                .collect();
            s.push_str(&format!(
                "  not excited (eigenvalue {:.3e}): {}\n",
                d.eigenvalue,
                comps.join(" ")
            ));
        }
        if let Some(w) = &self.phi_warning {
            s.push_str(&format!("warning: {w}\n"));
        }
        s
    }
}
