//! A reverse run's update through its stations' conditionals: the third
//! way a blocked solution absorbs a traverse, beside the promoted and the
//! local update of the parent module.
//!
//! A reverse run brings no new station, and with the diagonal model every
//! station it visits but the junctions is a group of one, whose conditional
//! given the junctions is
//!
//! ```text
//! x_g = x_g* - G_g (x_J - x_J*) + e_g,    cov(e_g) = N_gg^-1.
//! ```
//!
//! Written as two rows of unit weight, `U_g (d_g + G_g d_J)` with
//! `U_g' U_g = N_gg`, beside the station's two observation rows, the
//! station's two parameters are eliminated by a 4-row QR, as the dense
//! engine eliminates a new station: the two top rows fix `d_g` given the
//! junctions, the two bottom rows say what the observations say about the
//! junctions once `x_g` is integrated out. That is exact: the conditional
//! is a proper density in `x_g` for every `x_J`, so eliminating it leaves
//! the marginal likelihood of the rows. The promoted update instead
//! appends the station to the junction set with its exact cofactors, forms
//! the rank-m update over the grown set, and demotes the station again.
//!
//! The bottom rows are sparse in a way the promoted ones are not: a
//! station seen by one route before depends on that route's system
//! parameters and origin alone, so all such rows touch the same 14
//! junctions (those, the reverse run's own system parameters and its
//! origin), and only the crossings, which two routes see, touch 7 more
//! each. Rows with the same junctions are compressed by a QR of their own
//! (an orthogonal transformation of unit-weight rows, which the update
//! cannot tell from the rows themselves): what is left of a class beyond
//! its width is pure residual, whose square goes to v'Pv and whose rows to
//! the degrees of freedom. The rank of the update of `Q_JJ` falls from the
//! rows of the traverse (158 at u = 5,810, 308 at 21,620) to about 14 plus
//! 2 per crossing, over the junctions alone, and nothing is promoted.
//!
//! The traverse is relinearized at its local solution as the dense engine
//! does it ([`DenseSolution::linearize`]): the junctions it touches move
//! by the dense engine's local corrections, each eliminated station by its
//! top rows. After the update the stations are appended to the junction
//! set with their estimates only (no cofactors: [`Blocks::settle`] demotes
//! them at once and reads nothing else of them), so that settling is the
//! promoted path's: each station's new conditional is its old one plus its
//! rows.

use super::{Blocks, Group, Joined, Place, SharedColumns, ties_stations};
use crate::core::dense::{
    Absorbed, DenseSolution, Dropped, Linearization, TraverseUpdate, householder_qr,
};
use crate::core::error::{AdjustmentError, Result};
use crate::core::factors::root_weight;
use crate::core::model::ModelConfig;
use crate::core::observation::{Coefficients, ObservationRow, traverse_rows};
use crate::core::params::{Component, ParamKey, ParameterSet};
use crate::core::survey::Traverse;
use faer::Mat;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::Arc;

/// The stations of a traverse that [`Blocks::absorb_marginal`] eliminates
/// through their conditionals, and the origin's group, which it promotes
/// (the origin stays a junction).
pub(super) struct MarginalPlan {
    /// The group of the traverse's origin, when the origin is inner.
    origin: Option<usize>,
    /// The other groups it visits (one station each), in order of visit.
    visits: Vec<usize>,
}

/// Where a parameter of a traverse's own small parameter set lives.
#[derive(Debug, Clone, Copy)]
enum Target {
    /// At this junction index.
    Junction(usize),
    /// Coordinate `c` of eliminated station `v`.
    Visit(usize, usize),
}

/// An eliminated station: its conditional as two unit-weight rows.
struct Visit {
    /// Global latitude index.
    lat: usize,
    group: Arc<Group>,
    /// Its current estimate (X0 + x), latitude and longitude.
    value: [f64; 2],
    /// `U_g`, the upper Cholesky factor of `N_gg`, by rows.
    u: [[f64; 2]; 2],
    /// `U_g G_g` (2 x cols), column-major as the gain.
    ug: Vec<f64>,
}

/// The top rows of an eliminated station, `T d_g + T_r d_r + l = 0`.
#[derive(Default)]
struct Top {
    /// The junctions `d_r` of the rest, ascending.
    cols: Vec<usize>,
    /// `T`, upper triangular, by rows.
    t: [[f64; 2]; 2],
    /// `T_r`, one pair (both rows) per column.
    rest: Vec<[f64; 2]>,
    /// `l`.
    l: [f64; 2],
}

impl Top {
    /// `d_g = -T^-1 (l + T_r d_r)`, with `d(j)` the correction of junction j.
    fn correction(&self, d: impl Fn(usize) -> f64) -> [f64; 2] {
        let mut rhs = self.l;
        for (&j, r) in self.cols.iter().zip(&self.rest) {
            let dj = d(j);
            rhs[0] += r[0] * dj;
            rhs[1] += r[1] * dj;
        }
        let d1 = rhs[1] / self.t[1][1];
        let d0 = (rhs[0] - self.t[0][1] * d1) / self.t[0][0];
        [-d0, -d1]
    }
}

/// The rows of a reverse run over the junctions, its visited stations
/// eliminated ([`Linearization`] for [`DenseSolution::linearize`]).
struct Marginal<'a> {
    model: &'a ModelConfig,
    traverse: &'a Traverse,
    /// The traverse's own parameters: its system parameters (0 to 4), then
    /// its stations in order of visit; the rows are built over these.
    small: ParameterSet,
    /// Where each parameter of `small` lives.
    target: Vec<Target>,
    visits: Vec<Visit>,
    /// Each eliminated station's move from its estimate to the current
    /// linearization point.
    moved: Vec<[f64; 2]>,
    /// Of the last rows built: each station's top rows,
    tops: Vec<Top>,
    /// the square of the residual the compression took out of the rows,
    residual: f64,
    /// and the observation rows themselves, over `small`.
    raw: Vec<ObservationRow>,
}

/// Unit-weight rows over junctions, by the junctions they touch (ascending;
/// a `BTreeMap`, so that the compressed rows come in one order every run).
type Classes = BTreeMap<Vec<usize>, Vec<(Vec<f64>, f64)>>;

impl Marginal<'_> {
    /// The observation rows at the current point over `small`, misclosures
    /// referred back to the estimate.
    fn observation_rows(
        &self,
        solution: &DenseSolution,
        offset: &HashMap<usize, f64>,
    ) -> Vec<ObservationRow> {
        let off = |i: usize| match self.target[i] {
            Target::Junction(j) => offset.get(&j).copied().unwrap_or(0.0),
            Target::Visit(v, c) => self.moved[v][c],
        };
        let value = |i: usize| {
            let at_estimate = match self.target[i] {
                Target::Junction(j) => solution.value(j),
                Target::Visit(v, c) => self.visits[v].value[c],
            };
            at_estimate + off(i)
        };
        let mut rows = traverse_rows(self.model, self.traverse, &self.small, value);
        for row in &mut rows {
            for &(i, a) in &row.coefficients {
                row.misclosure -= a * off(i);
            }
        }
        rows
    }

    /// Eliminates station `v` from its two rows with its conditional:
    /// its top rows, and its two bottom rows into `classes`.
    fn eliminate(
        &self,
        v: usize,
        pair: [&ObservationRow; 2],
        classes: &mut Classes,
    ) -> Result<Top> {
        let visit = &self.visits[v];
        let g = &visit.group;
        let mut cols: Vec<usize> = g.cols.clone();
        for row in pair {
            for &(i, _) in &row.coefficients {
                if let Target::Junction(j) = self.target[i] {
                    cols.push(j);
                }
            }
        }
        cols.sort_unstable();
        cols.dedup();
        let nr = cols.len();
        let w = nr + 3;
        let at = |j: usize| 2 + cols.binary_search(&j).expect("a column of the station");
        // Row-major, 4 x w: the station's two rows (its two columns, the
        // rest, the misclosure), then its conditional.
        let mut m = vec![0.0; 4 * w];
        for (r, row) in pair.into_iter().enumerate() {
            let rw = root_weight(row)?;
            for &(i, a) in &row.coefficients {
                match self.target[i] {
                    Target::Visit(_, c) => m[r * w + c] += a * rw,
                    Target::Junction(j) => m[r * w + at(j)] += a * rw,
                }
            }
            m[r * w + nr + 2] = row.misclosure * rw;
        }
        for r in 0..2 {
            m[(2 + r) * w] = visit.u[r][0];
            m[(2 + r) * w + 1] = visit.u[r][1];
            for (c, &j) in g.cols.iter().enumerate() {
                m[(2 + r) * w + at(j)] = visit.ug[2 * c + r];
            }
        }
        if !m.iter().all(|v| v.is_finite()) {
            return Err(AdjustmentError::NotFinite(format!(
                "observations of `{}`",
                self.traverse.id
            )));
        }
        reflect_two_columns(&mut m, w);
        let top = Top {
            t: [[m[0], m[1]], [0.0, m[w + 1]]],
            rest: (0..nr).map(|c| [m[2 + c], m[w + 2 + c]]).collect(),
            l: [m[nr + 2], m[w + nr + 2]],
            cols: cols.clone(),
        };
        let bottom = classes.entry(cols).or_default();
        for row in 2..4 {
            let coefficients = m[row * w + 2..row * w + 2 + nr].to_vec();
            bottom.push((coefficients, m[row * w + nr + 2]));
        }
        Ok(top)
    }
}

/// Two Householder reflections of the 4-row matrix `m` (row-major, width
/// `w`) in place, which zero its first two columns below the diagonal:
/// rows 0 and 1 become the top rows of the QR, rows 2 and 3 its bottom
/// rows (an orthogonal transformation of the four, so what they say about
/// the other columns is what the four said once the first two are free).
fn reflect_two_columns(m: &mut [f64], w: usize) {
    for k in 0..2 {
        let norm = (k..4).map(|r| m[r * w + k].powi(2)).sum::<f64>().sqrt();
        if norm == 0.0 {
            continue;
        }
        let alpha = if m[k * w + k] > 0.0 { -norm } else { norm };
        let mut v = [0.0; 4];
        for r in k..4 {
            v[r] = m[r * w + k];
        }
        v[k] -= alpha;
        let vv: f64 = v.iter().map(|x| x * x).sum();
        for j in k + 1..w {
            let dot: f64 = (k..4).map(|r| v[r] * m[r * w + j]).sum();
            let f = 2.0 * dot / vv;
            for r in k..4 {
                m[r * w + j] -= f * v[r];
            }
        }
        m[k * w + k] = alpha;
        for r in k + 1..4 {
            m[r * w + k] = 0.0;
        }
    }
}

/// The rows of each class of `classes` (unit weight, the same junctions),
/// compressed: a class of more rows than junctions becomes the rows of its
/// R factor, and the residual it leaves (the factor's last diagonal entry,
/// squared) is added to `residual`.
fn compressed(classes: Classes, residual: &mut f64) -> Vec<ObservationRow> {
    let row = |support: &[usize], coefficients: &[f64], misclosure: f64| ObservationRow {
        point: 0,
        component: Component::Lat,
        coefficients: support
            .iter()
            .zip(coefficients)
            .filter(|&(_, &a)| a != 0.0)
            .map(|(&j, &a)| (j, a))
            .collect::<Coefficients>(),
        misclosure,
        sigma: 1.0,
    };
    let mut rows = Vec::new();
    for (support, members) in classes {
        let width = support.len();
        if members.len() <= width {
            rows.extend(members.iter().map(|(a, l)| row(&support, a, *l)));
            continue;
        }
        let m = Mat::from_fn(members.len(), width + 1, |i, j| {
            if j < width {
                members[i].0[j]
            } else {
                members[i].1
            }
        });
        let (r, _) = householder_qr(m);
        for i in 0..width {
            let a: Vec<f64> = (0..width)
                .map(|j| if j >= i { r[(i, j)] } else { 0.0 })
                .collect();
            rows.push(row(&support, &a, r[(i, width)]));
        }
        *residual += r[(width, width)].powi(2);
    }
    rows
}

impl Linearization for Marginal<'_> {
    fn rows(
        &mut self,
        solution: &DenseSolution,
        _first_new: usize,
        offset: &HashMap<usize, f64>,
    ) -> Result<Vec<ObservationRow>> {
        let raw = self.observation_rows(solution, offset);
        let mut classes = Classes::new();
        let mut tops: Vec<Top> = (0..self.visits.len()).map(|_| Top::default()).collect();
        // Two rows per point, latitude then longitude, on one station.
        for pair in raw.chunks_exact(2) {
            let station = self.traverse.points[pair[0].point].station.as_str();
            let lat = self
                .small
                .station(station)
                .expect("a station of the traverse");
            match self.target[lat] {
                Target::Visit(v, _) => {
                    tops[v] = self.eliminate(v, [&pair[0], &pair[1]], &mut classes)?;
                }
                Target::Junction(_) => {
                    for row in pair {
                        let w = root_weight(row)?;
                        let mut entries: Vec<(usize, f64)> = row
                            .coefficients
                            .iter()
                            .map(|&(i, a)| match self.target[i] {
                                Target::Junction(j) => (j, a * w),
                                Target::Visit(..) => unreachable!("a junction station's row"),
                            })
                            .collect();
                        entries.sort_unstable_by_key(|e| e.0);
                        let (support, a): (Vec<usize>, Vec<f64>) = entries.into_iter().unzip();
                        classes
                            .entry(support)
                            .or_default()
                            .push((a, row.misclosure * w));
                    }
                }
            }
        }
        let mut residual = 0.0;
        let rows = compressed(classes, &mut residual);
        self.tops = tops;
        self.residual = residual;
        self.raw = raw;
        Ok(rows)
    }

    fn follow(&mut self, touched: &[usize], d_t: &[f64]) -> f64 {
        let d = |j: usize| touched.binary_search(&j).map_or(0.0, |k| d_t[k]);
        let mut change: f64 = 0.0;
        for (top, moved) in self.tops.iter().zip(&mut self.moved) {
            let d_g = top.correction(d);
            change = change
                .max((d_g[0] - moved[0]).abs())
                .max((d_g[1] - moved[1]).abs());
            *moved = d_g;
        }
        change
    }
}

impl Blocks {
    /// The plan of [`Blocks::absorb_marginal`] for a traverse that visits
    /// the groups `whole` whole, or `None` when it does not apply: with
    /// correlated rows, a new station, a station visited twice, or a
    /// visited group of more than one station.
    pub(super) fn marginal_plan(
        &self,
        model: &ModelConfig,
        traverse: &Traverse,
        whole: &[usize],
        params: &ParameterSet,
    ) -> Option<MarginalPlan> {
        if ties_stations(model) || whole.is_empty() {
            return None;
        }
        let mut seen = HashSet::with_capacity(traverse.points.len());
        for p in &traverse.points {
            let lat = params.station(&p.station)?;
            if !seen.insert(lat) {
                return None;
            }
        }
        if whole.iter().any(|key| self.group(*key).k() != 2) {
            return None;
        }
        let origin_lat = params.station(&traverse.points[0].station)?;
        let origin = match self.place[origin_lat] {
            Place::Inner { group, .. } => Some(group),
            Place::Junction(_) => None,
        };
        let visits: Vec<usize> = whole
            .iter()
            .copied()
            .filter(|&k| Some(k) != origin)
            .collect();
        if visits.is_empty() {
            return None;
        }
        Some(MarginalPlan { origin, visits })
    }

    /// Absorbs a reverse run with its visited stations eliminated through
    /// their conditionals (module docs). Returns what the promoted path
    /// does: the update, its rows over junction indices, and each group
    /// with the junction index its station was appended at (the origin's
    /// with its exact cofactors, the others with their estimates only),
    /// for [`Blocks::settle`]. On error the caller restores the junctions.
    pub(super) fn absorb_marginal(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
        plan: &MarginalPlan,
        params: &ParameterSet,
        x: &[f64],
    ) -> Result<Joined> {
        let mut promoted: Vec<(usize, Arc<Group>)> = Vec::with_capacity(plan.visits.len() + 1);
        if let Some(key) = plan.origin {
            let g = Arc::clone(self.groups.get(&key).expect("the origin's group"));
            let mut shared = SharedColumns::of(self, &[key]);
            let base = self.promote(key, &[0], params, x, &mut shared);
            promoted.push((base, g));
        }
        let mut lin = self.eliminated_rows(model, traverse, &plan.visits, params, x)?;
        let jn = &mut self.junctions;
        jn.push_system_parameters(model, &traverse.id);
        let first_new = jn.params.len();
        let (rows, local) = jn.linearize(&mut lin, first_new, &traverse.id)?;
        let before = jn.x.clone();
        let absorbed = jn.absorb(&rows, first_new, &traverse.id, &Dropped::default())?;
        // The stations' estimates given the updated junctions, appended
        // (with no cofactors: `settle` demotes them before anything reads
        // `Q` there).
        let n = jn.params.len();
        let d = |j: usize| jn.x[j] - before[j];
        let mut appended = Vec::with_capacity(2 * lin.visits.len());
        for (visit, top) in lin.visits.iter().zip(&lin.tops) {
            let d_g = top.correction(d);
            appended.extend([x[visit.lat] + d_g[0], x[visit.lat + 1] + d_g[1]]);
        }
        for (v, visit) in lin.visits.iter().enumerate() {
            let ParamKey::Station(id, _) = params.key(visit.lat) else {
                unreachable!("a group holds stations")
            };
            jn.params
                .push_station_at(id, params.x0(visit.lat), params.x0(visit.lat + 1));
            promoted.push((n + 2 * v, Arc::clone(&visit.group)));
        }
        jn.x.extend(appended);
        let observations = lin.raw.len();
        jn.vtpv += lin.residual;
        jn.n1 += observations;
        jn.n2 += 5;
        let target = |i: usize| match lin.target[i] {
            Target::Junction(j) => j,
            Target::Visit(v, c) => n + 2 * v + c,
        };
        let mut rows = lin.raw;
        for row in &mut rows {
            for (i, _) in &mut row.coefficients {
                *i = target(*i);
            }
        }
        Ok(Joined {
            update: TraverseUpdate {
                new_stations: Vec::new(),
                observations,
                innovation: Absorbed {
                    vtpv: absorbed.vtpv + lin.residual,
                    dof: observations,
                },
                local,
            },
            rows,
            promoted,
        })
    }

    /// The rows of `traverse` for [`Blocks::absorb_marginal`], before its
    /// system parameters join the junctions (they will at the junction
    /// count, after the origin's promotion).
    fn eliminated_rows<'a>(
        &self,
        model: &'a ModelConfig,
        traverse: &'a Traverse,
        visits: &[usize],
        params: &ParameterSet,
        x: &[f64],
    ) -> Result<Marginal<'a>> {
        let jn = &self.junctions;
        let system = jn.params.len();
        let mut small = ParameterSet::default();
        small.push_traverse(&traverse.id);
        let mut target: Vec<Target> = (0..5).map(|p| Target::Junction(system + p)).collect();
        let mut visit_of: HashMap<usize, usize> = HashMap::with_capacity(visits.len());
        let mut out: Vec<Visit> = Vec::with_capacity(visits.len());
        for &key in visits {
            let group = Arc::clone(self.groups.get(&key).expect("a visited group"));
            let lat = group.stations[0];
            let i = &group.info;
            let u00 = i[0].sqrt();
            let u01 = i[2] / u00;
            let u11 = (i[3] - u01 * u01).sqrt();
            if !(u00 > 0.0 && u11 > 0.0 && u11.is_finite()) {
                return Err(super::not_positive_definite(&params.key(lat).name()));
            }
            let ug = group
                .gain
                .chunks_exact(2)
                .flat_map(|g| [u00 * g[0] + u01 * g[1], u11 * g[1]])
                .collect();
            visit_of.insert(lat, out.len());
            out.push(Visit {
                lat,
                value: [params.x0(lat) + x[lat], params.x0(lat + 1) + x[lat + 1]],
                u: [[u00, u01], [0.0, u11]],
                ug,
                group,
            });
        }
        for p in &traverse.points {
            let lat = params.station(&p.station).expect("a known station");
            small.push_station_at(&p.station, params.x0(lat), params.x0(lat + 1));
            match (self.place[lat], visit_of.get(&lat)) {
                (_, Some(&v)) => target.extend([Target::Visit(v, 0), Target::Visit(v, 1)]),
                (Place::Junction(j), None) => {
                    target.extend([Target::Junction(j), Target::Junction(j + 1)]);
                }
                (Place::Inner { .. }, None) => {
                    // The origin, promoted at the end of the junctions.
                    let j = jn.params.station(&p.station).expect("the promoted origin");
                    target.extend([Target::Junction(j), Target::Junction(j + 1)]);
                }
            }
        }
        Ok(Marginal {
            model,
            traverse,
            small,
            target,
            moved: vec![[0.0; 2]; out.len()],
            visits: out,
            tops: Vec::new(),
            residual: 0.0,
            raw: Vec::new(),
        })
    }
}
