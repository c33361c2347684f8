//! Durable snapshots of each network's served state (DESIGN.md section 10),
//! so that a restart replays only the journal entries after the newest good
//! one instead of the whole journal.
//!
//! A snapshot is the whole [`ServedNetwork`] (network, solution with its
//! cofactors in whichever form it keeps them, posted answers, history,
//! quality) in the binary framing of [`crate::core::codec`]:
//!
//! ```text
//! "ISNETSNP" | format (u32) | network, journal seq, journal time | state | CRC-32 of all before it
//! ```
//!
//! Snapshots live in their own SQLite file beside the journal
//! ([`SNAPSHOT_FILE`]): a snapshot of a large network is tens of megabytes,
//! and writing it in the journal's file would hold that file's one write
//! lock (and its size cap) away from the acknowledged writes for as long.
//! Each snapshot is one transaction, so a crash while one is written leaves
//! the previous ones as they were.
//!
//! The [`Snapshotter`] writes them on a thread of its own, from the state a
//! write has already published, after the acknowledgement: a write only
//! sends it a notice on an unbounded channel. It snapshots a network when
//! the journal entries since its last snapshot took [`SnapshotPolicy::after`]
//! to apply (what a restart would spend replaying them), or number
//! [`SnapshotPolicy::every`], or the network has been quiet for
//! [`SnapshotPolicy::idle`]; one snapshot at a time, so never two at once of
//! one network. The thread runs at a low CPU and I/O priority, normal again
//! for a snapshot that is [`URGENT_AFTER`] times overdue. The newest
//! [`KEEP`] per network are kept.
//!
//! On start ([`restore`]) the newest snapshot that verifies (format, checksum,
//! decoding, network, model, engine, and the journal entry it covers) is
//! loaded and the entries after it replayed; any other is skipped with a
//! warning, down to a full replay, which gives the same answers.

use crate::analysis::views::{MaxAbsW, Quality};
use crate::core::codec::{
    CodecError, Decode, DecodeResult, Encode, Reader, Writer, decode_map, encode_map,
};
use crate::core::error::AdjustmentError;
use crate::core::params::Component;
use crate::core::stats::{GlobalTest, Innovation};
use crate::core::{
    model::{Direction, Origin},
    survey::{ControlPoint, ControlRole, Traverse, TraversePoint},
};
use crate::network::Solver;
use crate::service::served::{HistoryEntry, Posted, ServedNetwork};
use crate::service::store::{Store, StoreError, StoredNetwork};
use rusqlite::{Connection, params};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Weak, mpsc};
use std::time::{Duration, Instant};
use thiserror::Error;

/// File name of the snapshot database inside the data directory.
pub const SNAPSHOT_FILE: &str = "snapshots.sqlite3";

/// The snapshot format. Raise it whenever the encoding of any type in a
/// snapshot changes (a field added to an engine type is one): snapshots of
/// another format are ignored, never misread.
pub const FORMAT_VERSION: u32 = 3;

/// First bytes of every snapshot.
const MAGIC: &[u8; 8] = b"ISNETSNP";

/// Snapshots kept per network: the newest, and one to fall back on should
/// the newest not verify.
pub const KEEP: usize = 2;

/// Why a snapshot is not used.
#[derive(Debug, Error)]
pub enum SnapshotError {
    /// Its format is not this build's.
    #[error("format {found}, this build reads format {FORMAT_VERSION}")]
    OtherFormat {
        /// The format it says it has.
        found: u32,
    },
    /// The bytes are not what was written.
    #[error("checksum mismatch (stored {stored:08x}, computed {computed:08x})")]
    Checksum {
        /// The CRC-32 at its end.
        stored: u32,
        /// The CRC-32 of its bytes.
        computed: u32,
    },
    /// Too short to be a snapshot, or not one.
    #[error("not a snapshot ({0})")]
    NotASnapshot(&'static str),
    /// The checksum holds but the state does not decode.
    #[error("does not decode: {0}")]
    Decode(#[from] CodecError),
    /// It is of another network, model or engine, or its journal entry is
    /// not the one in the journal now.
    #[error("does not match the store: {0}")]
    Mismatch(String),
    /// The snapshot database failed.
    #[error("snapshot store {path}: {source}")]
    Sqlite {
        /// The database file.
        path: PathBuf,
        /// What SQLite said.
        source: rusqlite::Error,
    },
}

/// What a snapshot says it covers, read before its state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Covers {
    /// The network.
    pub network: String,
    /// The last journal entry the state includes.
    pub seq: i64,
    /// That entry's time as the journal has it, so that a journal replaced
    /// under the snapshots (a restored backup) is noticed.
    pub at: String,
}

/// Encodes a served state that includes journal entries up to `covers.seq`.
pub fn encode(covers: &Covers, state: &ServedNetwork) -> Vec<u8> {
    encode_into(covers, state, Vec::new(), 1 << 16)
}

/// [`encode`] into `buffer`'s memory (the last snapshot's), with room for
/// `capacity` bytes to start with (the size of the network's last snapshot:
/// a buffer grown by doubling would briefly hold twice a large snapshot).
fn encode_into(
    covers: &Covers,
    state: &ServedNetwork,
    buffer: Vec<u8>,
    capacity: usize,
) -> Vec<u8> {
    let mut w = Writer::reusing(buffer, capacity);
    w.raw(MAGIC);
    w.u32(FORMAT_VERSION);
    w.str(&covers.network);
    w.i64(covers.seq);
    w.str(&covers.at);
    w.put(state);
    let mut bytes = w.into_bytes();
    let crc = crc32fast::hash(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    bytes
}

/// Verifies and decodes a snapshot.
pub fn decode(bytes: &[u8]) -> Result<(Covers, ServedNetwork), SnapshotError> {
    let head = MAGIC.len() + 4;
    if bytes.len() < head + 4 {
        return Err(SnapshotError::NotASnapshot("too short"));
    }
    if &bytes[..MAGIC.len()] != MAGIC {
        return Err(SnapshotError::NotASnapshot("no magic"));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 4);
    let stored = u32::from_le_bytes(tail.try_into().expect("4 bytes"));
    let computed = crc32fast::hash(body);
    let found = u32::from_le_bytes(body[MAGIC.len()..head].try_into().expect("4 bytes"));
    if found != FORMAT_VERSION {
        return Err(SnapshotError::OtherFormat { found });
    }
    if stored != computed {
        return Err(SnapshotError::Checksum { stored, computed });
    }
    let mut r = Reader::new(&body[head..]);
    let covers = Covers {
        network: r.get()?,
        seq: r.get()?,
        at: r.get()?,
    };
    let state: ServedNetwork = r.get()?;
    r.finish()?;
    if state.journal_seq != covers.seq {
        return Err(SnapshotError::Mismatch(format!(
            "state of entry {} in a snapshot of entry {}",
            state.journal_seq, covers.seq
        )));
    }
    Ok((covers, state))
}

// Encodings of the model, statistics and view types a served state holds.
// Their fields are public; each impl destructures its type, so a new field
// fails to compile here until it is written.

impl Encode for Direction {
    fn encode(&self, w: &mut Writer) {
        w.u8(match self {
            Direction::NS => 0,
            Direction::EW => 1,
        });
    }
}

impl Decode for Direction {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        match r.u8()? {
            0 => Ok(Direction::NS),
            1 => Ok(Direction::EW),
            _ => Err(r.invalid("direction")),
        }
    }
}

impl Encode for Origin {
    fn encode(&self, w: &mut Writer) {
        w.u8(match self {
            Origin::Control => 0,
            Origin::Smoothed => 1,
        });
    }
}

impl Decode for Origin {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        match r.u8()? {
            0 => Ok(Origin::Control),
            1 => Ok(Origin::Smoothed),
            _ => Err(r.invalid("origin")),
        }
    }
}

impl Encode for ControlRole {
    fn encode(&self, w: &mut Writer) {
        w.u8(match self {
            ControlRole::Constraint => 0,
            ControlRole::Check => 1,
        });
    }
}

impl Decode for ControlRole {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        match r.u8()? {
            0 => Ok(ControlRole::Constraint),
            1 => Ok(ControlRole::Check),
            _ => Err(r.invalid("control role")),
        }
    }
}

impl Encode for Component {
    fn encode(&self, w: &mut Writer) {
        w.u8(match self {
            Component::Lat => 0,
            Component::Lon => 1,
        });
    }
}

impl Decode for Component {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        match r.u8()? {
            0 => Ok(Component::Lat),
            1 => Ok(Component::Lon),
            _ => Err(r.invalid("component")),
        }
    }
}

impl Encode for ControlPoint {
    fn encode(&self, w: &mut Writer) {
        let ControlPoint {
            station,
            lat,
            lon,
            sigma_lat_arcsec,
            sigma_lon_arcsec,
            role,
        } = self;
        w.str(station);
        w.f64(*lat);
        w.f64(*lon);
        w.f64(*sigma_lat_arcsec);
        w.f64(*sigma_lon_arcsec);
        w.put(role);
    }
}

impl Decode for ControlPoint {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(ControlPoint {
            station: r.get()?,
            lat: r.get()?,
            lon: r.get()?,
            sigma_lat_arcsec: r.get()?,
            sigma_lon_arcsec: r.get()?,
            role: r.get()?,
        })
    }
}

impl Encode for TraversePoint {
    fn encode(&self, w: &mut Writer) {
        let TraversePoint {
            station,
            time,
            elapsed_s,
            lat,
            lon,
        } = self;
        w.str(station);
        w.str(time);
        w.f64(*elapsed_s);
        w.f64(*lat);
        w.f64(*lon);
    }
}

impl Decode for TraversePoint {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(TraversePoint {
            station: r.get()?,
            time: r.get()?,
            elapsed_s: r.get()?,
            lat: r.get()?,
            lon: r.get()?,
        })
    }
}

impl Encode for Traverse {
    fn encode(&self, w: &mut Writer) {
        let Traverse {
            id,
            direction,
            origin,
            points,
            covariance_factors: _,
            point_terms: _,
        } = self;
        w.str(id);
        w.put(direction);
        w.put(origin);
        w.put(points);
    }
}

impl Decode for Traverse {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Traverse {
            id: r.get()?,
            direction: r.get()?,
            origin: r.get()?,
            points: r.get()?,
            covariance_factors: crate::core::survey::CovarianceCache::default(),
            point_terms: crate::core::survey::PointTermsCache::default(),
        })
    }
}

impl Encode for Innovation {
    fn encode(&self, w: &mut Writer) {
        let Innovation {
            vtpv,
            dof,
            p_value,
            passed,
        } = self;
        w.f64(*vtpv);
        w.usize(*dof);
        w.f64(*p_value);
        w.put(passed);
    }
}

impl Decode for Innovation {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Innovation {
            vtpv: r.get()?,
            dof: r.get()?,
            p_value: r.get()?,
            passed: r.get()?,
        })
    }
}

impl Encode for GlobalTest {
    fn encode(&self, w: &mut Writer) {
        let GlobalTest {
            alpha,
            lower,
            upper,
            passed,
        } = self;
        w.f64(*alpha);
        w.put(lower);
        w.put(upper);
        w.put(passed);
    }
}

impl Decode for GlobalTest {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(GlobalTest {
            alpha: r.get()?,
            lower: r.get()?,
            upper: r.get()?,
            passed: r.get()?,
        })
    }
}

impl Encode for MaxAbsW {
    fn encode(&self, w: &mut Writer) {
        let MaxAbsW {
            value,
            traverse,
            station,
            component,
        } = self;
        w.f64(*value);
        w.str(traverse);
        w.str(station);
        w.put(component);
    }
}

impl Decode for MaxAbsW {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(MaxAbsW {
            value: r.get()?,
            traverse: r.get()?,
            station: r.get()?,
            component: r.get()?,
        })
    }
}

impl Encode for Quality {
    fn encode(&self, w: &mut Writer) {
        let Quality {
            network,
            revision,
            traverses,
            stations,
            observations,
            prior_observations,
            parameters,
            dof,
            vtpv,
            sigma0_squared,
            global_test,
            max_abs_w,
            updated_at,
        } = self;
        w.str(network);
        w.u64(*revision);
        w.usize(*traverses);
        w.usize(*stations);
        w.usize(*observations);
        w.usize(*prior_observations);
        w.usize(*parameters);
        w.i64(*dof);
        w.f64(*vtpv);
        w.put(sigma0_squared);
        w.put(global_test);
        w.put(max_abs_w);
        w.str(updated_at);
    }
}

impl Decode for Quality {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Quality {
            network: r.get()?,
            revision: r.get()?,
            traverses: r.get()?,
            stations: r.get()?,
            observations: r.get()?,
            prior_observations: r.get()?,
            parameters: r.get()?,
            dof: r.get()?,
            vtpv: r.get()?,
            sigma0_squared: r.get()?,
            global_test: r.get()?,
            max_abs_w: r.get()?,
            updated_at: r.get()?,
        })
    }
}

impl Encode for HistoryEntry {
    fn encode(&self, w: &mut Writer) {
        let HistoryEntry {
            revision,
            traverse,
            sigma0_squared,
            dof,
            max_station_sigma_m,
            innovation,
        } = self;
        w.u64(*revision);
        w.put(traverse);
        w.put(sigma0_squared);
        w.i64(*dof);
        w.f64(*max_station_sigma_m);
        w.put(innovation);
    }
}

impl Decode for HistoryEntry {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(HistoryEntry {
            revision: r.get()?,
            traverse: r.get()?,
            sigma0_squared: r.get()?,
            dof: r.get()?,
            max_station_sigma_m: r.get()?,
            innovation: r.get()?,
        })
    }
}

impl Encode for Posted {
    fn encode(&self, w: &mut Writer) {
        // Wire bodies and answers: their JSON is what the journal holds too
        // (finite numbers only, exact with serde_json's float round trip),
        // serialized once per answer, not once per snapshot.
        let (input, result) = self.json();
        w.str(input);
        w.str(result);
    }
}

impl Decode for Posted {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let input = serde_json::from_str(r.str()?).map_err(|_| r.invalid("posted body"))?;
        let result = serde_json::from_str(r.str()?).map_err(|_| r.invalid("posted answer"))?;
        Ok(Posted::new(input, result))
    }
}

impl Encode for ServedNetwork {
    fn encode(&self, w: &mut Writer) {
        let ServedNetwork {
            network,
            posted,
            history,
            quality,
            bounds: _,
            journal_seq,
        } = self;
        w.put(network);
        encode_map(w, posted);
        w.put(history);
        w.put(quality);
        w.i64(*journal_seq);
    }
}

impl Decode for ServedNetwork {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(ServedNetwork {
            network: r.get()?,
            posted: decode_map(r)?,
            history: r.get()?,
            quality: r.get()?,
            bounds: crate::analysis::bounds::Bounds::default(),
            journal_seq: r.get()?,
        })
    }
}

/// One stored snapshot, as listed (without its bytes).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredSnapshot {
    /// The last journal entry it includes.
    pub seq: i64,
    /// Its format, as the row says.
    pub format: u32,
    /// Its size, bytes.
    pub bytes: usize,
}

/// The snapshot database ([`SNAPSHOT_FILE`]); a shallow clone shares one
/// connection.
#[derive(Debug, Clone)]
pub struct SnapshotStore {
    conn: Arc<Mutex<Connection>>,
    path: PathBuf,
}

impl SnapshotStore {
    /// Opens (creating if needed) the snapshot database in `dir`, read-only
    /// when `writable` is false.
    pub fn open(dir: &Path, writable: bool) -> Result<Self, SnapshotError> {
        use rusqlite::OpenFlags;
        let path = dir.join(SNAPSHOT_FILE);
        let sql = |source| SnapshotError::Sqlite {
            path: path.clone(),
            source,
        };
        let conn = if writable {
            let conn = Connection::open(&path).map_err(sql)?;
            // A rollback journal rather than a write-ahead log: a snapshot
            // is written once into free pages and read only at start, so
            // the log would write every byte twice.
            conn.pragma_update(None, "journal_mode", "DELETE")
                .map_err(sql)?;
            // Snapshots are megabytes each: 64 KiB pages (for a new file;
            // an existing one keeps its own) make a fifth fewer overflow
            // pages to chain through (a 40 MB snapshot read back in 48 ms
            // instead of 56 ms, written in 101 ms instead of 135 ms).
            conn.pragma_update(None, "page_size", 65536).map_err(sql)?;
            conn.pragma_update(None, "synchronous", "FULL")
                .map_err(sql)?;
            conn.execute_batch(
                "CREATE TABLE IF NOT EXISTS snapshots (
                     network TEXT NOT NULL,
                     seq INTEGER NOT NULL,
                     format INTEGER NOT NULL,
                     created_at TEXT NOT NULL,
                     payload BLOB NOT NULL,
                     PRIMARY KEY (network, seq)
                 );",
            )
            .map_err(sql)?;
            conn
        } else {
            Connection::open_with_flags(&path, OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(sql)?
        };
        // A snapshot being written (the writer thread of a server that is
        // stopping) makes a reader wait for it rather than give up.
        conn.busy_timeout(Duration::from_secs(10)).map_err(sql)?;
        Ok(Self {
            conn: Arc::new(Mutex::new(conn)),
            path,
        })
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn with<T>(
        &self,
        f: impl FnOnce(&mut Connection) -> rusqlite::Result<T>,
    ) -> Result<T, SnapshotError> {
        let mut conn = self
            .conn
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        f(&mut conn).map_err(|source| SnapshotError::Sqlite {
            path: self.path.clone(),
            source,
        })
    }

    /// A network's snapshots, newest first.
    pub fn list(&self, network: &str) -> Result<Vec<StoredSnapshot>, SnapshotError> {
        self.with(|c| {
            let mut st = c.prepare(
                "SELECT seq, format, length(payload) FROM snapshots
                 WHERE network = ?1 ORDER BY seq DESC",
            )?;
            st.query_map(params![network], |r| {
                Ok(StoredSnapshot {
                    seq: r.get(0)?,
                    format: r.get(1)?,
                    bytes: r.get::<_, i64>(2)? as usize,
                })
            })?
            .collect()
        })
    }

    /// The bytes of one snapshot.
    pub fn read(&self, network: &str, seq: i64) -> Result<Vec<u8>, SnapshotError> {
        self.with(|c| {
            c.query_row(
                "SELECT payload FROM snapshots WHERE network = ?1 AND seq = ?2",
                params![network, seq],
                |r| r.get(0),
            )
        })
    }

    /// Stores a snapshot and prunes all but the newest [`KEEP`] of its
    /// network, in one transaction.
    pub fn put(&self, network: &str, seq: i64, bytes: &[u8]) -> Result<(), SnapshotError> {
        let now = chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Micros, true);
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            tx.execute(
                "INSERT OR REPLACE INTO snapshots (network, seq, format, created_at, payload)
                 VALUES (?1, ?2, ?3, ?4, ?5)",
                params![network, seq, FORMAT_VERSION, now, bytes],
            )?;
            tx.execute(
                "DELETE FROM snapshots WHERE network = ?1 AND seq NOT IN
                 (SELECT seq FROM snapshots WHERE network = ?1 ORDER BY seq DESC LIMIT ?2)",
                params![network, KEEP as i64],
            )?;
            tx.commit()
        })
    }
}

/// How a network came back at start.
#[derive(Debug, Clone, PartialEq)]
pub struct Restored {
    /// The snapshot it was loaded from (its journal seq), or `None` for a
    /// full replay.
    pub from_snapshot: Option<i64>,
    /// Journal entries replayed on top.
    pub replayed: usize,
    /// The snapshots passed over, newest first, and why.
    pub rejected: Vec<(i64, String)>,
    /// Time the restore took.
    pub elapsed: Duration,
}

/// Why a network cannot be restored at all.
#[derive(Debug, Error)]
pub enum RestoreError {
    /// The journal cannot be read.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The journal does not replay.
    #[error("journal entry {seq} does not replay: {error}")]
    Replay {
        /// The entry.
        seq: i64,
        /// Why.
        error: AdjustmentError,
    },
}

/// Tries one snapshot: decodes, checks it against the store and replays the
/// journal after it.
fn try_snapshot(
    snapshots: &SnapshotStore,
    store: &Store,
    stored: &StoredNetwork,
    solver: Solver,
    meta: &StoredSnapshot,
) -> Result<(ServedNetwork, usize), SnapshotError> {
    if meta.format != FORMAT_VERSION {
        return Err(SnapshotError::OtherFormat { found: meta.format });
    }
    let bytes = snapshots.read(&stored.name, meta.seq)?;
    let (covers, mut state) = decode(&bytes)?;
    drop(bytes);
    let mismatch = |what: String| Err(SnapshotError::Mismatch(what));
    if covers.network != stored.name || state.network.name() != stored.name {
        return mismatch(format!("it is of network `{}`", covers.network));
    }
    if covers.seq != meta.seq {
        return mismatch(format!(
            "it covers entry {}, listed as {}",
            covers.seq, meta.seq
        ));
    }
    if *state.network.model() != stored.model {
        return mismatch("its model is not the stored one".into());
    }
    if state.network.engine() != solver.engine {
        return mismatch(format!(
            "it was served on engine {:?}, this server runs {:?}",
            state.network.engine(),
            solver.engine
        ));
    }
    if state.network.relinearization_tolerance() != solver.tolerance_m {
        return mismatch(format!(
            "it was relinearized to {} m, this server to {} m",
            state.network.relinearization_tolerance(),
            solver.tolerance_m
        ));
    }
    match store
        .entry_time(&stored.name, covers.seq)
        .map_err(|e| SnapshotError::Mismatch(e.to_string()))?
    {
        Some(at) if at == covers.at => {}
        Some(at) => {
            return mismatch(format!(
                "journal entry {} is of {at}, the snapshot's of {}",
                covers.seq, covers.at
            ));
        }
        None => return mismatch(format!("the journal has no entry {}", covers.seq)),
    }
    let rows = store
        .journal_after(&stored.name, covers.seq)
        .map_err(|e| SnapshotError::Mismatch(e.to_string()))?;
    state
        .replay_rows(&rows)
        .map_err(|(seq, e)| SnapshotError::Mismatch(format!("entry {seq} does not replay: {e}")))?;
    Ok((state, rows.len()))
}

/// Restores a network: from the newest snapshot that verifies and the
/// journal after it, or by replaying the whole journal. Every snapshot passed
/// over is logged as a warning. Blocking.
pub fn restore(
    snapshots: Option<&SnapshotStore>,
    store: &Store,
    stored: &StoredNetwork,
    solver: Solver,
) -> Result<(ServedNetwork, Restored), RestoreError> {
    let started = Instant::now();
    let mut rejected = Vec::new();
    if let Some(snapshots) = snapshots {
        let listed = snapshots.list(&stored.name).unwrap_or_else(|e| {
            tracing::warn!(network = %stored.name, error = %e, "snapshots cannot be listed; replaying the journal");
            Vec::new()
        });
        for meta in &listed {
            match try_snapshot(snapshots, store, stored, solver, meta) {
                Ok((state, replayed)) => {
                    return Ok((
                        state,
                        Restored {
                            from_snapshot: Some(meta.seq),
                            replayed,
                            rejected,
                            elapsed: started.elapsed(),
                        },
                    ));
                }
                Err(e) => {
                    tracing::warn!(
                        network = %stored.name,
                        snapshot = meta.seq,
                        bytes = meta.bytes,
                        reason = %e,
                        "snapshot ignored"
                    );
                    rejected.push((meta.seq, e.to_string()));
                }
            }
        }
    }
    let rows = store.journal(&stored.name)?;
    let state = ServedNetwork::replay(&stored.name, stored.model, solver, &rows)
        .map_err(|(seq, error)| RestoreError::Replay { seq, error })?;
    Ok((
        state,
        Restored {
            from_snapshot: None,
            replayed: rows.len(),
            rejected,
            elapsed: started.elapsed(),
        },
    ))
}

/// When the [`Snapshotter`] writes a snapshot of a network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnapshotPolicy {
    /// After this many journal entries since the last snapshot; 0 turns
    /// snapshots off.
    pub every: usize,
    /// After the entries since the last snapshot took this long to apply:
    /// about what a restart would spend replaying them.
    pub after: Duration,
    /// After the network has had no new entry for this long (so that a
    /// quiet network's restart replays nothing).
    pub idle: Duration,
}

impl Default for SnapshotPolicy {
    fn default() -> Self {
        Self {
            every: 100,
            after: Duration::from_millis(500),
            idle: Duration::from_secs(1),
        }
    }
}

/// A published state the snapshotter may write.
#[derive(Debug)]
struct Notice {
    /// The network.
    network: String,
    /// The journal entry the state includes up to, and its time.
    seq: i64,
    at: String,
    /// The state; weak, so that a notice keeps no superseded state alive.
    state: Weak<ServedNetwork>,
    /// Time the change took to apply (what a replay of it would take).
    cost: Duration,
}

/// What the snapshotter owes a network since its last snapshot.
struct Debt {
    latest: Notice,
    entries: usize,
    cost: Duration,
    since: Instant,
}

/// The background writer of snapshots. Dropping it (with the app) ends its
/// thread after the snapshot it is writing, if any.
#[derive(Debug)]
pub struct Snapshotter {
    tx: mpsc::Sender<Notice>,
}

impl Snapshotter {
    /// Starts the writer thread over `store` with `policy`; `covered` is the
    /// newest snapshot of each network already stored.
    pub fn start(
        store: SnapshotStore,
        policy: SnapshotPolicy,
        covered: HashMap<String, i64>,
    ) -> std::io::Result<Self> {
        let (tx, rx) = mpsc::channel();
        std::thread::Builder::new()
            .name("isnet-snapshots".into())
            .spawn(move || {
                set_priority(false);
                Backlog::new(store, policy, covered).run(&rx);
            })?;
        Ok(Self { tx })
    }

    /// Tells the writer that `state` (including journal entries up to `seq`,
    /// accepted at `at`) is published, and that its change took `cost` to
    /// apply. Never blocks.
    pub fn published(
        &self,
        network: &str,
        seq: i64,
        at: &str,
        state: &Arc<ServedNetwork>,
        cost: Duration,
    ) {
        let _ = self.tx.send(Notice {
            network: network.to_string(),
            seq,
            at: at.to_string(),
            state: Arc::downgrade(state),
            cost,
        });
    }
}

/// A snapshot is urgent when the entries it would cover took this many
/// times [`SnapshotPolicy::after`] to apply (2 s by default, the restart
/// goal at 100,000 parameters): it is then written at normal priority.
pub const URGENT_AFTER: u32 = 4;

/// Sets the calling thread's CPU and I/O priority: normal when `urgent`,
/// else nice 10 and the lowest best-effort I/O level, so that on a busy
/// machine the snapshot writer takes what the writers and readers of the
/// service leave, until it falls so far behind that a restart would replay
/// more than [`URGENT_AFTER`] times [`SnapshotPolicy::after`]. Linux only;
/// elsewhere, and where the kernel refuses (raising the priority again
/// needs `CAP_SYS_NICE` or a `RLIMIT_NICE`), the thread keeps what it has.
fn set_priority(urgent: bool) {
    #[cfg(target_os = "linux")]
    // SAFETY: gettid, setpriority and ioprio_set take plain integers and
    // change only this thread's scheduling; a failure is a return value.
    unsafe {
        // ioprio_set(IOPRIO_WHO_PROCESS, tid, IOPRIO_PRIO_VALUE(BE, level)).
        const IOPRIO_WHO_PROCESS: libc::c_long = 1;
        let tid = libc::gettid();
        libc::setpriority(
            libc::PRIO_PROCESS,
            tid as libc::id_t,
            if urgent { 0 } else { 10 },
        );
        let best_effort: libc::c_long = (2 << 13) | if urgent { 4 } else { 7 };
        libc::syscall(
            libc::SYS_ioprio_set,
            IOPRIO_WHO_PROCESS,
            libc::c_long::from(tid),
            best_effort,
        );
    }
    #[cfg(not(target_os = "linux"))]
    let _ = urgent;
}

/// The writer thread's state: what each network's newest stored snapshot
/// covers, what it owes since, and how large its last snapshot was (the
/// next one's buffer hint).
struct Backlog {
    store: SnapshotStore,
    policy: SnapshotPolicy,
    covered: HashMap<String, i64>,
    owed: HashMap<String, Debt>,
    last_size: HashMap<String, usize>,
    /// The last snapshot's bytes, whose memory the next one is encoded
    /// into while notices keep coming: a fresh 100 MB buffer per snapshot
    /// (one after nearly every write at 100,000 parameters) had its pages
    /// mapped and zeroed each time, a quarter of the thread's time. Given
    /// back after [`SnapshotPolicy::idle`] with nothing owed.
    buffer: Vec<u8>,
}

impl Backlog {
    fn new(store: SnapshotStore, policy: SnapshotPolicy, covered: HashMap<String, i64>) -> Self {
        Self {
            store,
            policy,
            covered,
            owed: HashMap::new(),
            last_size: HashMap::new(),
            buffer: Vec::new(),
        }
    }

    /// Takes notices and writes the snapshots that fall due, until the app
    /// (the only sender) is gone.
    fn run(mut self, rx: &mpsc::Receiver<Notice>) {
        while self.receive(rx) {
            for network in self.due() {
                self.settle(network);
            }
        }
    }

    /// Waits for a notice, or none when a quiet network's time is up, and
    /// takes every notice waiting; false when the sender is gone.
    fn receive(&mut self, rx: &mpsc::Receiver<Notice>) -> bool {
        let deadline = self.owed.values().map(|d| d.since + self.policy.idle).min();
        let first = match deadline {
            // Nothing owed: keep the buffer for the next notice for a
            // while, and give it back if none comes.
            None if self.buffer.capacity() > 0 => match rx.recv_timeout(self.policy.idle) {
                Ok(n) => Some(n),
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    self.buffer = Vec::new();
                    None
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => return false,
            },
            None => match rx.recv() {
                Ok(n) => Some(n),
                Err(mpsc::RecvError) => return false,
            },
            Some(t) => match rx.recv_timeout(t.saturating_duration_since(Instant::now())) {
                Ok(n) => Some(n),
                Err(mpsc::RecvTimeoutError::Timeout) => None,
                Err(mpsc::RecvTimeoutError::Disconnected) => return false,
            },
        };
        if let Some(n) = first {
            self.take(n);
        }
        while let Ok(n) = rx.try_recv() {
            self.take(n);
        }
        true
    }

    /// Adds a notice to its network's debt, unless a stored snapshot
    /// already covers it.
    fn take(&mut self, n: Notice) {
        if self.covered.get(&n.network).is_some_and(|&c| c >= n.seq) {
            return;
        }
        let now = Instant::now();
        match self.owed.get_mut(&n.network) {
            Some(d) => {
                d.entries += 1;
                d.cost += n.cost;
                d.since = now;
                d.latest = n;
            }
            None => {
                self.owed.insert(
                    n.network.clone(),
                    Debt {
                        entries: 1,
                        cost: n.cost,
                        since: now,
                        latest: n,
                    },
                );
            }
        }
    }

    /// The networks whose debt is due: enough entries, enough replay time,
    /// or quiet for long enough.
    fn due(&self) -> Vec<String> {
        let now = Instant::now();
        let policy = &self.policy;
        self.owed
            .iter()
            .filter(|(_, d)| {
                d.entries >= policy.every || d.cost >= policy.after || now >= d.since + policy.idle
            })
            .map(|(k, _)| k.clone())
            .collect()
    }

    /// Writes the snapshot `network` owes, at normal priority when it is
    /// urgent.
    fn settle(&mut self, network: String) {
        let Some(debt) = self.owed.remove(&network) else {
            return;
        };
        let Some(state) = debt.latest.state.upgrade() else {
            // A newer state was published since: its notice is on its
            // way and takes over this debt.
            self.owed.insert(network, debt);
            return;
        };
        let urgent = debt.cost >= self.policy.after * URGENT_AFTER;
        if urgent {
            set_priority(true);
        }
        self.write(network, &debt, state, urgent);
        if urgent {
            set_priority(false);
        }
    }

    /// Encodes `state` (dropped as soon as it is encoded) and stores it as
    /// the snapshot covering `debt`, logging the outcome.
    fn write(&mut self, network: String, debt: &Debt, state: Arc<ServedNetwork>, urgent: bool) {
        let started = Instant::now();
        let covers = Covers {
            network: network.clone(),
            seq: debt.latest.seq,
            at: debt.latest.at.clone(),
        };
        let hint = self.last_size.get(&network).map_or(1 << 16, |&n| n + n / 8);
        let bytes = encode_into(&covers, &state, std::mem::take(&mut self.buffer), hint);
        self.last_size.insert(network.clone(), bytes.len());
        drop(state);
        let encoded = started.elapsed();
        let stored = self.store.put(&network, covers.seq, &bytes);
        self.buffer = bytes;
        match stored {
            Ok(()) => {
                tracing::info!(
                    network = %network,
                    seq = covers.seq,
                    entries = debt.entries,
                    owed_ms = debt.cost.as_millis() as u64,
                    urgent,
                    bytes = self.buffer.len(),
                    encode_ms = encoded.as_millis() as u64,
                    ms = started.elapsed().as_millis() as u64,
                    "snapshot written"
                );
                self.covered.insert(network, covers.seq);
            }
            Err(e) => {
                // The debt is dropped all the same: the next attempt
                // waits for as many entries again instead of retrying
                // a failing write after every entry.
                tracing::warn!(network = %network, seq = covers.seq, error = %e, "snapshot not written");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::survey::Traverse;
    use crate::offline::dataset::Dataset;
    use crate::service::store::{JournalEntry, JournalRow};

    const MANITOBA: &str = include_str!("../../fixtures/manitoba-like.json");

    /// The journal of the fixture: control, every traverse, a deletion, a
    /// change of a constraint and a re-solve.
    fn journal(ds: &Dataset) -> Vec<JournalRow> {
        let mut entries = Vec::new();
        for c in &ds.control {
            entries.push(JournalEntry::PutControl {
                station: c.station.clone(),
                control: c.body(),
            });
        }
        let has = |s: &str| ds.control.iter().any(|c| c.station == s);
        let empty = crate::network::Network::new(&ds.network, ds.config.model).unwrap();
        let quality = crate::analysis::views::quality(&empty);
        for t in &ds.traverses {
            entries.push(JournalEntry::AddTraverse {
                input: t.clone(),
                traverse: Traverse::from_input(t, has).unwrap(),
                // The stored answer is served back to re-posts; nothing
                // else reads it, so any answer will do here.
                result: crate::service::journal::TraverseAccepted {
                    network: ds.network.clone(),
                    revision: 0,
                    traverse: t.id.clone(),
                    arrival: crate::network::Arrival {
                        observations: 0,
                        new_stations: Vec::new(),
                        innovation: crate::core::stats::Innovation::new(0.0, 0),
                    },
                    quality: quality.clone(),
                    linearization: None,
                },
            });
        }
        entries.push(JournalEntry::DeleteTraverse {
            id: ds.traverses[1].id.clone(),
        });
        let c = ds
            .control
            .iter()
            .find(|c| c.role == ControlRole::Constraint)
            .unwrap();
        let mut moved = c.body();
        moved.lat += 1e-6;
        entries.push(JournalEntry::PutControl {
            station: c.station.clone(),
            control: moved,
        });
        entries.push(JournalEntry::Solve);
        entries
            .into_iter()
            .enumerate()
            .map(|(k, entry)| JournalRow {
                seq: k as i64 + 1,
                at: format!("2026-01-01T00:00:{:02}.000001Z", k % 60),
                entry,
            })
            .collect()
    }

    #[test]
    fn a_snapshot_and_the_rest_of_the_journal_equal_the_whole_journal() {
        use crate::core::solution::Engine;
        let ds = Dataset::from_json(MANITOBA).unwrap();
        let rows = journal(&ds);
        for engine in [Engine::Dense, Engine::Blocked] {
            let engine = Solver {
                engine,
                ..Solver::default()
            };
            let whole = ServedNetwork::replay(&ds.network, ds.config.model, engine, &rows).unwrap();
            // A replay is deterministic (the blocked re-solve once summed
            // in a map's order, which differs per map and per process).
            let again = ServedNetwork::replay(&ds.network, ds.config.model, engine, &rows).unwrap();
            let c0 = Covers {
                network: ds.network.clone(),
                seq: rows.len() as i64,
                at: String::new(),
            };
            assert!(
                encode(&c0, &whole) == encode(&c0, &again),
                "{engine:?}: two replays differ"
            );
            for cut in [rows.len() / 3, rows.len() - 2] {
                let head =
                    ServedNetwork::replay(&ds.network, ds.config.model, engine, &rows[..cut])
                        .unwrap();
                let covers = Covers {
                    network: ds.network.clone(),
                    seq: cut as i64,
                    at: rows[cut - 1].at.clone(),
                };
                let bytes = encode(&covers, &head);
                let (back, mut state) = decode(&bytes).unwrap();
                assert_eq!(back, covers);
                assert!(
                    encode(&covers, &state) == bytes,
                    "decode(encode) re-encodes the same"
                );
                state.replay_rows(&rows[cut..]).unwrap();
                let c = Covers {
                    seq: rows.len() as i64,
                    ..covers
                };
                assert!(
                    encode(&c, &state) == encode(&c, &whole),
                    "{engine:?}, snapshot of entry {cut}: not the whole journal's state"
                );
            }
        }
    }
}
