//! The `isnet` command line: argument shapes and what each subcommand runs.
//!
//! `main` parses [`Cli`] and calls [`run`]; every subcommand is a thin layer
//! over the library. Long work shows a progress bar on standard error.

use crate::dataset::{self, Dataset, DatasetError};
use crate::params::Component;
use crate::simulate::{Blunder, ControlError, ControlErrorRule, SurveyPlan, simulate};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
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
    Adjust {
        /// The data set (JSON, API.md "Offline").
        dataset: PathBuf,
        /// Print the sequential solution instead of the converged batch re-solve.
        #[arg(long)]
        sequential: bool,
        /// Engine: `auto` (dense, then Helmert blocks from 1000 parameters),
        /// `dense` or `blocked`.
        #[arg(long, default_value = "auto")]
        engine: crate::solution::Engine,
        /// Output format: `json` (stations, traverses, quality, check
        /// points), `geojson` (API.md "Export", for GIS) or `csv` (one line
        /// per station).
        #[arg(long, value_enum, default_value = "json")]
        format: AdjustFormat,
        /// With `--format geojson`: add each station's error ellipse as a
        /// polygon, `standard` (1 sigma) or `95` (95 % confidence).
        #[arg(long, value_enum)]
        ellipses: Option<crate::export::EllipseLevel>,
        /// Suppress the progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Simulate an area survey with known truth.
    Simulate(Box<SimulateArgs>),
    /// Predict what planned traverses would do to a data set's precision
    /// (DESIGN.md section 9): every station's sigmas before and after.
    Plan {
        /// The data set (JSON, API.md "Offline").
        dataset: PathBuf,
        /// The plan: `{"traverses": [<traverse bodies>]}` (API.md Planning);
        /// points' lat and lon are approximate.
        planned: PathBuf,
        /// Print the whole prediction as JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Leave the data set's traverses that have the plan's ids out of
        /// the network first: what would each of them have bought?
        #[arg(long)]
        withhold: bool,
        /// Plan each planned traverse alone and rank them by the largest
        /// station sigma after it (smallest first).
        #[arg(long)]
        rank: bool,
        /// Write the figure of the ellipses now and after the whole plan.
        #[arg(long)]
        svg: Option<PathBuf>,
        /// Engine: `auto`, `dense` or `blocked`.
        #[arg(long, default_value = "auto")]
        engine: crate::solution::Engine,
    },
    /// Write the paper's analysis of a data set as Markdown with SVG figures.
    Report {
        /// The data set (JSON, API.md "Offline").
        dataset: PathBuf,
        /// The simulation truth, to compare the area survey and the
        /// single-traverse baseline against.
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run the REST service on an embedded SQLite store.
    Serve {
        /// Address to listen on (loopback by default).
        #[arg(long, default_value = "127.0.0.1:8080")]
        listen: std::net::SocketAddr,
        /// Data directory of the store.
        #[arg(long, default_value = "./isnet-data")]
        data: PathBuf,
        /// Largest request body, bytes.
        #[arg(long, default_value_t = crate::http::Settings::default().body_bytes)]
        max_body_bytes: usize,
        /// Most points in one traverse.
        #[arg(long, default_value_t = crate::http::Settings::default().max_points)]
        max_points: usize,
        /// Most networks on the server.
        #[arg(long, default_value_t = crate::http::Settings::default().max_networks)]
        max_networks: usize,
        /// Longest time a request may take, seconds.
        #[arg(long, default_value_t = crate::http::Settings::default().request_timeout.as_secs())]
        request_timeout_s: u64,
        /// Most writes that may wait for one network before 503.
        #[arg(long, default_value_t = crate::http::Settings::default().max_pending_writes)]
        max_pending_writes: usize,
        /// Largest size of the store, MiB (writes past it get 503).
        #[arg(long)]
        max_store_mib: Option<u64>,
        /// File holding the bearer token for writes (instead of ISNET_TOKEN).
        #[arg(long)]
        token_file: Option<PathBuf>,
        /// Require the token for reads too.
        #[arg(long)]
        protect_reads: bool,
        /// Engine of the networks: `auto` (dense, then Helmert blocks from
        /// 1000 parameters), `dense` or `blocked`.
        #[arg(long, default_value = "auto")]
        engine: crate::solution::Engine,
        /// Millimetres: after every change, each network is relinearized
        /// (DESIGN.md 5a) until a step moves no station and no adjusted
        /// observation by more than this; what remains is this times the
        /// step's contraction (1e-4 or less), so the default keeps the
        /// solution within micrometres of the batch one.
        #[arg(long, default_value_t = crate::relinearization::DEFAULT_TOLERANCE_M * 1e3, value_parser = positive_mm)]
        relinearization_tolerance_mm: f64,
        /// Snapshot a network after this many journal entries at most
        /// (0: no snapshots, every restart replays whole journals).
        #[arg(long, default_value_t = crate::snapshot::SnapshotPolicy::default().every)]
        snapshot_every: usize,
        /// Snapshot a network once the entries since its last snapshot took
        /// this long to apply (about what a restart would replay), ms.
        #[arg(long, default_value_t = crate::snapshot::SnapshotPolicy::default().after.as_millis() as u64)]
        snapshot_after_ms: u64,
    },
    /// Post a data set to a running service: network, control, then the
    /// traverses in order. Re-running skips what the server already has.
    Post {
        /// The data set (JSON, API.md "Offline"), or a survey as CSV
        /// (`*.csv`: columns `traverse,direction,origin,station,time,lat,lon`,
        /// direction and origin may be empty), whose traverses are posted in
        /// the order they first appear.
        dataset: PathBuf,
        /// The network of a survey CSV (default: the file's name without
        /// `.csv`); created with the paper's model if the server lacks it.
        #[arg(long)]
        network: Option<String>,
        /// The service's base URL.
        #[arg(long, default_value = "http://127.0.0.1:8080")]
        url: String,
        /// Suppress the progress bar.
        #[arg(long, short)]
        quiet: bool,
        /// File holding the server's bearer token (instead of ISNET_TOKEN).
        #[arg(long)]
        token_file: Option<PathBuf>,
    },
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

/// The adjusted network in `format`.
fn render(
    net: &crate::network::Network,
    format: AdjustFormat,
    ellipses: Option<crate::export::EllipseLevel>,
) -> Result<String, String> {
    let text = match format {
        AdjustFormat::Json => {
            serde_json::to_string_pretty(&dataset::adjusted(net)).map_err(|e| e.to_string())?
        }
        AdjustFormat::Geojson => crate::export::geojson(net, ellipses)
            .map_err(|e| e.to_string())?
            .to_string(),
        AdjustFormat::Csv => {
            return crate::export::stations_csv(net).map_err(|e| e.to_string());
        }
    };
    Ok(text + "\n")
}

/// A simulation preset.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Preset {
    /// The paper's Manitoba test, modelled: 12 routes, 24 runs, 49-50 N, 97-100 W.
    ManitobaLike,
}

/// Options of `isnet simulate`; each overrides the preset (or the defaults).
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Start from a preset plan.
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// Where to write the data set.
    #[arg(long)]
    pub out: PathBuf,
    /// Where to write the truth.
    #[arg(long)]
    pub truth: PathBuf,
    /// Network name.
    #[arg(long)]
    pub network: Option<String>,
    /// Number of north-south routes.
    #[arg(long)]
    pub ns_routes: Option<usize>,
    /// Number of east-west routes.
    #[arg(long)]
    pub ew_routes: Option<usize>,
    /// Stations between crossings.
    #[arg(long)]
    pub between: Option<usize>,
    /// Run every route direct only (no reverse runs).
    #[arg(long)]
    pub direct_only: bool,
    /// Random seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Travel speed, km/h.
    #[arg(long)]
    pub speed_kmh: Option<f64>,
    /// Minutes between ZUPT stops.
    #[arg(long)]
    pub zupt_interval_min: Option<f64>,
    /// Seconds per ZUPT stop.
    #[arg(long)]
    pub zupt_stop_s: Option<f64>,
    /// Every k-th peripheral end point is a constraint.
    #[arg(long)]
    pub constraint_every: Option<usize>,
    /// Every k-th crossing is a check point (0: none).
    #[arg(long)]
    pub check_every: Option<usize>,
    /// A blunder, `TRAVERSE:POINT:lat|lon:METRES` (repeatable).
    #[arg(long, value_parser = parse_blunder)]
    pub blunder: Vec<Blunder>,
    /// A control error of a check point, `STATION:NORTH_M:EAST_M` (repeatable).
    #[arg(long, value_parser = parse_control_error)]
    pub control_error: Vec<ControlError>,
}

fn parse_blunder(s: &str) -> Result<Blunder, String> {
    let parts: Vec<&str> = s.rsplitn(3, ':').collect();
    let [metres, component, head] = parts[..] else {
        return Err("expected TRAVERSE:POINT:lat|lon:METRES".into());
    };
    let (traverse, point) = head
        .rsplit_once(':')
        .ok_or("expected TRAVERSE:POINT:lat|lon:METRES")?;
    Ok(Blunder {
        traverse: traverse.into(),
        point: point.parse().map_err(|e| format!("point index: {e}"))?,
        component: match component {
            "lat" => Component::Lat,
            "lon" => Component::Lon,
            other => return Err(format!("component `{other}` is neither lat nor lon")),
        },
        metres: metres.parse().map_err(|e| format!("metres: {e}"))?,
    })
}

fn parse_control_error(s: &str) -> Result<ControlError, String> {
    let parts: Vec<&str> = s.rsplitn(3, ':').collect();
    let [east, north, station] = parts[..] else {
        return Err("expected STATION:NORTH_M:EAST_M".into());
    };
    Ok(ControlError {
        station: station.into(),
        d_north_m: north.parse().map_err(|e| format!("north metres: {e}"))?,
        d_east_m: east.parse().map_err(|e| format!("east metres: {e}"))?,
    })
}

impl SimulateArgs {
    /// The plan these options describe.
    pub fn plan(&self) -> SurveyPlan {
        let mut plan = match self.preset {
            Some(Preset::ManitobaLike) => SurveyPlan::manitoba_like(),
            None => SurveyPlan::default(),
        };
        if let Some(v) = &self.network {
            plan.network = v.clone();
        }
        macro_rules! set {
            ($($f:ident),*) => { $(if let Some(v) = self.$f { plan.$f = v; })* };
        }
        set!(
            ns_routes,
            ew_routes,
            between,
            seed,
            speed_kmh,
            zupt_interval_min,
            zupt_stop_s,
            constraint_every,
            check_every
        );
        if self.direct_only {
            plan.reverse = false;
        }
        plan.blunders.extend(self.blunder.iter().cloned());
        plan.control_errors.extend(
            self.control_error
                .iter()
                .cloned()
                .map(ControlErrorRule::Station),
        );
        plan
    }
}

/// The bearer token from `--token-file`, else `ISNET_TOKEN`; empty is none.
fn read_token(file: Option<&PathBuf>) -> Result<Option<String>, ExitCode> {
    let token = match file {
        Some(p) => match std::fs::read_to_string(p) {
            Ok(t) => Some(t.trim().to_string()),
            Err(e) => {
                eprintln!("isnet: cannot read the token file {}: {e}", p.display());
                return Err(ExitCode::from(2));
            }
        },
        None => std::env::var("ISNET_TOKEN").ok(),
    };
    Ok(token.filter(|t| !t.is_empty()))
}

fn progress_bar(total: u64, quiet: bool) -> ProgressBar {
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

/// A text file's contents, or the message that names the file.
fn read(path: &PathBuf) -> Result<String, String> {
    std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))
}

/// Options of `isnet plan` beyond its two files.
struct PlanOptions {
    withhold: bool,
    rank: bool,
    svg: Option<PathBuf>,
    engine: crate::solution::Engine,
}

/// What `isnet plan` prints: the prediction, and the ranking table when
/// asked for (empty otherwise).
struct PlanOutput {
    plan: crate::planning::Plan,
    ranking: String,
}

/// `isnet plan`: ingests the data set (without the planned ids when
/// withholding), then predicts the plan on it, ranks its traverses one by
/// one and draws the figure, as the options say.
fn plan_command(
    dataset: &PathBuf,
    planned: &PathBuf,
    options: &PlanOptions,
) -> Result<PlanOutput, String> {
    use crate::planning::plan;
    let mut ds =
        Dataset::from_json(&read(dataset)?).map_err(|e| format!("{}: {e}", dataset.display()))?;
    let input: crate::planning::PlanInput =
        serde_json::from_str(&read(planned)?).map_err(|e| format!("{}: {e}", planned.display()))?;
    if options.withhold {
        ds.traverses
            .retain(|t| !input.traverses.iter().any(|p| p.id == t.id));
    }
    let net = ds
        .to_network_with(options.engine, |_, _| {})
        .map_err(|e| format!("{}: {e}", dataset.display()))?;
    let failed = |e: crate::planning::PlanError| format!("{}: {e}", planned.display());
    let whole = plan(&net, &input.traverses).map_err(failed)?;
    let mut ranking = String::new();
    if options.rank {
        // By the largest sigma of the stations there are now: a traverse's
        // own new stations may be weaker still, which the last column shows.
        let mut each = Vec::new();
        for t in &input.traverses {
            let p = plan(&net, std::slice::from_ref(t)).map_err(failed)?;
            let largest = |new: bool| {
                p.stations
                    .iter()
                    .filter(|s| s.before.is_none() == new)
                    .map(|s| s.sigma_north_m.max(s.sigma_east_m))
                    .fold(0.0, f64::max)
            };
            each.push((t.id.clone(), largest(false), largest(true)));
        }
        each.sort_by(|a, b| a.1.total_cmp(&b.1));
        ranking.push_str(&format!(
            "\neach planned traverse alone, by the largest sigma of today's stations after it (now {:.3} m):\n{:>3}  {:<12} {:>14} {:>18}\n",
            whole.largest_sigma_m.before, "", "traverse", "today's (m)", "its new ones (m)"
        ));
        for (k, (id, existing, new)) in each.iter().enumerate() {
            ranking.push_str(&format!(
                "{:>3}. {id:<12} {existing:>14.3} {new:>18.3}\n",
                k + 1
            ));
        }
    }
    if let Some(path) = &options.svg {
        let traverses = input
            .traverses
            .iter()
            .map(|t| crate::model::Traverse::from_input(t, |s| net.controls().contains_key(s)))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| format!("{}: {e}", planned.display()))?;
        std::fs::write(path, crate::report::plan_map(&net, &traverses, &whole))
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(PlanOutput {
        plan: whole,
        ranking,
    })
}

/// The plan as a table: every station's sigmas before and after, metres.
fn plan_table(plan: &crate::planning::Plan) -> String {
    let mut out = format!(
        "plan {} on {} at revision {}\n{:<12} {:>12} {:>12} {:>12} {:>12}\n",
        plan.planned.join(", "),
        plan.network,
        plan.revision,
        "station",
        "sN before",
        "sN after",
        "sE before",
        "sE after"
    );
    let cell = |v: Option<f64>| v.map_or_else(|| "new".to_string(), |v| format!("{v:.3}"));
    for s in &plan.stations {
        out.push_str(&format!(
            "{:<12} {:>12} {:>12.3} {:>12} {:>12.3}\n",
            s.station,
            cell(s.before.map(|b| b.sigma_north_m)),
            s.sigma_north_m,
            cell(s.before.map(|b| b.sigma_east_m)),
            s.sigma_east_m
        ));
    }
    out.push_str(&format!(
        "largest station sigma: {:.3} m before, {:.3} m after\n",
        plan.largest_sigma_m.before, plan.largest_sigma_m.after
    ));
    out
}

/// A positive, finite number of millimetres.
fn positive_mm(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a positive number of millimetres")),
    }
}

fn write_json(path: &PathBuf, value: &impl serde::Serialize) -> Result<(), String> {
    let text = serde_json::to_string_pretty(value).map_err(|e| e.to_string())?;
    std::fs::write(path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// `isnet post SURVEY.csv`: the survey's traverses to `network` (or the
/// file's stem).
fn post_survey_csv(
    path: &std::path::Path,
    network: Option<String>,
    url: &str,
    quiet: bool,
    token: Option<&str>,
) -> ExitCode {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("isnet: cannot read {}: {e}", path.display());
            return ExitCode::from(2);
        }
    };
    let survey = match crate::csv_in::parse_survey(&bytes) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("isnet: {}: {e}", path.display());
            return ExitCode::from(2);
        }
    };
    let Some(network) = network.or_else(|| {
        path.file_stem()
            .and_then(|s| s.to_str())
            .map(str::to_string)
    }) else {
        eprintln!("isnet: give the survey's network with --network");
        return ExitCode::from(2);
    };
    match crate::client::post_survey(&survey, &network, url, quiet, token) {
        Ok(s) => {
            eprintln!(
                "isnet: {} traverses posted, {} already there",
                s.posted, s.skipped
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("isnet: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Runs a parsed command line; the exit code is 2 for bad input.
pub fn run(cli: Cli) -> ExitCode {
    match cli.command {
        Command::Adjust {
            dataset,
            sequential,
            engine,
            format,
            ellipses,
            quiet,
        } => {
            if ellipses.is_some() && format != AdjustFormat::Geojson {
                eprintln!("isnet: --ellipses needs --format geojson");
                return ExitCode::from(2);
            }
            let text = match std::fs::read_to_string(&dataset) {
                Ok(t) => t,
                Err(e) => {
                    eprintln!("isnet: cannot read {}: {e}", dataset.display());
                    return ExitCode::from(2);
                }
            };
            let result = Dataset::from_json(&text).and_then(|ds| {
                let bar = progress_bar(ds.traverses.len() as u64, quiet);
                bar.set_message("ingesting");
                let mut net =
                    ds.to_network_with(engine, |done, _| bar.set_position(done as u64))?;
                bar.finish_and_clear();
                if !sequential {
                    net.solve().map_err(DatasetError::from)?;
                }
                Ok(net)
            });
            match result {
                Ok(net) => match render(&net, format, ellipses) {
                    Ok(text) => {
                        print!("{text}");
                        ExitCode::SUCCESS
                    }
                    Err(e) => {
                        eprintln!("isnet: {e}");
                        ExitCode::FAILURE
                    }
                },
                Err(e) => {
                    eprintln!("isnet: {}: {e}", dataset.display());
                    ExitCode::from(2)
                }
            }
        }
        Command::Plan {
            dataset,
            planned,
            json,
            withhold,
            rank,
            svg,
            engine,
        } => {
            let options = PlanOptions {
                withhold,
                rank,
                svg,
                engine,
            };
            match plan_command(&dataset, &planned, &options) {
                Ok(out) if json => {
                    println!(
                        "{}",
                        serde_json::to_string_pretty(&out.plan).expect("plans serialize")
                    );
                    ExitCode::SUCCESS
                }
                Ok(out) => {
                    print!("{}{}", plan_table(&out.plan), out.ranking);
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("isnet: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Command::Serve {
            listen,
            data,
            max_body_bytes,
            max_points,
            max_networks,
            request_timeout_s,
            max_pending_writes,
            max_store_mib,
            token_file,
            protect_reads,
            engine,
            relinearization_tolerance_mm,
            snapshot_every,
            snapshot_after_ms,
        } => {
            crate::telemetry::init();
            let settings = crate::http::Settings {
                body_bytes: max_body_bytes,
                max_points,
                max_networks,
                request_timeout: std::time::Duration::from_secs(request_timeout_s),
                max_pending_writes,
                engine,
                relinearization_tolerance_m: relinearization_tolerance_mm * 1e-3,
                snapshots: crate::snapshot::SnapshotPolicy {
                    every: snapshot_every,
                    after: std::time::Duration::from_millis(snapshot_after_ms),
                    ..Default::default()
                },
            };
            let token = match read_token(token_file.as_ref()) {
                Ok(t) => t,
                Err(code) => return code,
            };
            if protect_reads && token.is_none() {
                eprintln!("isnet: --protect-reads needs a token (ISNET_TOKEN or --token-file)");
                return ExitCode::from(2);
            }
            let access = crate::http::auth::Access {
                token,
                protect_reads,
            };
            match crate::serve::run(listen, &data, settings, access, max_store_mib) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("isnet: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Post {
            dataset,
            network,
            url,
            quiet,
            token_file,
        } => {
            let token = match read_token(token_file.as_ref()) {
                Ok(t) => t,
                Err(code) => return code,
            };
            let is_csv = dataset
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
            if is_csv {
                return post_survey_csv(&dataset, network, &url, quiet, token.as_deref());
            }
            if network.is_some() {
                eprintln!("isnet: --network is for a survey CSV; a data set names its network");
                return ExitCode::from(2);
            }
            let text = match std::fs::read_to_string(&dataset) {
                Ok(t) => t,
                Err(e) => {
                    eprintln!("isnet: cannot read {}: {e}", dataset.display());
                    return ExitCode::from(2);
                }
            };
            let ds = match Dataset::from_json(&text) {
                Ok(ds) => ds,
                Err(e) => {
                    eprintln!("isnet: {}: {e}", dataset.display());
                    return ExitCode::from(2);
                }
            };
            match crate::client::post(&ds, &url, quiet, token.as_deref()) {
                Ok(s) => {
                    eprintln!(
                        "isnet: {} traverses posted, {} already there, {} control records",
                        s.posted, s.skipped, s.control
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("isnet: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Report {
            dataset,
            truth,
            out,
        } => {
            let mut source = dataset.display().to_string();
            if let Some(p) = &truth {
                source.push_str(&format!(" --truth {}", p.display()));
            }
            source.push_str(&format!(" --out {}", out.display()));
            let result = read(&dataset)
                .and_then(|t| {
                    Dataset::from_json(&t).map_err(|e| format!("{}: {e}", dataset.display()))
                })
                .and_then(|ds| {
                    let truth = match &truth {
                        Some(p) => Some(
                            serde_json::from_str::<crate::simulate::Truth>(&read(p)?)
                                .map_err(|e| format!("{}: {e}", p.display()))?,
                        ),
                        None => None,
                    };
                    crate::report::write_report(&ds, truth.as_ref(), &out, &source)
                });
            match result {
                Ok(s) => {
                    eprintln!(
                        "isnet: report written to {}",
                        out.join("report.md").display()
                    );
                    if let (Some(a), Some(b)) = (s.area_rms_m, s.baseline_rms_m) {
                        eprintln!(
                            "isnet: area survey {a:.2} m RMS against single traverses {b:.2} m ({:.1} times better)",
                            b / a
                        );
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("isnet: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Command::Simulate(args) => {
            let (data, truth) = simulate(&args.plan());
            match write_json(&args.out, &data).and_then(|_| write_json(&args.truth, &truth)) {
                Ok(()) => {
                    eprintln!(
                        "isnet: wrote {} traverses, {} control points to {} and the truth to {}",
                        data.traverses.len(),
                        data.control.len(),
                        args.out.display(),
                        args.truth.display()
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("isnet: {e}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}
