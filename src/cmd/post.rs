//! `isnet post`: a data set, or a survey CSV, to a running service through
//! the field client ([`crate::cmd::client`]).

use super::{Failure, in_file, read_dataset, read_token};
use std::path::{Path, PathBuf};

/// Options of `isnet post`.
#[derive(Debug, clap::Args)]
pub struct PostArgs {
    /// The data set (JSON, API.md "Offline"), or a survey as CSV
    /// (`*.csv`: columns `traverse,direction,origin,station,time,lat,lon`,
    /// direction and origin may be empty), whose traverses are posted in
    /// the order they first appear.
    pub dataset: PathBuf,
    /// The network of a survey CSV (default: the file's name without
    /// `.csv`); created with the paper's model if the server lacks it.
    #[arg(long)]
    pub network: Option<String>,
    /// The service's base URL.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// Suppress the progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// File holding the server's bearer token (instead of ISNET_TOKEN).
    #[arg(long)]
    pub token_file: Option<PathBuf>,
}

/// Posts the data set or the survey and says what the server took.
pub fn run(args: &PostArgs) -> Result<(), Failure> {
    let token = read_token(args.token_file.as_deref())?;
    let is_csv = args
        .dataset
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    if is_csv {
        return post_survey_csv(args, token.as_deref());
    }
    if args.network.is_some() {
        return Err(Failure::input(
            "--network is for a survey CSV; a data set names its network",
        ));
    }
    let ds = read_dataset(&args.dataset)?;
    let s = crate::cmd::client::post(&ds, &args.url, args.quiet, token.as_deref())
        .map_err(Failure::failed)?;
    eprintln!(
        "isnet: {} traverses posted, {} already there, {} control records",
        s.posted, s.skipped, s.control
    );
    Ok(())
}

/// `isnet post SURVEY.csv`: the survey's traverses to `--network` (or the
/// file's stem).
fn post_survey_csv(args: &PostArgs, token: Option<&str>) -> Result<(), Failure> {
    let path = &args.dataset;
    let bytes = std::fs::read(path)
        .map_err(|e| Failure::input(format!("cannot read {}: {e}", path.display())))?;
    let survey = crate::offline::csv_in::parse_survey(&bytes).map_err(|e| in_file(path, e))?;
    let network = args
        .network
        .clone()
        .or_else(|| stem(path))
        .ok_or_else(|| Failure::input("give the survey's network with --network"))?;
    let s = crate::cmd::client::post_survey(&survey, &network, &args.url, args.quiet, token)
        .map_err(Failure::failed)?;
    eprintln!(
        "isnet: {} traverses posted, {} already there",
        s.posted, s.skipped
    );
    Ok(())
}

/// The file's name without its extension, if it is text.
fn stem(path: &Path) -> Option<String> {
    path.file_stem()
        .and_then(|s| s.to_str())
        .map(str::to_string)
}
