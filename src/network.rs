//! One network: its model, control, traverses and current solution.
//!
//! [`Network`] is the interface the service and the CLI use. It keeps the
//! ordered list of what entered the solution (constraints, traverses and
//! re-solves), so that any change the sequential update cannot express
//! (removing a traverse or a constraint, changing a constraint) rebuilds the
//! solution by replaying exactly that list without the removed item: the
//! result equals a network that never had it. Every method either succeeds
//! or leaves the network unchanged.

mod codec;

use crate::core::batch;
use crate::core::dense::{LocalLinearization, TraverseUpdate};
use crate::core::error::{AdjustmentError, Result};
use crate::core::factors::Observed;
use crate::core::relinearization::{DEFAULT_TOLERANCE_M, MIN_TOLERANCE_M, Relinearization};
use crate::core::solution::{AUTO_BLOCKED_FROM, Engine, Solution};
use crate::core::stats::Innovation;
use crate::core::{
    model::ModelConfig,
    survey::{ControlInput, ControlPoint, ControlRole, Traverse, TraverseInput},
};
use chrono::{DateTime, Utc};
use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

/// One entry of the replay list.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Entry {
    /// The constraint of the control record of this station.
    Constraint(String),
    /// The traverse with this id.
    Traverse(String),
    /// A batch re-solve of everything before it.
    Solve,
}

/// What a traverse brought when it arrived: the part of "what a traverse
/// did" that the engine's [`TraverseRecord`], the 201 answer
/// (`journal::TraverseAccepted`) and the list item (`views::TraverseSummary`)
/// say alike; the record holds it and the wire shapes copy it
/// (`docs/architecture.md`, "Five shapes of a traverse"). Flattened into
/// both wire shapes: its keys are theirs, in this order in the list item
/// (the answer sorts its keys).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Arrival {
    /// Number of observations (2 per point).
    pub observations: usize,
    /// Stations it brought into the solution.
    pub new_stations: Vec<String>,
    /// Its innovation test on arrival (recomputed by a rebuild).
    pub innovation: Innovation,
}

/// What the network remembers of a traverse's arrival.
#[derive(Debug, Clone, PartialEq)]
pub struct TraverseRecord {
    /// Network revision at which the traverse was accepted.
    pub revision: u64,
    /// Its observations, new stations and innovation test.
    pub arrival: Arrival,
    /// How its own re-linearization before the update went.
    pub local: LocalLinearization,
    /// How the network's relinearization after the update went.
    pub relinearization: Relinearization,
}

impl TraverseRecord {
    /// The record of a sequential update accepted at `revision` and the
    /// relinearization that followed it.
    fn new(revision: u64, update: TraverseUpdate, relinearization: Relinearization) -> Self {
        Self {
            revision,
            arrival: Arrival {
                observations: update.observations,
                new_stations: update.new_stations,
                innovation: Innovation::new(update.innovation.vtpv, update.innovation.dof),
            },
            local: update.local,
            relinearization,
        }
    }
}

/// Outcome of a re-solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveReport {
    /// Gauss-Newton iterations.
    pub iterations: usize,
    /// Largest change of a station position, metres.
    pub max_change_m: f64,
}

/// Whether a write changed the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    /// The network already was in the requested state.
    Unchanged,
    /// The change was applied and the revision advanced.
    Applied,
}

/// How a network computes: the form its solution keeps its cofactors in and
/// where the relinearization after each change stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solver {
    /// The form of the cofactors, or when to switch.
    pub engine: Engine,
    /// Step size, metres, at which the relinearization after each change
    /// stops ([`crate::core::relinearization`]); finite and at least
    /// [`MIN_TOLERANCE_M`].
    pub tolerance_m: f64,
}

impl Default for Solver {
    fn default() -> Self {
        Self {
            engine: Engine::Auto,
            tolerance_m: DEFAULT_TOLERANCE_M,
        }
    }
}

/// What a change to a [`Network`] started from, taken back if the change
/// fails: the solution (shared, not copied) and, when the change switched
/// the solution's form, the arrival records the switch recomputed.
struct Before {
    solution: Arc<Solution>,
    records: Option<HashMap<String, Arc<TraverseRecord>>>,
}

/// A network of inertial traverses and control, with its solution.
#[derive(Debug, Clone)]
pub struct Network {
    name: String,
    model: ModelConfig,
    controls: BTreeMap<String, ControlPoint>,
    /// Shared, so that the service's copy-on-write clone of a network per
    /// write does not copy every traverse's points.
    traverses: HashMap<String, Arc<Traverse>>,
    /// Shared for the same reason.
    records: HashMap<String, Arc<TraverseRecord>>,
    entries: Vec<Entry>,
    /// Shared as well, and for a second reason: a change keeps the solution
    /// it started from (a reference, not a copy) and takes it back if no
    /// converged adjustment holds the change. The update then copies the
    /// solution once ([`Arc::make_mut`]), the copy the service's clone of
    /// the network would otherwise make.
    solution: Arc<Solution>,
    /// Which form the solution keeps its cofactors in, or when to switch.
    engine: Engine,
    /// Step size, metres, at which the relinearization after each change
    /// stops ([`crate::core::relinearization`]).
    tolerance_m: f64,
    revision: u64,
    updated_at: DateTime<Utc>,
}

impl Network {
    /// An empty network with a validated model, its engine chosen by size.
    pub fn new(name: &str, model: ModelConfig) -> Result<Self> {
        Self::with_engine(name, model, Engine::Auto)
    }

    /// An empty network with a validated model and the given engine.
    pub fn with_engine(name: &str, model: ModelConfig, engine: Engine) -> Result<Self> {
        Self::with_solver(
            name,
            model,
            Solver {
                engine,
                ..Solver::default()
            },
        )
    }

    /// An empty network with a validated model and the given solver.
    pub fn with_solver(name: &str, model: ModelConfig, solver: Solver) -> Result<Self> {
        model.validate()?;
        let Solver {
            engine,
            tolerance_m,
        } = solver;
        if !(tolerance_m.is_finite() && tolerance_m >= MIN_TOLERANCE_M) {
            return Err(AdjustmentError::InvalidModel {
                field: "relinearization_tolerance_m".into(),
                reason: format!(
                    "{tolerance_m} m is not a number of metres of at least {MIN_TOLERANCE_M:e} (below it no step can meet the stopping rule)"
                ),
            });
        }
        Ok(Self {
            name: name.into(),
            model,
            controls: BTreeMap::new(),
            traverses: HashMap::new(),
            records: HashMap::new(),
            entries: Vec::new(),
            solution: Arc::new(Solution::for_engine(engine)),
            engine,
            tolerance_m,
            revision: 0,
            updated_at: Utc::now(),
        })
    }

    /// Network name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Model configuration.
    pub fn model(&self) -> &ModelConfig {
        &self.model
    }

    /// Revision: advanced by every applied change.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// When the network last changed.
    pub fn updated_at(&self) -> DateTime<Utc> {
        self.updated_at
    }

    /// Sets the time of the last change (a store replaying its journal).
    pub fn set_updated_at(&mut self, at: DateTime<Utc>) {
        self.updated_at = at;
    }

    /// Advances the revision. The time of the change is the caller's to set
    /// ([`Network::set_updated_at`]), so that a replay can reproduce it.
    fn bump(&mut self) {
        self.revision += 1;
    }

    /// The engine setting.
    pub fn engine(&self) -> Engine {
        self.engine
    }

    /// The relinearization tolerance, metres.
    pub fn relinearization_tolerance(&self) -> f64 {
        self.tolerance_m
    }

    /// The current solution.
    pub fn solution(&self) -> &Solution {
        &self.solution
    }

    /// Control records by station.
    pub fn controls(&self) -> &BTreeMap<String, ControlPoint> {
        &self.controls
    }

    /// A traverse by id.
    pub fn traverse(&self, id: &str) -> Option<&Traverse> {
        self.traverses.get(id).map(Arc::as_ref)
    }

    /// What the network remembers of a traverse's arrival.
    pub fn record(&self, id: &str) -> Option<&TraverseRecord> {
        self.records.get(id).map(Arc::as_ref)
    }

    /// Traverses in order of arrival.
    pub fn traverses(&self) -> impl Iterator<Item = &Traverse> {
        self.entries.iter().filter_map(|e| match e {
            Entry::Traverse(id) => self.traverses.get(id).map(Arc::as_ref),
            _ => None,
        })
    }

    /// Number of traverses.
    pub fn traverse_count(&self) -> usize {
        self.traverses.len()
    }

    /// The replay list.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// Puts a control record. A constraint enters the solution at once; a
    /// change or removal of an existing constraint rebuilds it.
    pub fn put_control(&mut self, station: &str, input: &ControlInput) -> Result<Change> {
        let control = ControlPoint::from_input(station, input, &self.model)?;
        let old = self.controls.get(station);
        if old == Some(&control) {
            return Ok(Change::Unchanged);
        }
        let was_constraint = old.is_some_and(|c| c.role == ControlRole::Constraint);
        let is_constraint = control.role == ControlRole::Constraint;
        if was_constraint {
            let mut entries = self.entries_without(&Entry::Constraint(station.into()));
            if is_constraint {
                entries.push(Entry::Constraint(station.into()));
            }
            let mut controls = self.controls.clone();
            controls.insert(station.into(), control);
            self.rebuild_with(entries, controls, self.traverses.clone())?;
        } else if is_constraint {
            let before = Before {
                solution: Arc::clone(&self.solution),
                records: None,
            };
            Arc::make_mut(&mut self.solution).add_constraint(&control)?;
            self.entries.push(Entry::Constraint(station.into()));
            let old = self.controls.insert(station.into(), control);
            match self.relinearize() {
                Ok(r) => warn_unconverged(&self.name, station, &r),
                Err(e) => {
                    self.entries.pop();
                    match old {
                        Some(old) => self.controls.insert(station.into(), old),
                        None => self.controls.remove(station),
                    };
                    return Err(self.refuse(station, e, before));
                }
            }
        } else {
            self.controls.insert(station.into(), control);
        }
        self.bump();
        Ok(Change::Applied)
    }

    /// Removes a control record; removing a constraint rebuilds the solution.
    pub fn delete_control(&mut self, station: &str) -> Result<()> {
        let control = self
            .controls
            .get(station)
            .ok_or_else(|| AdjustmentError::UnknownControl(station.into()))?;
        if control.role == ControlRole::Constraint {
            let entries = self.entries_without(&Entry::Constraint(station.into()));
            let mut controls = self.controls.clone();
            controls.remove(station);
            self.rebuild_with(entries, controls, self.traverses.clone())?;
        } else {
            self.controls.remove(station);
        }
        self.bump();
        Ok(())
    }

    /// Validates and adds a traverse with the sequential update. An absent
    /// origin is resolved against the control records now, once and for all.
    pub fn add_traverse(&mut self, input: &TraverseInput) -> Result<&TraverseRecord> {
        let traverse = Traverse::from_input(input, |s| self.controls.contains_key(s))?;
        self.add_validated_traverse(traverse)
    }

    /// Adds a traverse that is already validated (as replayed from a store).
    pub fn add_validated_traverse(&mut self, traverse: Traverse) -> Result<&TraverseRecord> {
        if self.traverses.contains_key(&traverse.id) {
            return Err(AdjustmentError::DuplicateTraverse(traverse.id.clone()));
        }
        let mut before = Before {
            solution: Arc::clone(&self.solution),
            records: None,
        };
        if self.engine == Engine::Auto
            && !self.solution.is_blocked()
            && self.solution.parameter_count() + 5 + 2 * traverse.points.len() >= AUTO_BLOCKED_FROM
        {
            // Large enough for Helmert blocking: replay into the blocked form
            // once (the two forms hold the same solution).
            before.records = Some(self.records.clone());
            self.rebuild_in(
                Engine::Blocked,
                self.entries.clone(),
                self.controls.clone(),
                self.traverses.clone(),
            )?;
        }
        let update = match Arc::make_mut(&mut self.solution).add_traverse(&self.model, &traverse) {
            Ok(update) => update,
            Err(e) => {
                self.take_back(before);
                return Err(e);
            }
        };
        let id = traverse.id.clone();
        self.entries.push(Entry::Traverse(id.clone()));
        self.traverses.insert(id.clone(), Arc::new(traverse));
        let relinearization = match self.relinearize() {
            Ok(r) => r,
            Err(e) => {
                self.entries.pop();
                self.traverses.remove(&id);
                return Err(self.refuse(&id, e, before));
            }
        };
        warn_unconverged(&self.name, &id, &relinearization);
        self.bump();
        self.records.insert(
            id.clone(),
            Arc::new(TraverseRecord::new(self.revision, update, relinearization)),
        );
        Ok(&self.records[&id])
    }

    /// Removes a traverse and rebuilds the solution without it.
    pub fn delete_traverse(&mut self, id: &str) -> Result<()> {
        if !self.traverses.contains_key(id) {
            return Err(AdjustmentError::UnknownTraverse(id.into()));
        }
        let entries = self.entries_without(&Entry::Traverse(id.into()));
        let mut traverses = self.traverses.clone();
        traverses.remove(id);
        self.rebuild_with(entries, self.controls.clone(), traverses)?;
        self.records.remove(id);
        self.bump();
        Ok(())
    }

    /// Re-linearizes: replaces the sequential solution by the converged batch
    /// adjustment of every stored observation.
    pub fn solve(&mut self) -> Result<SolveReport> {
        let (solution, report) = {
            let items = self.observed_items();
            resolve(&self.model, &items, &self.solution)?
        };
        let max_change_m = max_station_change_m(&self.solution, &solution);
        self.solution = Arc::new(solution);
        self.entries.push(Entry::Solve);
        self.bump();
        Ok(SolveReport {
            iterations: report.iterations,
            max_change_m,
        })
    }

    /// The batch adjustment of everything in the network from the data alone,
    /// independent of the sequential solution (the reference it must equal).
    pub fn batch_reference(&self) -> Result<Solution> {
        let items = self.observed_items();
        batch::adjust(&self.model, &items, None).map(|(s, _)| s)
    }

    /// [`Network::batch_reference`] computed in blocked form, for networks
    /// too large for a dense normal matrix.
    pub fn blocked_reference(&self) -> Result<Solution> {
        let items = self.observed_items();
        batch::adjust_blocked(&self.model, &items, None).map(|(s, _)| s)
    }

    /// Relinearizes the solution over everything the network holds.
    fn relinearize(&mut self) -> Result<Relinearization> {
        // The fields, not `observed_items`: the solution is borrowed mutably.
        let items = observed_items(&self.entries, &self.controls, &self.traverses);
        relinearize(
            &self.model,
            Arc::make_mut(&mut self.solution),
            &items,
            self.tolerance_m,
        )
    }

    /// Goes back to what a failed change started from.
    fn take_back(&mut self, before: Before) {
        self.solution = before.solution;
        if let Some(records) = before.records {
            self.records = records;
        }
    }

    /// Refuses the change `change`, which no converged adjustment holds
    /// (`error`), once its entry, control record or traverse is taken back
    /// out: the solution goes back to the one the change started from.
    fn refuse(&mut self, change: &str, error: AdjustmentError, before: Before) -> AdjustmentError {
        tracing::warn!(
            network = %self.name,
            change,
            error = %error,
            "change refused: the adjustment does not converge with it"
        );
        self.take_back(before);
        AdjustmentError::Diverges {
            change: change.into(),
            reason: Box::new(error),
        }
    }

    fn entries_without(&self, entry: &Entry) -> Vec<Entry> {
        self.entries
            .iter()
            .filter(|e| *e != entry)
            .cloned()
            .collect()
    }

    /// Everything the solution holds (constraints and traverses), in order
    /// of entry: what the batch adjustment and the relinearization take.
    pub fn observed_items(&self) -> Vec<Observed<'_>> {
        self.observed(&self.entries)
    }

    fn observed<'a>(&'a self, entries: &'a [Entry]) -> Vec<Observed<'a>> {
        observed_items(entries, &self.controls, &self.traverses)
    }

    /// Replays `entries` over the given control and traverses into a fresh
    /// solution and adopts all of it only on success.
    fn rebuild_with(
        &mut self,
        entries: Vec<Entry>,
        controls: BTreeMap<String, ControlPoint>,
        traverses: HashMap<String, Arc<Traverse>>,
    ) -> Result<()> {
        let form = if self.solution.is_blocked() {
            Engine::Blocked
        } else {
            Engine::Dense
        };
        self.rebuild_in(form, entries, controls, traverses)
    }

    /// [`Network::rebuild_with`] into a solution of the form `form`.
    fn rebuild_in(
        &mut self,
        form: Engine,
        entries: Vec<Entry>,
        controls: BTreeMap<String, ControlPoint>,
        traverses: HashMap<String, Arc<Traverse>>,
    ) -> Result<()> {
        let mut solution = Solution::for_engine(form);
        let mut records = HashMap::new();
        // Each change is relinearized as it was when it arrived, so that a
        // rebuilt network is the one that never had the removed item, down
        // to its traverses' innovation tests.
        for (k, entry) in entries.iter().enumerate() {
            let relinearize_entered = |solution: &mut Solution| {
                let items = observed_items(&entries[..=k], &controls, &traverses);
                relinearize(&self.model, solution, &items, self.tolerance_m)
            };
            match entry {
                Entry::Constraint(station) => {
                    solution.add_constraint(&controls[station])?;
                    relinearize_entered(&mut solution)?;
                }
                Entry::Traverse(id) => {
                    let update = solution.add_traverse(&self.model, &traverses[id])?;
                    let relinearization = relinearize_entered(&mut solution)?;
                    let revision = self
                        .records
                        .get(id)
                        .map_or(self.revision + 1, |r| r.revision);
                    records.insert(
                        id.clone(),
                        Arc::new(TraverseRecord::new(revision, update, relinearization)),
                    );
                }
                Entry::Solve => {
                    let items = observed_items(&entries[..k], &controls, &traverses);
                    solution = resolve(&self.model, &items, &solution)?.0;
                }
            }
        }
        self.solution = Arc::new(solution);
        self.records = records;
        self.entries = entries;
        self.controls = controls;
        self.traverses = traverses;
        Ok(())
    }
}

/// Logs a relinearization that stopped short of the batch solution (at its
/// step limit, or diverging), which a batch re-solve then replaced.
fn warn_unconverged(network: &str, change: &str, r: &Relinearization) {
    if !r.converged {
        tracing::warn!(
            network,
            change,
            steps = r.steps,
            first_step_m = r.first_step_m,
            last_step_m = r.last_step_m,
            "relinearization did not converge; a batch re-solve replaced it"
        );
    }
}

/// Largest relative change of a row coefficient since its traverse
/// entered the cofactors ([`Solution::linearization_change`]) beyond which
/// the cofactors are refreshed by a batch re-solve. The sigmas of the
/// cofactors as they stand differ from the batch's by up to about that
/// change (0.83 to 1.09 times it at the largest, over 2,581 revisions of
/// random surveys), so this keeps them within about 8.7e-4, inside
/// DESIGN.md's 0.1 %; a random correlated survey of direct runs once
/// reached 1.07e-3 (sigmas 1.03e-3 off) without it. The area surveys of the
/// benchmark reach 8.2e-4 (20k diagonal) and 7.4e-4 (20k, tau 30 min), so
/// they refresh a few times or never; at 5e-4 they refreshed 29 and 9
/// times in 180 posts, a blocked batch each.
pub const REFRESH_CHANGE: f64 = 8e-4;

/// Relinearizes `solution` over `items` (DESIGN.md 5a): the estimate onto
/// the batch solution ([`Solution::relinearize`]), and the cofactors too
/// by a batch re-solve when their linearization has drifted past
/// [`REFRESH_CHANGE`]. The one path of a live change and of its replay,
/// so that both reach the same bits.
///
/// A relinearization that stops short of the batch solution (at its step
/// limit, or diverging: a change the linearization cannot follow) is
/// replaced by the batch re-solve, so that the solution is the batch one
/// at every revision. When the re-solve fails too, no converged
/// adjustment holds the change: its error is returned, and the caller
/// refuses the change.
fn relinearize(
    model: &ModelConfig,
    solution: &mut Solution,
    items: &[Observed<'_>],
    tolerance_m: f64,
) -> Result<Relinearization> {
    let report = solution.relinearize(model, items, tolerance_m);
    if !report.converged {
        *solution = resolve(model, items, solution)?.0;
        return Ok(report);
    }
    let change = solution.linearization_change(items);
    if change > REFRESH_CHANGE {
        match resolve(model, items, solution) {
            Ok((refreshed, _)) => {
                tracing::info!(change, "cofactors refreshed by a batch re-solve");
                *solution = refreshed;
            }
            // The sequential solution stands (its estimate is the batch
            // one; only its cofactors are staler than the bound).
            Err(e) => tracing::warn!(change, error = %e, "cofactor refresh failed"),
        }
    }
    Ok(report)
}

/// The batch re-solve from `start`, in the form `start` keeps.
fn resolve(
    model: &ModelConfig,
    items: &[Observed<'_>],
    start: &Solution,
) -> Result<(Solution, batch::BatchReport)> {
    if start.is_blocked() {
        batch::adjust_blocked(model, items, Some(start))
    } else {
        batch::adjust(model, items, Some(start))
    }
}

fn observed_items<'a>(
    entries: &[Entry],
    controls: &'a BTreeMap<String, ControlPoint>,
    traverses: &'a HashMap<String, Arc<Traverse>>,
) -> Vec<Observed<'a>> {
    entries
        .iter()
        .filter_map(|e| match e {
            Entry::Constraint(s) => Some(Observed::Constraint(&controls[s])),
            Entry::Traverse(id) => Some(Observed::Traverse(&traverses[id])),
            Entry::Solve => None,
        })
        .collect()
}

/// Largest horizontal change of a station between two solutions, metres.
pub fn max_station_change_m(a: &Solution, b: &Solution) -> f64 {
    let mut max: f64 = 0.0;
    for id in b.params().stations() {
        let (Some(i), Some(j)) = (a.params().station(id), b.params().station(id)) else {
            continue;
        };
        let (north, east) = crate::core::geodesy::metres_per_arcsec(b.value(j) / 3600.0);
        let dn = (a.value(i) - b.value(j)) * north;
        let de = (a.value(i + 1) - b.value(j + 1)) * east;
        max = max.max(dn.hypot(de));
    }
    max
}
