//! The blocked form's side of the batch adjustment ([`crate::core::batch`]):
//! the partition of the parameters into junctions and inner groups, the
//! normal equations by group and junction, the groups eliminated onto the
//! junctions (the Schur complement `N_JJ - N_Jg N_gg^-1 N_gJ`), a dense
//! Cholesky of the junction system and back substitution; at convergence
//! `Q_JJ` is the inverse of the last Schur complement and each group's
//! conditional the one of the last step.

use super::ties::Ties;
use super::{Accumulator, BlockedSolution, Blocks, Group, Place, par_for, product, ties_stations};
use crate::core::dense::DenseSolution;
use crate::core::error::{AdjustmentError, Result};
use crate::core::factors::{Estimate, NormalEquations, Observed, weight};
use crate::core::observation::ObservationRow;
use crate::core::params::{Component, ParamKey, ParameterSet};
use crate::core::{model::ModelConfig, survey::Traverse};
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::{DenseSolveCore, Llt, Solve};
use faer::{Accum, Mat, MatRef, Par, Side};
use std::collections::{HashMap, HashSet};
use std::sync::Arc;

/// The blocked form's normal equations for one batch adjustment: where
/// each parameter lives, fixed from the start ([`partition`]).
#[derive(Debug)]
pub(crate) struct BlockedNormal {
    /// Place of each global parameter.
    place: Vec<Place>,
    /// Global index of each junction parameter.
    global_of: Vec<usize>,
    /// Each group's stations (ascending) by key.
    members: HashMap<usize, Vec<usize>>,
}

impl BlockedNormal {
    /// The partition of `params` for a batch adjustment of `items`.
    pub(crate) fn new(model: &ModelConfig, items: &[Observed<'_>], params: &ParameterSet) -> Self {
        let (place, global_of, members) = partition(model, items, params);
        Self {
            place,
            global_of,
            members,
        }
    }
}

/// What a solve leaves: the Cholesky factor of the Schur complement, and
/// each group's conditional with its right-hand side.
pub(crate) struct BlockedFactor {
    llt: Llt<f64>,
    groups: HashMap<usize, (Group, Vec<f64>)>,
}

impl NormalEquations for BlockedNormal {
    type Factor = BlockedFactor;
    type Solution = BlockedSolution;

    fn solve(
        &self,
        rows: &[ObservationRow],
        params: &ParameterSet,
    ) -> Result<(Vec<f64>, BlockedFactor)> {
        let h = self.global_of.len();
        let system = Normal::assemble(rows, &self.place, h, &self.members)?;
        let Reduced { schur, rhs, groups } = system.eliminate_inner(params, &self.members)?;
        let llt = schur
            .llt(Side::Lower)
            .map_err(|_| AdjustmentError::NotPositiveDefinite {
                context: "blocked batch normal matrix".into(),
            })?;
        let d_j = llt.solve(&rhs);
        let mut d = vec![0.0; params.len()];
        for (p, &g) in self.global_of.iter().enumerate() {
            d[g] = d_j[(p, 0)];
        }
        for (c, r) in groups.values() {
            // d_g = N_gg^-1 (r_g - N_gJ d_J)
            let k = c.k();
            let mut v = r.clone();
            for (ci, &kc) in c.cols.iter().enumerate() {
                for (a, va) in v.iter_mut().enumerate() {
                    *va -= c.coupling[ci * k + a] * d_j[(kc, 0)];
                }
            }
            for a in 0..k {
                let mut da = c.cof[a] * v[0];
                for (b, vb) in v.iter().enumerate().skip(1) {
                    da += c.cof[b * k + a] * vb;
                }
                d[c.global(a)] = da;
            }
        }
        Ok((d, BlockedFactor { llt, groups }))
    }

    fn solution(self, factor: BlockedFactor, estimate: Estimate) -> BlockedSolution {
        let BlockedFactor { llt, groups } = factor;
        let Estimate {
            params,
            x,
            vtpv,
            n1,
            n2,
        } = estimate;
        let BlockedNormal {
            place, global_of, ..
        } = self;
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
        let junctions = DenseSolution {
            x: global_of.iter().map(|&g| x[g]).collect(),
            params: jparams,
            capacity: global_of.len(),
            q,
            vtpv,
            n1,
            n2,
        };
        let blocks = Blocks {
            junctions,
            place,
            global_of,
            groups: groups
                .into_iter()
                .map(|(key, (c, _))| (key, Arc::new(c)))
                .collect(),
        };
        BlockedSolution {
            params,
            x,
            vtpv,
            n1,
            n2,
            blocks: Box::new(blocks),
        }
    }
}

/// The junctions and groups of a batch adjustment of `items` over `params`:
/// the place of every parameter, the global index of every junction, and
/// each group's stations (ascending) by key. The junctions are the system
/// parameters and the origins; with the diagonal model every other station
/// is a group of its own. With correlated rows the traverses are taken in
/// order as the sequential engine takes them: one that visits at least half
/// of a group's stations joins it, the stations it shares with any other
/// group become junctions, so that no traverse's rows touch two groups.
fn partition(
    model: &ModelConfig,
    items: &[Observed<'_>],
    params: &ParameterSet,
) -> (Vec<Place>, Vec<usize>, HashMap<usize, Vec<usize>>) {
    let mut junction: HashSet<usize> = items
        .iter()
        .filter_map(|item| match item {
            Observed::Traverse(t) => params.station(&t.points[0].station),
            Observed::Constraint(_) => None,
        })
        .collect();
    let mut ties = Ties::default();
    if ties_stations(model) {
        for item in items {
            if let Observed::Traverse(t) = item {
                join_or_split(t, params, &mut junction, &mut ties);
            }
        }
    }
    let members = groups(params, &junction, &mut ties);
    let (place, global_of) = places(params, &junction, &members);
    (place, global_of, members)
}

/// Takes traverse `t` into the groups as the sequential engine would: its
/// stations that are in no group yet join one new group, with every group
/// it visits at least half of; the stations it shares with the other
/// groups become junctions (`ties` counts only the non-junction members).
fn join_or_split(
    t: &Traverse,
    params: &ParameterSet,
    junction: &mut HashSet<usize>,
    ties: &mut Ties,
) {
    let mut stations: Vec<usize> = Vec::new();
    for p in &t.points {
        if let Some(lat) = params.station(&p.station)
            && !junction.contains(&lat)
            && !stations.contains(&lat)
        {
            stations.push(lat);
        }
    }
    let mut visited: Vec<(usize, Vec<usize>)> = Vec::new();
    let mut together: Vec<usize> = Vec::new();
    for &s in &stations {
        if ties.insert(s) {
            together.push(s);
        } else {
            let r = ties.root(s);
            match visited.iter_mut().find(|(g, _)| *g == r) {
                Some((_, v)) => v.push(s),
                None => visited.push((r, vec![s])),
            }
        }
    }
    for (r, v) in visited {
        if 2 * v.len() >= ties.size(r) {
            together.push(r);
        } else {
            ties.shrink(r, v.len());
            junction.extend(v);
        }
    }
    for pair in together.windows(2) {
        ties.tie(pair[0], pair[1]);
    }
}

/// Each group's stations (ascending) by key (its first station): the sets
/// of `ties` less the junctions, and every other station of `params` that
/// is not a junction on its own.
fn groups(
    params: &ParameterSet,
    junction: &HashSet<usize>,
    ties: &mut Ties,
) -> HashMap<usize, Vec<usize>> {
    let mut roots: HashMap<usize, Vec<usize>> = HashMap::new();
    for id in params.stations() {
        let lat = params.station(id).expect("listed station");
        if junction.contains(&lat) {
            continue;
        }
        if ties.contains(lat) {
            let r = ties.root(lat);
            roots.entry(r).or_default().push(lat);
        } else {
            roots.insert(lat, vec![lat]);
        }
    }
    roots
        .into_values()
        .map(|mut stations| {
            stations.sort_unstable();
            (stations[0], stations)
        })
        .collect()
}

/// The place of every parameter and the global index of every junction:
/// junctions in parameter order, inner stations at their place in their
/// group.
fn places(
    params: &ParameterSet,
    junction: &HashSet<usize>,
    members: &HashMap<usize, Vec<usize>>,
) -> (Vec<Place>, Vec<usize>) {
    let key_of: HashMap<usize, usize> = members
        .iter()
        .flat_map(|(&key, stations)| stations.iter().map(move |&s| (s, key)))
        .collect();
    let u = params.len();
    let mut place = Vec::with_capacity(u);
    let mut global_of = Vec::new();
    for g in 0..u {
        match params.key(g) {
            ParamKey::Station(id, c) => {
                let lat = params.station(id).expect("station");
                if junction.contains(&lat) {
                    place.push(Place::Junction(global_of.len()));
                    global_of.push(g);
                } else {
                    let key = key_of[&lat];
                    let p = members[&key]
                        .binary_search(&lat)
                        .expect("a member of its group");
                    let component = usize::from(*c == Component::Lon);
                    place.push(Place::Inner {
                        group: key,
                        local: 2 * p + component,
                    });
                }
            }
            ParamKey::System(..) => {
                place.push(Place::Junction(global_of.len()));
                global_of.push(g);
            }
        }
    }
    (place, global_of)
}

/// Normal equations split by group and junction.
struct Normal {
    /// `N_JJ`, lower triangle.
    jj: Mat<f64>,
    /// `A_J' P l`.
    rhs: Mat<f64>,
    /// Per group (by key): `N_gg` and `N_gJ`, and `A_g' P l`.
    groups: HashMap<usize, (Accumulator, Vec<f64>)>,
}

impl Normal {
    fn assemble(
        rows: &[ObservationRow],
        place: &[Place],
        h: usize,
        members: &HashMap<usize, Vec<usize>>,
    ) -> Result<Self> {
        let mut n = Normal {
            jj: Mat::zeros(h, h),
            rhs: Mat::zeros(h, 1),
            groups: HashMap::new(),
        };
        let group_of = |row: &ObservationRow| {
            row.coefficients.iter().find_map(|&(i, _)| match place[i] {
                Place::Inner { group, .. } => Some(group),
                Place::Junction(_) => None,
            })
        };
        let k_of = |key: usize| 2 * members[&key].len();
        // Consecutive rows of one group of several stations (a whitened
        // traverse) go in as one dense block.
        let mut block: Vec<&ObservationRow> = Vec::new();
        let mut block_key = usize::MAX;
        let mut junction: Vec<(usize, f64)> = Vec::with_capacity(8);
        for row in rows {
            let key = group_of(row);
            if let Some(g) = key
                && k_of(g) > 2
            {
                if g != block_key {
                    n.add_block(&block, block_key, place, k_of)?;
                    block.clear();
                    block_key = g;
                }
                block.push(row);
                continue;
            }
            let w = weight(row)?;
            junction.clear();
            let mut a = [0.0; 2];
            for &(i, v) in &row.coefficients {
                match place[i] {
                    Place::Junction(k) => junction.push((k, v)),
                    Place::Inner { local, .. } => a[local] += v,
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
            if let Some(g) = key {
                let (acc, r) = n
                    .groups
                    .entry(g)
                    .or_insert_with(|| (Accumulator::new(2), vec![0.0; 2]));
                for (i, ai) in a.iter().enumerate() {
                    r[i] += w * ai * row.misclosure;
                    for (j, aj) in a.iter().enumerate() {
                        acc.info[j * 2 + i] += w * ai * aj;
                    }
                }
                for &(k, v) in &junction {
                    acc.add_column(k, &[w * v * a[0], w * v * a[1]]);
                }
            }
        }
        n.add_block(&block, block_key, place, k_of)?;
        Ok(n)
    }

    /// Adds rows that touch the group `key` (of k parameters) and junctions
    /// as dense products.
    fn add_block(
        &mut self,
        rows: &[&ObservationRow],
        key: usize,
        place: &[Place],
        k_of: impl Fn(usize) -> usize,
    ) -> Result<()> {
        if rows.is_empty() {
            return Ok(());
        }
        let k = k_of(key);
        let mut cols: Vec<usize> = Vec::new();
        let mut col_at: HashMap<usize, usize> = HashMap::new();
        for row in rows {
            for &(i, _) in &row.coefficients {
                if let Place::Junction(j) = place[i]
                    && !col_at.contains_key(&j)
                {
                    col_at.insert(j, cols.len());
                    cols.push(j);
                }
            }
        }
        let (m, nc) = (rows.len(), cols.len());
        let mut a = Mat::<f64>::zeros(m, k);
        let mut aj = Mat::<f64>::zeros(m, nc);
        let mut w = vec![0.0; m];
        for (r, row) in rows.iter().enumerate() {
            w[r] = weight(row)?;
            for &(i, v) in &row.coefficients {
                match place[i] {
                    Place::Junction(j) => aj[(r, col_at[&j])] += v,
                    Place::Inner { group, local } => {
                        debug_assert_eq!(group, key, "a row ties one group");
                        a[(r, local)] += v;
                    }
                }
            }
        }
        let wa = Mat::from_fn(m, k, |r, c| w[r] * a[(r, c)]);
        let wl = Mat::from_fn(m, 1, |r, _| w[r] * rows[r].misclosure);
        let par = par_for(2.0 * (m * (k + nc) * (k + nc)) as f64);
        let info = product(a.transpose(), wa.as_ref(), par);
        let coupling = product(wa.transpose(), aj.as_ref(), par);
        let rg = product(a.transpose(), wl.as_ref(), Par::Seq);
        let waj = Mat::from_fn(m, nc, |r, c| w[r] * aj[(r, c)]);
        let jj = product(aj.transpose(), waj.as_ref(), par);
        let rj = product(aj.transpose(), wl.as_ref(), Par::Seq);
        let (acc, r) = self
            .groups
            .entry(key)
            .or_insert_with(|| (Accumulator::new(k), vec![0.0; k]));
        for b in 0..k {
            for a_ in 0..k {
                acc.info[b * k + a_] += info[(a_, b)];
            }
            r[b] += rg[(b, 0)];
        }
        for (c, &j) in cols.iter().enumerate() {
            let col: Vec<f64> = coupling.col(c).iter().copied().collect();
            acc.add_column(j, &col);
            self.rhs[(j, 0)] += rj[(c, 0)];
            for (d, &l) in cols.iter().enumerate() {
                if j >= l {
                    self.jj[(j, l)] += jj[(c, d)];
                }
            }
        }
        Ok(())
    }

    /// The Schur complement over the junctions and its right-hand side, with
    /// each group's conditional and right-hand side.
    fn eliminate_inner(
        self,
        params: &ParameterSet,
        members: &HashMap<usize, Vec<usize>>,
    ) -> Result<Reduced> {
        let Normal {
            mut jj,
            mut rhs,
            groups,
        } = self;
        let mut out = HashMap::with_capacity(groups.len());
        // In key order: the sums into `jj` and `rhs` then come out the same
        // bits on every run (a map's order differs per process, and a replay
        // must rebuild the acknowledged floats exactly).
        let mut groups: Vec<_> = groups.into_iter().collect();
        groups.sort_unstable_by_key(|&(key, _)| key);
        for (key, (acc, r)) in groups {
            let stations = members[&key].clone();
            let c = Group::new(stations, acc.info, acc.cols, acc.coupling, || {
                params.key(key).name()
            })?;
            let k = c.k();
            if k == 2 {
                let cof = [[c.cof[0], c.cof[2]], [c.cof[1], c.cof[3]]];
                let y = [
                    cof[0][0] * r[0] + cof[0][1] * r[1],
                    cof[1][0] * r[0] + cof[1][1] * r[1],
                ];
                for (ci, &kc) in c.cols.iter().enumerate() {
                    let ck = [c.coupling[2 * ci], c.coupling[2 * ci + 1]];
                    rhs[(kc, 0)] -= ck[0] * y[0] + ck[1] * y[1];
                    for (di, &l) in c.cols.iter().enumerate() {
                        if kc >= l {
                            let gl = [c.gain[2 * di], c.gain[2 * di + 1]];
                            jj[(kc, l)] -= ck[0] * gl[0] + ck[1] * gl[1];
                        }
                    }
                }
            } else {
                let nc = c.cols.len();
                let coupling = MatRef::from_column_major_slice(&c.coupling, k, nc);
                let gain = MatRef::from_column_major_slice(&c.gain, k, nc);
                let cof = MatRef::from_column_major_slice(&c.cof, k, k);
                let rv = MatRef::from_column_major_slice(&r, k, 1);
                let mut y = Mat::<f64>::zeros(k, 1);
                matmul(y.as_mut(), Accum::Replace, cof, rv, 1.0, Par::Seq);
                let mut s = Mat::<f64>::zeros(nc, nc);
                matmul(
                    s.as_mut(),
                    Accum::Replace,
                    coupling.transpose(),
                    gain,
                    1.0,
                    par_for(2.0 * (nc * nc * k) as f64),
                );
                let mut sy = Mat::<f64>::zeros(nc, 1);
                matmul(
                    sy.as_mut(),
                    Accum::Replace,
                    coupling.transpose(),
                    y.as_ref(),
                    1.0,
                    Par::Seq,
                );
                for (ci, &kc) in c.cols.iter().enumerate() {
                    rhs[(kc, 0)] -= sy[(ci, 0)];
                    for (di, &l) in c.cols.iter().enumerate() {
                        if kc >= l {
                            jj[(kc, l)] -= s[(ci, di)];
                        }
                    }
                }
            }
            out.insert(key, (c, r));
        }
        Ok(Reduced {
            schur: jj,
            rhs,
            groups: out,
        })
    }
}

/// The normal equations with the inner groups eliminated.
struct Reduced {
    /// `N_JJ - sum_g N_Jg N_gg^-1 N_gJ`, lower triangle.
    schur: Mat<f64>,
    /// Its right-hand side.
    rhs: Mat<f64>,
    /// Each group's conditional and right-hand side `A_g' P l`, by key.
    groups: HashMap<usize, (Group, Vec<f64>)>,
}
