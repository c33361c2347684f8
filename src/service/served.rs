//! A network as the service keeps it: the [`Network`] itself, the answers
//! given to posted traverses (for idempotent re-posts) and the per-revision
//! history dashboards plot. Every accepted change is a [`JournalEntry`];
//! applying the journal in order rebuilds exactly this state.
//!
//! A state also survives as a snapshot ([`crate::service::snapshot`]), from which a
//! restart replays only the journal after it.
//!
//! Synchronous and free of HTTP: the web layer clones a state, applies a
//! change to the clone on a blocking thread, commits the entry to the store
//! and only then publishes the clone.

use crate::analysis::bounds::Bounds;
use crate::analysis::views;
use crate::core::error::AdjustmentError;
use crate::core::stats::Innovation;
use crate::core::{
    model::ModelConfig,
    survey::{Traverse, TraverseInput},
};
use crate::network::{Change, Network, SolveReport, Solver};
use crate::service::journal::{JournalEntry, JournalRow, TraverseAccepted};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Arc;

/// One revision of a network, as the history lists it (API.md,
/// `GET .../history`): every change, not only traverses; of a traverse's
/// arrival only its innovation test, from the engine's record
/// (`docs/architecture.md`, "Five shapes of a traverse").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryEntry {
    /// Revision.
    pub revision: u64,
    /// The traverse this revision added; null for other changes.
    pub traverse: Option<String>,
    /// sigma0^2 after the change; null without redundancy.
    pub sigma0_squared: Option<f64>,
    /// Degrees of freedom after the change.
    pub dof: i64,
    /// Largest station sigma (north or east), metres.
    pub max_station_sigma_m: f64,
    /// The innovation test of the added traverse; null for other changes.
    pub innovation: Option<Innovation>,
}

/// What was answered when a traverse was accepted.
#[derive(Debug, Clone)]
pub struct Posted {
    /// The body as posted.
    pub input: TraverseInput,
    /// The 201 answer.
    pub result: TraverseAccepted,
    /// The JSON of both, made at the first snapshot that holds them: every
    /// snapshot holds every posted answer, and serializing them all anew
    /// each time was a tenth of a snapshot's encoding at 100,000 parameters.
    json: std::sync::OnceLock<(String, String)>,
}

impl PartialEq for Posted {
    /// The body and the answer; the JSON follows from them.
    fn eq(&self, other: &Self) -> bool {
        self.input == other.input && self.result == other.result
    }
}

impl Posted {
    /// What was posted and answered.
    pub fn new(input: TraverseInput, result: TraverseAccepted) -> Self {
        Self {
            input,
            result,
            json: std::sync::OnceLock::new(),
        }
    }

    /// The JSON of the body and of the answer.
    pub fn json(&self) -> (&str, &str) {
        let (input, result) = self.json.get_or_init(|| {
            (
                serde_json::to_string(&self.input).expect("bodies serialize"),
                serde_json::to_string(&self.result).expect("answers serialize"),
            )
        });
        (input, result)
    }
}

/// A served network.
#[derive(Debug, Clone)]
pub struct ServedNetwork {
    /// The network and its solution.
    pub network: Network,
    /// Accepted traverse bodies and answers, by id; shared, so that the
    /// copy-on-write clone per write does not copy them.
    pub posted: HashMap<String, Arc<Posted>>,
    /// One entry per revision, oldest first.
    pub history: Vec<HistoryEntry>,
    /// The quality summary of the current revision, computed once by the
    /// write that made it: its largest |w| needs every residual's cofactor,
    /// too much work to repeat for each read.
    pub quality: Arc<views::Quality>,
    /// What earlier revisions' summaries bound, so that the next needs to
    /// test only the traverses and stations that could hold its maxima
    /// ([`Bounds`]); not kept in snapshots (a restored state starts
    /// without, and its first summary tests everything).
    pub bounds: Bounds,
    /// The last journal entry this state includes (0: none yet), so that a
    /// snapshot of it says where the replay after it starts.
    pub journal_seq: i64,
}

impl ServedNetwork {
    /// An empty network.
    pub fn new(name: &str, model: ModelConfig) -> Result<Self, AdjustmentError> {
        Self::with_solver(name, model, Solver::default())
    }

    /// An empty network on the given solver.
    pub fn with_solver(
        name: &str,
        model: ModelConfig,
        solver: Solver,
    ) -> Result<Self, AdjustmentError> {
        let network = Network::with_solver(name, model, solver)?;
        Ok(Self {
            quality: Arc::new(views::quality(&network)),
            bounds: Bounds::default(),
            network,
            posted: HashMap::new(),
            history: Vec::new(),
            journal_seq: 0,
        })
    }

    /// Rebuilds a network from its journal.
    pub fn replay(
        name: &str,
        model: ModelConfig,
        solver: Solver,
        rows: &[JournalRow],
    ) -> Result<Self, (i64, AdjustmentError)> {
        let mut s = Self::with_solver(name, model, solver).map_err(|e| (0, e))?;
        s.replay_rows(rows)?;
        Ok(s)
    }

    /// Applies journal rows in order (the journal after a snapshot).
    pub fn replay_rows(&mut self, rows: &[JournalRow]) -> Result<(), (i64, AdjustmentError)> {
        for row in rows {
            if let Ok(at) = chrono::DateTime::parse_from_rfc3339(&row.at) {
                self.network.set_updated_at(at.with_timezone(&chrono::Utc));
            }
            self.apply(&row.entry).map_err(|e| (row.seq, e))?;
            self.journal_seq = row.seq;
        }
        Ok(())
    }

    /// Applies a journaled change. Returns whether it changed anything.
    pub fn apply(&mut self, entry: &JournalEntry) -> Result<Change, AdjustmentError> {
        match entry {
            JournalEntry::PutControl { station, control } => {
                let change = self.network.put_control(station, control)?;
                if change == Change::Applied {
                    self.record(None, None);
                }
                Ok(change)
            }
            JournalEntry::DeleteControl { station } => {
                self.network.delete_control(station)?;
                self.record(None, None);
                Ok(Change::Applied)
            }
            JournalEntry::AddTraverse {
                input,
                traverse,
                result,
            } => {
                self.add_traverse(input.clone(), traverse.clone(), Some(result.clone()))?;
                Ok(Change::Applied)
            }
            JournalEntry::DeleteTraverse { id } => {
                self.network.delete_traverse(id)?;
                self.posted.remove(id);
                self.record(None, None);
                Ok(Change::Applied)
            }
            JournalEntry::Solve => {
                self.solve()?;
                Ok(Change::Applied)
            }
        }
    }

    /// Re-solves with the batch adjustment.
    pub fn solve(&mut self) -> Result<SolveReport, AdjustmentError> {
        let report = self.network.solve()?;
        self.record(None, None);
        Ok(report)
    }

    /// Adds a validated traverse; `result` is the stored answer when
    /// replaying, `None` when it is accepted now (the answer is computed).
    pub fn add_traverse(
        &mut self,
        input: TraverseInput,
        traverse: Traverse,
        result: Option<TraverseAccepted>,
    ) -> Result<TraverseAccepted, AdjustmentError> {
        let id = traverse.id.clone();
        let adjusting = std::time::Instant::now();
        let record = self.network.add_validated_traverse(traverse)?.clone();
        let summarizing = std::time::Instant::now();
        self.record(Some(id.clone()), Some(record.arrival.innovation));
        tracing::debug!(
            traverse = %id,
            engine_ms = (summarizing - adjusting).as_secs_f64() * 1e3,
            summary_ms = summarizing.elapsed().as_secs_f64() * 1e3,
            "traverse adjusted and summarized"
        );
        let result = result.unwrap_or_else(|| {
            TraverseAccepted::new(
                self.network.name(),
                self.network.revision(),
                &id,
                &record,
                (*self.quality).clone(),
            )
        });
        self.posted
            .insert(id.clone(), Arc::new(Posted::new(input, result.clone())));
        Ok(result)
    }

    fn record(&mut self, traverse: Option<String>, innovation: Option<Innovation>) {
        let max_sigma = self.bounds.max_station_sigma_m(&self.network);
        self.quality = Arc::new(self.bounds.quality(&self.network));
        let s = self.network.solution();
        let (traverses_tested, stations_computed) = self.bounds.last_tested();
        tracing::debug!(
            network = self.network.name(),
            revision = self.network.revision(),
            traverses_tested,
            traverses = self.network.traverse_count(),
            stations_computed,
            stations = s.params().stations().len(),
            "quality summary from the bounds of earlier revisions"
        );
        self.history.push(HistoryEntry {
            revision: self.network.revision(),
            traverse,
            sigma0_squared: s.sigma0_squared(),
            dof: s.dof(),
            max_station_sigma_m: max_sigma,
            innovation,
        });
    }
}
