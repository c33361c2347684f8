//! The `isnet` binary: parse the command line and hand it to the library.

use clap::Parser;

fn main() -> std::process::ExitCode {
    // SAFETY: the first thing the process does, before any thread exists.
    unsafe { isnet::heap::release_large_blocks() };
    isnet::cmd::run(isnet::cmd::Cli::parse())
}
