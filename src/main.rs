//! The `isnet` binary: parse the command line and hand it to the library.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let missing = isnet::cpu::missing_features();
    if !missing.is_empty() {
        eprintln!(
            "isnet: this build needs x86-64-v3, and this CPU lacks {}; rebuild with \
             RUSTFLAGS=\"-C target-cpu=x86-64\" (the same results, slower writes)",
            missing.join(", ")
        );
        return std::process::ExitCode::FAILURE;
    }
    // SAFETY: before any thread exists (the CPU check starts none).
    unsafe { isnet::heap::release_large_blocks() };
    isnet::cmd::run(isnet::cmd::Cli::parse())
}
