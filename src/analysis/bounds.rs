//! What earlier revisions' quality summaries bound: the largest |w| and the
//! largest station sigma of the next revision, found by testing only the
//! traverses and stations that could hold them.
//!
//! Every write answers with the quality summary, whose largest |w| needs
//! every residual's cofactor `a Q' a'`: at 100,364 parameters that was
//! 369 ms of a write, and every station's sigma 112 ms more. Yet between
//! two revisions of one cofactor epoch ([`Solution::cofactor_epoch`](crate::core::solution::Solution::cofactor_epoch): the
//! network only gained traverses or constraints) `Q` only decreases in the
//! Loewner order, so every observation's `q_vv` grows and every station's
//! sigma shrinks. What a row's test was at an earlier revision therefore
//! bounds it now, up to the change of the row's own coefficients since,
//! which is bounded too (below). The traverses are tested in the order of
//! their bounds, largest first, until the next bound is below the largest
//! |w| found: the rest cannot hold it. Under the diagonal model each row's
//! bound is its own, so of a traverse tested once some |w| is found only
//! the rows whose bound is not below it are tested, and the others keep
//! their entries of the bound: a reverse run raises the bounds of the
//! traverses it crosses through the few rows near the new crossings, whose
//! `q_vv` grew (at 21,620 parameters the summary's last-10 median went from
//! 14.7 and 17.9 ms to 6.9 and 6.3, alternating builds). The answer is that of
//! [`views::quality`](crate::analysis::views::quality) bit for bit: the
//! same rows are tested the same way, and those skipped are strictly below
//! the maximum; the bounds decide only how much is tested. A new epoch (a
//! delete, a batch solve, a changed or removed constraint, a cofactor
//! refresh, the switch to the blocked engine, a restart from a snapshot)
//! starts without.
//!
//! The bounds hold along one line of states, each the one before with
//! observations added: a [`Bounds`] must only ever be given the next
//! revision of the network it was last given (the service keeps one with
//! each served state, and a failed write drops the copy with its bounds).
//! As a guard, it forgets its bounds when the revision or the number of
//! observations goes down.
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
//! bound is tight. A row that is uncontrolled (`q_vv = 0`) has no bound,
//! and its traverse is tested; one whose row as entered was
//! (`sigma^2 <= a0 Q a0'`) has none once its coefficients move.
//!
//! Rounding: `q_vv` is formed as `sigma^2 - a Q' a'`, whose terms reach
//! `(sum_j |a_j| sqrt(Q_jj))^2` before they cancel, and the cofactors of
//! two revisions differ by the roundings of the updates between them as
//! well as by information. Each `q_vv` (or `(P Q_vv P)_ii`) a bound is
//! built from is therefore lowered by [`ROUNDING`] times the size of those
//! terms, and every bound widened by [`SLACK`] = 1e-6 relative.
//!
//! # The bound of one component block (correlated model)
//!
//! There `w_i = (P v)_i / sqrt((P Q_vv P)_ii)` over the rows of one
//! component of a traverse, and with the block's own rows replaced
//! ([`crate::core::solution::Solution::tested_cofactor_blocks`]),
//! `P Q_vv P = M^-1` with `M = Sigma + A Q_o A'`, `Q_o` the cofactors
//! without the block as it entered. At a later revision `Q_o` is smaller
//! and `A = A_k + D`, so for any e > 0
//!
//! ```text
//! M <= (1 + e) M_k + (1 + 1/e) D Q_o^k D' <= gamma M_k,   gamma = (1 + sqrt(t / lambda))^2,
//! ```
//!
//! with `t >= lambda_max(D Q_o^k D')` (the sum over the block's rows of
//! `(sum_j |d_j| sqrt(Q_o,jj))^2`) and `lambda <= lambda_min(Sigma)`
//! (`1 / ||P||_inf`), since `D Q_o D' <= t I <= (t / lambda) M_k`. Then
//! `(M^-1)_ii >= (M_k^-1)_ii / gamma` bounds the denominator, and `P v` is
//! computed at the current estimate. `Q_o,jj <= Q_jj trace(Sigma C^-1)`
//! with `C = Sigma - A0 Q A0'` (`Q_o <= Q / (1 - rho)`, `rho` the largest
//! eigenvalue of `P^1/2 A0 Q A0' P^1/2`, and `1 / (1 - rho)` is at most
//! that trace); a block that alone determines something has `C` singular,
//! and no bound where its coefficients moved.

use crate::analysis::views::{
    Quality, TestedRow, correlated_tests, current_rows, largest_in, largest_in_order, sigma_m_from,
    summary,
};
use crate::core::correlation::{BlockTest, component_factors};
use crate::core::observation::{ObservationRow, touched_parameters};
use crate::core::solution::{TestedBlocks, TestedForm};
use crate::core::survey::Traverse;
use crate::network::Network;
use faer::Mat;
use rayon::prelude::*;
use std::borrow::Borrow;
use std::collections::HashMap;
use std::sync::Arc;

/// Relative widening of every bound, for rounding (module docs).
pub const SLACK: f64 = 1e-6;

/// How many roundings of the largest term a `q_vv` a bound is built from
/// is lowered by (module docs): 1e4 unit roundoffs, 2.2e-12 of the terms.
/// At r = 1e-6 with terms 100 times `sigma^2` that is 2.2e-4 of `q_vv`, a
/// bound on w looser by 1.1e-4 (it tests hardly more), and far more than
/// the roundings of a few thousand updates.
pub const ROUNDING: f64 = 1e4 * f64::EPSILON;

/// How many bounded traverses are tested at once (in parallel) before the
/// next bound is compared with the largest |w| found: one per thread of
/// this machine's two, since every test past the one that shows the next
/// bound below the maximum is wasted. With four the last ten writes of the
/// 5k survey tested 5 to 14 traverses (0.2 ms each), with two 5 to 12. A
/// constant, so that what is tested does not depend on the machine.
const TRAVERSES_AT_ONCE: usize = 2;

/// How many bounded stations' cofactors are computed at once, likewise (a
/// station's block is a small part of a traverse's tests): after a reverse
/// run of the 5k survey two chunks of 32 settle the largest sigma, where
/// one chunk of 128 had been computed.
const STATIONS_AT_ONCE: usize = 32;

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
    /// The revision and the number of observations (with priors) the
    /// bounds were last used at: neither goes down along one line of states
    /// of an epoch (module docs).
    last_seen: (u64, usize),
}

impl std::fmt::Debug for Bounds {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bounds")
            .field("epoch", &self.epoch)
            .field("traverses", &self.traverses.len())
            .field("stations", &self.stations.len())
            .field("last_tested", &self.last_tested)
            .field("last_seen", &self.last_seen)
            .finish()
    }
}

/// A traverse tested: its index, its largest |w| with the row, and its new
/// bound.
type Tested = (usize, Option<(f64, TestedRow)>, Option<TraverseBound>);

/// One traverse's rows as tested at some revision (module docs).
#[derive(Debug)]
struct TraverseBound {
    /// Every row's coefficients `a_k` in row order, with their parameters:
    /// rows of another shape bound nothing.
    coefficients: Vec<(usize, f64)>,
    /// Per coefficient, the bound on `sqrt(Q_o,jj)` of its row's (or its
    /// component block's) `Q_o`; infinite where that is unbounded.
    reach: Vec<f64>,
    /// What the rows' tests were.
    tests: Tests,
}

/// The tests of a traverse's rows as they were, for [`TraverseBound`].
#[derive(Debug)]
enum Tests {
    /// Per row, `sqrt(s_k)` (diagonal model); infinite where uncontrolled.
    Diagonal(Vec<f64>),
    /// Per component block (latitudes, longitudes), `(P Q_vv P)_ii` of
    /// each of its rows, and a lower bound on the smallest eigenvalue of
    /// the block's covariance (correlated model).
    Correlated([(Vec<f64>, f64); 2]),
}

impl TraverseBound {
    /// The rows' coefficients and reaches, given per row the widening of
    /// `Q_o` over `Q` (`Q_o <= widening Q` over the row's parameters;
    /// infinite or `None`: unbounded) and the cofactor diagonal `diag`.
    fn coefficients_and_reach<R: Borrow<ObservationRow>>(
        rows: &[R],
        widening: impl Fn(usize) -> Option<f64>,
        diag: &impl Fn(usize) -> f64,
    ) -> (Vec<(usize, f64)>, Vec<f64>) {
        let mut coefficients = Vec::with_capacity(7 * rows.len());
        let mut reach = Vec::with_capacity(7 * rows.len());
        for (n, row) in rows.iter().map(Borrow::borrow).enumerate() {
            let widening = widening(n).filter(|w| w.is_finite() && *w > 0.0);
            for &(i, a) in &row.coefficients {
                coefficients.push((i, a));
                reach.push(widening.map_or(f64::INFINITY, |w| (diag(i).max(0.0) * w).sqrt()));
            }
        }
        (coefficients, reach)
    }

    /// The diagonal model's bound from the rows `rows` were tested with,
    /// their forms `forms` and the cofactor diagonal `diag` of every
    /// parameter they touch.
    fn diagonal<R: Borrow<ObservationRow>>(
        rows: &[R],
        forms: &[TestedForm],
        diag: impl Fn(usize) -> f64,
    ) -> Self {
        let root_s = rows
            .iter()
            .map(Borrow::borrow)
            .zip(forms)
            .map(|(row, form)| {
                let var = row.sigma * row.sigma;
                // q_vv lowered by its rounding (module docs).
                let qvv = var - form.tested - ROUNDING * (var + terms(row, &diag));
                // Without the replacement (`as_entered` is None) the tested
                // form is not the one the bound is of: no bound.
                if qvv > 0.0 && form.as_entered.is_some() {
                    (var * var / qvv - var).max(0.0).sqrt()
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        // Q_o,jj <= Q_jj sigma^2 / (sigma^2 - a0 Q a0') (module docs); a0 Q a0'
        // is not negative but for rounding.
        let (coefficients, reach) = Self::coefficients_and_reach(
            rows,
            |n| {
                let sigma = rows[n].borrow().sigma;
                let var = sigma * sigma;
                forms[n].as_entered.map(|q0| var / (var - q0.max(0.0)))
            },
            &diag,
        );
        Self {
            coefficients,
            reach,
            tests: Tests::Diagonal(root_s),
        }
    }

    /// The correlated model's bound from the rows `rows` were tested with,
    /// their cofactor blocks `blocks`, the block tests `tests` and the
    /// weight matrices `weight` of the two components.
    fn correlated(
        rows: &[ObservationRow],
        blocks: &TestedBlocks,
        tests: &[BlockTest; 2],
        weight: &[Mat<f64>; 2],
    ) -> Self {
        let diag = |i: usize| {
            blocks
                .touched
                .binary_search(&i)
                .map_or(f64::INFINITY, |k| blocks.diag[k])
        };
        // Row 2j + c is of component c.
        let (coefficients, reach) =
            Self::coefficients_and_reach(rows, |n| blocks.removal[n % 2], &diag);
        let block = |c: usize| {
            // lambda_min(Sigma) = 1 / lambda_max(P) >= 1 / ||P||_inf.
            let p = &weight[c];
            let norm = (0..p.nrows())
                .map(|i| (0..p.ncols()).map(|j| p[(i, j)].abs()).sum::<f64>())
                .fold(0.0, f64::max);
            // (P Q_vv P)_ii lowered by its rounding: the terms of P B P reach
            // ||P||_inf^2 times the largest of B's (module docs).
            let scale = (c..rows.len())
                .step_by(2)
                .map(|i| rows[i].sigma * rows[i].sigma + terms(&rows[i], &diag))
                .fold(0.0, f64::max);
            let margin = ROUNDING * norm * norm * scale;
            let pqvvp = tests[c].pqvvp.iter().map(|q| q - margin).collect();
            (pqvvp, 1.0 / norm)
        };
        Self {
            coefficients,
            reach,
            tests: Tests::Correlated([block(0), block(1)]),
        }
    }

    /// Under the diagonal model, each row's own bound on |w| (without the
    /// slack), given each row's `moved`; `None` when the rows are not those
    /// bounded. A row's bound is its own: rows whose bound is below the
    /// largest |w| found need no test ([`Bounds::quality`]).
    fn diagonal_row_bounds(&self, rows: &[ObservationRow], moved: &[f64]) -> Option<Vec<f64>> {
        let Tests::Diagonal(root_s) = &self.tests else {
            return None;
        };
        (root_s.len() == rows.len()).then(|| {
            rows.iter()
                .zip(root_s)
                .zip(moved)
                .map(|((row, &root), &d)| {
                    let root = root + d;
                    let var = row.sigma * row.sigma;
                    row.misclosure.abs() * (var + root * root).sqrt() / var
                })
                .collect()
        })
    }

    /// Each row's bound on |w| with the slack (diagonal model; `None` when
    /// the rows are not those bounded): what [`TraverseBound::bound`] takes
    /// the largest of, a not-a-number bound unbounded.
    fn row_bounds(&self, rows: &[ObservationRow]) -> Option<Vec<f64>> {
        let moved = self.moved(rows)?;
        let bounds = self.diagonal_row_bounds(rows, &moved)?;
        Some(
            bounds
                .into_iter()
                .map(|b| nan_is_unbounded(0.0, b) * (1.0 + SLACK))
                .collect(),
        )
    }

    /// This bound with the rows `which` (ascending) replaced by those of
    /// `fresh`, made from them alone when they were tested again: each
    /// row's entries bound that row by themselves (module docs), whichever
    /// revision of the epoch they were taken at. `rows` are the
    /// traverse's rows now, with which this bound is aligned (its
    /// [`TraverseBound::row_bounds`] were `Some`). `None` unless both are
    /// of the diagonal model, as row bounds always are.
    fn renewed(
        &self,
        fresh: &TraverseBound,
        which: &[usize],
        rows: &[ObservationRow],
    ) -> Option<Self> {
        let (Tests::Diagonal(old_root), Tests::Diagonal(new_root)) = (&self.tests, &fresh.tests)
        else {
            return None;
        };
        let mut coefficients = Vec::with_capacity(self.coefficients.len());
        let mut reach = Vec::with_capacity(self.reach.len());
        let mut root_s = Vec::with_capacity(rows.len());
        let (mut at_old, mut at_new, mut j) = (0, 0, 0);
        for (n, row) in rows.iter().enumerate() {
            let len = row.coefficients.len();
            if which.get(j) == Some(&n) {
                coefficients.extend_from_slice(&fresh.coefficients[at_new..at_new + len]);
                reach.extend_from_slice(&fresh.reach[at_new..at_new + len]);
                root_s.push(new_root[j]);
                at_new += len;
                j += 1;
            } else {
                coefficients.extend_from_slice(&self.coefficients[at_old..at_old + len]);
                reach.extend_from_slice(&self.reach[at_old..at_old + len]);
                root_s.push(old_root[n]);
            }
            at_old += len;
        }
        Some(Self {
            coefficients,
            reach,
            tests: Tests::Diagonal(root_s),
        })
    }

    /// Per row of `rows`, the bound on the `Q_o`-norm of its change since it
    /// was tested, `sum_j |d_j| sqrt(Q_o,jj)`; `None` when the rows are not
    /// those bounded.
    fn moved(&self, rows: &[ObservationRow]) -> Option<Vec<f64>> {
        let mut k = 0;
        let mut moved = Vec::with_capacity(rows.len());
        for row in rows {
            let mut norm = 0.0;
            for &(i, a) in &row.coefficients {
                let &(j, was) = self.coefficients.get(k)?;
                if i != j {
                    return None;
                }
                let d = (a - was).abs();
                // An unchanged coefficient adds nothing, however far Q_o
                // reaches along it.
                if d != 0.0 {
                    norm += d * self.reach[k];
                }
                k += 1;
            }
            moved.push(norm);
        }
        (k == self.coefficients.len()).then_some(moved)
    }

    /// The bound on |w| of every row of `rows` (the traverse's rows at the
    /// current estimate) in a later state of the epoch, given the
    /// traverse's weight matrices under the correlated model; infinite
    /// when the rows are not those bounded.
    fn bound(&self, rows: &[ObservationRow], weight: Option<&[Mat<f64>; 2]>) -> f64 {
        let Some(moved) = self.moved(rows) else {
            return f64::INFINITY;
        };
        let largest = match (&self.tests, weight) {
            (Tests::Diagonal(_), None) => self
                .diagonal_row_bounds(rows, &moved)
                .map_or(f64::INFINITY, |b| b.into_iter().fold(0.0, nan_is_unbounded)),
            (Tests::Correlated(blocks), Some(weight)) => (0..2)
                .map(|c| {
                    let (pqvvp, lambda) = &blocks[c];
                    let block: Vec<usize> = (c..rows.len()).step_by(2).collect();
                    if block.len() != pqvvp.len() {
                        return f64::INFINITY;
                    }
                    // M <= gamma M_k with gamma = (1 + sqrt(t / lambda))^2,
                    // t >= lambda_max(D Q_o D') (module docs).
                    let t: f64 = block.iter().map(|&i| moved[i] * moved[i]).sum();
                    let gamma = (1.0 + (t / lambda).sqrt()).powi(2);
                    let p = &weight[c];
                    (0..block.len())
                        .map(|j| {
                            let pv: f64 = block
                                .iter()
                                .enumerate()
                                .map(|(l, &i)| p[(j, l)] * rows[i].misclosure)
                                .sum();
                            if pqvvp[j] > 0.0 {
                                pv.abs() * (gamma / pqvvp[j]).sqrt()
                            } else {
                                f64::INFINITY
                            }
                        })
                        .fold(0.0, nan_is_unbounded)
                })
                .fold(0.0, nan_is_unbounded),
            _ => f64::INFINITY,
        };
        largest * (1.0 + SLACK)
    }
}

/// `(sum_j |a_j| sqrt(Q_jj))^2` of `row`, given the cofactor diagonal
/// `diag`: how large the terms of `a Q a'` can be (`|Q_ij| <= sqrt(Q_ii
/// Q_jj)`), the scale of its rounding.
fn terms(row: &ObservationRow, diag: &impl Fn(usize) -> f64) -> f64 {
    let root: f64 = row
        .coefficients
        .iter()
        .map(|&(i, a)| a.abs() * diag(i).max(0.0).sqrt())
        .sum();
    root * root
}

/// The larger of `a` and `b`; infinite if `b` is not a number (a bound
/// that cannot be computed bounds nothing).
fn nan_is_unbounded(a: f64, b: f64) -> f64 {
    if b.is_nan() { f64::INFINITY } else { a.max(b) }
}

impl Bounds {
    /// How many traverses the last [`Bounds::quality`] tested, and how many
    /// stations' cofactors the last [`Bounds::max_station_sigma_m`]
    /// computed.
    pub fn last_tested(&self) -> (usize, usize) {
        self.last_tested
    }

    /// Forgets bounds of another cofactor epoch than `net`'s, or of a later
    /// state of it (module docs).
    fn align(&mut self, net: &Network) {
        let s = net.solution();
        let seen = (net.revision(), s.n1() + s.n2());
        if self.epoch != s.cofactor_epoch()
            || seen.0 < self.last_seen.0
            || seen.1 < self.last_seen.1
        {
            *self = Self {
                epoch: s.cofactor_epoch(),
                ..Self::default()
            };
        }
        self.last_seen = seen;
    }

    /// The quality summary of `net`, equal to [`views::quality`](crate::analysis::views::quality), testing
    /// the traverses in the order of their bounds until none left can hold
    /// the largest |w|; the bounds are renewed from what was tested.
    pub fn quality(&mut self, net: &Network) -> Quality {
        self.align(net);
        let traverses: Vec<&Traverse> = net.traverses().collect();
        let bounded: Vec<Bounded> = traverses
            .par_iter()
            .map(|t| {
                let rows = current_rows(net, t);
                let old = self.traverses.get(&t.id);
                let (bound, rows_bound) = match old {
                    None => (f64::INFINITY, None),
                    Some(b) if net.model().correlation.is_off() => match b.row_bounds(&rows) {
                        Some(r) => (r.iter().copied().fold(0.0, nan_is_unbounded), Some(r)),
                        None => (f64::INFINITY, None),
                    },
                    // The weights, kept with the traverse since it was
                    // absorbed.
                    Some(b) => (
                        component_factors(net.model(), t)
                            .map_or(f64::INFINITY, |f| b.bound(&rows, Some(&f.weight))),
                        None,
                    ),
                };
                Bounded {
                    rows,
                    bound,
                    rows_bound,
                    old: old.cloned(),
                }
            })
            .collect();
        let mut order: Vec<usize> = (0..traverses.len()).collect();
        order.sort_by(|&a, &b| {
            bounded[b]
                .bound
                .total_cmp(&bounded[a].bound)
                .then(a.cmp(&b))
        });
        let mut largest: Vec<Option<(f64, TestedRow)>> = vec![None; traverses.len()];
        let mut found: Option<f64> = None;
        // The unbounded first, all at once; then a few at a time until the
        // next bound is below the largest |w| found.
        let unbounded = order.partition_point(|&k| bounded[k].bound == f64::INFINITY);
        let chunk = TRAVERSES_AT_ONCE;
        let mut next = 0;
        while next < order.len() {
            if next >= unbounded
                && let Some(m) = found
                && bounded[order[next]].bound < m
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
                    let (rows, bound) = tested_with_bound(net, traverses[k], &bounded[k], found);
                    (k, largest_in(&rows), bound)
                })
                .collect();
            for (k, best, bound) in tested {
                // (A w that is not a number, from cofactors that are not,
                // which the engines do not make, would be passed over here
                // and could be kept by the full summary.)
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
        self.align(net);
        let s = net.solution();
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

/// One traverse's rows at the current estimate and what its bound of an
/// earlier revision says of them.
struct Bounded {
    /// The rows at the current estimate.
    rows: Vec<ObservationRow>,
    /// The bound on the largest |w| of its rows (infinite: none).
    bound: f64,
    /// Under the diagonal model, each row's bound, when the traverse has
    /// one: only the rows that could hold the largest |w| are tested.
    rows_bound: Option<Vec<f64>>,
    /// The bound those came from, whose entries the rows not tested keep.
    old: Option<Arc<TraverseBound>>,
}

/// The tests of `t`'s rows (at the current estimate), as
/// [`views::quality`](crate::analysis::views::quality) makes them, with
/// their bound for later revisions where there is one. Under the diagonal
/// model, when the rows have bounds of their own and some |w| was found
/// already (`found`), only the rows whose bound is not below it are
/// tested: the others cannot hold the largest |w| (nor tie it), and keep
/// their entries of the old bound. After a reverse run of the 20k survey
/// the traverses it crosses had bounds of 4 to 37 against their largest
/// |w| of 2.4 to 3.9, from a few rows near the new crossings whose `q_vv`
/// grew.
fn tested_with_bound(
    net: &Network,
    t: &Traverse,
    bounded: &Bounded,
    found: Option<f64>,
) -> (Vec<TestedRow>, Option<TraverseBound>) {
    let s = net.solution();
    let model = net.model();
    let rows = &bounded.rows;
    if !model.correlation.is_off() {
        let blocks = s.tested_cofactor_blocks(model, t, rows, true).ok();
        let (tested, tests) = correlated_tests(model, t, rows, blocks.as_ref().map(|b| &b.blocks));
        let bound =
            match (blocks, tests, component_factors(model, t)) {
                (Some(blocks), [Some(lat), Some(lon)], Ok(factors)) => Some(
                    TraverseBound::correlated(rows, &blocks, &[lat, lon], &factors.weight),
                ),
                _ => None,
            };
        return (tested, bound);
    }
    // The rows to test, with the bound the others keep their entries of.
    let (which, old): (Vec<usize>, _) = match (&bounded.rows_bound, &bounded.old, found) {
        (Some(row_bounds), Some(old), Some(m)) => (
            // Not below: were either not a number, the row is tested.
            (0..rows.len())
                .filter(|&n| row_bounds[n].partial_cmp(&m) != Some(std::cmp::Ordering::Less))
                .collect(),
            Some(old),
        ),
        _ => ((0..rows.len()).collect(), None),
    };
    let subset: Vec<&ObservationRow> = which.iter().map(|&n| &rows[n]).collect();
    let forms = s.tested_forms_of(model, t, rows, &which);
    let tested = subset
        .iter()
        .zip(&forms)
        .map(|(&row, f)| TestedRow::new(row, f.tested))
        .collect();
    let touched = touched_parameters(subset.iter().copied());
    let diag: Vec<f64> = touched.iter().map(|&i| s.cofactor(i, i)).collect();
    let fresh = TraverseBound::diagonal(&subset, &forms, |i| {
        touched.binary_search(&i).map_or(f64::INFINITY, |k| diag[k])
    });
    // (Were the old bound not renewable, the fresh one alone, of fewer rows
    // than the traverse's, would bound nothing: the next summary tests it
    // whole.)
    let bound = match old.and_then(|old| old.renewed(&fresh, &which, rows)) {
        Some(renewed) => renewed,
        None => fresh,
    };
    (tested, Some(bound))
}
