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

pub mod cli;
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
pub mod plot;
pub mod regression;
pub mod report;
pub mod simulation;
pub mod verify;
