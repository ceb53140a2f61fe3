//! The GPEBO (step S1): `ξ̇ = Wξ + L`, `Φ̇ = WΦ`, `Φ(0) = I`, so that `z = ξ − Φθ` with
//! `θ = ξ(0) − z(0)`, and `x = D(ξ − Φθ)` with `D = [I_n 0]`.
//!
//! The structure of `W` tells which entries of `Φ` stay 0 or 1 for all time: `Φ_ij` can
//! only become non-zero when `j` is reachable from `i` in the graph of `W`'s non-zero
//! entries, and `Φ_ii` stays 1 when `i` lies on no cycle. A row of `W` that is zero keeps
//! that row of `Φ` at `e_iᵀ`. The runtime integrates only what is not constant, and the
//! regression drops what is identically zero.
//!
//! A pair of rows `a, b` of `W` that only couple with each other through a skew-symmetric
//! block `[[0, c], [−c, 0]]` (the derivative of a `sin`/`cos` pair along a measured rate) makes
//! that block of `Φ` a rotation: `Φ_bb = Φ_aa`, `Φ_ba = −Φ_ab`, `Φ_aa² + Φ_ab² = 1` for all
//! time. Only rows `a, b` need to be closed (rows `a, b` of `Φ̇ = WΦ` then read only rows
//! `a, b` of `Φ`); other rows may read columns `a, b`. The identities are those of the exact
//! flow: a numerical integration keeps them only to its own error (RK4 shrinks a rotation by
//! `O(h⁶)` per step), which is why the independent verifier steps `Φ` exactly. The regression
//! uses these identities, so that columns of `ψ` that are equal along every trajectory are
//! merged instead of leaving directions that no signal can excite.

//!
//! At run time the GPEBO is a [`Gpebo`]: a [`StateObserver`], the interface every observer of
//! the simulation implements (its state is a flat slice that the caller integrates, so the
//! closed loop is one ODE), and [`Observer`] drives any of them sample by sample from
//! measured data.
//!
//! `StateObserver` is a trait, not an enum: the closed loop, the runner and the online driver
//! hold a `Box<dyn StateObserver>`, so an EKF, a UKF or a user's own observer plugs in
//! without touching them; the cost is one indirect call per right-hand side evaluation
//! (against the hundreds of tape operations of one evaluation).

pub mod ekf;
pub mod gpebo;
mod kalman;
pub mod online;
pub mod reconstruction;
mod structure;
pub mod ukf;

pub use ekf::{Ekf, EkfConfig};
pub use gpebo::{drem_indices, Gpebo, ObserverError, RuntimeSymbols};
pub use kalman::KalmanConfig;
pub use online::{Checkpoint, Hold, Observer, OnlineConfig, StepMethod, UpdateError};
pub use reconstruction::{Reconstruction, StateMap, Via};
pub use structure::Structure;
pub use ukf::{SigmaPoints, Ukf};

/// An observer of the state, driven by measured `(t, u, y)`: a flow of its own state between
/// measurements (integrated by the caller, together with anything else), an optional update
/// at each measurement, and the estimates.
///
/// The caller calls [`estimate`](Self::estimate) at `(t, s)` first, then
/// [`derivative`](Self::derivative) at the same `(t, s)` (with `u` possibly changed by a
/// controller that read the estimates). Neither may allocate.
pub trait StateObserver: Send {
    /// A short name (`"gpebo"`).
    fn name(&self) -> &'static str;
    /// Entries of its state.
    fn state_dim(&self) -> usize;
    /// Writes the initial state (and resets any memory kept outside it).
    fn init(&mut self, s: &mut [f64]);
    /// Computes the estimates at `(t, u, y, s)`: afterwards [`x_hat`](Self::x_hat) and the
    /// others are current.
    fn estimate(&mut self, t: f64, u: &[f64], y: &[f64], s: &[f64]);
    /// Readies the observer for [`derivative`](Self::derivative) at `(t, u, y, s)` when the
    /// estimates themselves are not wanted there (a driver's inner stages, where no
    /// controller reads them). The default computes them ([`estimate`](Self::estimate));
    /// an observer whose flow does not depend on its estimates may do less.
    fn prepare(&mut self, t: f64, u: &[f64], y: &[f64], s: &[f64]) {
        self.estimate(t, u, y, s);
    }
    /// False when [`prepare`](Self::prepare) does nothing (the flow reads the state
    /// alone, as a Kalman filter's does): a driver may then skip the call.
    fn prepares(&self) -> bool {
        true
    }
    /// `ds/dt` at the point of the last [`estimate`](Self::estimate) (or
    /// [`prepare`](Self::prepare)), with input `u`.
    fn derivative(&mut self, t: f64, u: &[f64], y: &[f64], s: &[f64], ds: &mut [f64]);
    /// A discrete update at a measurement taken at `t` (a Kalman filter's correction). The
    /// default does nothing: a continuous-time observer takes `y` through its flow.
    fn at_sample(&mut self, _t: f64, _u: &[f64], _y: &[f64], _s: &mut [f64]) {}
    /// True when [`at_sample`](Self::at_sample) does something (the runner then calls it at
    /// every measurement; a continuous-time observer need not pay for it).
    fn updates_at_samples(&self) -> bool {
        false
    }
    /// The current estimate of the state.
    fn x_hat(&self) -> &[f64];
    /// The current estimate of the observer's parameters (the GPEBO's `θ̂`; empty for
    /// observers without).
    fn parameters(&self) -> &[f64] {
        &[]
    }
    /// Estimates of further quantities (the GPEBO's extra coordinates `φ̂_k`).
    fn extra(&self) -> &[f64] {
        &[]
    }
    /// The period of state `i` when it is delivered as an angle (modulo the period).
    fn angle_period(&self, _state: usize) -> Option<f64> {
        None
    }
    /// What entry `k` of the state is, for a person (a failure names it).
    fn entry_name(&self, k: usize) -> String {
        format!("observer state entry {}", k + 1)
    }
    /// Appends what the observer keeps outside its state (for a checkpoint).
    fn memory(&self, _out: &mut Vec<f64>) {}
    /// Restores what [`memory`](Self::memory) gave.
    fn set_memory(&mut self, _m: &[f64]) {}
    /// Why the observer's state stopped being meaningful, when it did (a covariance that
    /// is no longer positive definite): the runner reports it with the time, instead of
    /// the first entry that became NaN.
    fn failure(&self) -> Option<&'static str> {
        None
    }
    /// The GPEBO behind this observer, for what only it has (its regression).
    fn as_gpebo(&mut self) -> Option<&mut Gpebo> {
        None
    }
}
