//! A least-squares solution: estimate, cofactor matrix and bookkeeping.
//!
//! Both engines produce a [`Solution`]: the sequential one
//! ([`crate::sequential`]) updates it traverse by traverse, the batch one
//! ([`crate::batch`]) computes it from every observation at once. Views and
//! statistics ([`crate::views`]) only read it.
//!
//! Only the lower triangle of the cofactor matrix `Q` is kept current: the
//! rank-k update of the sequential engine writes nothing else.

use crate::params::ParameterSet;
use faer::Mat;

/// Estimate, cofactor matrix and the v'Pv bookkeeping of one network.
#[derive(Debug, Clone)]
pub struct Solution {
    /// The unknowns, their names and fixed approximate values X0.
    pub(crate) params: ParameterSet,
    /// Corrections x to X0 (internal units), so the estimate is X0 + x.
    pub(crate) x: Vec<f64>,
    /// Cofactor matrix (A'PA + P2)^-1 of the estimate; lower triangle valid.
    pub(crate) q: Mat<f64>,
    /// Rows reserved in `q`, so that growth is amortized instead of a copy of
    /// the whole matrix per traverse.
    pub(crate) capacity: usize,
    /// Running weighted sum of squared residuals v'Pv.
    pub(crate) vtpv: f64,
    /// Number of traverse observations (2 per point).
    pub(crate) n1: usize,
    /// Number of prior observations (5 per traverse, 2 per constraint).
    pub(crate) n2: usize,
}

impl Default for Solution {
    fn default() -> Self {
        Self {
            params: ParameterSet::default(),
            x: Vec::new(),
            q: Mat::zeros(0, 0),
            capacity: 0,
            vtpv: 0.0,
            n1: 0,
            n2: 0,
        }
    }
}

impl Solution {
    /// The parameters in index order.
    pub fn params(&self) -> &ParameterSet {
        &self.params
    }

    /// Number of parameters u.
    pub fn parameter_count(&self) -> usize {
        self.params.len()
    }

    /// Current estimate X0 + x of parameter `i`, internal units.
    pub fn value(&self, i: usize) -> f64 {
        self.params.x0(i) + self.x[i]
    }

    /// Element (i, j) of the cofactor matrix.
    pub fn cofactor(&self, i: usize, j: usize) -> f64 {
        if i >= j {
            self.q[(i, j)]
        } else {
            self.q[(j, i)]
        }
    }

    /// Standard deviation (a priori, unit weight) of parameter `i`.
    pub fn sigma(&self, i: usize) -> f64 {
        self.cofactor(i, i).max(0.0).sqrt()
    }

    /// Weighted sum of squared residuals.
    pub fn vtpv(&self) -> f64 {
        self.vtpv
    }

    /// Number of traverse observations n1.
    pub fn n1(&self) -> usize {
        self.n1
    }

    /// Number of prior observations n2.
    pub fn n2(&self) -> usize {
        self.n2
    }

    /// Degrees of freedom n1 + n2 - u.
    pub fn dof(&self) -> i64 {
        self.n1 as i64 + self.n2 as i64 - self.params.len() as i64
    }

    /// A posteriori variance of unit weight, `None` without redundancy.
    pub fn sigma0_squared(&self) -> Option<f64> {
        let dof = self.dof();
        (dof > 0).then(|| self.vtpv / dof as f64)
    }

    /// Quadratic form a Q a' of a sparse row.
    pub fn quadratic_form(&self, row: &[(usize, f64)]) -> f64 {
        let mut s = 0.0;
        for &(i, ai) in row {
            for &(j, aj) in row {
                s += ai * aj * self.cofactor(i, j);
            }
        }
        s
    }

    /// Grows `q` and `x` to `n` parameters, new entries zero. Reserves ahead so
    /// that a sequence of small growths costs amortized O(u^2) in all.
    pub(crate) fn grow(&mut self, n: usize) {
        if n > self.capacity {
            let cap = (n + n / 4).max(64);
            self.q.reserve(cap, cap);
            self.capacity = cap;
        }
        self.q.resize_with(n, n, |_, _| 0.0);
        self.x.resize(n, 0.0);
    }

    /// Drops every parameter from index `n` on (rollback of a failed update).
    pub(crate) fn truncate(&mut self, n: usize) {
        self.q.truncate(n, n);
        self.x.truncate(n);
        self.params.truncate(n);
    }
}
