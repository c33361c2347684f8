//! `isnet adjust`: a whole data set adjusted offline, printed as JSON,
//! GeoJSON or CSV.

use super::{Failure, in_file, progress_bar, read_dataset};
use crate::analysis::export::EllipseLevel;
use crate::core::solution::Engine;
use crate::network::Network;
use crate::offline::dataset::{self, Dataset, DatasetError};
use clap::ValueEnum;
use std::path::PathBuf;

/// Options of `isnet adjust`.
#[derive(Debug, clap::Args)]
pub struct AdjustArgs {
    /// The data set (JSON, API.md "Offline").
    pub dataset: PathBuf,
    /// Print the sequential solution instead of the converged batch re-solve.
    #[arg(long)]
    pub sequential: bool,
    /// Engine: `auto` (dense, then Helmert blocks from 1000 parameters),
    /// `dense` or `blocked`.
    #[arg(long, default_value = "auto")]
    pub engine: Engine,
    /// Output format: `json` (stations, traverses, quality, check
    /// points), `geojson` (API.md "Export", for GIS) or `csv` (one line
    /// per station).
    #[arg(long, value_enum, default_value = "json")]
    pub format: AdjustFormat,
    /// With `--format geojson`: add each station's error ellipse as a
    /// polygon, `standard` (1 sigma) or `95` (95 % confidence).
    #[arg(long, value_enum)]
    pub ellipses: Option<EllipseLevel>,
    /// Suppress the progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// What `isnet adjust` prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AdjustFormat {
    /// `{"stations", "traverses", "quality", "checkpoints"}`.
    Json,
    /// An RFC 7946 FeatureCollection.
    Geojson,
    /// One line per station.
    Csv,
}

/// Reads the data set, adjusts it and prints the solution.
pub fn run(args: &AdjustArgs) -> Result<(), Failure> {
    if args.ellipses.is_some() && args.format != AdjustFormat::Geojson {
        return Err(Failure::input("--ellipses needs --format geojson"));
    }
    let ds = read_dataset(&args.dataset)?;
    let net = adjust(&ds, args).map_err(|e| in_file(&args.dataset, e))?;
    let text = render(&net, args.format, args.ellipses).map_err(Failure::failed)?;
    print!("{text}");
    Ok(())
}

/// The data set's network, ingested with a progress bar and re-solved
/// unless `--sequential`.
fn adjust(ds: &Dataset, args: &AdjustArgs) -> Result<Network, DatasetError> {
    let bar = progress_bar(ds.traverses.len() as u64, args.quiet);
    bar.set_message("ingesting");
    let mut net = ds.to_network_with(args.engine, |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    if !args.sequential {
        net.solve()?;
    }
    Ok(net)
}

/// The adjusted network in `format`.
fn render(
    net: &Network,
    format: AdjustFormat,
    ellipses: Option<EllipseLevel>,
) -> Result<String, String> {
    let text = match format {
        AdjustFormat::Json => {
            serde_json::to_string_pretty(&dataset::adjusted(net)).map_err(|e| e.to_string())?
        }
        AdjustFormat::Geojson => crate::analysis::export::geojson(net, ellipses)
            .map_err(|e| e.to_string())?
            .to_string(),
        AdjustFormat::Csv => {
            return crate::analysis::export::stations_csv(net).map_err(|e| e.to_string());
        }
    };
    Ok(text + "\n")
}
