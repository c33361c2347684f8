//! The offline data set format and the whole-network adjustment of
//! `isnet adjust`.
//!
//! A data set is `{"network", "config": {"model"}, "control": [...],
//! "traverses": [...]}` (API.md "Offline"); control records carry their
//! station id beside the control body.

use crate::analysis::views::{self, CheckPoints, Quality, StationView, TraverseView};
use crate::core::error::AdjustmentError;
use crate::core::{
    model::ModelConfig,
    survey::{ControlInput, ControlRole, TraverseInput},
};
use crate::network::{Network, SolveReport};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use thiserror::Error;

/// The network settings of a data set.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetConfig {
    /// Model configuration (paper defaults where absent).
    pub model: ModelConfig,
}

/// A control record of a data set: its station and the control body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlRecord {
    /// Station id.
    pub station: String,
    /// Published latitude, degrees.
    pub lat: f64,
    /// Published longitude, degrees.
    pub lon: f64,
    /// Sigma of both coordinates, arcseconds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_arcsec: Option<f64>,
    /// Sigma of latitude, arcseconds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_lat_arcsec: Option<f64>,
    /// Sigma of longitude, arcseconds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_lon_arcsec: Option<f64>,
    /// Constraint or check.
    pub role: ControlRole,
}

impl ControlRecord {
    /// The control body without the station.
    pub fn body(&self) -> ControlInput {
        ControlInput {
            lat: self.lat,
            lon: self.lon,
            sigma_arcsec: self.sigma_arcsec,
            sigma_lat_arcsec: self.sigma_lat_arcsec,
            sigma_lon_arcsec: self.sigma_lon_arcsec,
            role: self.role,
        }
    }
}

/// A whole survey: model, control and traverses in order of arrival.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dataset {
    /// Network name.
    pub network: String,
    /// Network settings.
    #[serde(default)]
    pub config: DatasetConfig,
    /// Control records.
    #[serde(default)]
    pub control: Vec<ControlRecord>,
    /// Traverses in order of arrival.
    pub traverses: Vec<TraverseInput>,
}

/// Why a data set could not be adjusted.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// The file is not valid JSON of the data set shape.
    #[error("malformed data set: {0}")]
    Json(#[from] serde_json::Error),
    /// The data set is well-formed but cannot be adjusted.
    #[error(transparent)]
    Adjustment(#[from] AdjustmentError),
}

/// The output of `isnet adjust`, in the shapes of API.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adjusted {
    /// Every station.
    pub stations: Vec<StationView>,
    /// Every traverse with parameters and residuals.
    pub traverses: Vec<TraverseView>,
    /// Quality summary.
    pub quality: Quality,
    /// Check-point table.
    pub checkpoints: CheckPoints,
}

impl Dataset {
    /// Parses a data set from JSON text.
    pub fn from_json(text: &str) -> Result<Self, DatasetError> {
        Ok(serde_json::from_str(text)?)
    }

    /// Builds the network sequentially: control first, then the traverses in
    /// order. `progress(done, total)` is called after each traverse.
    pub fn to_network(&self, progress: impl FnMut(usize, usize)) -> Result<Network, DatasetError> {
        self.to_network_with(crate::core::solution::Engine::Auto, progress)
    }

    /// [`Dataset::to_network`] with the engine given.
    pub fn to_network_with(
        &self,
        engine: crate::core::solution::Engine,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<Network, DatasetError> {
        let mut net = Network::with_engine(&self.network, self.config.model, engine)?;
        let mut seen = HashSet::new();
        for c in &self.control {
            if !seen.insert(c.station.as_str()) {
                return Err(AdjustmentError::DuplicateControl(c.station.clone()).into());
            }
            let body = c.body();
            body.check_sigmas(&c.station)?;
            net.put_control(&c.station, &body)?;
        }
        let total = self.traverses.len();
        for (k, t) in self.traverses.iter().enumerate() {
            net.add_traverse(t)?;
            progress(k + 1, total);
        }
        Ok(net)
    }
}

/// The views of a network as `isnet adjust` prints them.
pub fn adjusted(net: &Network) -> Adjusted {
    Adjusted {
        stations: views::stations(net),
        traverses: net
            .traverses()
            .filter_map(|t| views::traverse(net, &t.id))
            .collect(),
        quality: views::quality(net),
        checkpoints: views::checkpoints(net),
    }
}

/// Adjusts a data set: sequential ingestion, then the converged batch re-solve.
pub fn adjust(
    dataset: &Dataset,
    progress: impl FnMut(usize, usize),
) -> Result<(Network, SolveReport), DatasetError> {
    let mut net = dataset.to_network(progress)?;
    let report = net.solve()?;
    Ok((net, report))
}
