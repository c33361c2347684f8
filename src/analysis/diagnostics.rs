//! The paper's analysis beyond the adjustment itself: a datum (Helmert) fit
//! of the check points and the single-traverse smoothing the area survey
//! improves on.
//!
//! - [`helmert_fit`]: the 4-parameter 2D similarity transformation (shift,
//!   rotation, scale) between adjusted and published check points, the "more
//!   suitable datum transformation" the paper asks for in place of removing
//!   the mean.
//! - [`single_traverse_smoothing`]: each traverse on its own, its closures at
//!   control on both ends spread linearly in time per coordinate; traverses
//!   that do not run control to control are not smoothable.

use crate::core::geodesy::metres_per_arcsec;
use crate::core::survey::ControlRole;
use crate::network::Network;
use nalgebra::{Matrix4, Vector4};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A point of a Helmert fit: local position (metres north and east of any
/// fixed origin) and published minus adjusted (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitPoint {
    /// Station id.
    pub station: String,
    /// Local north coordinate of the adjusted position, metres.
    pub north_m: f64,
    /// Local east coordinate of the adjusted position, metres.
    pub east_m: f64,
    /// Published minus adjusted, north, metres.
    pub d_north_m: f64,
    /// Published minus adjusted, east, metres.
    pub d_east_m: f64,
}

/// A residual after the Helmert fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitResidual {
    /// Station id.
    pub station: String,
    /// Published minus transformed adjusted, north, metres.
    pub d_north_m: f64,
    /// Published minus transformed adjusted, east, metres.
    pub d_east_m: f64,
}

/// The fitted 2D similarity transformation, adjusted to published:
/// `d = t + m p + alpha J p` in local north/east metres about the centroid of
/// the points, with the rotation positive from north towards east.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HelmertFit {
    /// Number of points.
    pub points: usize,
    /// Shift north at the centroid, metres.
    pub shift_north_m: f64,
    /// Shift east at the centroid, metres.
    pub shift_east_m: f64,
    /// Rotation, arcseconds, positive from north towards east.
    pub rotation_arcsec: f64,
    /// Scale difference, parts per million.
    pub scale_ppm: f64,
    /// Sigma of the north shift (a posteriori), metres.
    pub sigma_shift_north_m: f64,
    /// Sigma of the east shift, metres.
    pub sigma_shift_east_m: f64,
    /// Sigma of the rotation, arcseconds.
    pub sigma_rotation_arcsec: f64,
    /// Sigma of the scale, ppm.
    pub sigma_scale_ppm: f64,
    /// RMS of the north residuals after the fit, metres.
    pub rms_north_m: f64,
    /// RMS of the east residuals after the fit, metres.
    pub rms_east_m: f64,
    /// Residuals after the fit.
    pub residuals: Vec<FitResidual>,
}

/// Fits a 2D similarity transformation to at least three points (unit
/// weights; sigmas from the residuals, 2n - 4 degrees of freedom). `None`
/// with fewer than three points or a degenerate configuration.
///
/// ```
/// use isnet::analysis::diagnostics::{helmert_fit, FitPoint};
/// // Three points shifted by 1 m north and 2 m east, nothing else.
/// let p = |s: &str, n: f64, e: f64| FitPoint { station: s.into(), north_m: n, east_m: e, d_north_m: 1.0, d_east_m: 2.0 };
/// let fit = helmert_fit(&[p("a", 0.0, 0.0), p("b", 1000.0, 0.0), p("c", 0.0, 1000.0)]).unwrap();
/// assert!((fit.shift_north_m - 1.0).abs() < 1e-12 && (fit.shift_east_m - 2.0).abs() < 1e-12);
/// assert!(fit.scale_ppm.abs() < 1e-9 && fit.rotation_arcsec.abs() < 1e-6);
/// ```
pub fn helmert_fit(points: &[FitPoint]) -> Option<HelmertFit> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let cn = points.iter().map(|p| p.north_m).sum::<f64>() / n as f64;
    let ce = points.iter().map(|p| p.east_m).sum::<f64>() / n as f64;
    // Unknowns (t_n, t_e, m, alpha) with m and alpha scaled by 1e-6 (ppm and
    // micro-radians) so the normal matrix is well conditioned.
    let rows = |p: &FitPoint| {
        let (y, x) = ((p.north_m - cn) * 1e-6, (p.east_m - ce) * 1e-6);
        [
            (Vector4::new(1.0, 0.0, y, -x), p.d_north_m),
            (Vector4::new(0.0, 1.0, x, y), p.d_east_m),
        ]
    };
    let mut nm = Matrix4::zeros();
    let mut rhs = Vector4::zeros();
    for p in points {
        for (a, l) in rows(p) {
            nm += a * a.transpose();
            rhs += a * l;
        }
    }
    let inv = nm.try_inverse()?;
    let x = inv * rhs;
    let mut residuals = Vec::with_capacity(n);
    let mut vtv = 0.0;
    for p in points {
        let [(an, ln), (ae, le)] = rows(p);
        let (rn, re) = (ln - an.dot(&x), le - ae.dot(&x));
        vtv += rn * rn + re * re;
        residuals.push(FitResidual {
            station: p.station.clone(),
            d_north_m: rn,
            d_east_m: re,
        });
    }
    let dof = 2 * n - 4;
    let s2 = if dof > 0 { vtv / dof as f64 } else { 0.0 };
    let sigma = |k: usize| (s2 * inv[(k, k)]).max(0.0).sqrt();
    let rms = |f: fn(&FitResidual) -> f64| {
        (residuals.iter().map(|r| f(r).powi(2)).sum::<f64>() / n as f64).sqrt()
    };
    let arcsec_per_microrad = 1e-6 / crate::core::geodesy::RAD_PER_ARCSEC;
    Some(HelmertFit {
        points: n,
        shift_north_m: x[0],
        shift_east_m: x[1],
        rotation_arcsec: x[3] * arcsec_per_microrad,
        scale_ppm: x[2],
        sigma_shift_north_m: sigma(0),
        sigma_shift_east_m: sigma(1),
        sigma_rotation_arcsec: sigma(3) * arcsec_per_microrad,
        sigma_scale_ppm: sigma(2),
        rms_north_m: rms(|r| r.d_north_m),
        rms_east_m: rms(|r| r.d_east_m),
        residuals,
    })
}

/// Check points of a network as Helmert fit points, in local metres about
/// the first one: each given as its station and its published minus
/// adjusted north and east, metres (the check point view's fields).
pub fn check_fit_points<'a>(
    net: &Network,
    points: impl IntoIterator<Item = (&'a str, f64, f64)>,
) -> Vec<FitPoint> {
    let s = net.solution();
    let mut origin = None;
    points
        .into_iter()
        .filter_map(|(station, d_north_m, d_east_m)| {
            let i = s.params().station(station)?;
            let (lat, lon) = (s.value(i), s.value(i + 1));
            let (lat0, lon0) = *origin.get_or_insert((lat, lon));
            let (north, east) = metres_per_arcsec(lat0 / 3600.0);
            Some(FitPoint {
                station: station.into(),
                north_m: (lat - lat0) * north,
                east_m: (lon - lon0) * east,
                d_north_m,
                d_east_m,
            })
        })
        .collect()
}

/// One traverse smoothed on its own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SmoothedTraverse {
    /// Traverse id.
    pub id: String,
    /// Whether it runs from control to control.
    pub smoothable: bool,
    /// Why not, when it does not.
    pub reason: Option<String>,
    /// Closure (observed minus published) at the start, metres north.
    pub closure_start_north_m: Option<f64>,
    /// Closure at the start, metres east.
    pub closure_start_east_m: Option<f64>,
    /// Closure at the end, metres north.
    pub closure_end_north_m: Option<f64>,
    /// Closure at the end, metres east.
    pub closure_end_east_m: Option<f64>,
    /// Smoothed positions (station, lat, lon in degrees), in point order.
    pub points: Vec<(String, f64, f64)>,
}

/// Smooths each traverse on its own: the closures at constraint control on
/// its first and last points are spread linearly in time, per coordinate.
pub fn single_traverse_smoothing(net: &Network) -> Vec<SmoothedTraverse> {
    let control = |s: &str| {
        net.controls()
            .get(s)
            .filter(|c| c.role == ControlRole::Constraint)
    };
    net.traverses()
        .map(|t| {
            let (first, last) = (&t.points[0], &t.points[t.points.len() - 1]);
            let (Some(c0), Some(c1)) = (control(&first.station), control(&last.station)) else {
                let missing = if control(&first.station).is_none() {
                    &first.station
                } else {
                    &last.station
                };
                return SmoothedTraverse {
                    id: t.id.clone(),
                    smoothable: false,
                    reason: Some(format!(
                        "end point {missing} is not a constraint control point"
                    )),
                    closure_start_north_m: None,
                    closure_start_east_m: None,
                    closure_end_north_m: None,
                    closure_end_east_m: None,
                    points: Vec::new(),
                };
            };
            let (dlat0, dlon0) = (first.lat - c0.lat, first.lon - c0.lon);
            let (dlat1, dlon1) = (last.lat - c1.lat, last.lon - c1.lon);
            let span = last.elapsed_s;
            let points = t
                .points
                .iter()
                .map(|p| {
                    let f = p.elapsed_s / span;
                    (
                        p.station.clone(),
                        p.lat - (dlat0 + f * (dlat1 - dlat0)),
                        p.lon - (dlon0 + f * (dlon1 - dlon0)),
                    )
                })
                .collect();
            let (n0, e0) = metres_per_arcsec(first.lat);
            let (n1, e1) = metres_per_arcsec(last.lat);
            SmoothedTraverse {
                id: t.id.clone(),
                smoothable: true,
                reason: None,
                closure_start_north_m: Some(dlat0 * 3600.0 * n0),
                closure_start_east_m: Some(dlon0 * 3600.0 * e0),
                closure_end_north_m: Some(dlat1 * 3600.0 * n1),
                closure_end_east_m: Some(dlon1 * 3600.0 * e1),
                points,
            }
        })
        .collect()
}

/// Station positions of the single-traverse baseline: the mean of every
/// smoothed traverse's value for the station (lat, lon in degrees).
pub fn baseline_positions(smoothed: &[SmoothedTraverse]) -> BTreeMap<String, (f64, f64)> {
    let mut sums: BTreeMap<String, (f64, f64, usize)> = BTreeMap::new();
    for t in smoothed.iter().filter(|t| t.smoothable) {
        for (s, lat, lon) in &t.points {
            let e = sums.entry(s.clone()).or_insert((0.0, 0.0, 0));
            e.0 += lat;
            e.1 += lon;
            e.2 += 1;
        }
    }
    sums.into_iter()
        .map(|(s, (a, b, k))| (s, (a / k as f64, b / k as f64)))
        .collect()
}
