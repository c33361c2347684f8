//! `isnet plan`: what planned traverses would do to a data set's precision
//! (DESIGN.md section 9), as a table or JSON, optionally ranked one by one
//! and drawn.

use super::{Failure, in_file, read_dataset, read_json};
use crate::analysis::planning::{Plan, PlanInput, plan};
use crate::core::solution::Engine;
use crate::core::survey::Traverse;
use crate::network::Network;
use crate::offline::dataset::Dataset;
use std::path::PathBuf;

/// Options of `isnet plan`.
#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// The data set (JSON, API.md "Offline").
    pub dataset: PathBuf,
    /// The plan: `{"traverses": [<traverse bodies>]}` (API.md Planning);
    /// points' lat and lon are approximate.
    pub planned: PathBuf,
    /// Print the whole prediction as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Leave the data set's traverses that have the plan's ids out of
    /// the network first: what would each of them have bought?
    #[arg(long)]
    pub withhold: bool,
    /// Plan each planned traverse alone and rank them by the largest
    /// station sigma after it (smallest first).
    #[arg(long)]
    pub rank: bool,
    /// Write the figure of the ellipses now and after the whole plan.
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// Engine: `auto`, `dense` or `blocked`.
    #[arg(long, default_value = "auto")]
    pub engine: Engine,
}

/// Ingests the data set (without the planned ids when withholding),
/// predicts the plan on it, ranks and draws as asked, and prints.
pub fn run(args: &PlanArgs) -> Result<(), Failure> {
    let ds = read_dataset(&args.dataset)?;
    let input: PlanInput = read_json(&args.planned)?;
    let net = network(ds, args, &input)?;
    let whole = plan(&net, &input.traverses).map_err(|e| in_file(&args.planned, e))?;
    let ranking = if args.rank {
        ranking(&net, &input, &whole).map_err(|e| in_file(&args.planned, e))?
    } else {
        String::new()
    };
    if let Some(path) = &args.svg {
        draw(&net, &input, &whole, args, path)?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&whole).expect("plans serialize")
        );
    } else {
        print!("{}{ranking}", table(&whole));
    }
    Ok(())
}

/// The data set's network, without the planned ids when withholding.
fn network(mut ds: Dataset, args: &PlanArgs, input: &PlanInput) -> Result<Network, Failure> {
    if args.withhold {
        ds.traverses
            .retain(|t| !input.traverses.iter().any(|p| p.id == t.id));
    }
    ds.to_network_with(args.engine, |_, _| {})
        .map_err(|e| in_file(&args.dataset, e))
}

/// Each planned traverse alone, ranked by the largest sigma of the stations
/// there are now: a traverse's own new stations may be weaker still, which
/// the last column shows.
fn ranking(
    net: &Network,
    input: &PlanInput,
    whole: &Plan,
) -> Result<String, crate::analysis::planning::PlanError> {
    let mut each = Vec::new();
    for t in &input.traverses {
        let p = plan(net, std::slice::from_ref(t))?;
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
    let mut out = format!(
        "\neach planned traverse alone, by the largest sigma of today's stations after it (now {:.3} m):\n{:>3}  {:<12} {:>14} {:>18}\n",
        whole.largest_sigma_m.before, "", "traverse", "today's (m)", "its new ones (m)"
    );
    for (k, (id, existing, new)) in each.iter().enumerate() {
        out.push_str(&format!(
            "{:>3}. {id:<12} {existing:>14.3} {new:>18.3}\n",
            k + 1
        ));
    }
    Ok(out)
}

/// Writes the figure of the ellipses now and after the whole plan.
fn draw(
    net: &Network,
    input: &PlanInput,
    whole: &Plan,
    args: &PlanArgs,
    path: &std::path::Path,
) -> Result<(), Failure> {
    let traverses = input
        .traverses
        .iter()
        .map(|t| Traverse::from_input(t, |s| net.controls().contains_key(s)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| in_file(&args.planned, e))?;
    std::fs::write(
        path,
        crate::offline::report::plan_map(net, &traverses, whole),
    )
    .map_err(|e| Failure::input(format!("cannot write {}: {e}", path.display())))
}

/// The plan as a table: every station's sigmas before and after, metres.
fn table(plan: &Plan) -> String {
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
