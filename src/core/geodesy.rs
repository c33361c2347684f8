//! Small fixed-size geometry on the GRS80 ellipsoid.
//!
//! Converts angular quantities of the adjustment (arcseconds of latitude and
//! longitude) into north and east metres at a station, and turns a station's
//! 2x2 covariance into its error ellipse. nalgebra's fixed-size types are the
//! right tool here; the big matrices live in [`crate::core::dense`] and [`crate::core::blocked`].

use nalgebra::{Matrix2, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// GRS80 semi-major axis, metres.
pub const GRS80_A: f64 = 6_378_137.0;
/// GRS80 first eccentricity squared (from f = 1/298.257222101).
pub const GRS80_E2: f64 = 0.006_694_380_022_90;
/// Radians per arcsecond.
pub const RAD_PER_ARCSEC: f64 = std::f64::consts::PI / 648_000.0;
/// Probability content of the standard (1-sigma) error ellipse in two dimensions,
/// 1 - exp(-1/2).
pub const STANDARD_ELLIPSE_CONFIDENCE: f64 = 0.393_469_340_287_366_6;
/// Scale from the standard ellipse to the 95 % ellipse: sqrt of the 0.95 quantile
/// of chi-square with 2 degrees of freedom, sqrt(-2 ln 0.05).
pub const ELLIPSE_95_SCALE: f64 = 2.447_746_830_680_816;

/// Meridian radius of curvature M and prime-vertical radius N at a latitude.
///
/// ```
/// let (m, n) = isnet::core::geodesy::radii_of_curvature(0.0);
/// assert!((n - 6_378_137.0).abs() < 1e-6);
/// assert!((m - 6_335_439.327).abs() < 1e-3);
/// ```
pub fn radii_of_curvature(lat_deg: f64) -> (f64, f64) {
    let s = lat_deg.to_radians().sin();
    let w2 = 1.0 - GRS80_E2 * s * s;
    let n = GRS80_A / w2.sqrt();
    let m = GRS80_A * (1.0 - GRS80_E2) / (w2 * w2.sqrt());
    (m, n)
}

/// Metres per arcsecond of latitude (north) and of longitude (east) at a latitude.
///
/// ```
/// let (north, east) = isnet::core::geodesy::metres_per_arcsec(49.5);
/// assert!((north - 30.89).abs() < 0.01);
/// assert!((east - 20.12).abs() < 0.01);
/// ```
pub fn metres_per_arcsec(lat_deg: f64) -> (f64, f64) {
    let (m, n) = radii_of_curvature(lat_deg);
    (
        m * RAD_PER_ARCSEC,
        n * lat_deg.to_radians().cos() * RAD_PER_ARCSEC,
    )
}

/// Standard error ellipse of a horizontal position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErrorEllipse {
    /// Semi-major axis of the standard (1-sigma) ellipse, metres.
    pub semi_major_m: f64,
    /// Semi-minor axis of the standard ellipse, metres.
    pub semi_minor_m: f64,
    /// Azimuth of the major axis, degrees clockwise from north, in [0, 180).
    pub azimuth_deg: f64,
    /// Probability that the true position lies inside the standard ellipse.
    pub confidence: f64,
    /// Semi-major axis scaled to 95 % confidence, metres.
    pub semi_major_95_m: f64,
    /// Semi-minor axis scaled to 95 % confidence, metres.
    pub semi_minor_95_m: f64,
}

impl ErrorEllipse {
    /// Ellipse of a north/east covariance in square metres:
    /// `var_n`, `var_e` and the covariance `cov_ne`.
    ///
    /// ```
    /// use isnet::core::geodesy::ErrorEllipse;
    /// // Variance 4 m^2 north, 1 m^2 east, uncorrelated: major axis north.
    /// let e = ErrorEllipse::from_covariance(4.0, 1.0, 0.0);
    /// assert!((e.semi_major_m - 2.0).abs() < 1e-12);
    /// assert!((e.semi_minor_m - 1.0).abs() < 1e-12);
    /// assert!(e.azimuth_deg.abs() < 1e-9);
    /// ```
    pub fn from_covariance(var_n: f64, var_e: f64, cov_ne: f64) -> Self {
        let m = Matrix2::new(var_n, cov_ne, cov_ne, var_e);
        let eig = SymmetricEigen::new(m);
        let (imax, imin) = if eig.eigenvalues[0] >= eig.eigenvalues[1] {
            (0, 1)
        } else {
            (1, 0)
        };
        let major = eig.eigenvalues[imax].max(0.0).sqrt();
        let minor = eig.eigenvalues[imin].max(0.0).sqrt();
        let v = eig.eigenvectors.column(imax);
        // Component 0 is north, 1 is east; azimuth is measured from north to east.
        let mut azimuth = v[1].atan2(v[0]).to_degrees();
        if azimuth < 0.0 {
            azimuth += 180.0;
        }
        if azimuth >= 180.0 {
            azimuth -= 180.0;
        }
        Self {
            semi_major_m: major,
            semi_minor_m: minor,
            azimuth_deg: azimuth,
            confidence: STANDARD_ELLIPSE_CONFIDENCE,
            semi_major_95_m: major * ELLIPSE_95_SCALE,
            semi_minor_95_m: minor * ELLIPSE_95_SCALE,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_axes_are_eigenvalues_and_azimuth_follows_correlation() {
        // Positive correlation tilts the major axis into the north-east quadrant.
        let e = ErrorEllipse::from_covariance(2.0, 2.0, 1.0);
        // Eigenvalues of [[2,1],[1,2]] are 3 and 1, eigenvector of 3 is (1,1): 45 deg.
        assert!((e.semi_major_m.powi(2) - 3.0).abs() < 1e-12);
        assert!((e.semi_minor_m.powi(2) - 1.0).abs() < 1e-12);
        assert!((e.azimuth_deg - 45.0).abs() < 1e-9);
        let w = ErrorEllipse::from_covariance(2.0, 2.0, -1.0);
        assert!((w.azimuth_deg - 135.0).abs() < 1e-9);
    }

    #[test]
    fn ellipse_95_scale_is_chi_square_quantile() {
        // P(chi2_2 <= k^2) = 1 - exp(-k^2/2) must be 0.95.
        let p = 1.0 - (-ELLIPSE_95_SCALE.powi(2) / 2.0).exp();
        assert!((p - 0.95).abs() < 1e-12);
        assert!((1.0 - (-0.5f64).exp() - STANDARD_ELLIPSE_CONFIDENCE).abs() < 1e-15);
    }
}
