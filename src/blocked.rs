//! Helmert blocking: the sequential and batch engines for large networks.
//!
//! Every observation row of an area survey ties one station to its
//! traverse's origin and five system parameters ([`crate::observation`]).
//! Call the system parameters and the origins the *junction* parameters and
//! every other station *inner*: no row ever ties two inner stations
//! together. Ordered inner stations first, the normal matrix is block
//! diagonal over them, and eliminating them leaves a dense system over the
//! junctions alone. That is the ordering of Helmert's blocking method for
//! continental networks, and the one a fill-reducing ordering finds for this
//! structure. A blocked solution keeps
//!
//! - the dense cofactor matrix `Q_JJ` of the junctions, and
//! - for each inner station its conditional given them: information `N_ii`
//!   (2 x 2), coupling `N_iJ` and gain `G_i = N_ii^-1 N_iJ`, so that
//!   `x_i = x_i* - G_i (x_J - x_J*)`.
//!
//! Every cofactor follows exactly, by the Takahashi recurrence on this
//! ordering:
//!
//! ```text
//! Q_iJ = -G_i Q_JJ,    Q_ij = delta_ij N_ii^-1 + G_i Q_JJ G_j'.
//! ```
//!
//! A traverse arrives: each old inner station it visits is *promoted* into
//! the junction set with its exact marginal and cross cofactors; the dense
//! engine ([`crate::sequential`]) absorbs the traverse in the junction space
//! exactly as it would in the full one; then every station of the traverse
//! but its origin is *demoted* again, its conditional updated with the rows it
//! got. The update costs what the dense one costs at the size of the
//! junction set (u_J^2 k instead of u^2 k), and the memory is u_J^2 instead
//! of u^2; u_J is the five parameters of each traverse plus two per origin,
//! a few per cent of u in an area survey.

mod codec;

use crate::batch::{BatchReport, MAX_ITERATIONS, Observed, all_rows, converged, vtpv_at, weight};
use crate::error::{AdjustmentError, Result};
use crate::model::{ControlPoint, ModelConfig, Traverse};
use crate::observation::{ObservationRow, constraint_rows};
use crate::params::{Component, ParamKey, ParameterSet};
use crate::sequential::{Absorbed, TraverseUpdate};
use crate::solution::Solution;
use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, Side};
use std::collections::{HashMap, HashSet};
use std::sync::Arc;

/// Where a parameter of a blocked solution lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Place {
    /// In the junction set, at this index of its dense solution.
    Junction(usize),
    /// Coordinate `component` (0 latitude, 1 longitude) of the inner station
    /// whose latitude has global index `lat`.
    Inner { lat: usize, component: usize },
}

/// The blocked form of a solution's cofactors (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct Blocks {
    /// Dense solution over the junction parameters only: their estimate and
    /// `Q_JJ`. Its parameter set names them as the global one does.
    pub(crate) junctions: Solution,
    /// Place of each global parameter.
    place: Vec<Place>,
    /// Global index of each junction parameter.
    global_of: Vec<usize>,
    /// Conditional of each inner station, by the global index of its
    /// latitude; shared, so that cloning a solution (the service does, per
    /// write) copies no station's coupling and gain.
    inner: HashMap<usize, Arc<Conditional>>,
}

/// An inner station's conditional given the junctions.
#[derive(Debug, Clone)]
struct Conditional {
    /// Information `N_ii`: what the rows of this station say about it alone.
    info: [[f64; 2]; 2],
    /// `N_ii^-1`, its cofactor were the junctions known.
    cof: [[f64; 2]; 2],
    /// Coupling `N_iJ`, by junction index: kept so that the conditional can
    /// take more rows when a later traverse visits the station.
    coupling: Vec<(usize, [f64; 2])>,
    /// Gain `G_i = N_ii^-1 N_iJ`, by junction index.
    gain: Vec<(usize, [f64; 2])>,
}

impl Conditional {
    /// The conditional of information `info` and coupling `coupling`; `name`
    /// names the station's latitude, and is called only for the error.
    fn new(
        info: [[f64; 2]; 2],
        coupling: Vec<(usize, [f64; 2])>,
        name: impl FnOnce() -> String,
    ) -> Result<Self> {
        let det = info[0][0] * info[1][1] - info[0][1] * info[1][0];
        if !(det.is_finite() && det > 0.0 && info[0][0] > 0.0) {
            return Err(AdjustmentError::NotPositiveDefinite {
                context: format!("conditional information of `{}`", name()),
            });
        }
        let cof = [
            [info[1][1] / det, -info[0][1] / det],
            [-info[1][0] / det, info[0][0] / det],
        ];
        let gain = coupling
            .iter()
            .map(|&(k, c)| {
                (
                    k,
                    [
                        cof[0][0] * c[0] + cof[0][1] * c[1],
                        cof[1][0] * c[0] + cof[1][1] * c[1],
                    ],
                )
            })
            .collect();
        Ok(Self {
            info,
            cof,
            coupling,
            gain,
        })
    }
}

/// Dot product in four independent sums, which the compiler can vectorize.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    acc[0] + acc[1] + acc[2] + acc[3] + tail
}

/// A station's information `N_ii` and coupling `N_iJ` being accumulated.
type Information = ([[f64; 2]; 2], Vec<(usize, Pair)>);

/// Adds `value` to the entry `k` of a short sparse vector.
fn add_entry<T: Copy + std::ops::AddAssign>(v: &mut Vec<(usize, T)>, k: usize, value: T) {
    match v.iter_mut().find(|(i, _)| *i == k) {
        Some((_, e)) => *e += value,
        None => v.push((k, value)),
    }
}

/// A two-vector that sums (for [`add_entry`]).
#[derive(Debug, Clone, Copy, Default)]
struct Pair([f64; 2]);

impl std::ops::AddAssign for Pair {
    fn add_assign(&mut self, o: Self) {
        self.0[0] += o.0[0];
        self.0[1] += o.0[1];
    }
}

impl Blocks {
    /// Element (a, b) of `Q_JJ`, from its lower triangle.
    #[inline]
    fn q(&self, a: usize, b: usize) -> f64 {
        let q = &self.junctions.q;
        if a >= b { q[(a, b)] } else { q[(b, a)] }
    }

    fn conditional(&self, lat: usize) -> &Conditional {
        self.inner
            .get(&lat)
            .expect("every inner station has a conditional")
    }

    /// Element (i, j) of the full cofactor matrix, global indices.
    pub(crate) fn cofactor(&self, i: usize, j: usize) -> f64 {
        match (self.place[i], self.place[j]) {
            (Place::Junction(a), Place::Junction(b)) => self.q(a, b),
            (Place::Inner { lat, component }, Place::Junction(b))
            | (Place::Junction(b), Place::Inner { lat, component }) => -self
                .conditional(lat)
                .gain
                .iter()
                .map(|&(k, g)| g[component] * self.q(k, b))
                .sum::<f64>(),
            (
                Place::Inner {
                    lat: s,
                    component: a,
                },
                Place::Inner {
                    lat: t,
                    component: b,
                },
            ) => {
                let (cs, ct) = (self.conditional(s), self.conditional(t));
                let mut v = if s == t { cs.cof[a][b] } else { 0.0 };
                for &(k, gk) in &cs.gain {
                    let row: f64 = ct.gain.iter().map(|&(l, gl)| self.q(k, l) * gl[b]).sum();
                    v += gk[a] * row;
                }
                v
            }
        }
    }

    /// The 2 x 2 cofactor block of the station whose latitude is `i`.
    pub(crate) fn station_cofactor(&self, i: usize) -> [[f64; 2]; 2] {
        match self.place[i] {
            Place::Junction(a) => {
                let off = self.q(a + 1, a);
                [[self.q(a, a), off], [off, self.q(a + 1, a + 1)]]
            }
            Place::Inner { lat, .. } => {
                let c = self.conditional(lat);
                let mut m = c.cof;
                for &(k, gk) in &c.gain {
                    for &(l, gl) in &c.gain {
                        let q = self.q(k, l);
                        for (a, row) in m.iter_mut().enumerate() {
                            for (b, e) in row.iter_mut().enumerate() {
                                *e += gk[a] * q * gl[b];
                            }
                        }
                    }
                }
                m
            }
        }
    }

    /// `Q g` of the full cofactor matrix, global indices: with
    /// `h = g_J - sum_i G_i' g_i`, `(Q g)_J = Q_JJ h` and
    /// `(Q g)_i = N_ii^-1 g_i - G_i (Q g)_J` (the recurrence of the module
    /// docs applied to a vector), O(u_J^2 + u).
    pub(crate) fn cofactor_product(&self, g: &[f64]) -> Vec<f64> {
        let mut h: Vec<f64> = self.global_of.iter().map(|&i| g[i]).collect();
        // In index order, not the map's (which differs per process), so that
        // a replay after a restart sums in the same order and gives the same
        // bits.
        let mut inner: Vec<(&usize, &Arc<Conditional>)> = self.inner.iter().collect();
        inner.sort_unstable_by_key(|(lat, _)| **lat);
        for (&lat, c) in inner {
            for &(k, gk) in &c.gain {
                h[k] -= gk[0] * g[lat] + gk[1] * g[lat + 1];
            }
        }
        let qh = self.junctions.cofactor_product(&h);
        let mut y = vec![0.0; g.len()];
        for (&i, &v) in self.global_of.iter().zip(&qh) {
            y[i] = v;
        }
        for (&lat, c) in &self.inner {
            let gi = [g[lat], g[lat + 1]];
            for a in 0..2 {
                let own = c.cof[a][0] * gi[0] + c.cof[a][1] * gi[1];
                let carried: f64 = c.gain.iter().map(|&(k, gk)| gk[a] * qh[k]).sum();
                y[lat + a] = own - carried;
            }
        }
        y
    }

    /// Sets the junction solution's estimate from the global corrections.
    pub(crate) fn set_estimate(&mut self, x: &[f64]) {
        for (p, &g) in self.global_of.iter().enumerate() {
            self.junctions.x[p] = x[g];
        }
    }

    /// a Q a' of sparse rows: each row's inner stations' own part plus a
    /// quadratic form in `Q_JJ` of the row carried over to the junctions
    /// (`z = a_J - G' a_i`). Consecutive rows over the same junctions (the
    /// two rows of a point, the points between two crossings) share one
    /// gathered block of `Q_JJ`, which is where the time goes.
    pub(crate) fn quadratic_forms(&self, rows: &[&[(usize, f64)]]) -> Vec<f64> {
        let mut index: Vec<usize> = Vec::new();
        let mut block: Vec<f64> = Vec::new();
        let mut z: Vec<(usize, f64)> = Vec::with_capacity(48);
        let mut zv: Vec<f64> = Vec::with_capacity(48);
        let mut stations: Vec<(usize, Pair)> = Vec::new();
        rows.iter()
            .map(|row| {
                let mut s = self.carry(row, &mut z, &mut stations);
                z.sort_unstable_by_key(|e| e.0);
                let n = z.len();
                if index.len() != n || index.iter().zip(&z).any(|(i, e)| *i != e.0) {
                    index.clear();
                    index.extend(z.iter().map(|e| e.0));
                    block.clear();
                    block.resize(n * n, 0.0);
                    for a in 0..n {
                        for b in 0..=a {
                            let v = self.q(index[a], index[b]);
                            block[a * n + b] = v;
                            block[b * n + a] = v;
                        }
                    }
                }
                zv.clear();
                zv.extend(z.iter().map(|e| e.1));
                for (za, brow) in zv.iter().zip(block.chunks_exact(n.max(1))) {
                    s += za * dot(brow, &zv);
                }
                s
            })
            .collect()
    }

    /// A row carried over to the junctions: the inner stations' own part of
    /// a Q a' and the junction row `z`.
    fn carry(
        &self,
        row: &[(usize, f64)],
        z: &mut Vec<(usize, f64)>,
        stations: &mut Vec<(usize, Pair)>,
    ) -> f64 {
        z.clear();
        stations.clear();
        for &(i, a) in row {
            match self.place[i] {
                Place::Junction(k) => add_entry(z, k, a),
                Place::Inner { lat, component } => {
                    let mut p = Pair::default();
                    p.0[component] = a;
                    add_entry(stations, lat, p);
                }
            }
        }
        let mut s = 0.0;
        for (lat, Pair(a)) in stations.iter() {
            let c = self.conditional(*lat);
            for (i, ai) in a.iter().enumerate() {
                for (j, aj) in a.iter().enumerate() {
                    s += ai * c.cof[i][j] * aj;
                }
            }
            // A gain's entries are distinct, so each needs merging only
            // with the entries there before it.
            let before = z.len();
            for &(k, g) in &c.gain {
                let v = -(g[0] * a[0] + g[1] * a[1]);
                match z[..before].iter_mut().find(|(i, _)| *i == k) {
                    Some((_, e)) => *e += v,
                    None => z.push((k, v)),
                }
            }
        }
        s
    }

    /// Moves the inner station with latitude `lat` into the junction set
    /// with its exact cofactors: `Q_iJ = -G_i Q_JJ`, `Q_ii = N_ii^-1 + G_i
    /// Q_JJ G_i'`. Its conditional stays until [`Blocks::settle`].
    fn promote(&mut self, lat: usize, id: &str, x0: [f64; 2], x: [f64; 2]) {
        let c = self
            .inner
            .get(&lat)
            .expect("every inner station has a conditional");
        let jn = &mut self.junctions;
        let n = jn.params.len();
        let mut p = vec![[0.0f64; 2]; n]; // Q_JJ G_i'
        for &(k, g) in &c.gain {
            for (r, pr) in p.iter_mut().enumerate() {
                let q = jn.cofactor(r, k);
                pr[0] += q * g[0];
                pr[1] += q * g[1];
            }
        }
        let mut qii = c.cof;
        for &(k, g) in &c.gain {
            for (a, row) in qii.iter_mut().enumerate() {
                for (b, e) in row.iter_mut().enumerate() {
                    *e += g[a] * p[k][b];
                }
            }
        }
        jn.grow(n + 2);
        for (r, pr) in p.iter().enumerate() {
            jn.q[(n, r)] = -pr[0];
            jn.q[(n + 1, r)] = -pr[1];
        }
        jn.q[(n, n)] = qii[0][0];
        jn.q[(n + 1, n)] = 0.5 * (qii[0][1] + qii[1][0]);
        jn.q[(n + 1, n + 1)] = qii[1][1];
        jn.params.push_station_at(id, x0[0], x0[1]);
        jn.x[n] = x[0];
        jn.x[n + 1] = x[1];
    }

    /// After the junction solution absorbed `rows`: demotes the junction
    /// parameters from `h0` on whose `keep` is false (station coordinates),
    /// with their conditionals updated by the rows, and brings every
    /// estimate and place up to date. `before` is the junction estimate
    /// before the update, `global_tail` the global index of each junction
    /// parameter from `h0` on.
    #[allow(clippy::too_many_arguments)] // the state of one update, used once
    fn settle(
        &mut self,
        params: &ParameterSet,
        x: &mut [f64],
        h0: usize,
        before: &[f64],
        global_tail: &[usize],
        keep: &[bool],
        rows: &[ObservationRow],
    ) -> Result<()> {
        let jn = &self.junctions;
        // Demoted coordinates: junction index -> (global latitude, component).
        let mut demoted: HashMap<usize, (usize, usize)> = HashMap::new();
        let mut kept_at: HashMap<usize, usize> = HashMap::new();
        let mut next = h0;
        for (t, (&g, &k)) in global_tail.iter().zip(keep).enumerate() {
            if k {
                kept_at.insert(h0 + t, next);
                next += 1;
            } else {
                let component = usize::from(matches!(
                    params.key(g),
                    ParamKey::Station(_, Component::Lon)
                ));
                demoted.insert(h0 + t, (g - component, component));
            }
        }
        // Their information: the old conditional plus the rows' own.
        let mut acc: HashMap<usize, Information> = HashMap::new();
        for &(lat, _) in demoted.values() {
            acc.entry(lat)
                .or_insert_with(|| match self.inner.get(&lat) {
                    Some(c) => (
                        c.info,
                        c.coupling.iter().map(|&(k, v)| (k, Pair(v))).collect(),
                    ),
                    None => ([[0.0; 2]; 2], Vec::new()),
                });
        }
        for row in rows {
            let mut a = [0.0; 2];
            let mut station = None;
            for &(j, v) in &row.coefficients {
                if let Some(&(lat, c)) = demoted.get(&j) {
                    debug_assert!(station.is_none_or(|s| s == lat), "one inner station a row");
                    station = Some(lat);
                    a[c] += v;
                }
            }
            let Some(lat) = station else { continue };
            let w = 1.0 / (row.sigma * row.sigma);
            let (info, coupling) = acc.get_mut(&lat).expect("accumulated station");
            for (i, ai) in a.iter().enumerate() {
                for (j, aj) in a.iter().enumerate() {
                    info[i][j] += w * ai * aj;
                }
            }
            for &(j, v) in &row.coefficients {
                if !demoted.contains_key(&j) {
                    add_entry(coupling, j, Pair([w * v * a[0], w * v * a[1]]));
                }
            }
        }
        let mut conditionals = Vec::with_capacity(acc.len());
        for (lat, (info, coupling)) in acc {
            let coupling = coupling
                .into_iter()
                .map(|(j, Pair(v))| (kept_at.get(&j).copied().unwrap_or(j), v))
                .collect();
            let c = Conditional::new(info, coupling, || params.key(lat).name())?;
            conditionals.push((lat, c));
        }
        // Estimates: the demoted from the joint update, the untouched inner
        // stations along their gains, the junctions as they are.
        for (&j, &(lat, c)) in &demoted {
            x[lat + c] = jn.x[j];
        }
        let d: Vec<f64> = (0..h0).map(|k| jn.x[k] - before[k]).collect();
        let replaced: HashSet<usize> = conditionals.iter().map(|(lat, _)| *lat).collect();
        for (&lat, c) in &self.inner {
            if replaced.contains(&lat) {
                continue;
            }
            let (mut d0, mut d1) = (0.0, 0.0);
            for &(k, g) in &c.gain {
                d0 += g[0] * d[k];
                d1 += g[1] * d[k];
            }
            x[lat] -= d0;
            x[lat + 1] -= d1;
        }
        self.junctions.retain_tail(h0, keep);
        self.global_of.truncate(h0);
        self.place.resize(params.len(), Place::Junction(usize::MAX));
        for (t, (&g, &k)) in global_tail.iter().zip(keep).enumerate() {
            if k {
                self.place[g] = Place::Junction(kept_at[&(h0 + t)]);
                self.global_of.push(g);
            }
        }
        for &(lat, c) in demoted.values() {
            self.place[lat + c] = Place::Inner { lat, component: c };
        }
        for (p, &g) in self.global_of.iter().enumerate() {
            x[g] = self.junctions.x[p];
        }
        for (lat, c) in conditionals {
            self.inner.insert(lat, Arc::new(c));
        }
        Ok(())
    }
}

/// Global index of a junction solution's parameter.
fn global_index(params: &ParameterSet, key: &ParamKey) -> usize {
    params
        .index(key)
        .expect("every junction parameter is a global one")
}

impl Solution {
    /// [`Solution::add_traverse`] of a blocked solution.
    pub(crate) fn add_traverse_blocked(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
    ) -> Result<TraverseUpdate> {
        if self.params.traverse(&traverse.id).is_some() {
            return Err(AdjustmentError::DuplicateTraverse(traverse.id.clone()));
        }
        let Solution {
            params, x, blocks, ..
        } = self;
        let b = blocks.as_mut().expect("a blocked solution");
        let h0 = b.junctions.params.len();
        let before = b.junctions.x.clone();
        let mut promoted: Vec<usize> = Vec::new();
        for p in &traverse.points {
            if let Some(lat) = params.station(&p.station)
                && matches!(b.place[lat], Place::Inner { .. })
                && !promoted.contains(&lat)
            {
                b.promote(
                    lat,
                    &p.station,
                    [params.x0(lat), params.x0(lat + 1)],
                    [x[lat], x[lat + 1]],
                );
                promoted.push(lat);
            }
        }
        let (update, rows) = match b.junctions.add_traverse_dense(model, traverse) {
            Ok(r) => r,
            Err(e) => {
                b.junctions.truncate(h0);
                return Err(e);
            }
        };
        params.push_traverse(&traverse.id);
        let jn = &b.junctions;
        for id in &update.new_stations {
            let j = jn.params.station(id).expect("new station in the junctions");
            params.push_station_at(id, jn.params.x0(j), jn.params.x0(j + 1));
        }
        x.resize(params.len(), 0.0);
        let origin = params
            .station(&traverse.points[0].station)
            .expect("origin station");
        let global_tail: Vec<usize> = (h0..jn.params.len())
            .map(|j| global_index(params, jn.params.key(j)))
            .collect();
        let keep: Vec<bool> = global_tail
            .iter()
            .map(|&g| match params.key(g) {
                ParamKey::System(..) => true,
                ParamKey::Station(id, _) => params.station(id) == Some(origin),
            })
            .collect();
        if promoted.contains(&origin) {
            // Promoted for good: its conditional gives way to its junction.
            b.inner.remove(&origin);
        }
        b.settle(params, x, h0, &before, &global_tail, &keep, &rows)?;
        self.vtpv += update.innovation.vtpv;
        self.n1 += update.observations;
        self.n2 += 5;
        Ok(update)
    }

    /// [`Solution::add_constraint`] of a blocked solution.
    pub(crate) fn add_constraint_blocked(&mut self, control: &ControlPoint) -> Result<Absorbed> {
        let Solution {
            params, x, blocks, ..
        } = self;
        let b = blocks.as_mut().expect("a blocked solution");
        let Some(lat) = params.station(&control.station) else {
            // A station no traverse has reached: inner, its prior its conditional.
            let lat = params.push_station(&control.station, control.lat, control.lon);
            x.resize(params.len(), 0.0);
            let info = [
                [control.sigma_lat_arcsec.powi(-2), 0.0],
                [0.0, control.sigma_lon_arcsec.powi(-2)],
            ];
            let c = Conditional::new(info, Vec::new(), || params.key(lat).name())?;
            b.inner.insert(lat, Arc::new(c));
            b.place.push(Place::Inner { lat, component: 0 });
            b.place.push(Place::Inner { lat, component: 1 });
            self.n2 += 2;
            return Ok(Absorbed { vtpv: 0.0, dof: 0 });
        };
        let h0 = b.junctions.params.len();
        let before = b.junctions.x.clone();
        let inner = matches!(b.place[lat], Place::Inner { .. });
        if inner {
            b.promote(
                lat,
                &control.station,
                [params.x0(lat), params.x0(lat + 1)],
                [x[lat], x[lat + 1]],
            );
        }
        let absorbed = match b.junctions.add_constraint(control) {
            Ok(a) => a,
            Err(e) => {
                b.junctions.truncate(h0);
                return Err(e);
            }
        };
        let (tail, keep, rows) = if inner {
            let jn = &b.junctions;
            let rows = constraint_rows(control, h0, |k| jn.value(k)).to_vec();
            (vec![lat, lat + 1], vec![false, false], rows)
        } else {
            (Vec::new(), Vec::new(), Vec::new())
        };
        b.settle(params, x, h0, &before, &tail, &keep, &rows)?;
        self.vtpv += absorbed.vtpv;
        self.n2 += 2;
        Ok(absorbed)
    }
}

/// Batch Gauss-Newton adjustment in blocked form: the normal equations by
/// station and junction, the inner stations eliminated (the Schur complement
/// `N_JJ - N_Ji N_ii^-1 N_iJ`), a dense Cholesky of the junction system, back
/// substitution, iterated to convergence; `Q_JJ` is the inverse of the last
/// Schur complement. The junctions are the system parameters and the
/// traverses' origins.
pub fn adjust(
    model: &ModelConfig,
    items: &[Observed<'_>],
    start: Option<&Solution>,
) -> Result<(Solution, BatchReport)> {
    let (params, mut x) = match start {
        Some(s) => (s.params.clone(), s.x.clone()),
        None => {
            let p = crate::batch::initial_parameters(items);
            let n = p.len();
            (p, vec![0.0; n])
        }
    };
    let u = params.len();
    let origins: HashSet<usize> = items
        .iter()
        .filter_map(|item| match item {
            Observed::Traverse(t) => params.station(&t.points[0].station),
            Observed::Constraint(_) => None,
        })
        .collect();
    let mut place = Vec::with_capacity(u);
    let mut global_of = Vec::new();
    for g in 0..u {
        match params.key(g) {
            ParamKey::Station(id, c) => {
                let lat = params.station(id).expect("station");
                if origins.contains(&lat) {
                    place.push(Place::Junction(global_of.len()));
                    global_of.push(g);
                } else {
                    let component = usize::from(*c == Component::Lon);
                    place.push(Place::Inner { lat, component });
                }
            }
            ParamKey::System(..) => {
                place.push(Place::Junction(global_of.len()));
                global_of.push(g);
            }
        }
    }
    let h = global_of.len();
    let mut last_step = f64::INFINITY;
    for iteration in 1..=MAX_ITERATIONS {
        let previous_step = last_step;
        let value = |i: usize| params.x0(i) + x[i];
        let (rows, n1, n2) = all_rows(model, items, &params, value)?;
        let system = Normal::assemble(&rows, &place, h)?;
        let (schur, rhs, stations) = system.eliminate_inner(&params)?;
        let llt = schur
            .llt(Side::Lower)
            .map_err(|_| AdjustmentError::NotPositiveDefinite {
                context: "blocked batch normal matrix".into(),
            })?;
        let d_j = llt.solve(&rhs);
        last_step = 0.0;
        let mut step = |g: usize, d: f64| -> Result<()> {
            if !d.is_finite() {
                return Err(AdjustmentError::NotFinite("batch correction".into()));
            }
            x[g] -= d;
            last_step = last_step.max(d.abs());
            Ok(())
        };
        for (p, &g) in global_of.iter().enumerate() {
            step(g, d_j[(p, 0)])?;
        }
        for (lat, (c, r)) in &stations {
            // d_i = N_ii^-1 (r_i - N_iJ d_J)
            let mut v = *r;
            for &(k, cv) in &c.coupling {
                v[0] -= cv[0] * d_j[(k, 0)];
                v[1] -= cv[1] * d_j[(k, 0)];
            }
            step(*lat, c.cof[0][0] * v[0] + c.cof[0][1] * v[1])?;
            step(*lat + 1, c.cof[1][0] * v[0] + c.cof[1][1] * v[1])?;
        }
        if converged(last_step, previous_step) {
            let vtpv = vtpv_at(model, items, &params, &x)?;
            let mut jparams = ParameterSet::default();
            for &g in &global_of {
                match params.key(g) {
                    ParamKey::System(id, p) if p.offset() == 0 => {
                        jparams.push_traverse(id);
                    }
                    ParamKey::Station(id, Component::Lat) => {
                        jparams.push_station_at(id, params.x0(g), params.x0(g + 1));
                    }
                    _ => {}
                }
            }
            let q = llt.inverse();
            let junctions = Solution {
                x: global_of.iter().map(|&g| x[g]).collect(),
                params: jparams,
                capacity: h,
                q,
                vtpv,
                n1,
                n2,
                blocks: None,
            };
            let blocks = Blocks {
                junctions,
                place,
                global_of,
                inner: stations
                    .into_iter()
                    .map(|(lat, (c, _))| (lat, Arc::new(c)))
                    .collect(),
            };
            let solution = Solution {
                params,
                x,
                q: Mat::zeros(0, 0),
                capacity: 0,
                vtpv,
                n1,
                n2,
                blocks: Some(Box::new(blocks)),
            };
            return Ok((
                solution,
                BatchReport {
                    iterations: iteration,
                    last_step,
                },
            ));
        }
    }
    Err(AdjustmentError::NotConverged {
        iterations: MAX_ITERATIONS,
        last_step,
    })
}

/// Normal equations split by inner station and junction.
struct Normal {
    /// `N_JJ`, lower triangle.
    jj: Mat<f64>,
    /// `A_J' P l`.
    rhs: Mat<f64>,
    /// Per inner station (global latitude): `N_ii`, `N_iJ`, `A_i' P l`.
    stations: HashMap<usize, (Information, [f64; 2])>,
}

impl Normal {
    fn assemble(rows: &[ObservationRow], place: &[Place], h: usize) -> Result<Self> {
        let mut n = Normal {
            jj: Mat::zeros(h, h),
            rhs: Mat::zeros(h, 1),
            stations: HashMap::new(),
        };
        let mut junction: Vec<(usize, f64)> = Vec::with_capacity(8);
        for row in rows {
            let w = weight(row)?;
            junction.clear();
            let mut a = [0.0; 2];
            let mut station = None;
            for &(i, v) in &row.coefficients {
                match place[i] {
                    Place::Junction(k) => junction.push((k, v)),
                    Place::Inner { lat, component } => {
                        station = Some(lat);
                        a[component] += v;
                    }
                }
            }
            for &(k, v) in &junction {
                n.rhs[(k, 0)] += w * v * row.misclosure;
                for &(l, b) in &junction {
                    if k >= l {
                        n.jj[(k, l)] += w * v * b;
                    }
                }
            }
            if let Some(lat) = station {
                let ((info, coupling), r) = n
                    .stations
                    .entry(lat)
                    .or_insert_with(|| (([[0.0; 2]; 2], Vec::new()), [0.0; 2]));
                for (i, ai) in a.iter().enumerate() {
                    r[i] += w * ai * row.misclosure;
                    for (j, aj) in a.iter().enumerate() {
                        info[i][j] += w * ai * aj;
                    }
                }
                for &(k, v) in &junction {
                    add_entry(coupling, k, Pair([w * v * a[0], w * v * a[1]]));
                }
            }
        }
        Ok(n)
    }

    /// The Schur complement over the junctions and its right-hand side, with
    /// each inner station's conditional and right-hand side.
    #[allow(clippy::type_complexity)]
    fn eliminate_inner(
        self,
        params: &ParameterSet,
    ) -> Result<(Mat<f64>, Mat<f64>, HashMap<usize, (Conditional, [f64; 2])>)> {
        let Normal {
            mut jj,
            mut rhs,
            stations,
        } = self;
        let mut out = HashMap::with_capacity(stations.len());
        // In index order: the sums into `jj` and `rhs` then come out the
        // same bits on every run (a map's order differs per process, and a
        // replay must rebuild the acknowledged floats exactly).
        let mut stations: Vec<_> = stations.into_iter().collect();
        stations.sort_unstable_by_key(|&(lat, _)| lat);
        for (lat, ((info, coupling), r)) in stations {
            let coupling: Vec<(usize, [f64; 2])> =
                coupling.into_iter().map(|(k, Pair(v))| (k, v)).collect();
            let c = Conditional::new(info, coupling, || params.key(lat).name())?;
            let y = [
                c.cof[0][0] * r[0] + c.cof[0][1] * r[1],
                c.cof[1][0] * r[0] + c.cof[1][1] * r[1],
            ];
            for &(k, ck) in &c.coupling {
                rhs[(k, 0)] -= ck[0] * y[0] + ck[1] * y[1];
                for &(l, gl) in &c.gain {
                    if k >= l {
                        jj[(k, l)] -= ck[0] * gl[0] + ck[1] * gl[1];
                    }
                }
            }
            out.insert(lat, (c, r));
        }
        Ok((jj, rhs, out))
    }
}
