//! Exchange formats of a solution (API.md "Export"): GeoJSON for GIS and a
//! station table as CSV.
//!
//! The GeoJSON is an RFC 7946 FeatureCollection, longitude first, built with
//! the `geojson` crate: a Point per station (the station object's fields as
//! properties), a LineString per traverse through its adjusted stations (its
//! direction, origin, system parameters and sigmas), a LineString per check
//! point from its adjusted to its published position, and optionally a closed
//! Polygon per station tracing its error ellipse. Every feature has a `kind`
//! property (`station`, `traverse`, `checkpoint`, `ellipse`), so that a GIS,
//! which reads the collection as one layer, can filter by it.
//!
//! The CSV has one line per station with the header of API.md. Both write
//! floats in their shortest round-trip form (`ryu`), so that they read back
//! to the same `f64`.

use crate::analysis::views::{self, StationView};
use crate::core::geodesy::metres_per_arcsec;
use crate::core::{
    model::{Direction, Origin},
    survey::ControlRole,
};
use crate::network::Network;
use geojson::{Feature, FeatureCollection, Geometry, JsonObject, Position};
use serde::{Deserialize, Serialize};
use serde_json::json;

/// Vertices of an ellipse polygon before it closes on its first one: the
/// contract asks for at least 32; 64 keeps the outline smooth at any zoom
/// a station's ellipse is looked at.
pub const ELLIPSE_VERTICES: usize = 64;

/// Which error ellipse the polygons trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum EllipseLevel {
    /// The standard (1-sigma) ellipse, 39.35 % confidence.
    #[serde(rename = "standard")]
    #[value(name = "standard")]
    Standard,
    /// The ellipse scaled to 95 % confidence.
    #[serde(rename = "95")]
    #[value(name = "95")]
    Confidence95,
}

/// Why an export could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The CSV writer failed (it writes to memory, so only on a bug).
    #[error("cannot write the CSV: {0}")]
    Csv(#[from] csv::Error),
    /// A view did not serialize (only on a bug).
    #[error("cannot serialize: {0}")]
    Json(#[from] serde_json::Error),
}

fn object(value: serde_json::Value) -> JsonObject {
    match value {
        serde_json::Value::Object(map) => map,
        _ => JsonObject::new(),
    }
}

fn feature(id: String, geometry: Geometry, properties: JsonObject) -> Feature {
    Feature {
        bbox: None,
        geometry: Some(geometry),
        id: Some(geojson::feature::Id::String(id)),
        properties: Some(properties),
        foreign_members: None,
    }
}

/// The closed ring tracing `station`'s error ellipse at `level`: the axes
/// in metres laid off north and east of the adjusted position, turned by
/// the azimuth (clockwise from north), and converted to degrees with the
/// GRS80 radii of curvature at the station.
pub fn ellipse_ring(station: &StationView, level: EllipseLevel) -> Vec<Position> {
    let e = &station.ellipse;
    let (a, b) = match level {
        EllipseLevel::Standard => (e.semi_major_m, e.semi_minor_m),
        EllipseLevel::Confidence95 => (e.semi_major_95_m, e.semi_minor_95_m),
    };
    let (north_per_arcsec, east_per_arcsec) = metres_per_arcsec(station.lat);
    let (sin_az, cos_az) = e.azimuth_deg.to_radians().sin_cos();
    let mut ring: Vec<Position> = (0..ELLIPSE_VERTICES)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / ELLIPSE_VERTICES as f64;
            let (major, minor) = (a * t.cos(), b * t.sin());
            // The major axis points to the azimuth, the minor axis 90 deg
            // clockwise of it.
            let north = major * cos_az - minor * sin_az;
            let east = major * sin_az + minor * cos_az;
            Position::from([
                station.lon + east / east_per_arcsec / 3600.0,
                station.lat + north / north_per_arcsec / 3600.0,
            ])
        })
        .collect();
    ring.push(ring[0].clone());
    ring
}

fn direction_name(d: Direction) -> serde_json::Value {
    serde_json::to_value(d).unwrap_or_default()
}

fn origin_name(o: Origin) -> serde_json::Value {
    serde_json::to_value(o).unwrap_or_default()
}

/// The network as a GeoJSON FeatureCollection (API.md "Export"), with an
/// ellipse polygon per station when `ellipses` is given.
pub fn geojson(
    net: &Network,
    ellipses: Option<EllipseLevel>,
) -> Result<FeatureCollection, ExportError> {
    let stations = views::stations(net);
    let position = |id: &str| -> Option<Position> {
        let s = net.solution();
        let i = s.params().station(id)?;
        Some(Position::from([
            s.value(i + 1) / 3600.0,
            s.value(i) / 3600.0,
        ]))
    };
    let mut features = Vec::with_capacity(stations.len() * 2 + net.traverse_count());
    for s in &stations {
        let mut props = object(serde_json::to_value(s)?);
        props.insert("kind".into(), json!("station"));
        features.push(feature(
            format!("station/{}", s.station),
            Geometry::new_point([s.lon, s.lat]),
            props,
        ));
    }
    for t in views::traverse_summaries(net) {
        let Some(p) = views::system_parameters(net, &t.id) else {
            continue;
        };
        let line: Vec<Position> = t.stations.iter().filter_map(|s| position(s)).collect();
        let props = object(json!({
            "kind": "traverse",
            "traverse": t.id,
            "direction": direction_name(t.direction),
            "origin": origin_name(t.origin),
            "points": t.points,
            "added_revision": t.added_revision,
            "innovation_vtpv": t.arrival.innovation.vtpv,
            "innovation_dof": t.arrival.innovation.dof,
            "innovation_p_value": t.arrival.innovation.p_value,
            "innovation_passed": t.arrival.innovation.passed,
            "scale_lat": p.scale_lat.value,
            "sigma_scale_lat": p.scale_lat.sigma,
            "scale_lon": p.scale_lon.value,
            "sigma_scale_lon": p.scale_lon.sigma,
            "misalignment_n": p.misalignment_n.value,
            "sigma_misalignment_n": p.misalignment_n.sigma,
            "misalignment_e": p.misalignment_e.value,
            "sigma_misalignment_e": p.misalignment_e.sigma,
            "schuler_amplitude_arcsec": p.schuler_amplitude.value_arcsec,
            "sigma_schuler_amplitude_arcsec": p.schuler_amplitude.sigma_arcsec,
        }));
        features.push(feature(
            format!("traverse/{}", t.id),
            Geometry::new_line_string(line),
            props,
        ));
    }
    for c in views::checkpoints(net).points {
        let (Some(adjusted), Some(published)) =
            (position(&c.station), net.controls().get(&c.station))
        else {
            continue;
        };
        let mut props = object(serde_json::to_value(&c)?);
        props.remove("station");
        props.insert("kind".into(), json!("checkpoint"));
        props.insert("checkpoint".into(), json!(c.station));
        features.push(feature(
            format!("checkpoint/{}", c.station),
            Geometry::new_line_string([adjusted, Position::from([published.lon, published.lat])]),
            props,
        ));
    }
    if let Some(level) = ellipses {
        for s in &stations {
            let props = object(json!({
                "kind": "ellipse",
                "station": s.station,
                "level": level,
                "ellipse": s.ellipse,
            }));
            features.push(feature(
                format!("ellipse/{}", s.station),
                Geometry::new_polygon([ellipse_ring(s, level)]),
                props,
            ));
        }
    }
    Ok(FeatureCollection {
        bbox: None,
        features,
        foreign_members: None,
    })
}

/// The header of the station CSV, as API.md fixes it.
pub const STATION_CSV_HEADER: &str =
    "station,lat,lon,sigma_north_m,sigma_east_m,semi_major_m,semi_minor_m,azimuth_deg,role";

/// One line of the station CSV.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationRow {
    /// Station id.
    pub station: String,
    /// Adjusted latitude, degrees.
    pub lat: f64,
    /// Adjusted longitude, degrees.
    pub lon: f64,
    /// Sigma north, metres.
    pub sigma_north_m: f64,
    /// Sigma east, metres.
    pub sigma_east_m: f64,
    /// Semi-major axis of the standard ellipse, metres.
    pub semi_major_m: f64,
    /// Semi-minor axis of the standard ellipse, metres.
    pub semi_minor_m: f64,
    /// Azimuth of the major axis, degrees clockwise from north.
    pub azimuth_deg: f64,
    /// The control role; empty for a station without control.
    pub role: Option<ControlRole>,
}

impl From<&StationView> for StationRow {
    fn from(s: &StationView) -> Self {
        Self {
            station: s.station.clone(),
            lat: s.lat,
            lon: s.lon,
            sigma_north_m: s.sigma_north_m,
            sigma_east_m: s.sigma_east_m,
            semi_major_m: s.ellipse.semi_major_m,
            semi_minor_m: s.ellipse.semi_minor_m,
            azimuth_deg: s.ellipse.azimuth_deg,
            role: s.control.as_ref().map(|c| c.role),
        }
    }
}

/// Every station as CSV, one line each after the header, in order of entry.
pub fn stations_csv(net: &Network) -> Result<String, ExportError> {
    let mut out = csv::Writer::from_writer(Vec::new());
    let stations = views::stations(net);
    if stations.is_empty() {
        // The serializer writes the header with the first row; an empty
        // network still answers the header line.
        out.write_record(STATION_CSV_HEADER.split(','))?;
    }
    for s in &stations {
        out.serialize(StationRow::from(s))?;
    }
    let bytes = out
        .into_inner()
        .map_err(|e| csv::Error::from(e.into_error()))?;
    Ok(String::from_utf8(bytes).expect("the CSV is written from UTF-8 strings"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geodesy::ErrorEllipse;

    fn station(var_n: f64, var_e: f64, cov: f64) -> StationView {
        StationView {
            station: "S".into(),
            lat: 49.5,
            lon: -98.25,
            sigma_lat_arcsec: 0.0,
            sigma_lon_arcsec: 0.0,
            sigma_north_m: var_n.sqrt(),
            sigma_east_m: var_e.sqrt(),
            ellipse: ErrorEllipse::from_covariance(var_n, var_e, cov),
            control: None,
            traverses: vec![],
        }
    }

    #[test]
    fn the_ellipse_ring_is_closed_and_lies_on_the_ellipse() {
        // A tilted ellipse (azimuth 31.7 deg), so that a swapped axis or a
        // counter-clockwise azimuth would put vertices off it.
        let s = station(4.0, 1.0, 1.2);
        let (north_m, east_m) = metres_per_arcsec(s.lat);
        for level in [EllipseLevel::Standard, EllipseLevel::Confidence95] {
            let ring = ellipse_ring(&s, level);
            assert_eq!(ring.len(), ELLIPSE_VERTICES + 1);
            assert_eq!(ring[0], ring[ELLIPSE_VERTICES]);
            let (a, b) = match level {
                EllipseLevel::Standard => (s.ellipse.semi_major_m, s.ellipse.semi_minor_m),
                EllipseLevel::Confidence95 => {
                    (s.ellipse.semi_major_95_m, s.ellipse.semi_minor_95_m)
                }
            };
            let (sin_az, cos_az) = s.ellipse.azimuth_deg.to_radians().sin_cos();
            let mut farthest: f64 = 0.0;
            for p in &ring {
                let n = (p.as_slice()[1] - s.lat) * 3600.0 * north_m;
                let e = (p.as_slice()[0] - s.lon) * 3600.0 * east_m;
                let along = n * cos_az + e * sin_az;
                let across = -n * sin_az + e * cos_az;
                // Degrees near 98 carry about 1.4e-14 deg (1.6 nm) of
                // rounding, a relative 1e-8 of these metre-sized axes:
                // 1e-6 leaves room and still catches any wrong axis.
                let on = (along / a).powi(2) + (across / b).powi(2);
                assert!((on - 1.0).abs() < 1e-6, "{level:?}: {on}");
                farthest = farthest.max((n * n + e * e).sqrt());
            }
            assert!((farthest - a).abs() < 1e-6 * a, "the major axis is reached");
        }
    }
}
