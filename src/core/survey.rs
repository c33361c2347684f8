//! What a survey observes: traverses and control points, as the wire
//! sends them (`*Input`, exactly the JSON of `shared/API.md`, unknown
//! fields rejected) and as the adjustment uses them once checked
//! ([`Traverse`], [`ControlPoint`]); validation fails with an
//! [`AdjustmentError`] that says what is wrong. The weights they get are
//! the stochastic model's ([`crate::core::model`]).

use crate::core::error::{AdjustmentError, Result};
use crate::core::model::{Direction, ModelConfig, Origin, SIGMA_ARCSEC_RANGE};
use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};

/// Longest accepted station or traverse id, in characters.
pub const MAX_ID_LEN: usize = 64;

/// Role of a control point in the adjustment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlRole {
    /// An a priori observation of the station's coordinates (the paper's P2).
    Constraint,
    /// Published coordinates only compared with the adjustment, never used in it.
    Check,
}

/// Checks a station or traverse id: 1 to [`MAX_ID_LEN`] characters of
/// `A-Z a-z 0-9 . _ - :`, so that it is safe in URL paths and parameter names.
pub fn validate_id(id: &str) -> std::result::Result<(), String> {
    if id.is_empty() {
        return Err("id must not be empty".into());
    }
    if id.chars().count() > MAX_ID_LEN {
        return Err(format!("id is longer than {MAX_ID_LEN} characters"));
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-' | ':')))
    {
        return Err(format!(
            "id `{id}` contains `{c}`; use letters, digits and . _ - : only"
        ));
    }
    Ok(())
}

/// A control record as it comes over the wire (`PUT .../control/{station}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlInput {
    /// Published latitude, decimal degrees.
    pub lat: f64,
    /// Published longitude, decimal degrees (east positive).
    pub lon: f64,
    /// Sigma of both coordinates, arcseconds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_arcsec: Option<f64>,
    /// Sigma of latitude, arcseconds; overrides `sigma_arcsec`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_lat_arcsec: Option<f64>,
    /// Sigma of longitude, arcseconds; overrides `sigma_arcsec`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_lon_arcsec: Option<f64>,
    /// Whether the record constrains the adjustment or only checks it.
    pub role: ControlRole,
}

/// A validated control point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlPoint {
    /// Station id.
    pub station: String,
    /// Published latitude, decimal degrees.
    pub lat: f64,
    /// Published longitude, decimal degrees.
    pub lon: f64,
    /// Sigma of the published latitude, arcseconds.
    pub sigma_lat_arcsec: f64,
    /// Sigma of the published longitude, arcseconds.
    pub sigma_lon_arcsec: f64,
    /// Constraint or check.
    pub role: ControlRole,
}

fn check_coordinates(lat: f64, lon: f64) -> std::result::Result<(), String> {
    if !lat.is_finite() || !(-90.0..=90.0).contains(&lat) {
        return Err(format!("latitude {lat} is outside -90..90 degrees"));
    }
    if !lon.is_finite() || !(-180.0..=180.0).contains(&lon) {
        return Err(format!("longitude {lon} is outside -180..180 degrees"));
    }
    Ok(())
}

impl ControlInput {
    /// Checks the sigmas a new control record gives against the range the
    /// wire contract documents ([`SIGMA_ARCSEC_RANGE`], as for the model's
    /// sigmas): beyond it the cofactor `sigma^2` or the weight `sigma^-2`
    /// leaves the range of `f64`, and the record's sigmas would be answered
    /// as null. [`ControlPoint::from_input`] does not check it, so that a
    /// journal written before this check still replays.
    pub fn check_sigmas(&self, station: &str) -> Result<()> {
        let (lo, hi) = SIGMA_ARCSEC_RANGE;
        for (name, value) in [
            ("sigma_arcsec", self.sigma_arcsec),
            ("sigma_lat_arcsec", self.sigma_lat_arcsec),
            ("sigma_lon_arcsec", self.sigma_lon_arcsec),
        ] {
            if let Some(s) = value
                && !(s.is_finite() && (lo..=hi).contains(&s))
            {
                return Err(AdjustmentError::InvalidControl {
                    station: station.into(),
                    reason: format!("{name} must lie between {lo:e} and {hi:e}, got {s}"),
                });
            }
        }
        Ok(())
    }
}

impl ControlPoint {
    /// Validates a wire control record for `station` under `model`.
    pub fn from_input(station: &str, input: &ControlInput, model: &ModelConfig) -> Result<Self> {
        let bad = |reason: String| AdjustmentError::InvalidControl {
            station: station.into(),
            reason,
        };
        validate_id(station).map_err(bad)?;
        check_coordinates(input.lat, input.lon).map_err(bad)?;
        let general = input.sigma_arcsec.unwrap_or(model.control_sigma_arcsec);
        let sigma_lat = input.sigma_lat_arcsec.unwrap_or(general);
        let sigma_lon = input.sigma_lon_arcsec.unwrap_or(general);
        for (name, s) in [
            ("sigma_lat_arcsec", sigma_lat),
            ("sigma_lon_arcsec", sigma_lon),
        ] {
            if !(s.is_finite() && s > 0.0) {
                return Err(bad(format!(
                    "{name} must be a positive finite number, got {s}"
                )));
            }
        }
        Ok(Self {
            station: station.into(),
            lat: input.lat,
            lon: input.lon,
            sigma_lat_arcsec: sigma_lat,
            sigma_lon_arcsec: sigma_lon,
            role: input.role,
        })
    }

    /// The wire form of this record (sigmas written out per coordinate).
    pub fn to_input(&self) -> ControlInput {
        ControlInput {
            lat: self.lat,
            lon: self.lon,
            sigma_arcsec: None,
            sigma_lat_arcsec: Some(self.sigma_lat_arcsec),
            sigma_lon_arcsec: Some(self.sigma_lon_arcsec),
            role: self.role,
        }
    }
}

/// One observed point of a traverse as it comes over the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointInput {
    /// Station id.
    pub station: String,
    /// RFC 3339 time of the observation.
    pub time: String,
    /// Observed latitude, decimal degrees.
    pub lat: f64,
    /// Observed longitude, decimal degrees.
    pub lon: f64,
}

/// A traverse body as it comes over the wire (`POST .../traverses`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TraverseInput {
    /// Traverse id, unique in its network.
    pub id: String,
    /// Principal heading; derived from the end points when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<Direction>,
    /// Origin kind; derived from the control records when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<Origin>,
    /// Observed points; the first is the traverse's initial station.
    pub points: Vec<PointInput>,
}

/// A validated observed point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraversePoint {
    /// Station id.
    pub station: String,
    /// The RFC 3339 time as posted, kept for the residual listing.
    pub time: String,
    /// Seconds since the traverse's initial point.
    pub elapsed_s: f64,
    /// Observed latitude, decimal degrees.
    pub lat: f64,
    /// Observed longitude, decimal degrees.
    pub lon: f64,
}

/// A validated traverse with its direction and origin resolved once and for all.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Traverse {
    /// Traverse id.
    pub id: String,
    /// Principal heading used for the weights.
    pub direction: Direction,
    /// Origin kind used for the weights (stored, never re-derived).
    pub origin: Origin,
    /// Observed points in time order; `points[0]` is the initial station.
    pub points: Vec<TraversePoint>,
    /// The factors of its covariances under the correlated model (DESIGN.md
    /// section 8), once computed: they depend on its times and the model
    /// alone, and every relinearization step and every write's w-tests
    /// need them.
    #[serde(skip)]
    pub covariance_factors: CovarianceCache,
    /// Its points' sigmas and Schuler sines, once computed, for the same
    /// reason.
    #[serde(skip)]
    pub point_terms: PointTermsCache,
}

/// Something computed from a traverse's times and the model alone, kept
/// with the bits of the model terms it was computed for, so that a later
/// call with the same terms reuses it. Never stored, and never part of
/// what makes two traverses equal.
pub struct ModelCache<K, V>(std::sync::OnceLock<(K, std::sync::Arc<V>)>);

impl<K, V> Default for ModelCache<K, V> {
    fn default() -> Self {
        Self(std::sync::OnceLock::new())
    }
}

impl<K: Clone, V> Clone for ModelCache<K, V> {
    fn clone(&self) -> Self {
        Self(self.0.clone())
    }
}

impl<K: PartialEq, V> ModelCache<K, V> {
    /// What was computed for `key`, if it is here.
    pub fn get(&self, key: &K) -> Option<std::sync::Arc<V>> {
        self.0
            .get()
            .filter(|(k, _)| k == key)
            .map(|(_, v)| std::sync::Arc::clone(v))
    }

    /// Keeps `value` for `key` (a cache that already holds one keeps that).
    pub fn keep(&self, key: K, value: std::sync::Arc<V>) {
        let _ = self.0.set((key, value));
    }
}

impl<K, V> PartialEq for ModelCache<K, V> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl<K, V> std::fmt::Debug for ModelCache<K, V> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.get().is_some() {
            "ModelCache(filled)"
        } else {
            "ModelCache(empty)"
        })
    }
}

/// A traverse's correlated covariance factors (`crate::core::correlation`
/// fills it).
pub type CovarianceCache = ModelCache<CovarianceKey, CovarianceFactors>;

/// The factors of a traverse's two covariances (latitude, longitude), each
/// n x n over its points.
#[derive(Debug)]
pub struct CovarianceFactors {
    /// The lower Cholesky factor `L` of `Sigma`: whitening and `P e`.
    pub lower: [faer::Mat<f64>; 2],
    /// The weight matrix `P = Sigma^-1`: the correlated w-tests, at every
    /// write.
    pub weight: [faer::Mat<f64>; 2],
}

/// The model terms a traverse's covariance follows from: the bits of tau
/// (hours), sigma_o and the two drift rates.
pub type CovarianceKey = [u64; 4];

/// What a traverse's observation equations take from its times and the
/// model alone (`crate::core::observation` fills it): each point's a priori
/// sigmas and Schuler sine, which every row of every relinearization step
/// and quality summary needs.
pub type PointTermsCache = ModelCache<PointTermsKey, PointTerms>;

/// The model terms a traverse's point terms follow from: the bits of
/// sigma_o, the two drift rates and the Schuler frequency.
pub type PointTermsKey = [u64; 4];

/// Each point's a priori sigmas (latitude, longitude; arcseconds) and
/// `sin(omega t_j)`.
#[derive(Debug)]
pub struct PointTerms {
    /// The sigmas of each point's two observations.
    pub sigmas: Vec<[f64; 2]>,
    /// The Schuler sine of each point.
    pub sines: Vec<f64>,
}

fn parse_time(s: &str) -> std::result::Result<DateTime<FixedOffset>, String> {
    DateTime::parse_from_rfc3339(s).map_err(|e| format!("time `{s}` is not RFC 3339: {e}"))
}

impl Traverse {
    /// Validates a wire traverse. `has_control` tells whether a station has a
    /// control record now; it resolves an absent `origin`.
    ///
    /// ```
    /// use isnet::core::{model::{Direction, Origin}, survey::{Traverse, TraverseInput}};
    /// let input: TraverseInput = serde_json::from_str(r#"{"id": "R1", "points": [
    ///   {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
    ///   {"station": "B", "time": "1980-06-10T14:15:00Z", "lat": 49.2, "lon": -98.0}]}"#).unwrap();
    /// let t = Traverse::from_input(&input, |s| s == "A").unwrap();
    /// assert_eq!(t.direction, Direction::NS);
    /// assert_eq!(t.origin, Origin::Control);
    /// assert_eq!(t.points[1].elapsed_s, 900.0);
    /// ```
    pub fn from_input(input: &TraverseInput, has_control: impl Fn(&str) -> bool) -> Result<Self> {
        let bad = |reason: String| AdjustmentError::InvalidTraverse {
            traverse: input.id.clone(),
            reason,
        };
        validate_id(&input.id).map_err(|r| bad(format!("traverse {r}")))?;
        if input.points.len() < 2 {
            return Err(bad(format!(
                "a traverse needs at least two points, got {}",
                input.points.len()
            )));
        }
        let t0 = parse_time(&input.points[0].time).map_err(|r| bad(format!("point 0: {r}")))?;
        let mut points = Vec::with_capacity(input.points.len());
        let mut previous = None;
        for (i, p) in input.points.iter().enumerate() {
            validate_id(&p.station).map_err(|r| bad(format!("point {i}: station {r}")))?;
            check_coordinates(p.lat, p.lon).map_err(|r| bad(format!("point {i}: {r}")))?;
            let t = parse_time(&p.time).map_err(|r| bad(format!("point {i}: {r}")))?;
            if previous.is_some_and(|prev| t <= prev) {
                return Err(bad(format!(
                    "point {i}: time {} does not come after the previous point's",
                    p.time
                )));
            }
            previous = Some(t);
            let elapsed = (t - t0)
                .num_microseconds()
                .ok_or_else(|| bad(format!("point {i}: time span too large")))?
                as f64
                * 1e-6;
            points.push(TraversePoint {
                station: p.station.clone(),
                time: p.time.clone(),
                elapsed_s: elapsed,
                lat: p.lat,
                lon: p.lon,
            });
        }
        let direction = input.direction.unwrap_or_else(|| {
            let first = &points[0];
            let last = &points[points.len() - 1];
            let (north, east) =
                crate::core::geodesy::metres_per_arcsec(0.5 * (first.lat + last.lat));
            let dn = (last.lat - first.lat).abs() * 3600.0 * north;
            let de = (last.lon - first.lon).abs() * 3600.0 * east;
            if dn >= de {
                Direction::NS
            } else {
                Direction::EW
            }
        });
        let origin = input.origin.unwrap_or_else(|| {
            if has_control(&points[0].station) {
                Origin::Control
            } else {
                Origin::Smoothed
            }
        });
        Ok(Self {
            id: input.id.clone(),
            direction,
            origin,
            points,
            covariance_factors: CovarianceCache::default(),
            point_terms: PointTermsCache::default(),
        })
    }

    /// The wire form of this traverse, with direction and origin written out.
    pub fn to_input(&self) -> TraverseInput {
        TraverseInput {
            id: self.id.clone(),
            direction: Some(self.direction),
            origin: Some(self.origin),
            points: self
                .points
                .iter()
                .map(|p| PointInput {
                    station: p.station.clone(),
                    time: p.time.clone(),
                    lat: p.lat,
                    lon: p.lon,
                })
                .collect(),
        }
    }
}

/// Traverses for the engines' unit tests.
#[cfg(test)]
pub(crate) mod test_traverses {
    use super::{Traverse, TraverseInput};

    /// A traverse `id` through `stations` (name, latitude, longitude), a
    /// point every 5 minutes from `hour`, each observation up to 1e-6
    /// degrees (11 cm) off, deterministically, so that the rows have
    /// residuals.
    pub(crate) fn traverse(id: &str, hour: u32, stations: &[(String, f64, f64)]) -> Traverse {
        let points: Vec<String> = stations
            .iter()
            .enumerate()
            .map(|(k, (name, lat, lon))| {
                let e = 1e-6 * (1.7 * k as f64).sin();
                format!(
                    r#"{{"station": "{name}", "time": "1980-06-10T{hour:02}:{:02}:00Z", "lat": {}, "lon": {}}}"#,
                    5 * k,
                    lat + e,
                    lon - e
                )
            })
            .collect();
        let json = format!(r#"{{"id": "{id}", "points": [{}]}}"#, points.join(", "));
        let input: TraverseInput = serde_json::from_str(&json).expect("a traverse body");
        Traverse::from_input(&input, |_| false).expect("a valid traverse")
    }

    /// The stations (name, latitude, longitude) of two crossing routes: one
    /// north through N0..N7, and one east through E0..E6 that crosses it at
    /// N3.
    pub(crate) fn crossing_route_stations() -> [Vec<(String, f64, f64)>; 2] {
        let north = (0..8)
            .map(|k| (format!("N{k}"), 49.0 + 0.05 * f64::from(k), -98.0))
            .collect();
        let east = (0..7)
            .map(|k| match k {
                3 => ("N3".to_string(), 49.15, -98.0),
                _ => (format!("E{k}"), 49.15, -98.15 + 0.05 * f64::from(k)),
            })
            .collect();
        [north, east]
    }
}
