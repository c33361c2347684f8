//! What a network's solution looks like on the wire (API.md).
//!
//! Stations, traverses with their system parameters and residuals, quality,
//! check points and covariance blocks, computed from the current estimate and
//! its cofactor matrix. Sigmas are a priori (unit-weight sigma 1); the quality
//! summary gives sigma0^2 for scaling. North and east metres use GRS80 radii
//! of curvature at the station's adjusted latitude.

use crate::core::correlation;
use crate::core::geodesy::{ErrorEllipse, metres_per_arcsec};
use crate::core::observation::ObservationRow;
use crate::core::params::{Component, PPM, ParamKey, SystemParameter};
use crate::core::solution::Solution;
use crate::core::{
    model::{Direction, ModelConfig, Origin},
    survey::{ControlRole, Traverse},
};
use crate::network::{Arrival, Network};

use crate::core::stats::{
    GlobalTest, Innovation, MIN_REDUNDANCY, W_CRITICAL, minimal_detectable_bias,
    minimal_detectable_bias_correlated,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// The published coordinates of a station's control record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlSummary {
    /// Constraint or check.
    pub role: ControlRole,
    /// Published latitude, degrees.
    pub lat: f64,
    /// Published longitude, degrees.
    pub lon: f64,
}

/// An adjusted station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationView {
    /// Station id.
    pub station: String,
    /// Adjusted latitude, degrees.
    pub lat: f64,
    /// Adjusted longitude, degrees.
    pub lon: f64,
    /// Sigma of latitude, arcseconds.
    pub sigma_lat_arcsec: f64,
    /// Sigma of longitude, arcseconds.
    pub sigma_lon_arcsec: f64,
    /// Sigma north, metres.
    pub sigma_north_m: f64,
    /// Sigma east, metres.
    pub sigma_east_m: f64,
    /// Standard error ellipse (and its 95 % axes).
    pub ellipse: ErrorEllipse,
    /// The station's control record, if any.
    pub control: Option<ControlSummary>,
    /// Traverses that observe the station, in order of arrival.
    pub traverses: Vec<String>,
}

/// Value and sigma of a dimensionless system parameter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Estimated value.
    pub value: f64,
    /// Its sigma.
    pub sigma: f64,
}

/// Value and sigma of the Schuler amplitude.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AngleEstimate {
    /// Estimated amplitude, arcseconds.
    pub value_arcsec: f64,
    /// Its sigma, arcseconds.
    pub sigma_arcsec: f64,
}

/// The five system parameters of a traverse.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SystemParameters {
    /// Latitude scale factor S_phi.
    pub scale_lat: Estimate,
    /// Longitude scale factor S_lambda.
    pub scale_lon: Estimate,
    /// Misalignment theta_n.
    pub misalignment_n: Estimate,
    /// Misalignment theta_e.
    pub misalignment_e: Estimate,
    /// Schuler amplitude a.
    pub schuler_amplitude: AngleEstimate,
}

/// Residuals of one observed point: adjusted observation minus observed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Residual {
    /// Station id.
    pub station: String,
    /// Observation time as posted.
    pub time: String,
    /// Latitude residual, arcseconds.
    pub v_lat_arcsec: f64,
    /// Longitude residual, arcseconds.
    pub v_lon_arcsec: f64,
    /// Latitude residual, metres north.
    pub v_north_m: f64,
    /// Longitude residual, metres east.
    pub v_east_m: f64,
    /// Standardized latitude residual (w-test); null where uncontrolled.
    pub w_lat: Option<f64>,
    /// Standardized longitude residual; null where uncontrolled.
    pub w_lon: Option<f64>,
    /// Redundancy number r = q_vv / sigma^2 of the latitude observation:
    /// the part of it the others check; null where uncontrolled.
    pub r_lat: Option<f64>,
    /// Redundancy number of the longitude observation; null where uncontrolled.
    pub r_lon: Option<f64>,
    /// Minimal detectable bias of the latitude observation (DESIGN.md
    /// section 9), metres north: the smallest blunder the w-test finds with
    /// power 0.80; null where uncontrolled.
    pub mdb_lat_m: Option<f64>,
    /// Minimal detectable bias of the longitude observation, metres east;
    /// null where uncontrolled.
    pub mdb_lon_m: Option<f64>,
    /// |w_lat| exceeds the critical value 3.29.
    pub flagged_lat: bool,
    /// |w_lon| exceeds the critical value 3.29.
    pub flagged_lon: bool,
}

/// A traverse as listed (API.md, `GET .../traverses`): what it is and what
/// its arrival brought, without the solution's estimates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraverseSummary {
    /// Traverse id.
    pub id: String,
    /// Direction used for the weights.
    pub direction: Direction,
    /// Origin kind used for the weights.
    pub origin: Origin,
    /// Network revision at which it was accepted.
    pub added_revision: u64,
    /// Number of points.
    pub points: usize,
    /// The stations of its points, in order (the line to draw).
    pub stations: Vec<String>,
    /// Its observations, new stations and innovation test on arrival.
    #[serde(flatten)]
    pub arrival: Arrival,
}

/// A traverse with its estimated system parameters and residuals (API.md,
/// `GET .../traverses/{id}`): of its arrival only the revision and the
/// innovation test, beside the current revision's estimates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraverseView {
    /// Traverse id.
    pub id: String,
    /// Direction used for the weights.
    pub direction: Direction,
    /// Origin kind used for the weights.
    pub origin: Origin,
    /// Network revision of the solution shown.
    pub revision: u64,
    /// Network revision at which it was accepted.
    pub added_revision: u64,
    /// Its innovation test on arrival.
    pub innovation: Innovation,
    /// The five system parameters.
    pub parameters: SystemParameters,
    /// One entry per point.
    pub residuals: Vec<Residual>,
}

/// The largest standardized residual of the network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaxAbsW {
    /// |w|.
    pub value: f64,
    /// Traverse of the observation.
    pub traverse: String,
    /// Station of the observation.
    pub station: String,
    /// `lat` or `lon`.
    pub component: Component,
}

/// The quality summary dashboards poll.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Quality {
    /// Network name.
    pub network: String,
    /// Revision.
    pub revision: u64,
    /// Number of traverses.
    pub traverses: usize,
    /// Number of stations in the solution.
    pub stations: usize,
    /// Traverse observations n1.
    pub observations: usize,
    /// Prior observations n2.
    pub prior_observations: usize,
    /// Parameters u.
    pub parameters: usize,
    /// Degrees of freedom n1 + n2 - u.
    pub dof: i64,
    /// Weighted sum of squared residuals.
    pub vtpv: f64,
    /// A posteriori variance of unit weight; null without redundancy.
    pub sigma0_squared: Option<f64>,
    /// The global chi-square test.
    pub global_test: GlobalTest,
    /// The largest |w|; null when no observation is controlled.
    pub max_abs_w: Option<MaxAbsW>,
    /// Time of the last change, RFC 3339.
    pub updated_at: String,
}

/// One check point: published minus adjusted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckPoint {
    /// Station id.
    pub station: String,
    /// Published minus adjusted latitude, metres north.
    pub d_north_m: f64,
    /// Published minus adjusted longitude, metres east.
    pub d_east_m: f64,
    /// Sigma of the adjusted position, north, metres.
    pub sigma_north_m: f64,
    /// Sigma of the adjusted position, east, metres.
    pub sigma_east_m: f64,
}

/// The check-point table as the paper reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckPoints {
    /// Every check point reached by a traverse.
    pub points: Vec<CheckPoint>,
    /// RMS of d_north; null without points.
    pub rms_north_m: Option<f64>,
    /// RMS of d_east.
    pub rms_east_m: Option<f64>,
    /// Mean of d_north.
    pub mean_north_m: Option<f64>,
    /// Mean of d_east.
    pub mean_east_m: Option<f64>,
    /// RMS of d_north after removing its mean.
    pub rms_after_mean_north_m: Option<f64>,
    /// RMS of d_east after removing its mean.
    pub rms_after_mean_east_m: Option<f64>,
    /// The 4-parameter similarity fit; null with fewer than three points.
    pub helmert: Option<crate::analysis::diagnostics::HelmertFit>,
}

/// A block of the covariance matrix in model units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CovarianceBlock {
    /// Parameter names, as asked.
    pub params: Vec<String>,
    /// Model unit of each parameter.
    pub units: Vec<String>,
    /// Cofactor (a priori covariance) matrix.
    pub matrix: Vec<Vec<f64>>,
}

/// A view could not be built because a name is unknown.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ViewError {
    /// The parameter name does not parse.
    BadName(String),
    /// The parameter is not in the solution.
    UnknownParameter(String),
}

fn station_traverses(net: &Network) -> HashMap<&str, Vec<String>> {
    let mut map: HashMap<&str, Vec<String>> = HashMap::new();
    for t in net.traverses() {
        for p in &t.points {
            let list = map.entry(p.station.as_str()).or_default();
            if list.last() != Some(&t.id) {
                list.push(t.id.clone());
            }
        }
    }
    map
}

fn station_view(net: &Network, id: &str, traverses: Vec<String>) -> Option<StationView> {
    let s = net.solution();
    let i = s.params().station(id)?;
    let lat = s.value(i) / 3600.0;
    let lon = s.value(i + 1) / 3600.0;
    let (north, east) = metres_per_arcsec(lat);
    // The 2 x 2 block at once: a blocked solution computes all three entries
    // in one pass over the station's gains, not one pass each.
    let q = s.station_cofactor(i);
    let (sl, sn) = (q[0][0].max(0.0).sqrt(), q[1][1].max(0.0).sqrt());
    let ellipse = ErrorEllipse::from_covariance(
        q[0][0] * north * north,
        q[1][1] * east * east,
        q[0][1] * north * east,
    );
    Some(StationView {
        station: id.into(),
        lat,
        lon,
        sigma_lat_arcsec: sl,
        sigma_lon_arcsec: sn,
        sigma_north_m: sl * north,
        sigma_east_m: sn * east,
        ellipse,
        control: net.controls().get(id).map(|c| ControlSummary {
            role: c.role,
            lat: c.lat,
            lon: c.lon,
        }),
        traverses,
    })
}

/// One adjusted station.
///
/// The traverses that visit it are found by the station's parameter index
/// in each traverse's indices ([`Solution::visits`]), not by comparing its
/// name with every point's: at 100,364 parameters (396 traverses, 100,000
/// points) the names took 2 to 25 ms a read while traverses were posted,
/// the whole of the read's time.
///
/// [`Solution::visits`]: crate::core::solution::Solution::visits
pub fn station(net: &Network, id: &str) -> Option<StationView> {
    let s = net.solution();
    let lat = s.params().station(id)?;
    let traverses = net
        .traverses()
        .filter(|t| s.visits(t, id, lat))
        .map(|t| t.id.clone())
        .collect();
    station_view(net, id, traverses)
}

/// Every adjusted station, in order of entry.
pub fn stations(net: &Network) -> Vec<StationView> {
    let mut map = station_traverses(net);
    net.solution()
        .params()
        .stations()
        .iter()
        .filter_map(|id| station_view(net, id, map.remove(&**id).unwrap_or_default()))
        .collect()
}

/// One observation row tested at the current estimate.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TestedRow {
    /// Index of the point in its traverse.
    point: usize,
    /// Which coordinate the row observes.
    component: Component,
    /// Residual (misclosure at the estimate), arcseconds.
    v: f64,
    /// w = v / sigma_v; `None` where the redundancy is below
    /// [`MIN_REDUNDANCY`] and the observation controls nothing.
    w: Option<f64>,
    /// Redundancy number r = q_vv / q_ll; `None` where uncontrolled.
    r: Option<f64>,
    /// Minimal detectable bias, arcseconds; `None` where uncontrolled.
    mdb: Option<f64>,
}

impl TestedRow {
    /// The test of `row` given its `a Q a'`: the one place
    /// `q_vv = q_ll - a Q a'` is formed.
    pub(crate) fn new(row: &ObservationRow, aqa: f64) -> Self {
        let var = row.sigma * row.sigma;
        let qvv = var - aqa;
        let r = qvv / var;
        let controlled = r >= MIN_REDUNDANCY;
        Self {
            point: row.point,
            component: row.component,
            v: row.misclosure,
            w: controlled.then(|| row.misclosure / qvv.sqrt()),
            r: controlled.then_some(r),
            mdb: minimal_detectable_bias(r, row.sigma),
        }
    }

    /// The test of `row` in the correlated forms of DESIGN.md section 8,
    /// given `(P v)_i`, its variance `(P Q_vv P)_ii` and `r_i = (Q_vv P)_ii`.
    fn correlated(row: &ObservationRow, pv: f64, pqvvp: f64, r: f64) -> Self {
        let controlled = r >= MIN_REDUNDANCY && pqvvp > 0.0;
        Self {
            point: row.point,
            component: row.component,
            v: row.misclosure,
            w: controlled.then(|| pv / pqvvp.sqrt()),
            r: controlled.then_some(r),
            mdb: controlled
                .then(|| minimal_detectable_bias_correlated(r, pqvvp))
                .flatten(),
        }
    }
}

/// The rows of a traverse (2j latitude, 2j+1 longitude of point j) tested
/// at the current estimate.
fn tested_rows(net: &Network, t: &Traverse) -> Vec<TestedRow> {
    let rows = current_rows(net, t);
    let s = net.solution();
    if !net.model().correlation.is_off() {
        return correlated_tested_rows(net.model(), s, t, &rows);
    }
    let aqa = s.tested_quadratic_forms(net.model(), t, &rows);
    rows.iter()
        .zip(aqa)
        .map(|(row, aqa)| TestedRow::new(row, aqa))
        .collect()
}

/// The observation rows of `t` at the current estimate.
pub(crate) fn current_rows(net: &Network, t: &Traverse) -> Vec<ObservationRow> {
    let s = net.solution();
    s.traverse_rows(net.model(), t, |i| s.value(i))
}

/// [`tested_rows`] under the correlated model: per component, `A Q' A'` of
/// the traverse's rows ([`Solution::tested_cofactor_blocks`]) and the tests
/// of [`correlation::block_test`].
fn correlated_tested_rows(
    model: &ModelConfig,
    s: &Solution,
    t: &Traverse,
    rows: &[ObservationRow],
) -> Vec<TestedRow> {
    // The covariance was factored when the traverse was absorbed, from its
    // times alone; were it to fail now, its rows would show as uncontrolled
    // rather than with numbers from another model.
    let blocks = s.tested_cofactor_blocks(model, t, rows, false).ok();
    correlated_tests(model, t, rows, blocks.as_ref().map(|b| &b.blocks)).0
}

/// The correlated tests of `rows` given their components' `A Q' A'`
/// (`None`: uncontrolled), with each component's block test.
pub(crate) fn correlated_tests(
    model: &ModelConfig,
    t: &Traverse,
    rows: &[ObservationRow],
    blocks: Option<&[faer::Mat<f64>; 2]>,
) -> (Vec<TestedRow>, [Option<correlation::BlockTest>; 2]) {
    let mut tested: Vec<TestedRow> = rows.iter().map(|row| TestedRow::new(row, 0.0)).collect();
    let mut tests = [None, None];
    for (c, component) in [Component::Lat, Component::Lon].into_iter().enumerate() {
        let block: Vec<usize> = (c..rows.len()).step_by(2).collect();
        let v: Vec<f64> = block.iter().map(|&i| rows[i].misclosure).collect();
        let test =
            blocks.and_then(|b| correlation::block_test(model, t, component, &v, &b[c]).ok());
        for (j, &i) in block.iter().enumerate() {
            let row = &rows[i];
            tested[i] = match &test {
                Some(test) => TestedRow::correlated(row, test.pv[j], test.pqvvp[j], test.r[j]),
                None => TestedRow {
                    w: None,
                    r: None,
                    mdb: None,
                    ..TestedRow::new(row, 0.0)
                },
            };
        }
        tests[c] = test;
    }
    (tested, tests)
}

/// The residuals of a traverse at the current estimate, with w-tests.
pub fn residuals(net: &Network, id: &str) -> Option<Vec<Residual>> {
    let t = net.traverse(id)?;
    let s = net.solution();
    let tested = tested_rows(net, t);
    debug_assert_eq!(
        tested.len(),
        2 * t.points.len(),
        "a lat and a lon row a point"
    );
    Some(
        t.points
            .iter()
            .zip(tested.chunks_exact(2))
            .map(|(p, pair)| {
                let (lat, lon) = (pair[0], pair[1]);
                let i = s
                    .params()
                    .station(&p.station)
                    .expect("station of a stored traverse");
                let (north, east) = metres_per_arcsec(s.value(i) / 3600.0);
                Residual {
                    station: p.station.clone(),
                    time: p.time.clone(),
                    v_lat_arcsec: lat.v,
                    v_lon_arcsec: lon.v,
                    v_north_m: lat.v * north,
                    v_east_m: lon.v * east,
                    w_lat: lat.w,
                    w_lon: lon.w,
                    r_lat: lat.r,
                    r_lon: lon.r,
                    mdb_lat_m: lat.mdb.map(|m| m * north),
                    mdb_lon_m: lon.mdb.map(|m| m * east),
                    flagged_lat: lat.w.is_some_and(|w| w.abs() > W_CRITICAL),
                    flagged_lon: lon.w.is_some_and(|w| w.abs() > W_CRITICAL),
                }
            })
            .collect(),
    )
}

/// How well the observations of one station are checked: the colour field
/// of the dashboard shows it per station (`GET .../reliability`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationReliability {
    /// Station id.
    pub station: String,
    /// Largest |w| of its observations; null when none is controlled.
    pub max_abs_w: Option<f64>,
    /// Largest minimal detectable bias of its observations, metres (north
    /// for latitude, east for longitude); null when none is controlled.
    pub max_mdb_m: Option<f64>,
    /// Its observations: two (latitude, longitude) per traverse point.
    pub observations: usize,
    /// Of those, the ones no other observation checks (w is null).
    pub uncontrolled: usize,
}

impl StationReliability {
    /// A station before any of its observations is counted.
    fn unobserved(station: &str) -> Self {
        Self {
            station: station.into(),
            max_abs_w: None,
            max_mdb_m: None,
            observations: 0,
            uncontrolled: 0,
        }
    }
}

/// One tested row as the reliability of its station needs it.
#[derive(Debug, Clone, Copy)]
struct RowReliability<'a> {
    /// Station of the observed point.
    station: &'a str,
    /// |w|; `None` where uncontrolled.
    abs_w: Option<f64>,
    /// Minimal detectable bias, metres north or east; `None` where uncontrolled.
    mdb_m: Option<f64>,
}

/// The larger of two optional values; `None` only when both are.
fn larger(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    }
}

/// The reliability of every station, in the order of [`stations`]: its
/// largest |w| and MDB over the observations of every traverse through it,
/// from the same tested rows as [`residuals`] and [`quality`].
pub fn reliability(net: &Network) -> Vec<StationReliability> {
    let s = net.solution();
    // Every row's w needs its cofactor: the traverses are tested in
    // parallel, one station, |w| and MDB in metres per row.
    let traverses: Vec<&Traverse> = net.traverses().collect();
    let rows: Vec<Vec<RowReliability>> = traverses
        .par_iter()
        .map(|t| {
            tested_rows(net, t)
                .into_iter()
                .map(|row| {
                    let station = t.points[row.point].station.as_str();
                    let i = s
                        .params()
                        .station(station)
                        .expect("station of a stored traverse");
                    let (north, east) = metres_per_arcsec(s.value(i) / 3600.0);
                    let metres = match row.component {
                        Component::Lat => north,
                        Component::Lon => east,
                    };
                    RowReliability {
                        station,
                        abs_w: row.w.map(f64::abs),
                        mdb_m: row.mdb.map(|m| m * metres),
                    }
                })
                .collect()
        })
        .collect();
    let mut by_station: HashMap<&str, StationReliability> = HashMap::new();
    for RowReliability {
        station,
        abs_w: w,
        mdb_m: mdb,
    } in rows.into_iter().flatten()
    {
        let entry = by_station
            .entry(station)
            .or_insert_with(|| StationReliability::unobserved(station));
        entry.max_abs_w = larger(entry.max_abs_w, w);
        entry.max_mdb_m = larger(entry.max_mdb_m, mdb);
        entry.observations += 1;
        entry.uncontrolled += usize::from(w.is_none());
    }
    s.params()
        .stations()
        .iter()
        .map(|id| {
            by_station
                .remove(&**id)
                .unwrap_or_else(|| StationReliability::unobserved(id))
        })
        .collect()
}

/// The estimated system parameters of a traverse in model units.
pub fn system_parameters(net: &Network, id: &str) -> Option<SystemParameters> {
    let s = net.solution();
    let first = s.params().traverse(id)?;
    let est = |p: SystemParameter| {
        let i = first + p.offset();
        Estimate {
            value: s.value(i) / PPM,
            sigma: s.sigma(i) / PPM,
        }
    };
    let i = first + SystemParameter::SchulerAmplitude.offset();
    Some(SystemParameters {
        scale_lat: est(SystemParameter::ScaleLat),
        scale_lon: est(SystemParameter::ScaleLon),
        misalignment_n: est(SystemParameter::MisalignmentN),
        misalignment_e: est(SystemParameter::MisalignmentE),
        schuler_amplitude: AngleEstimate {
            value_arcsec: s.value(i),
            sigma_arcsec: s.sigma(i),
        },
    })
}

/// A traverse with parameters and residuals.
pub fn traverse(net: &Network, id: &str) -> Option<TraverseView> {
    let t = net.traverse(id)?;
    let record = net.record(id)?;
    Some(TraverseView {
        id: t.id.clone(),
        direction: t.direction,
        origin: t.origin,
        revision: net.revision(),
        added_revision: record.revision,
        innovation: record.arrival.innovation,
        parameters: system_parameters(net, id)?,
        residuals: residuals(net, id)?,
    })
}

/// Every traverse, in order of arrival.
pub fn traverse_summaries(net: &Network) -> Vec<TraverseSummary> {
    net.traverses()
        .filter_map(|t| {
            let r = net.record(&t.id)?;
            Some(TraverseSummary {
                id: t.id.clone(),
                direction: t.direction,
                origin: t.origin,
                added_revision: r.revision,
                points: t.points.len(),
                stations: t.points.iter().map(|p| p.station.clone()).collect(),
                arrival: r.arrival.clone(),
            })
        })
        .collect()
}

/// The quality summary, every traverse's rows tested
/// ([`crate::analysis::bounds::Bounds::quality`] gives the same summary
/// from fewer, with what earlier revisions bound).
pub fn quality(net: &Network) -> Quality {
    // Every residual's w needs its cofactor: the traverses are tested in
    // parallel.
    let traverses: Vec<&Traverse> = net.traverses().collect();
    let largest: Vec<Option<(f64, TestedRow)>> = traverses
        .par_iter()
        .map(|t| largest_in(&tested_rows(net, t)))
        .collect();
    summary(net, largest_in_order(&traverses, largest))
}

/// The row of `tested` with the largest |w| (the first of equals), with it.
pub(crate) fn largest_in(tested: &[TestedRow]) -> Option<(f64, TestedRow)> {
    let mut best: Option<(f64, TestedRow)> = None;
    for row in tested {
        if let Some(w) = row.w
            && best.is_none_or(|(m, _)| w.abs() > m)
        {
            best = Some((w.abs(), *row));
        }
    }
    best
}

/// The largest |w| over `traverses` (in entry order) given each one's
/// [`largest_in`] (`None` for one with no controlled row, or one that
/// cannot hold the largest): a tie goes to the earlier traverse, as it
/// would were they tested one after another.
pub(crate) fn largest_in_order(
    traverses: &[&Traverse],
    largest: impl IntoIterator<Item = Option<(f64, TestedRow)>>,
) -> Option<MaxAbsW> {
    let mut max_abs_w: Option<MaxAbsW> = None;
    for (t, best) in traverses.iter().zip(largest) {
        let Some((value, row)) = best else { continue };
        if max_abs_w.as_ref().is_none_or(|m| value > m.value) {
            max_abs_w = Some(MaxAbsW {
                value,
                traverse: t.id.clone(),
                station: t.points[row.point].station.clone(),
                component: row.component,
            });
        }
    }
    max_abs_w
}

/// The quality summary of `net` with its largest |w|.
pub(crate) fn summary(net: &Network, max_abs_w: Option<MaxAbsW>) -> Quality {
    let s = net.solution();
    Quality {
        network: net.name().into(),
        revision: net.revision(),
        traverses: net.traverse_count(),
        stations: s.params().stations().len(),
        observations: s.n1(),
        prior_observations: s.n2(),
        parameters: s.parameter_count(),
        dof: s.dof(),
        vtpv: s.vtpv(),
        sigma0_squared: s.sigma0_squared(),
        global_test: GlobalTest::new(s.vtpv(), s.dof()),
        max_abs_w,
        updated_at: net
            .updated_at()
            .to_rfc3339_opts(chrono::SecondsFormat::Secs, true),
    }
}

/// The largest station sigma, north or east, metres (the history's
/// `max_station_sigma_m`), from every station's cofactor block.
pub fn max_station_sigma_m(net: &Network) -> f64 {
    let s = net.solution();
    // Each station's sigma needs its cofactor block: in parallel (the
    // largest is the same in any order).
    s.params()
        .stations()
        .par_iter()
        .map(|id| station_sigma_m(s, s.params().station(id).expect("listed station")))
        .reduce(|| 0.0, f64::max)
}

/// The larger of the north and east sigma of the station whose latitude is
/// parameter `i`, metres.
pub(crate) fn station_sigma_m(s: &Solution, i: usize) -> f64 {
    sigma_m_from(s, i, s.station_cofactor(i))
}

/// [`station_sigma_m`] from the station's cofactor block `q` (a bound on it
/// gives a bound).
pub(crate) fn sigma_m_from(s: &Solution, i: usize, q: [[f64; 2]; 2]) -> f64 {
    let (north, east) = metres_per_arcsec(s.value(i) / 3600.0);
    (q[0][0].max(0.0).sqrt() * north).max(q[1][1].max(0.0).sqrt() * east)
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Published minus adjusted at every check point reached by a traverse.
pub fn checkpoints(net: &Network) -> CheckPoints {
    let s = net.solution();
    let points: Vec<CheckPoint> = net
        .controls()
        .values()
        .filter(|c| c.role == ControlRole::Check)
        .filter_map(|c| {
            let i = s.params().station(&c.station)?;
            let (north, east) = metres_per_arcsec(s.value(i) / 3600.0);
            Some(CheckPoint {
                station: c.station.clone(),
                d_north_m: (c.lat * 3600.0 - s.value(i)) * north,
                d_east_m: (c.lon * 3600.0 - s.value(i + 1)) * east,
                sigma_north_m: s.sigma(i) * north,
                sigma_east_m: s.sigma(i + 1) * east,
            })
        })
        .collect();
    if points.is_empty() {
        return CheckPoints {
            points,
            rms_north_m: None,
            rms_east_m: None,
            mean_north_m: None,
            mean_east_m: None,
            rms_after_mean_north_m: None,
            rms_after_mean_east_m: None,
            helmert: None,
        };
    }
    let n: Vec<f64> = points.iter().map(|p| p.d_north_m).collect();
    let e: Vec<f64> = points.iter().map(|p| p.d_east_m).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (mn, me) = (mean(&n), mean(&e));
    let n0: Vec<f64> = n.iter().map(|x| x - mn).collect();
    let e0: Vec<f64> = e.iter().map(|x| x - me).collect();
    CheckPoints {
        rms_north_m: Some(rms(&n)),
        rms_east_m: Some(rms(&e)),
        mean_north_m: Some(mn),
        mean_east_m: Some(me),
        rms_after_mean_north_m: Some(rms(&n0)),
        rms_after_mean_east_m: Some(rms(&e0)),
        helmert: crate::analysis::diagnostics::helmert_fit(
            &crate::analysis::diagnostics::check_fit_points(
                net,
                points
                    .iter()
                    .map(|p| (p.station.as_str(), p.d_north_m, p.d_east_m)),
            ),
        ),
        points,
    }
}

/// Named parameters found in a solution: what [`covariance_of`] reads.
#[derive(Debug, Clone)]
pub struct NamedParameters {
    /// The names, as asked (in order, repeats kept).
    names: Vec<String>,
    /// Each name's parameter index.
    idx: Vec<usize>,
    /// Internal units per model unit of each.
    factors: Vec<f64>,
    /// Model unit of each.
    units: Vec<String>,
}

/// Finds the named parameters in `net`'s solution: cheap, so that a bad
/// name is answered before anything is computed.
pub fn named_parameters(net: &Network, names: &[String]) -> Result<NamedParameters, ViewError> {
    let s = net.solution();
    let mut found = NamedParameters {
        names: names.to_vec(),
        idx: Vec::with_capacity(names.len()),
        factors: Vec::with_capacity(names.len()),
        units: Vec::with_capacity(names.len()),
    };
    for name in names {
        let key = ParamKey::parse(name).ok_or_else(|| ViewError::BadName(name.clone()))?;
        let i = s
            .params()
            .index(&key)
            .ok_or_else(|| ViewError::UnknownParameter(name.clone()))?;
        found.idx.push(i);
        found.factors.push(key.internal_per_model_unit());
        found.units.push(key.model_unit().to_string());
    }
    Ok(found)
}

/// The covariance block of parameters found by [`named_parameters`], in
/// model units, exactly symmetric. The cofactors come as one block over
/// the distinct parameters ([`crate::core::solution::Solution::cofactor_block`]):
/// entry by entry, `GET .../covariance` of 518 station coordinates of the
/// 21,620-parameter survey took 190 to 235 ms (every entry between inner
/// stations a product over their junctions), as one block 91 to 100.
pub fn covariance_of(net: &Network, p: &NamedParameters) -> CovarianceBlock {
    let mut distinct = p.idx.clone();
    distinct.sort_unstable();
    distinct.dedup();
    let q = net.solution().cofactor_block(&distinct);
    let at: Vec<usize> = p
        .idx
        .iter()
        .map(|&i| distinct.partition_point(|&d| d < i))
        .collect();
    let matrix = at
        .iter()
        .zip(&p.factors)
        .map(|(&a, fa)| {
            at.iter()
                .zip(&p.factors)
                .map(|(&b, fb)| q[(a.max(b), a.min(b))] / (fa * fb))
                .collect()
        })
        .collect();
    CovarianceBlock {
        params: p.names.clone(),
        units: p.units.clone(),
        matrix,
    }
}

/// The covariance block of named parameters, in model units
/// ([`named_parameters`], then [`covariance_of`]).
pub fn covariance(net: &Network, names: &[String]) -> Result<CovarianceBlock, ViewError> {
    named_parameters(net, names).map(|p| covariance_of(net, &p))
}
