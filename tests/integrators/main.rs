//! Tests of `src/integrators/` (one test binary, one module per source file).

mod dopri;
mod problems;
mod rk4;
