//! The embedded store: SQLite (WAL, `synchronous=FULL`) holding each network's
//! model and its journal of accepted changes.
//!
//! A change is committed here before the service acknowledges it, and on
//! start every network is rebuilt by replaying its journal in order (after
//! the newest good snapshot of it, [`crate::service::snapshot`], if any). Replay is
//! deterministic, so the rebuilt network is the one that was acknowledged,
//! bit for bit. A store that cannot be opened or read fails loudly; it never
//! turns into a silently empty network.

use crate::core::model::ModelConfig;
pub use crate::service::journal::{JournalEntry, JournalRow};
use rusqlite::{Connection, OptionalExtension, params};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use thiserror::Error;

/// File name of the database inside the data directory.
pub const DB_FILE: &str = "isnet.sqlite3";

/// Failures of the store.
#[derive(Debug, Error)]
pub enum StoreError {
    /// SQLite refused an operation.
    #[error("store {path}: {source}")]
    Sqlite {
        /// The database file.
        path: PathBuf,
        /// What SQLite said.
        source: rusqlite::Error,
    },
    /// The data directory cannot be created or read.
    #[error("data directory {path}: {source}")]
    Io {
        /// The directory.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The database is damaged.
    #[error(
        "store {path} is damaged ({detail}); restore it from a backup or move it aside to start empty"
    )]
    Corrupt {
        /// The database file.
        path: PathBuf,
        /// SQLite's integrity report.
        detail: String,
    },
    /// A journal row does not decode.
    #[error("store {path}: journal entry {seq} of network `{network}` does not decode: {detail}")]
    BadEntry {
        /// The database file.
        path: PathBuf,
        /// The network.
        network: String,
        /// The entry's sequence number.
        seq: i64,
        /// The decoding error.
        detail: String,
    },
}

/// A stored network.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredNetwork {
    /// Name.
    pub name: String,
    /// Model configuration.
    pub model: ModelConfig,
}

/// Handle to the store: a shallow clone shares one connection.
#[derive(Debug, Clone)]
pub struct Store {
    conn: Arc<Mutex<Connection>>,
    path: PathBuf,
}

/// SQLite's `quick_check`: a damaged file is an error that names it.
fn integrity_check(conn: &Connection, path: &Path) -> Result<(), StoreError> {
    let corrupt = |detail: String| StoreError::Corrupt {
        path: path.to_path_buf(),
        detail,
    };
    let check: String = conn
        .query_row("PRAGMA quick_check", [], |r| r.get(0))
        .map_err(|e| corrupt(e.to_string()))?;
    if check == "ok" {
        Ok(())
    } else {
        Err(corrupt(check))
    }
}

/// Whether this process can create files in `dir` (checked by doing it, so
/// that permissions, read-only mounts and full disks all count).
fn dir_is_writable(dir: &Path) -> bool {
    let probe = dir.join(format!(".isnet-write-probe-{}", std::process::id()));
    match std::fs::File::create(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            true
        }
        Err(_) => false,
    }
}

impl Store {
    /// Opens (creating if needed) the store in `dir`, checks its integrity and
    /// sets WAL with full synchronous commits.
    pub fn open(dir: &Path) -> Result<Self, StoreError> {
        std::fs::create_dir_all(dir).map_err(|source| StoreError::Io {
            path: dir.into(),
            source,
        })?;
        let path = dir.join(DB_FILE);
        if path.exists() && !dir_is_writable(dir) {
            return Self::open_read_only(&path);
        }
        let sql = |source| StoreError::Sqlite {
            path: path.clone(),
            source,
        };
        let conn = Connection::open(&path).map_err(sql)?;
        integrity_check(&conn, &path)?;
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(sql)?;
        conn.pragma_update(None, "synchronous", "FULL")
            .map_err(sql)?;
        conn.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(sql)?;
        conn.execute_batch(
            "CREATE TABLE IF NOT EXISTS networks (
                 name TEXT PRIMARY KEY,
                 model TEXT NOT NULL,
                 created_at TEXT NOT NULL
             );
             CREATE TABLE IF NOT EXISTS journal (
                 network TEXT NOT NULL REFERENCES networks(name),
                 seq INTEGER NOT NULL,
                 at TEXT NOT NULL,
                 entry TEXT NOT NULL,
                 PRIMARY KEY (network, seq)
             );",
        )
        .map_err(sql)?;
        Ok(Self {
            conn: Arc::new(Mutex::new(conn)),
            path,
        })
    }

    /// Opens an existing store that this process may not write (a read-only
    /// data directory): reads are served, every write fails and is answered
    /// 503. After a clean shutdown there is no write-ahead log and
    /// `immutable=1` lets SQLite read without creating its shared-memory
    /// file; after a crash the log holds acknowledged changes, so it is read
    /// through the existing shared-memory file instead (or the start fails).
    fn open_read_only(path: &Path) -> Result<Self, StoreError> {
        use rusqlite::OpenFlags;
        let sql = |source| StoreError::Sqlite {
            path: path.to_path_buf(),
            source,
        };
        let wal = path.with_file_name(format!("{DB_FILE}-wal"));
        let pending_log = std::fs::metadata(&wal).is_ok_and(|m| m.len() > 0);
        let uri = if pending_log {
            format!("file:{}?mode=ro", path.display())
        } else {
            format!("file:{}?mode=ro&immutable=1", path.display())
        };
        let conn = Connection::open_with_flags(
            &uri,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_URI,
        )
        .map_err(sql)?;
        integrity_check(&conn, path)?;
        tracing::warn!(path = %path.display(), "the data directory is read-only: serving reads, writes answer 503");
        Ok(Self {
            conn: Arc::new(Mutex::new(conn)),
            path: path.to_path_buf(),
        })
    }

    /// Caps the database at about `bytes` (SQLite's `max_page_count`): past
    /// it every write fails as on a full disk and is answered 503, while
    /// reads go on. Never shrinks below the current size.
    pub fn limit_size(&self, bytes: u64) -> Result<(), StoreError> {
        self.with(|c| {
            let page: i64 = c.query_row("PRAGMA page_size", [], |r| r.get(0))?;
            let pages = (bytes as i64 / page).max(1);
            c.query_row(&format!("PRAGMA max_page_count = {pages}"), [], |_| Ok(()))
        })
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn with<T>(
        &self,
        f: impl FnOnce(&mut Connection) -> rusqlite::Result<T>,
    ) -> Result<T, StoreError> {
        let mut conn = self
            .conn
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        f(&mut conn).map_err(|source| StoreError::Sqlite {
            path: self.path.clone(),
            source,
        })
    }

    /// Every stored network, by name.
    pub fn networks(&self) -> Result<Vec<StoredNetwork>, StoreError> {
        let rows: Vec<(String, String)> = self.with(|c| {
            let mut st = c.prepare("SELECT name, model FROM networks ORDER BY name")?;
            st.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?.collect()
        })?;
        rows.into_iter()
            .map(|(name, model)| {
                let model = serde_json::from_str(&model).map_err(|e| StoreError::BadEntry {
                    path: self.path.clone(),
                    network: name.clone(),
                    seq: 0,
                    detail: e.to_string(),
                })?;
                Ok(StoredNetwork { name, model })
            })
            .collect()
    }

    /// Creates a network (committed before return).
    pub fn create_network(
        &self,
        name: &str,
        model: &ModelConfig,
        at: &str,
    ) -> Result<(), StoreError> {
        let model = serde_json::to_string(model).expect("model serializes");
        self.with(|c| {
            c.execute(
                "INSERT INTO networks (name, model, created_at) VALUES (?1, ?2, ?3)",
                params![name, model, at],
            )
            .map(|_| ())
        })
    }

    /// Appends a change to a network's journal (committed before return).
    pub fn append(&self, network: &str, at: &str, entry: &JournalEntry) -> Result<i64, StoreError> {
        let text = serde_json::to_string(entry).expect("journal entries serialize");
        self.with(|c| {
            // IMMEDIATE takes the write lock up front, so another process
            // holding it makes this wait out the busy timeout. A deferred
            // transaction would read first and then fail at once on the
            // upgrade to writing (SQLite cannot wait there without risking
            // deadlock).
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let last: Option<i64> = tx
                .query_row(
                    "SELECT MAX(seq) FROM journal WHERE network = ?1",
                    params![network],
                    |r| r.get(0),
                )
                .optional()?
                .flatten();
            let seq = last.unwrap_or(0) + 1;
            tx.execute(
                "INSERT INTO journal (network, seq, at, entry) VALUES (?1, ?2, ?3, ?4)",
                params![network, seq, at, text],
            )?;
            tx.commit()?;
            Ok(seq)
        })
    }

    /// A network's journal in order.
    pub fn journal(&self, network: &str) -> Result<Vec<JournalRow>, StoreError> {
        self.journal_after(network, 0)
    }

    /// A network's journal entries after entry `seq`, in order (what a
    /// restart from a snapshot of entry `seq` replays).
    pub fn journal_after(&self, network: &str, seq: i64) -> Result<Vec<JournalRow>, StoreError> {
        let rows: Vec<(i64, String, String)> = self.with(|c| {
            let mut st = c.prepare(
                "SELECT seq, at, entry FROM journal WHERE network = ?1 AND seq > ?2 ORDER BY seq",
            )?;
            st.query_map(params![network, seq], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?))
            })?
            .collect()
        })?;
        rows.into_iter()
            .map(|(seq, at, entry)| {
                let entry = serde_json::from_str(&entry).map_err(|e| StoreError::BadEntry {
                    path: self.path.clone(),
                    network: network.into(),
                    seq,
                    detail: e.to_string(),
                })?;
                Ok(JournalRow { seq, at, entry })
            })
            .collect()
    }

    /// The time of journal entry `seq` of a network, if there is one.
    pub fn entry_time(&self, network: &str, seq: i64) -> Result<Option<String>, StoreError> {
        self.with(|c| {
            c.query_row(
                "SELECT at FROM journal WHERE network = ?1 AND seq = ?2",
                params![network, seq],
                |r| r.get(0),
            )
            .optional()
        })
    }

    /// Whether the data directory is read-only (every write answers 503).
    pub fn is_read_only(&self) -> bool {
        self.with(|c| Ok(c.is_readonly(rusqlite::MAIN_DB).unwrap_or(true)))
            .unwrap_or(true)
    }
}
