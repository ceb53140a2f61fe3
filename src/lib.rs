//! # gpebo
//!
//! Turns a nonlinear model `ẋ = f(x,u), y = h(x,u)` into a state-affine immersion
//! `ż = W(y,u) z + L(y,u)`, a generalized parameter estimation-based observer (GPEBO) and its
//! regression equation, following Ortega, Bobtsov, Romero and Fang, *Immersion of general
//! nonlinear systems into state-affine ones for the design of GPEBOs*.
//!
//! The modules follow the pipeline: [`expr`] (symbolic core) → [`model`] (model files) →
//! [`immersion`] → [`observer`] (GPEBO structure) → [`regression`] → [`report`].
#![warn(missing_docs)]

pub mod codegen;
pub mod compile;
pub mod design;
pub mod diagnostics;
pub mod escape;
pub mod estimation;
pub mod excitation;
pub mod expr;
pub mod files;
pub mod immersion;
pub mod integrators;
pub mod model;
pub mod observer;
#[cfg(feature = "plot")]
pub mod plot;
pub mod regression;
pub mod report;
pub mod simulation;
pub mod verify;

pub use design::{design, Design};
pub use diagnostics::InputError;
pub use estimation::{Estimator, EstimatorConfig, EstimatorKind};
pub use immersion::{Immersion, ImmersionError, Options};
pub use model::Model;
pub use observer::{Gpebo, Observer, ObserverError, OnlineConfig, StateObserver};
pub use regression::Regression;
pub use simulation::{Columns, Monitor, RunError, Scenario, Summary};
