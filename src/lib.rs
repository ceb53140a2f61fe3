//! # gpebo
//!
//! Turns a nonlinear model `ẋ = f(x,u), y = h(x,u)` into a state-affine immersion
//! `ż = W(y,u) z + L(y,u)`, a generalized parameter estimation-based observer (GPEBO) and its
//! regression equation, following Ortega, Bobtsov, Romero and Fang, *Immersion of general
//! nonlinear systems into state-affine ones for the design of GPEBOs*.
//!
//! The modules follow the pipeline: [`expr`] (symbolic core) → [`model`] (model files and
//! the bundled models) → [`immersion`] → [`observer`] (structure of `Φ`, reconstruction of
//! each state, and the observer at run time) → [`regression`] → [`report`]; [`estimation`]
//! holds the estimators of `θ`, [`simulation`] the closed loop of plant, observer and
//! controller and its runner, [`verify`] the checks that share no code with what they check.
//!
//! A design, a scenario built in code and a simulation:
//!
//! ```
//! use gpebo::simulation::{run, Recorder};
//! use gpebo::{design, EstimatorConfig, Options, Scenario};
//!
//! // The pendulum measured in velocity, bundled with gpebo.
//! let model = gpebo::model::bundled::load("pendulum_velocity").unwrap()?;
//! let d = design(&model, &Options::default())?;
//! assert!(d.verified());
//! let m = d.regression.g.len();
//! let sc = Scenario::builder(d)
//!     .x0(&[0.5, 6.0])
//!     .xi0(&[1.5, 0.0, 0.9975, 0.0707])
//!     .estimator(EstimatorConfig::finite_time(m))
//!     .controller("u", "2*sin(t) + 1.5*cos(0.7*t)")
//!     .t_end(5.0)
//!     .build()?;
//! let mut rec = Recorder::default();
//! let (_stats, result) = run(&sc, &mut [&mut rec]);
//! result?;
//! // The angle is delivered from the estimated sin and cos: it converges.
//! let err = rec.column(gpebo::Columns::of(&sc.design).x_err(0));
//! assert!(err.last().unwrap().abs() < 1e-3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! On measured data, sample by sample, see [`Observer`]. Without its default features
//! (`cli`, `plot`) the crate is the library alone.
#![warn(missing_docs)]
#![warn(missing_debug_implementations)]

pub mod codegen;
pub mod compile;
pub mod data;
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
pub mod offline;
#[cfg(feature = "plot")]
pub mod plot;
pub mod regression;
pub mod report;
pub mod simulation;
pub mod sweep;
pub mod verify;

pub use design::{design, Design};
pub use diagnostics::InputError;
pub use estimation::{Estimator, EstimatorConfig, EstimatorKind};
pub use immersion::{Immersion, ImmersionError, Options};
pub use model::Model;
pub use observer::{Gpebo, Observer, ObserverError, OnlineConfig, StateObserver};
pub use regression::Regression;
pub use simulation::{Columns, Monitor, RunError, Scenario, Summary};
