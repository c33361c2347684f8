//! The `isnet` command line, one file per subcommand (as mini-redis's
//! `src/cmd/`): this module holds the argument shapes' root, the dispatch and
//! what the commands share (reading input files, the bearer token, the
//! progress bar, how a failure is reported).
//!
//! `main` parses [`Cli`] and calls [`run`]. Every subcommand is a thin layer
//! over the library: it reads its input, calls the library and prints. It
//! returns a [`Failure`] instead of printing errors itself, so the
//! "print to standard error, exit 2" of bad input is written once, here.
//! Long work shows a progress bar on standard error.

pub mod adjust;
pub mod client;
pub mod plan;
pub mod post;
pub mod report;
pub mod serve;
pub mod simulate;

use crate::offline::dataset::Dataset;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::Path;
use std::process::ExitCode;

/// Rigorous, self-calibrating network adjustment of inertial surveys.
#[derive(Debug, Parser)]
#[command(name = "isnet", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Adjust a whole data set offline and print the solution as JSON.
    Adjust(adjust::AdjustArgs),
    /// Simulate an area survey with known truth.
    Simulate(Box<simulate::SimulateArgs>),
    /// Predict what planned traverses would do to a data set's precision
    /// (DESIGN.md section 9): every station's sigmas before and after.
    Plan(plan::PlanArgs),
    /// Write the paper's analysis of a data set as Markdown with SVG figures.
    Report(report::ReportArgs),
    /// Run the REST service on an embedded SQLite store.
    Serve(Box<serve::ServeArgs>),
    /// Post a data set to a running service: network, control, then the
    /// traverses in order. Re-running skips what the server already has.
    Post(post::PostArgs),
}

/// Runs a parsed command line: exit status 0 on success, 2 for bad input, 1
/// when the work itself failed, with the reason on standard error.
pub fn run(cli: Cli) -> ExitCode {
    let done = match cli.command {
        Command::Adjust(args) => adjust::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Plan(args) => plan::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Serve(args) => serve::run(&args),
        Command::Post(args) => post::run(&args),
    };
    match done {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("isnet: {}", failure.message);
            ExitCode::from(failure.status)
        }
    }
}

/// Why a command failed, and its exit status.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    /// What to print (after `isnet: `).
    pub message: String,
    /// The exit status.
    pub status: u8,
}

impl Failure {
    /// Bad input, exit status 2: a file that does not read or parse, an
    /// option that does not fit the others.
    pub fn input(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            status: 2,
        }
    }

    /// The work failed, exit status 1: a server that refused, a file that
    /// cannot be written.
    pub fn failed(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            status: 1,
        }
    }
}

/// A text file's contents; bad input, naming the file, when it cannot be read.
pub fn read_text(path: &Path) -> Result<String, Failure> {
    std::fs::read_to_string(path)
        .map_err(|e| Failure::input(format!("cannot read {}: {e}", path.display())))
}

/// The data set (JSON, API.md "Offline") in `path`; bad input, naming the
/// file, when it does not read or parse.
pub fn read_dataset(path: &Path) -> Result<Dataset, Failure> {
    Dataset::from_json(&read_text(path)?).map_err(|e| in_file(path, e))
}

/// A JSON file read as `T`; bad input, naming the file, when it does not
/// read or parse.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, Failure> {
    serde_json::from_str(&read_text(path)?).map_err(|e| in_file(path, e))
}

/// Bad input about the file `path`.
pub fn in_file(path: &Path, error: impl std::fmt::Display) -> Failure {
    Failure::input(format!("{}: {error}", path.display()))
}

/// The bearer token from `--token-file`, else `ISNET_TOKEN`; empty is none.
pub fn read_token(file: Option<&Path>) -> Result<Option<String>, Failure> {
    let token = match file {
        Some(p) => Some(
            std::fs::read_to_string(p)
                .map_err(|e| {
                    Failure::input(format!("cannot read the token file {}: {e}", p.display()))
                })?
                .trim()
                .to_string(),
        ),
        None => std::env::var("ISNET_TOKEN").ok(),
    };
    Ok(token.filter(|t| !t.is_empty()))
}

/// The progress bar of ingesting `total` traverses (hidden when `quiet`).
pub fn progress_bar(total: u64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} traverses ({elapsed})")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar
}
