//! A least-squares solution: estimate, cofactor matrix and bookkeeping.
//!
//! Both engines produce a [`Solution`]: the sequential one
//! ([`crate::sequential`]) updates it traverse by traverse, the batch one
//! ([`crate::batch`]) computes it from every observation at once. Views and
//! statistics ([`crate::views`]) only read it.
//!
//! A solution keeps its cofactors in one of two forms ([`Engine`]):
//!
//! - **dense**: the whole cofactor matrix `Q`, of which only the lower
//!   triangle is kept current (the rank-k update of the sequential engine
//!   writes nothing else);
//! - **blocked** ([`crate::blocked`]): Helmert blocking, a dense `Q` over the
//!   junction parameters and each inner station's conditional given them.
//!
//! Both answer every cofactor exactly; [`Solution::cofactor`] hides which.

mod codec;

use crate::blocked::Blocks;
use crate::params::ParameterSet;
use faer::Mat;
use serde::{Deserialize, Serialize};

/// Which form a network's solution keeps its cofactors in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// Dense below [`AUTO_BLOCKED_FROM`] parameters, blocked from there on.
    #[default]
    Auto,
    /// Always the dense `Q` (cost per traverse grows as u^2).
    Dense,
    /// Always Helmert blocking (cost per traverse grows as the square of the
    /// junction count, a few per cent of u in an area survey).
    Blocked,
}

/// Parameter count from which [`Engine::Auto`] turns to the blocked form:
/// where the benchmark (`docs/performance.md`) shows it ahead.
pub const AUTO_BLOCKED_FROM: usize = 1000;

impl std::str::FromStr for Engine {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Engine::Auto),
            "dense" => Ok(Engine::Dense),
            "blocked" => Ok(Engine::Blocked),
            _ => Err(format!("unknown engine `{s}` (auto, dense or blocked)")),
        }
    }
}

/// Estimate, cofactor matrix and the v'Pv bookkeeping of one network.
#[derive(Debug)]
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
    /// The blocked form, when the solution keeps one (then `q` is empty).
    pub(crate) blocks: Option<Box<Blocks>>,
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
            blocks: None,
        }
    }
}

impl Clone for Solution {
    /// Copies the lower triangle of `Q` column by column into a matrix with
    /// the same reserved capacity. (faer's own clone copies element by
    /// element into an exact fit, so the next growth would reallocate and
    /// copy the whole matrix again: that cost a service, which clones the
    /// solution on every write, a full copy of `Q` per promoted station.)
    fn clone(&self) -> Self {
        let n = self.q.nrows();
        let cap = self.capacity.max(n);
        let mut q = Mat::<f64>::zeros(0, 0);
        q.reserve(cap, cap);
        q.resize_with(n, n, |_, _| 0.0);
        for j in 0..n {
            q.col_mut(j)
                .subrows_mut(j, n - j)
                .copy_from(self.q.col(j).subrows(j, n - j));
        }
        Self {
            params: self.params.clone(),
            x: self.x.clone(),
            q,
            capacity: cap,
            vtpv: self.vtpv,
            n1: self.n1,
            n2: self.n2,
            blocks: self.blocks.clone(),
        }
    }
}

impl Solution {
    /// An empty solution that keeps its cofactors in Helmert blocks.
    pub fn blocked() -> Self {
        Self {
            blocks: Some(Box::default()),
            ..Self::default()
        }
    }

    /// An empty solution of the form `engine` starts in.
    pub fn for_engine(engine: Engine) -> Self {
        match engine {
            Engine::Blocked => Self::blocked(),
            Engine::Auto | Engine::Dense => Self::default(),
        }
    }

    /// Whether the cofactors are kept in Helmert blocks.
    pub fn is_blocked(&self) -> bool {
        self.blocks.is_some()
    }

    /// Number of junction parameters of a blocked solution (all of them
    /// when dense).
    pub fn junction_count(&self) -> usize {
        self.blocks
            .as_ref()
            .map_or(self.params.len(), |b| b.junctions.params.len())
    }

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
        if let Some(b) = &self.blocks {
            b.cofactor(i, j)
        } else if i >= j {
            self.q[(i, j)]
        } else {
            self.q[(j, i)]
        }
    }

    /// The block of the cofactor matrix over `indices` (ascending): what the
    /// correlated tests of a traverse need. Dense: read column by column
    /// from the lower triangle, so that each column of `Q` is walked once
    /// downwards. Blocked: at once, `D + Z Q_CC Z'` over the junctions the
    /// parameters involve ([`crate::blocked`]), instead of a product over
    /// the junctions for each entry between inner stations (5k, tau 30
    /// min: 163 parameters, 51.7 ms entry by entry, 0.6 ms as a block).
    ///
    /// ```
    /// use isnet::model::{ModelConfig, Traverse, TraverseInput};
    /// use isnet::solution::Solution;
    /// let input: TraverseInput = serde_json::from_str(r#"{"id": "T1", "points": [
    ///   {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
    ///   {"station": "B", "time": "1980-06-10T14:30:00Z", "lat": 49.2, "lon": -98.0}]}"#).unwrap();
    /// let t = Traverse::from_input(&input, |_| false).unwrap();
    /// let mut s = Solution::default();
    /// s.add_traverse(&ModelConfig::default(), &t).unwrap();
    /// let idx = [0, 2, 5, 8];
    /// let q = s.cofactor_block(&idx);
    /// for (a, &i) in idx.iter().enumerate() {
    ///     for (b, &j) in idx.iter().enumerate() {
    ///         assert_eq!(q[(a, b)], s.cofactor(i, j));
    ///     }
    /// }
    /// ```
    pub fn cofactor_block(&self, indices: &[usize]) -> faer::Mat<f64> {
        if let Some(b) = &self.blocks {
            return b.cofactor_block(indices);
        }
        let k = indices.len();
        let mut q = faer::Mat::<f64>::zeros(k, k);
        for b in 0..k {
            for a in b..k {
                let v = self.cofactor(indices[a], indices[b]);
                q[(a, b)] = v;
                q[(b, a)] = v;
            }
        }
        q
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

    /// The 2 x 2 cofactor block of the station whose latitude is index `i`.
    pub fn station_cofactor(&self, i: usize) -> [[f64; 2]; 2] {
        if let Some(b) = &self.blocks {
            return b.station_cofactor(i);
        }
        let off = self.cofactor(i, i + 1);
        [
            [self.cofactor(i, i), off],
            [off, self.cofactor(i + 1, i + 1)],
        ]
    }

    /// Quadratic forms a Q a' of sparse rows, one per row: faster than
    /// [`Solution::quadratic_form`] row by row for a blocked solution.
    pub fn quadratic_forms(&self, rows: &[&[(usize, f64)]]) -> Vec<f64> {
        match &self.blocks {
            Some(b) => b.quadratic_forms(rows),
            None => rows.iter().map(|r| self.quadratic_form(r)).collect(),
        }
    }

    /// Quadratic form a Q a' of a sparse row.
    pub fn quadratic_form(&self, row: &[(usize, f64)]) -> f64 {
        if let Some(b) = &self.blocks {
            return b.quadratic_forms(&[row])[0];
        }
        let mut s = 0.0;
        for &(i, ai) in row {
            for &(j, aj) in row {
                s += ai * aj * self.cofactor(i, j);
            }
        }
        s
    }

    /// The product `Q g` of the full cofactor matrix with a vector, in
    /// O(u^2) dense (from the lower triangle) and O(u_J^2 + u) blocked.
    ///
    /// ```
    /// use isnet::model::{ModelConfig, Traverse, TraverseInput};
    /// use isnet::solution::Solution;
    /// let input: TraverseInput = serde_json::from_str(r#"{"id": "T1", "points": [
    ///   {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
    ///   {"station": "B", "time": "1980-06-10T14:30:00Z", "lat": 49.2, "lon": -98.0}]}"#).unwrap();
    /// let t = Traverse::from_input(&input, |_| false).unwrap();
    /// let mut s = Solution::default();
    /// s.add_traverse(&ModelConfig::default(), &t).unwrap();
    /// let u = s.parameter_count();
    /// let g: Vec<f64> = (0..u).map(|i| (i as f64).sin()).collect();
    /// let qg = s.cofactor_product(&g);
    /// for i in 0..u {
    ///     let direct: f64 = (0..u).map(|j| s.cofactor(i, j) * g[j]).sum();
    ///     // Same sums in another order: rounding only.
    ///     assert!((qg[i] - direct).abs() <= 1e-12 * direct.abs().max(1e-6));
    /// }
    /// ```
    pub fn cofactor_product(&self, g: &[f64]) -> Vec<f64> {
        if let Some(b) = &self.blocks {
            return b.cofactor_product(g);
        }
        let n = self.q.nrows();
        let mut y = vec![0.0; n];
        for j in 0..n {
            let col = &self.q.col_as_slice(j)[j..];
            let gj = g[j];
            let mut s = col[0] * gj;
            for (k, &q) in col.iter().enumerate().skip(1) {
                y[j + k] += q * gj;
                s += q * g[j + k];
            }
            y[j] += s;
        }
        y
    }

    /// Replaces the corrections x (to the same X0), keeping every form's
    /// copy of the estimate in step.
    pub(crate) fn set_estimate(&mut self, x: Vec<f64>) {
        if let Some(b) = &mut self.blocks {
            b.set_estimate(&x);
        }
        self.x = x;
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

    /// Keeps, of the parameters from index `start` on, those with `keep` set,
    /// in order: `Q`, `x` and the parameter set shrink together. Only the
    /// rows from `start` on move, so the cost is O(start) per kept index.
    pub(crate) fn retain_tail(&mut self, start: usize, keep: &[bool]) {
        let kept: Vec<usize> = (0..keep.len())
            .filter(|&k| keep[k])
            .map(|k| start + k)
            .collect();
        for (r, &old) in kept.iter().enumerate() {
            let new = start + r;
            if new != old {
                for c in 0..start {
                    self.q[(new, c)] = self.q[(old, c)];
                }
            }
            for (rc, &oldc) in kept[..=r].iter().enumerate() {
                self.q[(new, start + rc)] = self.q[(old, oldc)];
            }
            self.x[new] = self.x[old];
        }
        let n = start + kept.len();
        self.q.truncate(n, n);
        self.x.truncate(n);
        self.params.retain_tail(start, keep);
    }

    /// Drops every parameter from index `n` on (rollback of a failed update).
    pub(crate) fn truncate(&mut self, n: usize) {
        self.q.truncate(n, n);
        self.x.truncate(n);
        self.params.truncate(n);
    }
}
