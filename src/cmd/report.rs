//! `isnet report`: the paper's analysis of a data set as Markdown with SVG
//! figures.

use super::{Failure, read_dataset, read_json};
use crate::report::{ReportSummary, write_report};
use crate::simulate::Truth;
use std::path::PathBuf;

/// Options of `isnet report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// The data set (JSON, API.md "Offline").
    pub dataset: PathBuf,
    /// The simulation truth, to compare the area survey and the
    /// single-traverse baseline against.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
}

/// Reads the data set (and the truth), writes the report and says where.
pub fn run(args: &ReportArgs) -> Result<(), Failure> {
    let ds = read_dataset(&args.dataset)?;
    let truth: Option<Truth> = args.truth.as_deref().map(read_json).transpose()?;
    let summary =
        write_report(&ds, truth.as_ref(), &args.out, &source(args)).map_err(Failure::input)?;
    print_summary(args, &summary);
    Ok(())
}

/// The command line the report says it was made by.
fn source(args: &ReportArgs) -> String {
    let mut source = args.dataset.display().to_string();
    if let Some(p) = &args.truth {
        source.push_str(&format!(" --truth {}", p.display()));
    }
    source.push_str(&format!(" --out {}", args.out.display()));
    source
}

fn print_summary(args: &ReportArgs, s: &ReportSummary) {
    eprintln!(
        "isnet: report written to {}",
        args.out.join("report.md").display()
    );
    if let (Some(a), Some(b)) = (s.area_rms_m, s.baseline_rms_m) {
        eprintln!(
            "isnet: area survey {a:.2} m RMS against single traverses {b:.2} m ({:.1} times better)",
            b / a
        );
    }
}
