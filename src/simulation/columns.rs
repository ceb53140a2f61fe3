//! The layout of a run's samples: one place names the columns and knows their offsets.

use super::ObserverKind;
use crate::design::Design;
use std::ops::Range;

/// The columns of a run's samples, in order: `t`, `x`, `x̂`, `x̃ = x̂ − x`, `θ̂`,
/// `θ̃ = θ̂ − θ`, the measured `y`, `u` (names from the model), and the estimates `φ̂_k` of the
/// extra coordinates of `z` the design estimates (`phi1_hat`, …).
#[derive(Clone, Debug, PartialEq)]
pub struct Columns {
    names: Vec<String>,
    n: usize,
    nz: usize,
    ny: usize,
    nu: usize,
    extra: usize,
}

impl Columns {
    /// The layout of a design's runs with its GPEBO.
    pub fn of(d: &Design) -> Columns {
        Self::of_kind(d, ObserverKind::Gpebo)
    }

    /// The layout of a design's runs with the observer `kind`: an observer without `θ`
    /// (the EKF, the UKF) has no `θ̂`, `θ̃` or `φ̂` columns.
    pub fn of_kind(d: &Design, kind: ObserverKind) -> Columns {
        let gpebo = kind == ObserverKind::Gpebo;
        let m = &d.model;
        let nz = if gpebo { d.immersion.nz() } else { 0 };
        let states: Vec<&str> = m.states.iter().map(|s| m.name_of(*s)).collect();
        let mut c = vec!["t".to_string()];
        c.extend(states.iter().map(|s| s.to_string()));
        c.extend(states.iter().map(|s| format!("{s}_hat")));
        c.extend(states.iter().map(|s| format!("{s}_err")));
        c.extend((1..=nz).map(|j| format!("theta{j}_hat")));
        c.extend((1..=nz).map(|j| format!("theta{j}_err")));
        c.extend(m.outputs.iter().map(|s| m.name_of(*s).to_string()));
        c.extend(m.inputs.iter().map(|s| m.name_of(*s).to_string()));
        let n = m.n();
        let extra: Vec<usize> = if gpebo {
            crate::observer::gpebo::estimated_extra(d).collect()
        } else {
            Vec::new()
        };
        c.extend(extra.iter().map(|k| format!("phi{}_hat", k - n + 1)));
        Columns {
            names: c,
            n,
            nz,
            ny: m.outputs.len(),
            nu: m.inputs.len(),
            extra: extra.len(),
        }
    }

    /// The names, in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Number of columns.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Never: there is always `t`.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The column of a name.
    pub fn position(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|c| c == name)
    }

    /// State `i`.
    pub fn x(&self, i: usize) -> usize {
        1 + i
    }

    /// Its estimate.
    pub fn x_hat(&self, i: usize) -> usize {
        1 + self.n + i
    }

    /// Its error `x̂_i − x_i`.
    pub fn x_err(&self, i: usize) -> usize {
        1 + 2 * self.n + i
    }

    /// Entries of `θ̂` (0 for an observer without `θ`).
    pub fn theta_len(&self) -> usize {
        self.nz
    }

    /// `θ̂_j`.
    pub fn theta_hat(&self, j: usize) -> usize {
        1 + 3 * self.n + j
    }

    /// `θ̂_j − θ_j`.
    pub fn theta_err(&self, j: usize) -> usize {
        1 + 3 * self.n + self.nz + j
    }

    /// Output `j` as measured.
    pub fn y(&self, j: usize) -> usize {
        1 + 3 * self.n + 2 * self.nz + j
    }

    /// Input `j`.
    pub fn u(&self, j: usize) -> usize {
        self.y(self.ny) + j
    }

    /// The estimates of the extra coordinates.
    pub fn extra(&self) -> Range<usize> {
        let a = self.u(self.nu);
        a..a + self.extra
    }
}
