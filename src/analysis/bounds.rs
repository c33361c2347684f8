//! What earlier revisions' quality summaries bound: the largest |w| and the
//! largest station sigma of the next revision, found by testing only the
//! traverses and stations that could hold them.
//!
//! Every write answers with the quality summary, whose largest |w| needs
//! every residual's cofactor `a Q' a'`: at 100,364 parameters that was
//! 369 ms of a write, and every station's sigma 112 ms more. Yet between
//! two revisions of one cofactor epoch ([`Solution::cofactor_epoch`]: the
//! network only gained traverses or constraints) `Q` only decreases in the
//! Loewner order, so every observation's `q_vv` grows and every station's
//! sigma shrinks. What a row's test was at an earlier revision therefore
//! bounds it now, up to the change of the row's own coefficients since,
//! which is bounded too (below). The traverses are tested in the order of
//! their bounds, largest first, until the next bound is below the largest
//! |w| found: the rest cannot hold it. The answer is that of
//! [`views::quality`](crate::analysis::views::quality) bit for bit (the same rows are tested the same way,
//! and those skipped are strictly below the maximum), whatever the bounds
//! held; they only decide how much is tested. A new epoch (a delete, a
//! batch solve, a changed constraint, a cofactor refresh) starts without.
//!
//! # The bound of one row (diagonal model)
//!
//! Let `N_o` be the normal matrix without the row's own contribution as it
//! entered (`a0`), `Q_o = N_o^-1` and `s = a Q_o a'` for the row `a` at the
//! current estimate. The tested cofactor is `a Q' a'` with
//! `Q' = (N_o + a'a / sigma^2)^-1` ([`crate::core::solution::relinearized_form`]), so
//!
//! ```text
//! q_vv = sigma^2 - a Q' a' = sigma^4 / (sigma^2 + s),   |w| = |v| sqrt(sigma^2 + s) / sigma^2.
//! ```
//!
//! At a later revision of the epoch `Q_o` is smaller, and the row is
//! `a = a_k + d` for the row `a_k` tested at revision k. By the triangle
//! inequality in the `Q_o^k` norm and `||d|| <= sum |d_j| ||e_j||`,
//!
//! ```text
//! sqrt(s) <= sqrt(s_k) + sum_j |d_j| sqrt(Q_o,jj^k),   Q_o,jj <= Q_jj sigma^2 / (sigma^2 - a0 Q a0'),
//! ```
//!
//! the last by Sherman-Morrison and Cauchy-Schwarz
//! (`(Q a0')_j^2 <= Q_jj a0 Q a0'`). With the new misclosure `v`, computed
//! exactly (a traverse's rows are built for its bound), that bounds |w|.
//! The coefficients move by parts per million between revisions, so the
//! bound is tight; a row that is uncontrolled (`q_vv = 0` or
//! `sigma^2 <= a0 Q a0'`) has no bound, and its traverse is tested.
//!
//! Rounding: `q_vv` is formed as `sigma^2 - a Q' a'`, so its relative
//! rounding error is about 1e-16 / r, below 1e-10 for any row that can be
//! controlled (r >= 1e-6); the bounds are widened by [`SLACK`] = 1e-6.
//!
//! The correlated model's tests are not bounded yet: every traverse is
//! tested there, as [`views::quality`](crate::analysis::views::quality) does.

use crate::analysis::views::{
    Quality, TestedRow, current_rows, largest_in, largest_in_order, sigma_m_from, summary,
    tested_rows_of,
};
use crate::core::observation::{ObservationRow, touched_parameters};
use crate::core::solution::{Solution, TestedForm};
use crate::core::survey::Traverse;
use crate::network::Network;
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::Arc;

/// Relative widening of every bound, for rounding (module docs).
pub const SLACK: f64 = 1e-6;

/// How many bounded traverses are tested at once (in parallel) before the
/// next bound is compared with the largest |w| found: enough for a few
/// threads, few enough to waste little; a constant, so that what is tested
/// does not depend on the machine.
const TRAVERSES_AT_ONCE: usize = 4;

/// How many bounded stations' cofactors are computed at once, likewise (a
/// station's block is a small part of a traverse's tests).
const STATIONS_AT_ONCE: usize = 128;

/// What earlier revisions of one cofactor epoch bound (module docs).
#[derive(Clone, Default)]
pub struct Bounds {
    /// The cofactor epoch the bounds are of.
    epoch: u64,
    /// Each traverse's rows as last tested, by traverse id; shared, so
    /// that the per-write clone of a served network does not copy them.
    traverses: HashMap<String, Arc<TraverseBound>>,
    /// Each station's cofactor diagonal (latitude, longitude) as last
    /// computed, in the order of the parameter set's stations, with the
    /// id it was computed for (an entry of another id bounds nothing).
    stations: Vec<(Arc<str>, [f64; 2])>,
    /// How many traverses the last summary tested, and how many stations'
    /// cofactors the last largest sigma computed: what the bounds saved.
    last_tested: (usize, usize),
}

impl std::fmt::Debug for Bounds {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bounds")
            .field("epoch", &self.epoch)
            .field("traverses", &self.traverses.len())
            .field("stations", &self.stations.len())
            .field("last_tested", &self.last_tested)
            .finish()
    }
}

/// A traverse tested: its index, its largest |w| with the row, and its new
/// bound.
type Tested = (usize, Option<(f64, TestedRow)>, Option<TraverseBound>);

/// One traverse's rows as tested at some revision (module docs).
#[derive(Debug)]
struct TraverseBound {
    /// Per row, `sqrt(s_k)`; infinite where the row was uncontrolled.
    root_s: Vec<f64>,
    /// Every row's coefficients `a_k` in row order, with their parameters:
    /// rows of another shape bound nothing.
    coefficients: Vec<(usize, f64)>,
    /// Per coefficient, the bound on `sqrt(Q_o,jj)` of its row's `Q_o`;
    /// infinite where the row was uncontrolled as it entered.
    reach: Vec<f64>,
}

impl TraverseBound {
    /// The bound from the rows `rows` were tested with, their forms
    /// `forms` and the cofactor diagonal `diag` of every parameter they
    /// touch.
    fn new(rows: &[ObservationRow], forms: &[TestedForm], diag: impl Fn(usize) -> f64) -> Self {
        let mut root_s = Vec::with_capacity(rows.len());
        let mut coefficients = Vec::with_capacity(7 * rows.len());
        let mut reach = Vec::with_capacity(7 * rows.len());
        for (row, form) in rows.iter().zip(forms) {
            let var = row.sigma * row.sigma;
            let qvv = var - form.tested;
            let entered = form.as_entered.map_or(0.0, |q0| var - q0);
            // Without the replacement (`as_entered` is None) the tested form
            // is not the one the bound is of: no bound.
            root_s.push(if qvv > 0.0 && form.as_entered.is_some() {
                (var * var / qvv - var).max(0.0).sqrt()
            } else {
                f64::INFINITY
            });
            for &(i, a) in &row.coefficients {
                coefficients.push((i, a));
                reach.push(if entered > 0.0 {
                    (diag(i).max(0.0) * var / entered).sqrt()
                } else {
                    f64::INFINITY
                });
            }
        }
        Self {
            root_s,
            coefficients,
            reach,
        }
    }

    /// The bound on |w| of every row of `rows` (the traverse's rows at the
    /// current estimate) in a later state of the epoch; infinite when the
    /// rows are not those bounded.
    fn bound(&self, rows: &[ObservationRow]) -> f64 {
        if rows.len() != self.root_s.len() {
            return f64::INFINITY;
        }
        let mut k = 0;
        let mut largest: f64 = 0.0;
        for (row, &root_s) in rows.iter().zip(&self.root_s) {
            let mut root = root_s;
            for &(i, a) in &row.coefficients {
                let Some(&(j, was)) = self.coefficients.get(k) else {
                    return f64::INFINITY;
                };
                if i != j {
                    return f64::INFINITY;
                }
                let moved = (a - was).abs();
                if moved != 0.0 {
                    root += moved * self.reach[k];
                }
                k += 1;
            }
            let var = row.sigma * row.sigma;
            let w = row.misclosure.abs() * (var + root * root).sqrt() / var;
            if w.is_nan() {
                return f64::INFINITY;
            }
            largest = largest.max(w);
        }
        if k == self.coefficients.len() {
            largest * (1.0 + SLACK)
        } else {
            f64::INFINITY
        }
    }
}

impl Bounds {
    /// How many traverses the last [`Bounds::quality`] tested, and how many
    /// stations' cofactors the last [`Bounds::max_station_sigma_m`]
    /// computed.
    pub fn last_tested(&self) -> (usize, usize) {
        self.last_tested
    }

    /// Forgets bounds of another cofactor epoch than `s`'s.
    fn align(&mut self, s: &Solution) {
        if self.epoch != s.cofactor_epoch() {
            *self = Self {
                epoch: s.cofactor_epoch(),
                ..Self::default()
            };
        }
    }

    /// The quality summary of `net`, equal to [`views::quality`](crate::analysis::views::quality), testing
    /// the traverses in the order of their bounds until none left can hold
    /// the largest |w|; the bounds are renewed from what was tested.
    pub fn quality(&mut self, net: &Network) -> Quality {
        let s = net.solution();
        self.align(s);
        let correlated = !net.model().correlation.is_off();
        let traverses: Vec<&Traverse> = net.traverses().collect();
        let bounded: Vec<(Vec<ObservationRow>, f64)> = traverses
            .par_iter()
            .map(|t| {
                let rows = current_rows(net, t);
                let bound = match self.traverses.get(&t.id) {
                    Some(b) if !correlated => b.bound(&rows),
                    _ => f64::INFINITY,
                };
                (rows, bound)
            })
            .collect();
        let mut order: Vec<usize> = (0..traverses.len()).collect();
        order.sort_by(|&a, &b| bounded[b].1.total_cmp(&bounded[a].1).then(a.cmp(&b)));
        let mut largest: Vec<Option<(f64, TestedRow)>> = vec![None; traverses.len()];
        let mut found: Option<f64> = None;
        // The unbounded first, all at once; then a few at a time until the
        // next bound is below the largest |w| found.
        let unbounded = order.partition_point(|&k| bounded[k].1 == f64::INFINITY);
        let chunk = TRAVERSES_AT_ONCE;
        let mut next = 0;
        while next < order.len() {
            if next >= unbounded
                && let Some(m) = found
                && bounded[order[next]].1 < m
            {
                break;
            }
            let end = if next < unbounded {
                unbounded
            } else {
                (next + chunk).min(order.len())
            };
            let tested: Vec<Tested> = order[next..end]
                .par_iter()
                .map(|&k| {
                    let (rows, bound) = tested_with_bound(net, traverses[k], &bounded[k].0);
                    (k, largest_in(&rows), bound)
                })
                .collect();
            for (k, best, bound) in tested {
                if let Some((w, _)) = best {
                    found = Some(found.map_or(w, |m| m.max(w)));
                }
                largest[k] = best;
                let id = traverses[k].id.clone();
                match bound {
                    Some(b) => {
                        self.traverses.insert(id, Arc::new(b));
                    }
                    None => {
                        self.traverses.remove(&id);
                    }
                }
            }
            next = end;
        }
        self.last_tested.0 = next;
        summary(net, largest_in_order(&traverses, largest))
    }

    /// The largest station sigma of `net`, metres, equal to
    /// [`views::max_station_sigma_m`](crate::analysis::views::max_station_sigma_m): the stations in the order of their
    /// bounds (each one's sigma as last computed, at its latitude now)
    /// until the next is below the largest found.
    pub fn max_station_sigma_m(&mut self, net: &Network) -> f64 {
        let s = net.solution();
        self.align(s);
        let params = s.params();
        let ids = params.stations();
        let index = |id: &str| params.station(id).expect("listed station");
        let bounds: Vec<f64> = ids
            .par_iter()
            .enumerate()
            .map(|(n, id)| match self.stations.get(n) {
                Some((was, q)) if was == id => {
                    let q = [[q[0], 0.0], [0.0, q[1]]];
                    sigma_m_from(s, index(id), q) * (1.0 + SLACK)
                }
                _ => f64::INFINITY,
            })
            .collect();
        self.stations.truncate(ids.len());
        let mut order: Vec<usize> = (0..ids.len()).collect();
        order.sort_by(|&a, &b| bounds[b].total_cmp(&bounds[a]).then(a.cmp(&b)));
        let unbounded = order.partition_point(|&k| bounds[k] == f64::INFINITY);
        let chunk = STATIONS_AT_ONCE;
        let mut largest: f64 = 0.0;
        let mut next = 0;
        while next < order.len() {
            if next >= unbounded && bounds[order[next]] < largest {
                break;
            }
            let end = if next < unbounded {
                unbounded
            } else {
                (next + chunk).min(order.len())
            };
            let computed: Vec<(usize, [f64; 2], f64)> = order[next..end]
                .par_iter()
                .map(|&n| {
                    let i = index(&ids[n]);
                    let q = s.station_cofactor(i);
                    (n, [q[0][0], q[1][1]], sigma_m_from(s, i, q))
                })
                .collect();
            for (n, q, sigma) in computed {
                largest = largest.max(sigma);
                let entry = (ids[n].clone(), q);
                if n < self.stations.len() {
                    self.stations[n] = entry;
                } else {
                    // Stations are tested in bound order: fill the gap with
                    // entries that bound nothing.
                    self.stations
                        .resize(n, (Arc::from(""), [f64::INFINITY, f64::INFINITY]));
                    self.stations.push(entry);
                }
            }
            next = end;
        }
        self.last_tested.1 = next;
        largest
    }
}

/// The tests of `t`'s rows `rows` (at the current estimate), as
/// [`views::quality`](crate::analysis::views::quality) makes them, with their bound for later revisions
/// where there is one (the diagonal model).
fn tested_with_bound(
    net: &Network,
    t: &Traverse,
    rows: &[ObservationRow],
) -> (Vec<TestedRow>, Option<TraverseBound>) {
    if !net.model().correlation.is_off() {
        return (tested_rows_of(net, t, rows), None);
    }
    let s = net.solution();
    let forms = s.tested_forms(net.model(), t, rows);
    let tested = rows
        .iter()
        .zip(&forms)
        .map(|(row, f)| TestedRow::new(row, f.tested))
        .collect();
    let touched = touched_parameters(rows);
    let diag: Vec<f64> = touched.iter().map(|&i| s.cofactor(i, i)).collect();
    let bound = TraverseBound::new(rows, &forms, |i| {
        touched.binary_search(&i).map_or(f64::INFINITY, |k| diag[k])
    });
    (tested, Some(bound))
}
