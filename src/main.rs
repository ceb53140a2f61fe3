//! The `gpebo` binary: a thin layer over [`gpebo::cli`].

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    gpebo::cli::run(gpebo::cli::Cli::parse())
}
