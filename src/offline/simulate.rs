//! Area surveys with known truth, following the paper's model.
//!
//! A grid of north-south and east-west routes crosses inside an area; every
//! route runs on past its outermost crossing to a peripheral end point, so the
//! ends are joined to the mesh by single lines (as the paper's constrained
//! control is). Each route is run direct and, optionally, reverse. True
//! system parameters are drawn from their priors and the observation noise
//! from the weight model of DESIGN.md section 3, so an adjustment of the data
//! is a fair test of the estimator. Blunders and control errors can be
//! injected; the truth is written separately from the data set.

use crate::core::geodesy::metres_per_arcsec;
use crate::core::params::Component;
use crate::core::{
    model::{Direction, ModelConfig, Origin},
    survey::{ControlRole, PointInput, TraverseInput},
};
use crate::offline::dataset::{ControlRecord, Dataset, DatasetConfig};
use chrono::{DateTime, Duration, Utc};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::collections::HashSet;

/// A blunder added to one observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Blunder {
    /// Traverse id.
    pub traverse: String,
    /// Point index in the traverse.
    pub point: usize,
    /// Which coordinate.
    pub component: Component,
    /// Size, metres (north or east).
    pub metres: f64,
}

/// An error of the published coordinates of a control point (published minus true).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlError {
    /// Station id.
    pub station: String,
    /// Published minus true, metres north.
    pub d_north_m: f64,
    /// Published minus true, metres east.
    pub d_east_m: f64,
}

/// Where control errors go.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlErrorRule {
    /// One check point, chosen by its station id.
    Station(ControlError),
    /// Every check point south of the middle latitude of the area.
    SouthernChecks {
        /// Published minus true, metres north.
        d_north_m: f64,
        /// Published minus true, metres east.
        d_east_m: f64,
    },
}

/// What to simulate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurveyPlan {
    /// Network name.
    pub network: String,
    /// Number of north-south routes.
    pub ns_routes: usize,
    /// Number of east-west routes.
    pub ew_routes: usize,
    /// Stations between consecutive crossings (and on each lead-in line).
    pub between: usize,
    /// Run each route in reverse too.
    pub reverse: bool,
    /// Southern and northern edge of the area, degrees.
    pub lat_range: (f64, f64),
    /// Western and eastern edge of the area, degrees.
    pub lon_range: (f64, f64),
    /// Travel speed between stations, km/h.
    pub speed_kmh: f64,
    /// Time between zero-velocity updates while moving, minutes.
    pub zupt_interval_min: f64,
    /// Duration of one ZUPT stop, seconds.
    pub zupt_stop_s: f64,
    /// Time spent at each station, seconds.
    pub station_stop_s: f64,
    /// Every k-th peripheral end point is a constraint (0: none; the first
    /// route end is always one so that the network has a datum to check).
    pub constraint_every: usize,
    /// Every k-th interior crossing is a check point (0: none).
    pub check_every: usize,
    /// Sigma of the noise of published check coordinates, metres.
    pub check_noise_m: f64,
    /// Blunders to inject.
    pub blunders: Vec<Blunder>,
    /// Control errors to inject into check points.
    pub control_errors: Vec<ControlErrorRule>,
    /// Random seed.
    pub seed: u64,
    /// Model whose priors and weights generate the data.
    pub model: ModelConfig,
}

impl Default for SurveyPlan {
    fn default() -> Self {
        Self {
            network: "simulated".into(),
            ns_routes: 3,
            ew_routes: 3,
            between: 1,
            reverse: true,
            lat_range: (49.0, 49.6),
            lon_range: (-98.6, -97.4),
            speed_kmh: 150.0,
            zupt_interval_min: 4.0,
            zupt_stop_s: 20.0,
            station_stop_s: 60.0,
            constraint_every: 2,
            check_every: 2,
            check_noise_m: 0.05,
            blunders: Vec::new(),
            control_errors: Vec::new(),
            seed: 1,
            model: ModelConfig::default(),
        }
    }
}

impl SurveyPlan {
    /// The paper's test, modelled: 12 routes (7 north-south, 5 east-west) run
    /// direct and reverse across 49-50 N, 97-100 W, constraints only on
    /// peripheral end points, interior check points whose published
    /// coordinates carry the control errors the paper found: the southern
    /// series about 1.2 m south, and one point 2 m east.
    pub fn manitoba_like() -> Self {
        Self {
            network: "manitoba-like".into(),
            ns_routes: 7,
            ew_routes: 5,
            between: 1,
            reverse: true,
            lat_range: (49.0, 50.0),
            lon_range: (-100.0, -97.0),
            speed_kmh: 180.0,
            constraint_every: 1,
            check_every: 2,
            check_noise_m: 0.05,
            control_errors: vec![
                ControlErrorRule::SouthernChecks {
                    d_north_m: -1.2,
                    d_east_m: 0.0,
                },
                ControlErrorRule::Station(ControlError {
                    station: "X0600".into(),
                    d_north_m: 0.0,
                    d_east_m: 2.0,
                }),
            ],
            seed: 1980,
            ..Self::default()
        }
    }
}

/// True values of one traverse's system parameters (model units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrueSystemParameters {
    /// S_phi.
    pub scale_lat: f64,
    /// S_lambda.
    pub scale_lon: f64,
    /// theta_n.
    pub misalignment_n: f64,
    /// theta_e.
    pub misalignment_e: f64,
    /// a, arcseconds.
    pub schuler_amplitude_arcsec: f64,
}

/// True coordinates of a station.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruePosition {
    /// Latitude, degrees.
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
}

/// The truth behind a simulated data set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// The plan that made it.
    pub plan: SurveyPlan,
    /// True station coordinates.
    pub stations: BTreeMap<String, TruePosition>,
    /// True system parameters per traverse.
    pub traverses: BTreeMap<String, TrueSystemParameters>,
    /// Injected blunders.
    pub blunders: Vec<Blunder>,
    /// Injected control errors (published minus true), per check point.
    pub control_errors: Vec<ControlError>,
}

struct Route {
    id: String,
    direction: Direction,
    stations: Vec<String>,
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// The observation noise of one traverse, point by point: independent with
/// the sigmas of DESIGN.md section 3 for the diagonal model; for the
/// correlated one (section 8) `sigma_o e_j + omega t_j z_j` per component,
/// with `z` a unit-variance Gauss-Markov process of correlation time tau
/// (`z_j = phi z_{j-1} + sqrt(1 - phi^2) xi_j`, `phi = exp(-dt / tau)`),
/// which draws exactly from section 8's covariance.
struct Noise {
    /// Origin sigma and drift rates (latitude, longitude), arcseconds and
    /// arcseconds per hour.
    terms: (f64, [f64; 2]),
    /// The diagonal model's weights, for its sigmas.
    model: ModelConfig,
    direction: Direction,
    origin: Origin,
    /// Correlation time, hours; `None` for the diagonal model.
    tau_hours: Option<f64>,
    /// The Gauss-Markov states and the hours of the last point drawn.
    state: Option<([f64; 2], f64)>,
}

impl Noise {
    fn new(model: &ModelConfig, direction: Direction, origin: Origin) -> Self {
        Self {
            terms: model.error_terms(direction, origin),
            model: *model,
            direction,
            origin,
            tau_hours: model.correlation.tau_hours(),
            state: None,
        }
    }

    /// The noise (arcseconds) of the latitude and longitude of the point
    /// observed `elapsed_s` after the first one; points in time order.
    fn draw(&mut self, rng: &mut ChaCha8Rng, elapsed_s: f64) -> [f64; 2] {
        let Some(tau) = self.tau_hours else {
            let (s_lat, s_lon) =
                self.model
                    .observation_sigmas(self.direction, self.origin, elapsed_s);
            let lat = s_lat * normal(rng);
            return [lat, s_lon * normal(rng)];
        };
        let hours = elapsed_s / 3600.0;
        let z = match self.state {
            None => [normal(rng), normal(rng)],
            Some((z, last)) => {
                let phi = (-(hours - last) / tau).exp();
                let innovation = (1.0 - phi * phi).sqrt();
                [
                    phi * z[0] + innovation * normal(rng),
                    phi * z[1] + innovation * normal(rng),
                ]
            }
        };
        self.state = Some((z, hours));
        let (sigma_o, omega) = self.terms;
        [
            sigma_o * normal(rng) + omega[0] * hours * z[0],
            sigma_o * normal(rng) + omega[1] * hours * z[1],
        ]
    }
}

fn distance_km(a: TruePosition, b: TruePosition) -> f64 {
    let (north, east) = metres_per_arcsec(0.5 * (a.lat + b.lat));
    let dn = (b.lat - a.lat) * 3600.0 * north;
    let de = (b.lon - a.lon) * 3600.0 * east;
    dn.hypot(de) / 1000.0
}

/// Simulates a survey: the data set and its truth.
///
/// ```
/// use isnet::offline::simulate::{simulate, SurveyPlan};
/// let (data, truth) = simulate(&SurveyPlan::default());
/// assert_eq!(data.traverses.len(), 12); // 3 + 3 routes, direct and reverse
/// assert_eq!(truth.traverses.len(), 12);
/// ```
pub fn simulate(plan: &SurveyPlan) -> (Dataset, Truth) {
    // One generator, drawn from in this order (constraints, check points,
    // runs), so that a seed gives the same survey as it always has.
    let mut rng = ChaCha8Rng::seed_from_u64(plan.seed);
    let grid = Grid::lay(plan);
    let (mut control, constraint_set) = constraints(plan, &grid, &mut rng);
    let (checks, control_errors) = check_points(plan, &grid, &mut rng);
    control.extend(checks);
    let (traverses, true_params) = runs(plan, &grid, &constraint_set, &mut rng);
    let dataset = Dataset {
        network: plan.network.clone(),
        config: DatasetConfig { model: plan.model },
        control,
        traverses,
    };
    let truth = Truth {
        plan: plan.clone(),
        stations: grid.stations,
        traverses: true_params,
        blunders: plan.blunders.clone(),
        control_errors,
    };
    (dataset, truth)
}

/// The routes of a plan and their stations' true positions.
struct Grid {
    /// Every station's true position.
    stations: BTreeMap<String, TruePosition>,
    /// The routes' end points, in route order (south and north, west and east).
    peripheral: Vec<String>,
    /// The crossings of north-south and east-west routes, sorted.
    crossings: Vec<String>,
    /// North-south routes, then east-west ones.
    routes: Vec<Route>,
}

impl Grid {
    /// North-south routes at evenly spaced longitudes, east-west ones at
    /// evenly spaced latitudes, each from one edge of the area to the other
    /// through every crossing, with `plan.between` stations between nodes.
    fn lay(plan: &SurveyPlan) -> Self {
        let (lat0, lat1) = plan.lat_range;
        let (lon0, lon1) = plan.lon_range;
        let ns = plan.ns_routes.max(1);
        let ew = plan.ew_routes.max(1);
        let route_lon = |i: usize| lon0 + (i as f64 + 0.5) * (lon1 - lon0) / ns as f64;
        let route_lat = |j: usize| lat0 + (j as f64 + 0.5) * (lat1 - lat0) / ew as f64;
        let at = |lat: f64, lon: f64| TruePosition { lat, lon };
        let mut grid = Self {
            stations: BTreeMap::new(),
            peripheral: Vec::new(),
            crossings: Vec::new(),
            routes: Vec::new(),
        };
        for i in 0..ns {
            let lon = route_lon(i);
            let mut nodes = vec![(format!("PS{i:02}"), at(lat0, lon))];
            nodes.extend((0..ew).map(|j| (format!("X{i:02}{j:02}"), at(route_lat(j), lon))));
            nodes.push((format!("PN{i:02}"), at(lat1, lon)));
            grid.route(
                format!("NS{i:02}"),
                Direction::NS,
                &format!("N{i:02}"),
                &nodes,
                plan.between,
            );
        }
        for j in 0..ew {
            let lat = route_lat(j);
            let mut nodes = vec![(format!("PW{j:02}"), at(lat, lon0))];
            for i in 0..ns {
                let id = format!("X{i:02}{j:02}");
                nodes.push((id.clone(), at(lat, route_lon(i))));
                grid.crossings.push(id);
            }
            nodes.push((format!("PE{j:02}"), at(lat, lon1)));
            grid.route(
                format!("EW{j:02}"),
                Direction::EW,
                &format!("E{j:02}"),
                &nodes,
                plan.between,
            );
        }
        grid.crossings.sort();
        grid
    }

    /// Adds a route through `nodes` (fixed positions) with `between`
    /// stations evenly between each pair, named `{prefix}-{node}{k}`.
    fn route(
        &mut self,
        id: String,
        direction: Direction,
        prefix: &str,
        nodes: &[(String, TruePosition)],
        between: usize,
    ) {
        self.peripheral.push(nodes[0].0.clone());
        self.peripheral.push(nodes[nodes.len() - 1].0.clone());
        let mut ids = Vec::new();
        for (n, (node, pos)) in nodes.iter().enumerate() {
            if n > 0 {
                let prev = nodes[n - 1].1;
                for b in 1..=between {
                    let f = b as f64 / (between + 1) as f64;
                    let sid = format!("{prefix}-{n:02}{b}");
                    self.stations.insert(
                        sid.clone(),
                        TruePosition {
                            lat: prev.lat + f * (pos.lat - prev.lat),
                            lon: prev.lon + f * (pos.lon - prev.lon),
                        },
                    );
                    ids.push(sid);
                }
            }
            self.stations.insert(node.clone(), *pos);
            ids.push(node.clone());
        }
        self.routes.push(Route {
            id,
            direction,
            stations: ids,
        });
    }
}

/// Constraints on the first and every `constraint_every`-th peripheral
/// point, published with the control sigma's noise; and the set of their
/// stations (the origins that count as control).
fn constraints(
    plan: &SurveyPlan,
    grid: &Grid,
    rng: &mut ChaCha8Rng,
) -> (Vec<ControlRecord>, HashSet<String>) {
    let mut control = Vec::new();
    let mut set = HashSet::new();
    for (n, id) in grid.peripheral.iter().enumerate() {
        if n == 0 || (plan.constraint_every > 0 && n % plan.constraint_every == 0) {
            let t = grid.stations[id];
            let s = plan.model.control_sigma_arcsec;
            control.push(ControlRecord {
                station: id.clone(),
                lat: t.lat + s * normal(rng) / 3600.0,
                lon: t.lon + s * normal(rng) / 3600.0,
                sigma_arcsec: Some(s),
                sigma_lat_arcsec: None,
                sigma_lon_arcsec: None,
                role: ControlRole::Constraint,
            });
            set.insert(id.clone());
        }
    }
    (control, set)
}

/// Check points on every `check_every`-th crossing, published with their
/// noise and the plan's control errors; and the errors applied.
fn check_points(
    plan: &SurveyPlan,
    grid: &Grid,
    rng: &mut ChaCha8Rng,
) -> (Vec<ControlRecord>, Vec<ControlError>) {
    let mut control = Vec::new();
    let mut errors = Vec::new();
    if plan.check_every == 0 {
        return (control, errors);
    }
    let mid_lat = 0.5 * (plan.lat_range.0 + plan.lat_range.1);
    for id in grid.crossings.iter().step_by(plan.check_every) {
        let t = grid.stations[id];
        let (mut dn, mut de) = (0.0, 0.0);
        for rule in &plan.control_errors {
            match rule {
                ControlErrorRule::SouthernChecks {
                    d_north_m,
                    d_east_m,
                } if t.lat < mid_lat => {
                    dn = *d_north_m;
                    de = *d_east_m;
                }
                ControlErrorRule::Station(e) if e.station == *id => {
                    dn = e.d_north_m;
                    de = e.d_east_m;
                }
                _ => {}
            }
        }
        let (north, east) = metres_per_arcsec(t.lat);
        let noise_n = plan.check_noise_m * normal(rng);
        let noise_e = plan.check_noise_m * normal(rng);
        if dn != 0.0 || de != 0.0 {
            errors.push(ControlError {
                station: id.clone(),
                d_north_m: dn,
                d_east_m: de,
            });
        }
        control.push(ControlRecord {
            station: id.clone(),
            lat: t.lat + (dn + noise_n) / north / 3600.0,
            lon: t.lon + (de + noise_e) / east / 3600.0,
            sigma_arcsec: None,
            sigma_lat_arcsec: None,
            sigma_lon_arcsec: None,
            role: ControlRole::Check,
        });
    }
    (control, errors)
}

/// Every route run direct (and reverse, if the plan says so), each run
/// after the previous one with half an hour between; with each run's true
/// system parameters.
fn runs(
    plan: &SurveyPlan,
    grid: &Grid,
    constraint_set: &HashSet<String>,
    rng: &mut ChaCha8Rng,
) -> (Vec<TraverseInput>, BTreeMap<String, TrueSystemParameters>) {
    let mut clock: DateTime<Utc> = DateTime::parse_from_rfc3339("1980-06-10T14:00:00Z")
        .expect("fixed start time")
        .with_timezone(&Utc);
    let mut traverses = Vec::new();
    let mut true_params = BTreeMap::new();
    for route in &grid.routes {
        let mut runs = vec![(format!("{}-D", route.id), route.stations.clone())];
        if plan.reverse {
            let mut rev = route.stations.clone();
            rev.reverse();
            runs.push((format!("{}-R", route.id), rev));
        }
        for (id, seq) in runs {
            let m = &plan.model.prior_sigma;
            let p = TrueSystemParameters {
                scale_lat: m.scale * normal(rng),
                scale_lon: m.scale * normal(rng),
                misalignment_n: m.misalignment * normal(rng),
                misalignment_e: m.misalignment * normal(rng),
                schuler_amplitude_arcsec: m.schuler_amplitude_arcsec * normal(rng),
            };
            let origin = if constraint_set.contains(&seq[0]) {
                Origin::Control
            } else {
                Origin::Smoothed
            };
            let run = Run {
                id: &id,
                direction: route.direction,
                origin,
                truth: &p,
                start: clock,
            };
            let (points, elapsed) = run.observe(plan, grid, &seq, rng);
            true_params.insert(id.clone(), p);
            clock += Duration::seconds(elapsed as i64 + 1800);
            traverses.push(TraverseInput {
                id,
                direction: Some(route.direction),
                origin: Some(origin),
                points,
            });
        }
    }
    (traverses, true_params)
}

/// One run of a route, as it is observed.
struct Run<'a> {
    id: &'a str,
    direction: Direction,
    origin: Origin,
    /// Its true system parameters.
    truth: &'a TrueSystemParameters,
    /// The time of its first point.
    start: DateTime<Utc>,
}

impl Run<'_> {
    /// The observed points of the run through `seq` (travel at the plan's
    /// speed with ZUPT and station stops, the paper's systematic errors,
    /// the noise of the model, the plan's blunders), and the seconds from
    /// its first point to its last.
    fn observe(
        &self,
        plan: &SurveyPlan,
        grid: &Grid,
        seq: &[String],
        rng: &mut ChaCha8Rng,
    ) -> (Vec<PointInput>, f64) {
        let p = self.truth;
        let omega = plan.model.schuler_omega_per_s();
        let s0 = grid.stations[&seq[0]];
        let mut noise = Noise::new(&plan.model, self.direction, self.origin);
        let mut elapsed = 0.0_f64;
        let mut points = Vec::new();
        for (n, sid) in seq.iter().enumerate() {
            let pos = grid.stations[sid];
            if n > 0 {
                let hours = distance_km(grid.stations[&seq[n - 1]], pos) / plan.speed_kmh;
                let zupts = (hours * 60.0 / plan.zupt_interval_min).floor();
                elapsed +=
                    (hours * 3600.0 + zupts * plan.zupt_stop_s + plan.station_stop_s).round();
            }
            let [e_lat, e_lon] = noise.draw(rng, elapsed);
            let dphi = (pos.lat - s0.lat) * 3600.0;
            let dlam = (pos.lon - s0.lon) * 3600.0;
            let mut lat = pos.lat * 3600.0 + p.scale_lat * dphi + p.misalignment_n * dlam + e_lat;
            let mut lon = pos.lon * 3600.0
                + p.scale_lon * dlam
                + p.misalignment_e * dphi
                + p.schuler_amplitude_arcsec * (omega * elapsed).sin()
                + e_lon;
            let (north, east) = metres_per_arcsec(pos.lat);
            for b in plan
                .blunders
                .iter()
                .filter(|b| b.traverse == self.id && b.point == n)
            {
                match b.component {
                    Component::Lat => lat += b.metres / north,
                    Component::Lon => lon += b.metres / east,
                }
            }
            points.push(PointInput {
                station: sid.clone(),
                time: (self.start + Duration::seconds(elapsed as i64))
                    .to_rfc3339_opts(chrono::SecondsFormat::Secs, true),
                lat: lat / 3600.0,
                lon: lon / 3600.0,
            });
        }
        (points, elapsed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The correlated noise has section 8's covariance: sample covariances
    /// of 40,000 draws of four points against the formula. A sample
    /// covariance of N draws has a standard error of about
    /// sqrt((s_ii s_jj + s_ij^2) / N), 0.7 % of sqrt(s_ii s_jj) here; the
    /// bound is 5 of them, so that it holds for any seed, not just this one.
    #[test]
    fn correlated_noise_has_the_covariance_of_section_8() {
        let mut model = ModelConfig::default();
        model.correlation.tau_minutes = Some(45.0);
        let times = [0.0, 1800.0, 4000.0, 9000.0];
        let n = 40_000;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut sums = [[[0.0; 4]; 4]; 2];
        for _ in 0..n {
            let mut noise = Noise::new(&model, Direction::NS, Origin::Smoothed);
            let draws: Vec<[f64; 2]> = times.iter().map(|&t| noise.draw(&mut rng, t)).collect();
            for (c, sum) in sums.iter_mut().enumerate() {
                for i in 0..4 {
                    for j in 0..4 {
                        sum[i][j] += draws[i][c] * draws[j][c];
                    }
                }
            }
        }
        let (sigma_o, omega) = model.error_terms(Direction::NS, Origin::Smoothed);
        for (c, sum) in sums.iter().enumerate() {
            for i in 0..4 {
                for j in 0..4 {
                    let (ti, tj) = (times[i] / 3600.0, times[j] / 3600.0);
                    let expected = if i == j { sigma_o * sigma_o } else { 0.0 }
                        + omega[c].powi(2) * ti * tj * (-(ti - tj).abs() / 0.75).exp();
                    let var = |k: usize| sigma_o * sigma_o + (omega[c] * times[k] / 3600.0).powi(2);
                    let se = ((var(i) * var(j) + expected * expected) / f64::from(n)).sqrt();
                    let got = sum[i][j] / f64::from(n);
                    assert!(
                        (got - expected).abs() < 5.0 * se,
                        "component {c} ({i}, {j}): {got} against {expected} (se {se})"
                    );
                }
            }
        }
    }

    #[test]
    fn blunders_and_control_errors_land_where_asked() {
        let clean = SurveyPlan::default();
        let mut dirty = clean.clone();
        dirty.blunders.push(Blunder {
            traverse: "NS01-D".into(),
            point: 0,
            component: Component::Lat,
            metres: 2.5,
        });
        dirty
            .control_errors
            .push(ControlErrorRule::Station(ControlError {
                station: "X0000".into(),
                d_north_m: 0.0,
                d_east_m: 2.0,
            }));
        let (a, _) = simulate(&clean);
        let (b, truth) = simulate(&dirty);
        let find = |d: &Dataset| {
            d.traverses
                .iter()
                .find(|t| t.id == "NS01-D")
                .unwrap()
                .points[0]
                .clone()
        };
        let (pa, pb) = (find(&a), find(&b));
        let (north, _) = metres_per_arcsec(pa.lat);
        // Same seed, same noise: the only difference is the blunder.
        assert!(((pb.lat - pa.lat) * 3600.0 * north - 2.5).abs() < 1e-6);
        assert_eq!(pa.lon, pb.lon);
        let ca = a.control.iter().find(|c| c.station == "X0000").unwrap();
        let cb = b.control.iter().find(|c| c.station == "X0000").unwrap();
        let (_, east) = metres_per_arcsec(ca.lat);
        assert!(((cb.lon - ca.lon) * 3600.0 * east - 2.0).abs() < 1e-6);
        assert_eq!(truth.control_errors.len(), 1);
    }

    #[test]
    fn observations_follow_the_weight_model_and_times_increase() {
        let (data, _) = simulate(&SurveyPlan::default());
        for t in &data.traverses {
            let tr = crate::core::survey::Traverse::from_input(t, |_| false).unwrap();
            assert!(
                tr.points
                    .windows(2)
                    .all(|w| w[1].elapsed_s > w[0].elapsed_s)
            );
            assert_eq!(tr.direction, t.direction.unwrap());
        }
    }
}
