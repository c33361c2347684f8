//! `isnet simulate`: an area survey with known truth, written as a data
//! set and its truth.

use super::Failure;
use crate::core::params::Component;
use crate::offline::simulate::{Blunder, ControlError, ControlErrorRule, SurveyPlan, simulate};
use clap::ValueEnum;
use std::path::PathBuf;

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
    /// Draw each traverse's drift noise correlated in time with this
    /// correlation time, minutes (DESIGN.md section 8); the data set's
    /// model then carries it, so that `isnet adjust` uses the same model.
    #[arg(long)]
    pub tau_minutes: Option<f64>,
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
            plan.network.clone_from(v);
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
        if self.tau_minutes.is_some() {
            plan.model.correlation.tau_minutes = self.tau_minutes;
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

/// Simulates the plan and writes the data set and the truth.
pub fn run(args: &SimulateArgs) -> Result<(), Failure> {
    let plan = args.plan();
    plan.model
        .validate()
        .map_err(|e| Failure::input(e.to_string()))?;
    let (data, truth) = simulate(&plan);
    write_json(&args.out, &data)
        .and_then(|()| write_json(&args.truth, &truth))
        .map_err(Failure::failed)?;
    eprintln!(
        "isnet: wrote {} traverses, {} control points to {} and the truth to {}",
        data.traverses.len(),
        data.control.len(),
        args.out.display(),
        args.truth.display()
    );
    Ok(())
}

fn write_json(path: &PathBuf, value: &impl serde::Serialize) -> Result<(), String> {
    let text = serde_json::to_string_pretty(value).map_err(|e| e.to_string())?;
    std::fs::write(path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))
}
