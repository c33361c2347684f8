//! Observation equations of the paper (section 2), linearized.
//!
//! For traverse k with initial station s and each point j:
//!
//! ```text
//! lat_obs(j) = phi_j    + S_phi    (phi_j - phi_s)    + theta_n (lambda_j - lambda_s)
//! lon_obs(j) = lambda_j + S_lambda (lambda_j - lambda_s) + theta_e (phi_j - phi_s)
//!                       + a sin(omega_s (t_j - t_s))
//! ```
//!
//! Rows are built at the current estimate X* with the misclosure
//! `e = f(X*) - L_b`, so that the residual of a correction d is `v = e + A d`.
//! Each row is sparse (at most seven coefficients) and carries its a priori
//! sigma; whitening is left to the solver.

use crate::core::linearization::TraverseIndices;
use crate::core::params::{Component, PPM, ParameterSet, SystemParameter};
use crate::core::{
    model::ModelConfig,
    survey::{ControlPoint, PointTerms, Traverse},
};
use smallvec::{SmallVec, smallvec};
use std::sync::Arc;

/// A row's sparse design coefficients: (parameter index, partial
/// derivative). A traverse row has at most seven, kept inline so that
/// building every row of a network (each relinearization step and quality
/// summary does) allocates once per item, not twice per point; a whitened
/// correlated row, which ties its traverse's stations, spills to the heap.
pub type Coefficients = SmallVec<[(usize, f64); 7]>;

/// One linearized observation.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationRow {
    /// Index of the point in its traverse (or 0 for a prior observation).
    pub point: usize,
    /// Which coordinate the row observes.
    pub component: Component,
    /// Sparse design row: (parameter index, partial derivative), indices unique.
    pub coefficients: Coefficients,
    /// Misclosure f(X*) - L_b in the observation's unit (arcseconds or ppm).
    pub misclosure: f64,
    /// A priori sigma of the observation, same unit.
    pub sigma: f64,
}

/// The parameters `rows` touch, ascending, each once.
pub fn touched_parameters<'a>(rows: impl IntoIterator<Item = &'a ObservationRow>) -> Vec<usize> {
    let mut touched: Vec<usize> = rows
        .into_iter()
        .flat_map(|r| r.coefficients.iter().map(|&(i, _)| i))
        .collect();
    touched.sort_unstable();
    touched.dedup();
    touched
}

/// Builds the 2 rows per point of `traverse`, at the values `value(i)` of the
/// parameters (internal units, absolute). Every station of the traverse and its
/// system parameters must already be in `params`.
///
/// ```
/// use isnet::core::{model::ModelConfig, survey::{Traverse, TraverseInput}};
/// use isnet::core::params::ParameterSet;
/// use isnet::core::observation::traverse_rows;
/// let input: TraverseInput = serde_json::from_str(r#"{"id": "T", "points": [
///   {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
///   {"station": "B", "time": "1980-06-10T15:00:00Z", "lat": 49.1, "lon": -98.0}]}"#).unwrap();
/// let t = Traverse::from_input(&input, |_| true).unwrap();
/// let mut params = ParameterSet::default();
/// params.push_traverse("T");
/// params.push_station("A", 49.0, -98.0);
/// params.push_station("B", 49.1, -98.0);
/// let rows = traverse_rows(&ModelConfig::default(), &t, &params, |i| params.x0(i));
/// assert_eq!(rows.len(), 4);
/// // At X0 = observed values and zero system parameters the misclosures vanish.
/// assert!(rows.iter().all(|r| r.misclosure.abs() < 1e-9));
/// // The latitude row of B depends on S_phi through phi_B - phi_A = 360".
/// let d_scale = rows[2].coefficients.iter().find(|(i, _)| *i == 0).unwrap().1;
/// assert!((d_scale - 360.0e-6).abs() < 1e-9);
/// ```
pub fn traverse_rows(
    model: &ModelConfig,
    traverse: &Traverse,
    params: &ParameterSet,
    value: impl Fn(usize) -> f64,
) -> Vec<ObservationRow> {
    TraverseEquations::new(model, traverse, params).rows(value)
}

impl TraverseEquations<'_> {
    /// The rows [`traverse_rows`] builds, at `value`.
    pub(crate) fn rows(&self, value: impl Fn(usize) -> f64) -> Vec<ObservationRow> {
        let mut rows = Vec::with_capacity(2 * self.traverse.points.len());
        self.each_point(value, |j, point| {
            let terms = [point.lat.as_slice(), point.lon.as_slice()];
            for (c, component) in [Component::Lat, Component::Lon].into_iter().enumerate() {
                rows.push(ObservationRow {
                    point: j,
                    component,
                    coefficients: Coefficients::from_slice(terms[c]),
                    misclosure: point.misclosure[c],
                    sigma: self.terms.sigmas[j][c],
                });
            }
        });
        rows
    }
}

/// A traverse's observation equations with everything that does not
/// depend on the estimate looked up once: the parameter indices of its
/// system parameters and of each point's station, each point's sigmas and
/// Schuler sine. [`traverse_rows`] builds its rows from these, and a
/// relinearization evaluates them at each step without building rows.
pub(crate) struct TraverseEquations<'a> {
    /// The traverse.
    traverse: &'a Traverse,
    /// Index of its first system parameter.
    sys: usize,
    /// Latitude index of each point's station.
    stations: Arc<[usize]>,
    /// Each point's a priori sigmas and Schuler sine, kept with the
    /// traverse.
    pub(crate) terms: Arc<PointTerms>,
}

/// `traverse`'s point terms under `model`, from its cache when they were
/// computed for the same model terms.
fn point_terms(model: &ModelConfig, traverse: &Traverse) -> Arc<PointTerms> {
    let (sigma_o, omega) = model.error_terms(traverse.direction, traverse.origin);
    let schuler = model.schuler_omega_per_s();
    let key = [
        sigma_o.to_bits(),
        omega[0].to_bits(),
        omega[1].to_bits(),
        schuler.to_bits(),
    ];
    if let Some(terms) = traverse.point_terms.get(&key) {
        return terms;
    }
    let terms = Arc::new(PointTerms {
        sigmas: traverse
            .points
            .iter()
            .map(|p| {
                let (lat, lon) =
                    model.observation_sigmas(traverse.direction, traverse.origin, p.elapsed_s);
                [lat, lon]
            })
            .collect(),
        sines: traverse
            .points
            .iter()
            .map(|p| (schuler * p.elapsed_s).sin())
            .collect(),
    });
    traverse.point_terms.keep(key, Arc::clone(&terms));
    terms
}

/// The two observation equations of one point at an estimate: the terms
/// of its latitude and longitude rows and their misclosures.
pub(crate) struct PointEquations {
    /// Latitude row terms.
    pub(crate) lat: Terms<6>,
    /// Longitude row terms.
    pub(crate) lon: Terms<7>,
    /// Misclosures f(X*) - L_b of the latitude and longitude rows,
    /// arcseconds.
    pub(crate) misclosure: [f64; 2],
}

/// At most `N` terms (parameter index, partial derivative) of one row, in
/// the order of its equation, each index once: a term whose index is
/// already there (the point's station is the traverse's origin, as at the
/// first point) is added to that one, so that a row's coefficients name
/// each index once.
pub(crate) struct Terms<const N: usize> {
    /// The terms, the first `len` in use.
    terms: [(usize, f64); N],
    /// How many are in use.
    len: usize,
}

impl<const N: usize> Terms<N> {
    /// The terms of `equation`, merged where `repeats` says an index may
    /// repeat (where it cannot, merging would find nothing to add to).
    fn merged(equation: [(usize, f64); N], repeats: bool) -> Self {
        if !repeats {
            return Self {
                terms: equation,
                len: N,
            };
        }
        let mut out = Self {
            terms: [(0, 0.0); N],
            len: 0,
        };
        for (index, value) in equation {
            if let Some(entry) = out.terms[..out.len].iter_mut().find(|(i, _)| *i == index) {
                entry.1 += value;
            } else {
                out.terms[out.len] = (index, value);
                out.len += 1;
            }
        }
        out
    }

    /// The terms in use.
    pub(crate) fn as_slice(&self) -> &[(usize, f64)] {
        &self.terms[..self.len]
    }
}

impl<'a> TraverseEquations<'a> {
    /// The equations of `traverse`, whose stations and system parameters
    /// must be in `params`.
    pub(crate) fn new(model: &ModelConfig, traverse: &'a Traverse, params: &ParameterSet) -> Self {
        let indices = TraverseIndices::look_up(traverse, params)
            .expect("traverse parameters are in the parameter set");
        Self::at(model, traverse, &indices)
    }

    /// The equations of `traverse` whose parameters are at `indices`
    /// (looked up already, as a solution keeps them with the traverse's
    /// linearization point).
    pub(crate) fn at(
        model: &ModelConfig,
        traverse: &'a Traverse,
        indices: &TraverseIndices,
    ) -> Self {
        Self {
            traverse,
            sys: indices.system,
            stations: Arc::clone(&indices.stations),
            terms: point_terms(model, traverse),
        }
    }

    /// The traverse.
    pub(crate) fn traverse(&self) -> &'a Traverse {
        self.traverse
    }

    /// The traverse's five system prior rows at `value`
    /// ([`system_prior_rows`]), from the index looked up once.
    pub(crate) fn prior_rows(
        &self,
        model: &ModelConfig,
        value: impl Fn(usize) -> f64,
    ) -> Vec<ObservationRow> {
        system_prior_rows(model, self.sys, value)
    }

    /// Calls `f(j, equations)` for each point j in order, at the values
    /// `value(i)` of the parameters (internal units, absolute).
    pub(crate) fn each_point(
        &self,
        value: impl Fn(usize) -> f64,
        mut f: impl FnMut(usize, PointEquations),
    ) {
        let sys = self.sys;
        let i_scale_lat = sys + SystemParameter::ScaleLat.offset();
        let i_scale_lon = sys + SystemParameter::ScaleLon.offset();
        let i_mis_n = sys + SystemParameter::MisalignmentN.offset();
        let i_mis_e = sys + SystemParameter::MisalignmentE.offset();
        let i_schuler = sys + SystemParameter::SchulerAmplitude.offset();
        let s_lat = value(i_scale_lat) / PPM;
        let s_lon = value(i_scale_lon) / PPM;
        let th_n = value(i_mis_n) / PPM;
        let th_e = value(i_mis_e) / PPM;
        let a = value(i_schuler);
        let s = self.stations[0];
        let (phi_s, lam_s) = (value(s), value(s + 1));
        for (j, (p, &i)) in self
            .traverse
            .points
            .iter()
            .zip(self.stations.iter())
            .enumerate()
        {
            let (phi, lam) = (value(i), value(i + 1));
            let (dphi, dlam) = (phi - phi_s, lam - lam_s);
            let sine = self.terms.sines[j];
            // An index repeats only where the point's station is the
            // origin: the other indices are other parameters.
            let repeats = i == s;
            f(
                j,
                PointEquations {
                    lat: Terms::merged(
                        [
                            (i, 1.0 + s_lat),
                            (s, -s_lat),
                            (i + 1, th_n),
                            (s + 1, -th_n),
                            (i_scale_lat, dphi / PPM),
                            (i_mis_n, dlam / PPM),
                        ],
                        repeats,
                    ),
                    lon: Terms::merged(
                        [
                            (i + 1, 1.0 + s_lon),
                            (s + 1, -s_lon),
                            (i, th_e),
                            (s, -th_e),
                            (i_scale_lon, dlam / PPM),
                            (i_mis_e, dphi / PPM),
                            (i_schuler, sine),
                        ],
                        repeats,
                    ),
                    misclosure: [
                        (phi - p.lat * 3600.0) + s_lat * dphi + th_n * dlam,
                        (lam - p.lon * 3600.0) + s_lon * dlam + th_e * dphi + a * sine,
                    ],
                },
            );
        }
    }
}

/// The five prior observations of a traverse's system parameters (observed as 0).
pub fn system_prior_rows(
    model: &ModelConfig,
    first: usize,
    value: impl Fn(usize) -> f64,
) -> Vec<ObservationRow> {
    SystemParameter::ALL
        .iter()
        .map(|&p| {
            let i = first + p.offset();
            ObservationRow {
                point: 0,
                component: Component::Lat,
                coefficients: smallvec![(i, 1.0)],
                misclosure: value(i),
                sigma: system_prior_sigma(model, p),
            }
        })
        .collect()
}

/// A priori sigma of a system parameter, internal units.
pub fn system_prior_sigma(model: &ModelConfig, p: SystemParameter) -> f64 {
    match p {
        SystemParameter::ScaleLat | SystemParameter::ScaleLon => model.prior_sigma.scale * PPM,
        SystemParameter::MisalignmentN | SystemParameter::MisalignmentE => {
            model.prior_sigma.misalignment * PPM
        }
        SystemParameter::SchulerAmplitude => model.prior_sigma.schuler_amplitude_arcsec,
    }
}

/// The two prior observations (A2 = I) of a constrained control point whose
/// latitude has index `i`.
pub fn constraint_rows(
    control: &ControlPoint,
    i: usize,
    value: impl Fn(usize) -> f64,
) -> [ObservationRow; 2] {
    [
        ObservationRow {
            point: 0,
            component: Component::Lat,
            coefficients: smallvec![(i, 1.0)],
            misclosure: value(i) - control.lat * 3600.0,
            sigma: control.sigma_lat_arcsec,
        },
        ObservationRow {
            point: 0,
            component: Component::Lon,
            coefficients: smallvec![(i + 1, 1.0)],
            misclosure: value(i + 1) - control.lon * 3600.0,
            sigma: control.sigma_lon_arcsec,
        },
    ]
}
