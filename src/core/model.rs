//! The stochastic model: a network's [`ModelConfig`] (origin sigmas,
//! drift rates, system parameter priors, the correlation time) and the
//! weights it gives an observation by its traverse's [`Direction`] and
//! [`Origin`] (DESIGN.md section 3).
//!
//! [`ModelConfig`] deserializes exactly the JSON of `shared/API.md`, with
//! unknown fields rejected, and validates to an [`AdjustmentError`] that
//! says what is wrong. What is observed (traverses, control points) is
//! [`crate::core::survey`]'s.

use crate::core::error::{AdjustmentError, Result};
use serde::{Deserialize, Serialize};

/// A priori sigma of the origin (initial point) of a traverse, by origin kind.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OriginSigma {
    /// Traverse starting on a control point (paper: 0.01").
    pub control: f64,
    /// Traverse starting on a field-smoothed point (paper: 0.02").
    pub smoothed: f64,
}

impl Default for OriginSigma {
    fn default() -> Self {
        Self {
            control: 0.01,
            smoothed: 0.02,
        }
    }
}

/// Error accumulation rate of the inertial coordinates, arcseconds per hour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriftRates {
    /// Along-track coordinate (latitude on a north-south run), paper: 0.15"/h.
    pub along: f64,
    /// Cross-track coordinate (longitude on a north-south run), paper: 0.30"/h.
    pub across: f64,
}

impl Default for DriftRates {
    fn default() -> Self {
        Self {
            along: 0.15,
            across: 0.30,
        }
    }
}

/// A priori sigmas of each traverse's five system parameters (observed as zero).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorSigma {
    /// Scale factors S_phi and S_lambda, dimensionless.
    pub scale: f64,
    /// Misalignments theta_n and theta_e, dimensionless.
    pub misalignment: f64,
    /// Schuler amplitude a, arcseconds (paper: 1.5e-6 rad = 0.30940").
    pub schuler_amplitude_arcsec: f64,
}

impl Default for PriorSigma {
    fn default() -> Self {
        Self {
            scale: 0.00015,
            misalignment: 0.00015,
            schuler_amplitude_arcsec: 0.30940,
        }
    }
}

/// The stochastic and functional model settings of one network.
///
/// Every field is optional on the wire; the defaults are the paper's values.
///
/// ```
/// let m: isnet::core::model::ModelConfig = serde_json::from_str(r#"{"schuler_period_minutes": 84.0}"#).unwrap();
/// assert_eq!(m.drift_arcsec_per_hour.across, 0.30);
/// assert!(m.validate().is_ok());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Sigma of a traverse's initial point, by origin kind.
    pub origin_sigma_arcsec: OriginSigma,
    /// Drift rates that make later points of a traverse weaker.
    pub drift_arcsec_per_hour: DriftRates,
    /// Priors of the system parameters, which keep the adjustment regular.
    pub prior_sigma: PriorSigma,
    /// Schuler period of the sine term, minutes.
    pub schuler_period_minutes: f64,
    /// Sigma of a control coordinate when its record gives none.
    pub control_sigma_arcsec: f64,
    /// Correlation in time of each traverse's observations (DESIGN.md
    /// section 8); off, the paper's diagonal weights. Left out of the JSON
    /// when off, so that the model of every network made before it reads
    /// and answers exactly as it did.
    #[serde(skip_serializing_if = "Correlation::is_off")]
    pub correlation: Correlation,
}

/// Longest accepted correlation time, minutes: about a week. Far beyond any
/// traverse, where the model is the paper's fully correlated drift.
pub const MAX_TAU_MINUTES: f64 = 1e4;

/// The correlated model's setting: `Sigma_ij = delta_ij sigma_o^2 +
/// omega^2 t_i t_j exp(-|t_i - t_j| / tau)` within each traverse and
/// component (DESIGN.md section 8).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Correlation {
    /// Correlation time tau, minutes; `None` (null or absent) for the
    /// diagonal model.
    pub tau_minutes: Option<f64>,
}

impl Correlation {
    /// Whether the diagonal model is in force.
    pub fn is_off(&self) -> bool {
        self.tau_minutes.is_none()
    }

    /// The correlation time in hours, the unit of `t` in section 8's
    /// covariance; `None` for the diagonal model.
    pub fn tau_hours(&self) -> Option<f64> {
        self.tau_minutes.map(|m| m / 60.0)
    }
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            origin_sigma_arcsec: OriginSigma::default(),
            drift_arcsec_per_hour: DriftRates::default(),
            prior_sigma: PriorSigma::default(),
            schuler_period_minutes: 84.4,
            control_sigma_arcsec: 0.01,
            correlation: Correlation::default(),
        }
    }
}

/// Accepted range of every sigma given in arcseconds: from 1 microarcsecond
/// (0.03 mm) to 1e4" (300 km). Outside it the squares lose all precision or
/// overflow, and no real survey comes near either end.
pub const SIGMA_ARCSEC_RANGE: (f64, f64) = (1e-6, 1e4);

fn in_range(field: &str, value: f64, (lo, hi): (f64, f64)) -> Result<()> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(AdjustmentError::InvalidModel {
            field: field.into(),
            reason: format!("must lie between {lo:e} and {hi:e}, got {value}"),
        })
    }
}

impl ModelConfig {
    /// Checks that every sigma and the Schuler period are positive and finite and
    /// that the drift rates are non-negative.
    pub fn validate(&self) -> Result<()> {
        let sigma = SIGMA_ARCSEC_RANGE;
        in_range(
            "origin_sigma_arcsec.control",
            self.origin_sigma_arcsec.control,
            sigma,
        )?;
        in_range(
            "origin_sigma_arcsec.smoothed",
            self.origin_sigma_arcsec.smoothed,
            sigma,
        )?;
        in_range(
            "drift_arcsec_per_hour.along",
            self.drift_arcsec_per_hour.along,
            (0.0, sigma.1),
        )?;
        in_range(
            "drift_arcsec_per_hour.across",
            self.drift_arcsec_per_hour.across,
            (0.0, sigma.1),
        )?;
        in_range("prior_sigma.scale", self.prior_sigma.scale, (1e-12, 1.0))?;
        in_range(
            "prior_sigma.misalignment",
            self.prior_sigma.misalignment,
            (1e-12, 1.0),
        )?;
        in_range(
            "prior_sigma.schuler_amplitude_arcsec",
            self.prior_sigma.schuler_amplitude_arcsec,
            sigma,
        )?;
        in_range(
            "schuler_period_minutes",
            self.schuler_period_minutes,
            (1.0, 1e5),
        )?;
        in_range("control_sigma_arcsec", self.control_sigma_arcsec, sigma)?;
        if let Some(tau) = self.correlation.tau_minutes
            && !(tau.is_finite() && tau > 0.0 && tau <= MAX_TAU_MINUTES)
        {
            // Zero or less is no correlation time (null is the diagonal
            // model); beyond a week is no traverse's.
            return Err(AdjustmentError::InvalidModel {
                field: "correlation.tau_minutes".into(),
                reason: format!("must be above 0 and at most {MAX_TAU_MINUTES}, got {tau}"),
            });
        }
        Ok(())
    }

    /// Schuler angular frequency omega_s, radians per second.
    pub fn schuler_omega_per_s(&self) -> f64 {
        2.0 * std::f64::consts::PI / (self.schuler_period_minutes * 60.0)
    }

    /// The two terms of DESIGN.md section 3's weights: the origin's sigma
    /// sigma_o (arcseconds) and the drift rates omega of latitude and
    /// longitude (arcseconds per hour) for a traverse of `direction`
    /// starting on an `origin`.
    pub fn error_terms(&self, direction: Direction, origin: Origin) -> (f64, [f64; 2]) {
        let sigma_o = match origin {
            Origin::Control => self.origin_sigma_arcsec.control,
            Origin::Smoothed => self.origin_sigma_arcsec.smoothed,
        };
        let along = self.drift_arcsec_per_hour.along;
        let across = self.drift_arcsec_per_hour.across;
        let omega = match direction {
            Direction::NS => [along, across],
            Direction::EW => [across, along],
        };
        (sigma_o, omega)
    }

    /// A priori sigmas (arcseconds) of the latitude and longitude observed
    /// `elapsed_s` seconds after the start of a traverse:
    /// sigma^2 = sigma_o^2 + (omega * t_hours)^2 per component.
    ///
    /// ```
    /// use isnet::core::model::{ModelConfig, Direction, Origin};
    /// let m = ModelConfig::default();
    /// let (lat, lon) = m.observation_sigmas(Direction::NS, Origin::Control, 3600.0);
    /// assert!((lat - (0.01f64.powi(2) + 0.15f64.powi(2)).sqrt()).abs() < 1e-15);
    /// assert!((lon - (0.01f64.powi(2) + 0.30f64.powi(2)).sqrt()).abs() < 1e-15);
    /// ```
    pub fn observation_sigmas(
        &self,
        direction: Direction,
        origin: Origin,
        elapsed_s: f64,
    ) -> (f64, f64) {
        let (sigma_o, [omega_lat, omega_lon]) = self.error_terms(direction, origin);
        let hours = elapsed_s / 3600.0;
        (
            (sigma_o * sigma_o + (omega_lat * hours).powi(2)).sqrt(),
            (sigma_o * sigma_o + (omega_lon * hours).powi(2)).sqrt(),
        )
    }
}

/// Principal heading of a traverse, which decides its along- and cross-track drift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Direction {
    /// North-south (or south-north) run: latitude is along-track.
    NS,
    /// East-west (or west-east) run: longitude is along-track.
    EW,
}

/// What the initial station of a traverse is, which decides its origin sigma.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// The traverse starts on a control point.
    Control,
    /// The traverse starts on a point smoothed in the field.
    Smoothed,
}
