//! Survey planning (DESIGN.md section 9): what planned traverses would do to
//! the network's precision, before anyone drives them.
//!
//! The cofactor update of the sequential engine needs the design rows and the
//! weights, not the observed values. A planned traverse has the shape of a
//! traverse; it is given observations equal to what the current estimate
//! predicts (the stations' current coordinates, and the plan's approximate
//! ones for stations not yet in the network, with the new system parameters
//! at zero), so that its misclosures vanish: adding it to a copy of the
//! network leaves every estimate where it is and changes only the cofactors,
//! exactly as the real traverse would change them when linearized at the
//! current estimate. The network itself is never touched.

use crate::analysis::views;
use crate::core::error::AdjustmentError;
use crate::core::geodesy::ErrorEllipse;
use crate::core::params::Component;
use crate::core::survey::{Traverse, TraverseInput};
use crate::network::Network;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use thiserror::Error;

/// Why a plan cannot be predicted.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlanError {
    /// The plan names no traverse.
    #[error("a plan needs at least one traverse")]
    Empty,
    /// A planned traverse is invalid, its id is taken, or it cannot be
    /// absorbed (it determines nothing, say).
    #[error(transparent)]
    Adjustment(#[from] AdjustmentError),
}

/// A plan as posted (API.md, Planning).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanInput {
    /// The planned traverses, in the order they would be driven.
    pub traverses: Vec<TraverseInput>,
}

/// North and east sigmas of a station, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sigmas {
    /// North sigma, metres.
    pub sigma_north_m: f64,
    /// East sigma, metres.
    pub sigma_east_m: f64,
}

/// A station's predicted precision after the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedStation {
    /// Station id.
    pub station: String,
    /// Predicted north sigma, metres.
    pub sigma_north_m: f64,
    /// Predicted east sigma, metres.
    pub sigma_east_m: f64,
    /// Predicted error ellipse.
    pub ellipse: ErrorEllipse,
    /// The sigmas now; null for a station only the plan reaches.
    pub before: Option<Sigmas>,
}

/// The largest station sigma (north or east) before and after the plan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LargestSigma {
    /// Now, metres (0 for an empty network).
    pub before: f64,
    /// After the plan, metres.
    pub after: f64,
}

/// A planned observation's reliability (DESIGN.md section 9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedObservation {
    /// The planned traverse.
    pub traverse: String,
    /// Index of the point in the planned traverse's `points`.
    pub point: usize,
    /// Its station.
    pub station: String,
    /// Which coordinate.
    pub component: Component,
    /// Redundancy number; null where it would be uncontrolled.
    pub redundancy: Option<f64>,
    /// Minimal detectable bias, metres (north for lat, east for lon); null
    /// where uncontrolled.
    pub mdb_m: Option<f64>,
}

/// What a plan would do (API.md, Planning).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Network name.
    pub network: String,
    /// The revision the prediction starts from (the plan makes none).
    pub revision: u64,
    /// The planned traverse ids, in order.
    pub planned: Vec<String>,
    /// Every station after the plan, planned new ones included.
    pub stations: Vec<PlannedStation>,
    /// The largest station sigma before and after.
    pub largest_sigma_m: LargestSigma,
    /// Every planned observation, traverse by traverse, lat before lon.
    pub observations: Vec<PlannedObservation>,
}

/// The planned traverse `input` with observations the current estimate of
/// `net` predicts: a station's current coordinates, or for a station not in
/// the network its first approximate position in the plan.
fn predicted(net: &Network, input: &TraverseInput) -> Result<Traverse, AdjustmentError> {
    let mut t = Traverse::from_input(input, |s| net.controls().contains_key(s))?;
    let s = net.solution();
    let mut first: HashMap<String, (f64, f64)> = HashMap::new();
    for p in &mut t.points {
        let (lat, lon) = match s.params().station(&p.station) {
            Some(i) => (s.value(i) / 3600.0, s.value(i + 1) / 3600.0),
            None => *first.entry(p.station.clone()).or_insert((p.lat, p.lon)),
        };
        p.lat = lat;
        p.lon = lon;
    }
    Ok(t)
}

/// Largest station sigma (north or east) of a station list, metres.
fn largest(stations: &[views::StationView]) -> f64 {
    stations
        .iter()
        .map(|s| s.sigma_north_m.max(s.sigma_east_m))
        .fold(0.0, f64::max)
}

/// Predicts what the planned traverses would do to `net` (module docs).
/// `net` is not changed.
pub fn plan(net: &Network, planned: &[TraverseInput]) -> Result<Plan, PlanError> {
    if planned.is_empty() {
        return Err(PlanError::Empty);
    }
    let before = views::stations(net);
    let mut copy = net.clone();
    for input in planned {
        let t = predicted(&copy, input)?;
        copy.add_validated_traverse(t)?;
    }
    let after = views::stations(&copy);
    let now: HashMap<&str, Sigmas> = before
        .iter()
        .map(|s| {
            (
                s.station.as_str(),
                Sigmas {
                    sigma_north_m: s.sigma_north_m,
                    sigma_east_m: s.sigma_east_m,
                },
            )
        })
        .collect();
    let mut observations = Vec::new();
    for input in planned {
        let residuals = views::residuals(&copy, &input.id).expect("the planned traverse was added");
        for (point, r) in residuals.into_iter().enumerate() {
            for (component, redundancy, mdb_m) in [
                (Component::Lat, r.r_lat, r.mdb_lat_m),
                (Component::Lon, r.r_lon, r.mdb_lon_m),
            ] {
                observations.push(PlannedObservation {
                    traverse: input.id.clone(),
                    point,
                    station: r.station.clone(),
                    component,
                    redundancy,
                    mdb_m,
                });
            }
        }
    }
    Ok(Plan {
        network: net.name().into(),
        revision: net.revision(),
        planned: planned.iter().map(|t| t.id.clone()).collect(),
        largest_sigma_m: LargestSigma {
            before: largest(&before),
            after: largest(&after),
        },
        stations: after
            .into_iter()
            .map(|s| PlannedStation {
                before: now.get(s.station.as_str()).copied(),
                station: s.station,
                sigma_north_m: s.sigma_north_m,
                sigma_east_m: s.sigma_east_m,
                ellipse: s.ellipse,
            })
            .collect(),
        observations,
    })
}
