//! The unknowns of the adjustment and their names.
//!
//! Stations carry two parameters (latitude and longitude, adjacent indices),
//! traverses five (adjacent, in [`SystemParameter::ALL`] order). Inside the
//! engine, coordinates are arcseconds, scale factors and misalignments are
//! parts per million and the Schuler amplitude is arcseconds: units in which
//! the normal matrices stay well conditioned. On the wire (API.md "model
//! units") scale factors and misalignments are dimensionless.

mod codec;

use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Arc;

/// Internal units of a scale factor or misalignment per dimensionless unit.
pub const PPM: f64 = 1e6;

/// One of the five system parameters of a traverse (paper section 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SystemParameter {
    /// Latitude scale factor S_phi.
    ScaleLat,
    /// Longitude scale factor S_lambda.
    ScaleLon,
    /// Misalignment theta_n (latitude error per longitude travelled).
    MisalignmentN,
    /// Misalignment theta_e (longitude error per latitude travelled).
    MisalignmentE,
    /// Amplitude a of the Schuler-period sine in longitude.
    SchulerAmplitude,
}

impl SystemParameter {
    /// The five in their storage order.
    pub const ALL: [SystemParameter; 5] = [
        SystemParameter::ScaleLat,
        SystemParameter::ScaleLon,
        SystemParameter::MisalignmentN,
        SystemParameter::MisalignmentE,
        SystemParameter::SchulerAmplitude,
    ];

    /// Offset from the traverse's first parameter index.
    pub fn offset(self) -> usize {
        self as usize
    }

    /// Wire name of the parameter.
    pub fn name(self) -> &'static str {
        match self {
            SystemParameter::ScaleLat => "scale_lat",
            SystemParameter::ScaleLon => "scale_lon",
            SystemParameter::MisalignmentN => "misalignment_n",
            SystemParameter::MisalignmentE => "misalignment_e",
            SystemParameter::SchulerAmplitude => "schuler_amplitude",
        }
    }

    /// Parses a wire name.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == s)
    }

    /// Internal units per model unit (ppm for the dimensionless ones).
    pub fn internal_per_model_unit(self) -> f64 {
        match self {
            SystemParameter::SchulerAmplitude => 1.0,
            _ => PPM,
        }
    }

    /// Name of the model unit.
    pub fn model_unit(self) -> &'static str {
        match self {
            SystemParameter::SchulerAmplitude => "arcsec",
            _ => "1",
        }
    }
}

/// Coordinate component of a station.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Component {
    /// Latitude.
    Lat,
    /// Longitude.
    Lon,
}

impl Component {
    /// Wire name.
    pub fn name(self) -> &'static str {
        match self {
            Component::Lat => "lat",
            Component::Lon => "lon",
        }
    }
}

/// What a parameter is, in the survey's terms.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum ParamKey {
    /// A coordinate of a station.
    Station(Arc<str>, Component),
    /// A system parameter of a traverse.
    System(Arc<str>, SystemParameter),
}

impl ParamKey {
    /// The wire name, `station/<id>/lat` or `traverse/<id>/<parameter>`.
    pub fn name(&self) -> String {
        match self {
            ParamKey::Station(id, c) => format!("station/{id}/{}", c.name()),
            ParamKey::System(id, p) => format!("traverse/{id}/{}", p.name()),
        }
    }

    /// Parses a wire name.
    ///
    /// ```
    /// use isnet::core::params::{ParamKey, Component};
    /// let k = ParamKey::parse("station/25411/lon").unwrap();
    /// assert_eq!(k, ParamKey::Station("25411".into(), Component::Lon));
    /// assert_eq!(k.name(), "station/25411/lon");
    /// assert!(ParamKey::parse("traverse/R03-D/tilt").is_none());
    /// ```
    pub fn parse(s: &str) -> Option<Self> {
        let mut parts = s.splitn(3, '/');
        let (kind, id, what) = (parts.next()?, parts.next()?, parts.next()?);
        if id.is_empty() || what.contains('/') {
            return None;
        }
        match kind {
            "station" => match what {
                "lat" => Some(ParamKey::Station(id.into(), Component::Lat)),
                "lon" => Some(ParamKey::Station(id.into(), Component::Lon)),
                _ => None,
            },
            "traverse" => SystemParameter::from_name(what).map(|p| ParamKey::System(id.into(), p)),
            _ => None,
        }
    }

    /// Internal units per model unit.
    pub fn internal_per_model_unit(&self) -> f64 {
        match self {
            ParamKey::Station(..) => 1.0,
            ParamKey::System(_, p) => p.internal_per_model_unit(),
        }
    }

    /// Name of the model unit.
    pub fn model_unit(&self) -> &'static str {
        match self {
            ParamKey::Station(..) => "arcsec",
            ParamKey::System(_, p) => p.model_unit(),
        }
    }
}

/// Id to index. Every observation row looks its stations up here (each
/// relinearization step and quality summary builds every row), so the map
/// hashes with foldhash, where SipHash was 5.9 % of a whole 100,000
/// parameter ingest's profile. foldhash is seeded per map: the minimal
/// flooding resistance that ids from authenticated crews need.
pub(crate) type IdMap = HashMap<Arc<str>, usize, foldhash::fast::RandomState>;

/// The parameters of a solution in index order, with their fixed approximate
/// values X0 (internal units; station coordinates as absolute arcseconds).
#[derive(Debug, Clone, Default)]
pub struct ParameterSet {
    /// X0 per index.
    x0: Vec<f64>,
    /// Owner of each index, for naming.
    keys: Vec<ParamKey>,
    /// Station id to the index of its latitude (longitude follows).
    stations: IdMap,
    /// Traverse id to the index of its first system parameter.
    traverses: IdMap,
    /// Station ids in order of entry.
    station_order: Vec<Arc<str>>,
    /// Traverse ids in order of entry.
    traverse_order: Vec<Arc<str>>,
}

impl ParameterSet {
    /// Number of parameters u.
    pub fn len(&self) -> usize {
        self.x0.len()
    }

    /// Whether there are no parameters yet.
    pub fn is_empty(&self) -> bool {
        self.x0.is_empty()
    }

    /// Approximate value X0 of index `i`.
    pub fn x0(&self, i: usize) -> f64 {
        self.x0[i]
    }

    /// What index `i` is.
    pub fn key(&self, i: usize) -> &ParamKey {
        &self.keys[i]
    }

    /// Index of a named parameter.
    pub fn index(&self, key: &ParamKey) -> Option<usize> {
        match key {
            ParamKey::Station(id, c) => self.station(id).map(|i| match c {
                Component::Lat => i,
                Component::Lon => i + 1,
            }),
            ParamKey::System(id, p) => self.traverse(id).map(|i| i + p.offset()),
        }
    }

    /// Index of a station's latitude (its longitude is the next index).
    pub fn station(&self, id: &str) -> Option<usize> {
        self.stations.get(id).copied()
    }

    /// Index of a traverse's first system parameter.
    pub fn traverse(&self, id: &str) -> Option<usize> {
        self.traverses.get(id).copied()
    }

    /// Station ids in order of entry.
    pub fn stations(&self) -> &[Arc<str>] {
        &self.station_order
    }

    /// Traverse ids in order of entry.
    pub fn traverses(&self) -> &[Arc<str>] {
        &self.traverse_order
    }

    /// Adds a station at approximate coordinates (decimal degrees); returns the
    /// index of its latitude.
    pub fn push_station(&mut self, id: &str, lat_deg: f64, lon_deg: f64) -> usize {
        self.push_station_at(id, lat_deg * 3600.0, lon_deg * 3600.0)
    }

    /// Adds a traverse's five system parameters at zero; returns the first index.
    pub fn push_traverse(&mut self, id: &str) -> usize {
        let i = self.x0.len();
        let id: Arc<str> = id.into();
        for p in SystemParameter::ALL {
            self.x0.push(0.0);
            self.keys.push(ParamKey::System(id.clone(), p));
        }
        self.traverses.insert(id.clone(), i);
        self.traverse_order.push(id);
        i
    }
}

impl ParameterSet {
    /// Moves the approximate value of a parameter that has no estimate yet.
    pub(crate) fn set_x0(&mut self, i: usize, value: f64) {
        self.x0[i] = value;
    }

    /// Adds a station at approximate coordinates given in arcseconds (as the
    /// junction set of a blocked solution copies a station's X0).
    pub(crate) fn push_station_at(&mut self, id: &str, lat: f64, lon: f64) -> usize {
        let i = self.x0.len();
        self.x0.push(lat);
        self.x0.push(lon);
        let id: Arc<str> = id.into();
        self.keys
            .push(ParamKey::Station(id.clone(), Component::Lat));
        self.keys
            .push(ParamKey::Station(id.clone(), Component::Lon));
        self.stations.insert(id.clone(), i);
        self.station_order.push(id);
        i
    }

    /// Keeps, of the parameters from index `start` on, those with `keep` set
    /// (one flag each, whole stations and traverses only), in their order.
    pub(crate) fn retain_tail(&mut self, start: usize, keep: &[bool]) {
        let keys = self.keys.split_off(start);
        let x0 = self.x0.split_off(start);
        self.stations.retain(|_, &mut i| i < start);
        self.traverses.retain(|_, &mut i| i < start);
        for ((key, x0), &k) in keys.into_iter().zip(x0).zip(keep) {
            if !k {
                continue;
            }
            let i = self.x0.len();
            match &key {
                ParamKey::Station(id, Component::Lat) => {
                    self.stations.insert(id.clone(), i);
                }
                ParamKey::System(id, SystemParameter::ScaleLat) => {
                    self.traverses.insert(id.clone(), i);
                }
                _ => {}
            }
            self.keys.push(key);
            self.x0.push(x0);
        }
        let stations = &self.stations;
        self.station_order.retain(|s| stations.contains_key(s));
        let traverses = &self.traverses;
        self.traverse_order.retain(|t| traverses.contains_key(t));
    }

    /// Drops every parameter from index `n` on; `n` must fall between entries.
    pub(crate) fn truncate(&mut self, n: usize) {
        self.x0.truncate(n);
        self.keys.truncate(n);
        self.stations.retain(|_, &mut i| i < n);
        self.traverses.retain(|_, &mut i| i < n);
        while self
            .station_order
            .last()
            .is_some_and(|s| !self.stations.contains_key(s))
        {
            self.station_order.pop();
        }
        while self
            .traverse_order
            .last()
            .is_some_and(|t| !self.traverses.contains_key(t))
        {
            self.traverse_order.pop();
        }
    }
}
