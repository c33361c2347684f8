//! Where each traverse's rows in a solution's cofactors were linearized.
//!
//! The relinearization after every change ([`crate::core::relinearization`])
//! moves the estimate onto the batch solution exactly, but keeps the
//! cofactor matrix `Q`: the inverse of a normal matrix in which each
//! traverse's rows sit as they were linearized when it arrived. The model
//! is bilinear, so those rows differ from the rows at the current estimate
//! by the change of the traverse's scale and misalignment (station
//! coefficients `1 + S`, `theta`) and of its position differences (system
//! coefficients `phi_j - phi_s`). The misalignments are weakly determined
//! (sigmas near their prior) and move by ppm with every crossing route, so
//! on a 12 x 12 route survey ten or more traverses a post changed their
//! normal-matrix contribution by more than 1e-4 relative to `Q`: replacing
//! their rows (DESIGN.md 5a) would cost about ten updates per post.
//!
//! What the staleness does is small and bounded everywhere but in one
//! place. Sigmas and every cofactor are off by at most 3.7e-4 relative on
//! 300 random surveys, inside DESIGN.md's 0.1 %. But `q_vv = sigma^2 - a Q
//! a'` of an observation with a small redundancy r is `r sigma^2`, so a
//! relative error e in `a Q a'` is an error e / r in `q_vv`: w differed
//! from its batch value by up to 0.46 at r = 9e-4 on 30 x 30 routes. That
//! amplified part comes from the observation's own row alone (the other
//! rows' staleness enters `a Q a'` scaled by r^2, so `q_vv` only by e):
//! the tests of a row therefore use `Q` with that row relinearized: a
//! rank-2 correction exact in the row's own terms with the diagonal model
//! ([`crate::core::solution::Solution::tested_quadratic_forms`]), and with
//! the correlated one, where a row's weight ties it to its component block,
//! the block's rows replaced exactly
//! ([`crate::core::solution::Solution::tested_cofactor_blocks`]). This
//! module keeps what the correction needs: for each traverse the values its
//! rows were linearized at.

use crate::core::params::{PPM, ParameterSet, SystemParameter};
use crate::core::survey::Traverse;
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, OnceLock};

/// The linearization point of every traverse a solution holds, by id
/// ([`Linearized`]). Shared entries, so that a solution's clone (the
/// service clones one per write) copies no point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Linearizations {
    pub(crate) points: BTreeMap<String, Arc<Linearized>>,
}

/// One traverse's linearization point, and where its parameters are.
#[derive(Debug)]
pub(crate) struct Linearized {
    /// Its five system parameters, then the latitude and longitude of each
    /// point's station (arcseconds and ppm, the internal units), as
    /// absolute values.
    pub(crate) values: Box<[f64]>,
    /// Where those parameters are in the solution's parameter set, looked
    /// up once: when the point is recorded, or at its first use after a
    /// snapshot is decoded. Every write measures every traverse's change,
    /// and looking each point's station up by its name there was a
    /// twentieth of a write's time at 100,000 parameters. A solution's
    /// parameters are only ever appended to, so the indices hold as long
    /// as the solution, and every clone of it, holds the entry; a solution
    /// made afresh (a batch re-solve) records its own. `None` when a
    /// parameter is not in the set (it always is).
    indices: OnceLock<Option<TraverseIndices>>,
}

impl PartialEq for Linearized {
    /// The point alone: the indices follow from it and the parameters.
    fn eq(&self, other: &Self) -> bool {
        self.values == other.values
    }
}

impl Linearized {
    /// The point `values` of a traverse, its indices not looked up yet.
    pub(crate) fn new(values: Box<[f64]>) -> Self {
        Self {
            values,
            indices: OnceLock::new(),
        }
    }

    /// The indices of `traverse`'s parameters in `params`, the parameter
    /// set of the solution that holds this entry; `None` when the point
    /// does not fit the traverse (another traverse's of the same id) or a
    /// parameter is not in the set.
    fn indices(&self, traverse: &Traverse, params: &ParameterSet) -> Option<&TraverseIndices> {
        if self.values.len() != 5 + 2 * traverse.points.len() {
            return None;
        }
        self.indices
            .get_or_init(|| TraverseIndices::look_up(traverse, params))
            .as_ref()
    }
}

/// Where a traverse's parameters are in a parameter set.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TraverseIndices {
    /// Index of its first system parameter.
    pub(crate) system: usize,
    /// Latitude index of each point's station.
    pub(crate) stations: Arc<[usize]>,
}

impl TraverseIndices {
    /// `traverse`'s indices in `params`; `None` if one is not there.
    pub(crate) fn look_up(traverse: &Traverse, params: &ParameterSet) -> Option<Self> {
        Some(Self {
            system: params.traverse(&traverse.id)?,
            stations: traverse
                .points
                .iter()
                .map(|p| params.station(&p.station))
                .collect::<Option<_>>()?,
        })
    }
}

impl Linearizations {
    /// Records `traverse` as linearized at `value` (absolute values by
    /// parameter index of `params`, which holds the traverse).
    pub(crate) fn record(
        &mut self,
        traverse: &Traverse,
        params: &ParameterSet,
        value: impl Fn(usize) -> f64,
    ) {
        let indices = TraverseIndices::look_up(traverse, params).expect("traverse parameters");
        let mut v: Vec<f64> = SystemParameter::ALL
            .iter()
            .map(|p| value(indices.system + p.offset()))
            .collect();
        for &i in indices.stations.iter() {
            v.push(value(i));
            v.push(value(i + 1));
        }
        let entry = Linearized {
            values: v.into(),
            indices: OnceLock::from(Some(indices)),
        };
        self.points.insert(traverse.id.clone(), Arc::new(entry));
    }

    /// Where `traverse`'s parameters are in `params` (the parameter set of
    /// the solution that holds these linearizations), from its entry; `None`
    /// if it has none.
    pub(crate) fn indices(
        &self,
        traverse: &Traverse,
        params: &ParameterSet,
    ) -> Option<&TraverseIndices> {
        self.points.get(&traverse.id)?.indices(traverse, params)
    }

    /// The values of `traverse`'s parameters (indices of `params`) where
    /// its rows were linearized, if recorded.
    pub(crate) fn values(
        &self,
        traverse: &Traverse,
        params: &ParameterSet,
    ) -> Option<HashMap<usize, f64>> {
        let entry = self.points.get(&traverse.id)?;
        let TraverseIndices { system, stations } = entry.indices(traverse, params)?;
        let v = &entry.values;
        let mut map: HashMap<usize, f64> = SystemParameter::ALL
            .iter()
            .zip(v.iter())
            .map(|(p, &value)| (system + p.offset(), value))
            .collect();
        for (k, &i) in stations.iter().enumerate() {
            map.insert(i, v[5 + 2 * k]);
            map.insert(i + 1, v[6 + 2 * k]);
        }
        Some(map)
    }

    /// The largest relative change of a coefficient of `traverse`'s rows
    /// between its linearization point and `value`: the station
    /// coefficients `1 + S` and `theta` change by the scale factors' and
    /// misalignments' change (relative to 1), the system coefficients
    /// `phi_j - phi_s` and `lambda_j - lambda_s` by the change of the
    /// position differences relative to the largest of them. `None` if no
    /// point is recorded.
    pub(crate) fn change(
        &self,
        traverse: &Traverse,
        params: &ParameterSet,
        value: impl Fn(usize) -> f64,
    ) -> Option<f64> {
        let entry = self.points.get(&traverse.id)?;
        let TraverseIndices { system, stations } = entry.indices(traverse, params)?;
        let v = &entry.values;
        let mut change: f64 = 0.0;
        for (p, &old) in SystemParameter::ALL.iter().zip(v.iter()) {
            if *p != SystemParameter::SchulerAmplitude {
                change = change.max((value(system + p.offset()) - old).abs() / PPM);
            }
        }
        let origin = stations[0];
        let (phi_s, lam_s) = (value(origin), value(origin + 1));
        let (phi_s0, lam_s0) = (v[5], v[6]);
        let (mut extent, mut moved): (f64, f64) = (0.0, 0.0);
        for (k, &i) in stations.iter().enumerate() {
            let (d_phi, d_lam) = (value(i) - phi_s, value(i + 1) - lam_s);
            let (d_phi0, d_lam0) = (v[5 + 2 * k] - phi_s0, v[6 + 2 * k] - lam_s0);
            extent = extent.max(d_phi.abs()).max(d_lam.abs());
            moved = moved
                .max((d_phi - d_phi0).abs())
                .max((d_lam - d_lam0).abs());
        }
        if extent > 0.0 {
            change = change.max(moved / extent);
        }
        Some(change)
    }

    /// Number of traverses recorded.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no traverse is recorded.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}
