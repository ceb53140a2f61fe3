//! Tests of `src/estimation/` (one test binary, one module per source file).

mod batch;
mod common;
mod config;
mod drem;
mod estimator;
mod finite_time;
mod fixed;
mod gradient;
mod jacobi;
mod kreisselmeier;
mod least_squares;
mod tridiagonal;
