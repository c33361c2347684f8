//! A least-squares solution: estimate, cofactor matrix and bookkeeping.
//!
//! Both engines produce a [`Solution`]: the sequential one updates it
//! traverse by traverse ([`Solution::add_traverse`]), the batch one
//! ([`crate::core::batch`]) computes it from every observation at once. Views and
//! statistics ([`crate::analysis::views`]) only read it.
//!
//! A solution keeps its cofactors in one of two forms ([`Engine`]; the enum
//! `Form` inside it):
//!
//! - `Form::Dense` ([`crate::core::dense`]): the whole cofactor matrix `Q`,
//!   of which only the lower triangle is kept current, and the sequential
//!   (Uotila) update on it;
//! - `Form::Blocked` ([`crate::core::blocked`]): Helmert blocking, a dense
//!   solution over the junction parameters and each inner group's
//!   conditional given them.
//!
//! Both answer every cofactor exactly; the methods of [`Solution`] dispatch
//! to the form and hide which. The engines layer as [`crate::core::factors`] ->
//! [`crate::core::dense`] -> [`crate::core::blocked`] -> `solution` -> [`crate::core::batch`],
//! [`crate::core::relinearization`] and [`crate::network`]: each imports only
//! the ones before it.

mod codec;
mod tested;

pub use tested::{TestedBlocks, TestedForm, relinearized_form};

use crate::core::blocked::{BlockedSolution, GroupProducts};
use crate::core::dense::{Absorbed, DenseSolution, TraverseUpdate};
use crate::core::error::Result;
use crate::core::linearization::Linearizations;
use crate::core::observation::{ObservationRow, TraverseEquations};
use crate::core::params::ParameterSet;
use crate::core::{
    model::ModelConfig,
    survey::{ControlPoint, Traverse},
};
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

/// Estimate, cofactors and the v'Pv bookkeeping of one network, in the
/// dense or the blocked form, with where each traverse's rows in the
/// cofactors were linearized.
#[derive(Debug, Clone)]
pub struct Solution {
    /// The form the cofactors are kept in.
    pub(crate) form: Form,
    /// Which cofactors these are: drawn anew whenever the cofactor matrix
    /// is made afresh (a new or decoded solution, a batch solve), and kept
    /// while it only gains observations (traverses and constraints), so
    /// that `Q` can only have decreased since an earlier state of the same
    /// epoch ([`Solution::cofactor_epoch`]).
    pub(crate) epoch: u64,
    /// Each traverse's linearization point in the cofactors: the estimate
    /// just after its update, or the batch estimate after a re-solve
    /// ([`crate::core::linearization`]). The tests of its rows correct `Q`
    /// for the change since.
    pub(crate) linearized: Linearizations,
}

/// The form of a solution's cofactors.
#[derive(Debug, Clone)]
pub(crate) enum Form {
    /// The whole cofactor matrix ([`crate::core::dense`]).
    Dense(DenseSolution),
    /// Helmert blocking ([`crate::core::blocked`]).
    Blocked(BlockedSolution),
}

impl Default for Form {
    /// An empty dense solution.
    fn default() -> Self {
        Form::Dense(DenseSolution::default())
    }
}

impl Default for Solution {
    /// An empty dense solution.
    fn default() -> Self {
        Self::from_form(Form::default())
    }
}

/// A cofactor epoch not drawn before in this process.
pub(crate) fn new_epoch() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

impl Solution {
    /// An empty solution that keeps its cofactors in Helmert blocks.
    pub fn blocked() -> Self {
        Self::from_form(Form::Blocked(BlockedSolution::default()))
    }

    /// A solution of `form` with no traverse's linearization recorded.
    pub(crate) fn from_form(form: Form) -> Self {
        Self {
            form,
            epoch: new_epoch(),
            linearized: Linearizations::default(),
        }
    }

    /// The epoch of the cofactors: two states of one epoch hold the same
    /// observations' rows as they entered, the later with more, so that
    /// its `Q` is the smaller in the Loewner order (every quadratic form
    /// `a Q a'` is at most the earlier one's). What the quality summary's
    /// bounds from earlier revisions rely on
    /// ([`crate::analysis::bounds`]).
    pub fn cofactor_epoch(&self) -> u64 {
        self.epoch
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
        matches!(self.form, Form::Blocked(_))
    }

    /// Number of junction parameters of a blocked solution (all of them
    /// when dense).
    pub fn junction_count(&self) -> usize {
        match &self.form {
            Form::Dense(d) => d.params.len(),
            Form::Blocked(b) => b.junction_count(),
        }
    }

    /// The parameters in index order.
    pub fn params(&self) -> &ParameterSet {
        match &self.form {
            Form::Dense(d) => &d.params,
            Form::Blocked(b) => &b.params,
        }
    }

    /// The corrections x to X0 (internal units), so the estimate is X0 + x.
    pub(crate) fn x(&self) -> &[f64] {
        match &self.form {
            Form::Dense(d) => &d.x,
            Form::Blocked(b) => &b.x,
        }
    }

    /// Number of parameters u.
    pub fn parameter_count(&self) -> usize {
        self.params().len()
    }

    /// Current estimate X0 + x of parameter `i`, internal units.
    pub fn value(&self, i: usize) -> f64 {
        self.params().x0(i) + self.x()[i]
    }

    /// Element (i, j) of the cofactor matrix.
    pub fn cofactor(&self, i: usize, j: usize) -> f64 {
        match &self.form {
            Form::Dense(d) => d.cofactor(i, j),
            Form::Blocked(b) => b.blocks.cofactor(i, j),
        }
    }

    /// The block of the cofactor matrix over `indices` (ascending): what the
    /// correlated tests of a traverse need. Dense: read column by column
    /// from the lower triangle, so that each column of `Q` is walked once
    /// downwards. Blocked: at once, `D + Z Q_CC Z'` over the junctions the
    /// parameters involve ([`crate::core::blocked`]), instead of a product over
    /// the junctions for each entry between inner stations (5k, tau 30
    /// min: 163 parameters, 51.7 ms entry by entry, 0.6 ms as a block).
    ///
    /// ```
    /// use isnet::core::{model::ModelConfig, survey::{Traverse, TraverseInput}};
    /// use isnet::core::solution::Solution;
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
        match &self.form {
            Form::Dense(d) => d.cofactor_block(indices),
            Form::Blocked(b) => b.blocks.cofactor_block(indices),
        }
    }

    /// Standard deviation (a priori, unit weight) of parameter `i`.
    pub fn sigma(&self, i: usize) -> f64 {
        self.cofactor(i, i).max(0.0).sqrt()
    }

    /// Weighted sum of squared residuals.
    pub fn vtpv(&self) -> f64 {
        match &self.form {
            Form::Dense(d) => d.vtpv,
            Form::Blocked(b) => b.vtpv,
        }
    }

    /// Number of traverse observations n1.
    pub fn n1(&self) -> usize {
        match &self.form {
            Form::Dense(d) => d.n1,
            Form::Blocked(b) => b.n1,
        }
    }

    /// Number of prior observations n2.
    pub fn n2(&self) -> usize {
        match &self.form {
            Form::Dense(d) => d.n2,
            Form::Blocked(b) => b.n2,
        }
    }

    /// Degrees of freedom n1 + n2 - u.
    pub fn dof(&self) -> i64 {
        self.n1() as i64 + self.n2() as i64 - self.params().len() as i64
    }

    /// A posteriori variance of unit weight, `None` without redundancy.
    pub fn sigma0_squared(&self) -> Option<f64> {
        let dof = self.dof();
        (dof > 0).then(|| self.vtpv() / dof as f64)
    }

    /// The 2 x 2 cofactor block of the station whose latitude is index `i`.
    pub fn station_cofactor(&self, i: usize) -> [[f64; 2]; 2] {
        match &self.form {
            Form::Dense(d) => d.station_cofactor(i),
            Form::Blocked(b) => b.blocks.station_cofactor(i),
        }
    }

    /// Quadratic forms a Q a' of sparse rows, one per row: faster than
    /// [`Solution::quadratic_form`] row by row for a blocked solution.
    pub fn quadratic_forms(&self, rows: &[&[(usize, f64)]]) -> Vec<f64> {
        match &self.form {
            Form::Dense(d) => rows.iter().map(|r| d.quadratic_form(r)).collect(),
            Form::Blocked(b) => b.blocks.quadratic_forms(rows),
        }
    }

    /// Quadratic form a Q a' of a sparse row.
    pub fn quadratic_form(&self, row: &[(usize, f64)]) -> f64 {
        match &self.form {
            Form::Dense(d) => d.quadratic_form(row),
            Form::Blocked(b) => b.blocks.quadratic_forms(&[row])[0],
        }
    }

    /// The product `Q g` of the full cofactor matrix with a vector, in
    /// O(u^2) dense (from the lower triangle) and O(u_J^2 + u) blocked.
    /// The blocked form reads its groups from their flat copy, made for
    /// the call when a group changed since [`Solution::prepare_products`]
    /// last made it.
    ///
    /// ```
    /// use isnet::core::{model::ModelConfig, survey::{Traverse, TraverseInput}};
    /// use isnet::core::solution::Solution;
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
        self.cofactor_products().apply(g)
    }

    /// Brings the blocked form's flat copy of its groups, which the
    /// products `Q g` read in sequence, up to date (from the last copy and
    /// the groups changed since) and keeps it.
    pub(crate) fn prepare_products(&mut self) {
        if let Form::Blocked(b) = &mut self.form {
            b.blocks.refresh_groups();
        }
    }

    /// The full cofactor matrix as an operator for several products `Q g`
    /// ([`Solution::cofactor_product`]): the blocked form reads its
    /// groups in sequence from their flat copy ([`crate::core::blocked`]),
    /// which is what a relinearization's steps take; call
    /// [`Solution::prepare_products`] first to have it kept.
    pub(crate) fn cofactor_products(&self) -> CofactorProducts<'_> {
        match &self.form {
            Form::Dense(d) => CofactorProducts::Dense(d),
            Form::Blocked(b) => CofactorProducts::Blocked(b.blocks.products()),
        }
    }

    /// Replaces the corrections x (to the same X0), keeping every form's
    /// copy of the estimate in step, and v'Pv.
    pub(crate) fn set_estimate(&mut self, x: Vec<f64>, vtpv: f64) {
        match &mut self.form {
            Form::Dense(d) => {
                d.x = x;
                d.vtpv = vtpv;
            }
            Form::Blocked(b) => {
                b.blocks.set_estimate(&x);
                b.x = x;
                b.vtpv = vtpv;
            }
        }
    }

    /// Adds a traverse (DESIGN.md section 5, steps 1 to 6). On error the
    /// solution is unchanged.
    ///
    /// ```
    /// use isnet::core::{model::ModelConfig, survey::{Traverse, TraverseInput}};
    /// use isnet::core::solution::Solution;
    /// let input: TraverseInput = serde_json::from_str(r#"{"id": "T1", "points": [
    ///   {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
    ///   {"station": "B", "time": "1980-06-10T14:30:00Z", "lat": 49.2, "lon": -98.0}]}"#).unwrap();
    /// let t = Traverse::from_input(&input, |_| false).unwrap();
    /// let mut s = Solution::default();
    /// let up = s.add_traverse(&ModelConfig::default(), &t).unwrap();
    /// assert_eq!(up.new_stations, ["A", "B"]);
    /// // 4 observations + 5 priors - (4 coordinates + 5 system parameters) = 0.
    /// assert_eq!(s.dof(), 0);
    /// assert_eq!(up.innovation.dof, 0);
    /// ```
    pub fn add_traverse(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
    ) -> Result<TraverseUpdate> {
        let update = match &mut self.form {
            Form::Dense(d) => d.add_traverse_dense(model, traverse).map(|(up, _)| up),
            Form::Blocked(b) => b.add_traverse(model, traverse),
        }?;
        // The rows entered the cofactors at the traverse's local solution,
        // which the update's estimate equals to the local iteration's
        // tolerance (1e-7", 3 micrometres).
        self.record_linearization(traverse);
        Ok(update)
    }

    /// How far the cofactors' linearization is from the current estimate:
    /// the largest relative change, over the traverses of `items`, of a
    /// row coefficient since the traverse's rows entered the cofactors
    /// ([`crate::core::linearization::Linearizations::change`]).
    pub fn linearization_change(&self, items: &[crate::core::factors::Observed<'_>]) -> f64 {
        items
            .iter()
            .filter_map(|item| match item {
                crate::core::factors::Observed::Traverse(t) => Some(t),
                crate::core::factors::Observed::Constraint(_) => None,
            })
            .map(|t| {
                self.linearized
                    .change(t, self.params(), |i| self.value(i))
                    .unwrap_or(0.0)
            })
            .fold(0.0, f64::max)
    }

    /// Whether `traverse`, which this solution holds, visits the station
    /// `station`, whose latitude index is `lat`: from the traverse's
    /// parameter indices where its linearization entry has them, by the
    /// points' station names where it has none.
    pub fn visits(&self, traverse: &Traverse, station: &str, lat: usize) -> bool {
        match self.linearized.indices(traverse, self.params()) {
            Some(indices) => indices.stations.contains(&lat),
            None => traverse.points.iter().any(|p| p.station == station),
        }
    }

    /// The observation rows of `traverse`, which this solution holds, at
    /// `value` ([`crate::core::observation::traverse_rows`]), with its
    /// parameter indices from its linearization entry instead of a lookup
    /// of every point's station by name.
    pub(crate) fn traverse_rows(
        &self,
        model: &ModelConfig,
        traverse: &Traverse,
        value: impl Fn(usize) -> f64,
    ) -> Vec<ObservationRow> {
        self.traverse_equations(model, traverse).rows(value)
    }

    /// The observation equations of `traverse`, which this solution holds,
    /// with its parameter indices from its linearization entry (looked up
    /// by name only if it has none).
    pub(crate) fn traverse_equations<'t>(
        &self,
        model: &ModelConfig,
        traverse: &'t Traverse,
    ) -> TraverseEquations<'t> {
        match self.linearized.indices(traverse, self.params()) {
            Some(indices) => TraverseEquations::at(model, traverse, indices),
            None => TraverseEquations::new(model, traverse, self.params()),
        }
    }

    /// Records `traverse`'s rows in the cofactors as linearized at the
    /// current estimate.
    pub(crate) fn record_linearization(&mut self, traverse: &Traverse) {
        let mut linearized = std::mem::take(&mut self.linearized);
        linearized.record(traverse, self.params(), |i| self.value(i));
        self.linearized = linearized;
    }

    /// Adds a constraint (a priori observation of a control point). A station
    /// already in the solution gets the identity-row update; one that no
    /// traverse has reached yet enters as a parameter carrying the constraint
    /// as its prior. On error the solution is unchanged.
    pub fn add_constraint(&mut self, control: &ControlPoint) -> Result<Absorbed> {
        match &mut self.form {
            Form::Dense(d) => d.add_constraint(control),
            Form::Blocked(b) => b.add_constraint(control),
        }
    }
}

/// A solution's full cofactor matrix as an operator for products `Q g`
/// ([`Solution::cofactor_products`]).
pub(crate) enum CofactorProducts<'a> {
    /// From the lower triangle of the dense `Q`.
    Dense(&'a DenseSolution),
    /// From the junctions' `Q_JJ` and the groups' conditionals.
    Blocked(GroupProducts<'a>),
}

impl CofactorProducts<'_> {
    /// `Q g`, global indices.
    pub(crate) fn apply(&self, g: &[f64]) -> Vec<f64> {
        match self {
            Self::Dense(d) => d.cofactor_product(g),
            Self::Blocked(b) => b.apply(g),
        }
    }
}
