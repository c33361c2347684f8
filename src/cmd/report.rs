//! `isnet report`: the paper's analysis of a data set as Markdown with SVG
//! figures.

use super::{Failure, read_dataset, read_json};
use crate::offline::report::{ReportSummary, write_report};
use crate::offline::simulate::{SurveyPlan, Truth};
use crate::offline::study::{correlation_study, figure, point_spacing_minutes, section};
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
    /// Add the section on correlated observations: this many surveys of
    /// the truth's plan per correlation time, simulated with correlated
    /// noise and adjusted with the diagonal and the correlated model
    /// (needs `--truth`).
    #[arg(long, requires = "truth")]
    pub correlation_study: Option<usize>,
    /// The correlation times of that section, minutes.
    #[arg(long, value_delimiter = ',', default_values_t = [5.0, 30.0, 120.0, 600.0])]
    pub study_tau_minutes: Vec<f64>,
}

/// Reads the data set (and the truth), writes the report and says where.
pub fn run(args: &ReportArgs) -> Result<(), Failure> {
    let ds = read_dataset(&args.dataset)?;
    let truth: Option<Truth> = args.truth.as_deref().map(read_json).transpose()?;
    let summary =
        write_report(&ds, truth.as_ref(), &args.out, &source(args)).map_err(Failure::input)?;
    if let (Some(surveys), Some(truth)) = (args.correlation_study, &truth) {
        correlation_section(args, &truth.plan, surveys)?;
    }
    print_summary(args, &summary);
    Ok(())
}

/// Runs the correlation study (a progress bar over its surveys) and adds its
/// section to `report.md`, with its figure `correlation.svg`.
fn correlation_section(
    args: &ReportArgs,
    plan: &SurveyPlan,
    surveys: usize,
) -> Result<(), Failure> {
    for &tau in &args.study_tau_minutes {
        let mut model = plan.model;
        model.correlation.tau_minutes = Some(tau);
        model
            .validate()
            .map_err(|e| Failure::input(e.to_string()))?;
    }
    let total = (surveys * args.study_tau_minutes.len()) as u64;
    let bar = super::progress_bar(total, false);
    bar.set_message("study");
    let rows = correlation_study(plan, &args.study_tau_minutes, surveys, |done, _| {
        bar.set_position(done as u64);
    })
    .map_err(|e| Failure::failed(e.to_string()))?;
    bar.finish_and_clear();
    let path = args.out.join("report.md");
    let mut md = std::fs::read_to_string(&path)
        .map_err(|e| Failure::failed(format!("cannot read {}: {e}", path.display())))?;
    md.push('\n');
    md.push_str(&section(
        &rows,
        surveys,
        point_spacing_minutes(plan),
        "correlation.svg",
    ));
    std::fs::write(&path, md)
        .and_then(|()| std::fs::write(args.out.join("correlation.svg"), figure(&rows)))
        .map_err(|e| Failure::failed(format!("cannot write the correlation section: {e}")))
}

/// The command line the report says it was made by.
fn source(args: &ReportArgs) -> String {
    let mut source = args.dataset.display().to_string();
    if let Some(p) = &args.truth {
        source.push_str(&format!(" --truth {}", p.display()));
    }
    source.push_str(&format!(" --out {}", args.out.display()));
    if let Some(n) = args.correlation_study {
        source.push_str(&format!(" --correlation-study {n}"));
    }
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
