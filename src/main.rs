//! The `isnet` binary: parse the command line and hand it to the library.

use clap::Parser;

fn main() -> std::process::ExitCode {
    isnet::cli::run(isnet::cli::Cli::parse())
}
