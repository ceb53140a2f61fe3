//! The `gpebo` binary: a thin layer over the `gpebo` library. Arguments are parsed and
//! validated here, once; everything else is library code.

mod cli;
mod codegen;
mod estimate;
mod simulate;
mod sweep;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    cli::run(cli::Cli::parse())
}
