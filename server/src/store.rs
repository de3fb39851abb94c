//! The durable store: every accepted observation as one row of an embedded
//! SQLite database (WAL mode, `synchronous = FULL`), in commit order.
//!
//! The complex is not stored; it is a pure function of the observations in
//! commit order, so the server rebuilds the identical complex (same simplices,
//! same change log, same versions) by replaying them on start.

use std::fs::File;
use std::path::{Path, PathBuf};

use lcx_proto::complex::ComplexError;
use lcx_proto::{LandmarkComplex, LandmarkId};
use rusqlite::{Connection, OptionalExtension, params};

/// Errors from the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("the database failed")]
    Sqlite(#[from] rusqlite::Error),
    #[error("cannot create the database folder {path}")]
    Folder {
        path: String,
        source: std::io::Error,
    },
    #[error("the database is in use by another lcx-server (it holds the lock {})", .lock.display())]
    InUse { lock: PathBuf },
    #[error("cannot lock the database with {}", .lock.display())]
    Lock {
        lock: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "the database holds an observation this server does not take; the file was left unchanged \
         (remove the row, or serve the file with the lcx-server that wrote it)"
    )]
    Refused(#[source] RowError),
    #[error("cannot read a stored observation")]
    Row(#[source] RowError),
    #[error("the database cannot be written (it was left unchanged)")]
    NotWritable(#[source] rusqlite::Error),
    #[error(
        "the database has schema {found}, newer than this server's {SCHEMA_VERSION}: use a newer lcx-server"
    )]
    NewerSchema { found: String },
    #[error(
        "the database's schema version {found:?} is not a number: a damaged file, or not an lcx-server database"
    )]
    UnreadableSchema { found: String },
}

/// A stored row that is not an observation this server would have stored.
#[derive(Debug, thiserror::Error)]
#[error("row {row} (agent {agent}, seq {seq})")]
pub struct RowError {
    pub row: i64,
    pub agent: i64,
    pub seq: i64,
    #[source]
    pub problem: RowProblem,
}

/// What is wrong with a stored row.
#[derive(Debug, thiserror::Error)]
pub enum RowProblem {
    #[error("its landmark list is {0} bytes, not a whole number of 4-byte ids")]
    Length(usize),
    /// Over the current limits (a file from a server that took more).
    #[error(transparent)]
    Limits(#[from] ComplexError),
    #[error("its landmark ids are not sorted and distinct")]
    NotCanonical,
    #[error("its {0} is negative")]
    Negative(&'static str),
}

/// A resend of `(agent, seq)` with other landmarks than the ones stored
/// under it: a seq names one observation, so the request is refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SeqConflict {
    pub agent: u64,
    pub seq: u64,
    pub stored: Vec<LandmarkId>,
    pub sent: Vec<LandmarkId>,
}

/// One stored observation.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StoredObservation {
    pub agent: u64,
    pub seq: u64,
    pub landmarks: Vec<LandmarkId>,
    /// The sim tick the sender made it at, when it said.
    pub tick: Option<u64>,
    /// Observation requests the server had received when this one was
    /// committed (this one's request included): the communication x-axis.
    pub requests: u64,
    /// Request body bytes received up to and including this one's request.
    pub bytes: u64,
}

/// The SQLite connection; owned by the writer thread. It holds the
/// database's lock file (see [`lock_path`]) for as long as it lives.
pub struct Store {
    conn: Connection,
    /// Locked (`flock`, exclusive) while this store is open; the kernel
    /// releases it when the process dies, however it dies.
    _lock: File,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS observations (
    id        INTEGER PRIMARY KEY,  -- commit order: replaying by id rebuilds the complex
    agent     INTEGER NOT NULL,
    seq       INTEGER NOT NULL,
    landmarks BLOB    NOT NULL,     -- sorted ids, little-endian u32 each
    requests  INTEGER NOT NULL,     -- requests received so far (communication cost)
    bytes     INTEGER NOT NULL,     -- request bytes received so far
    tick      INTEGER,              -- sim tick of the observation (NULL: not reported)
    UNIQUE (agent, seq)             -- an observation is counted once, however often resent
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
";

/// Schema version written to `meta`, checked on open. 3 added the `tick`
/// column; a version-2 database gains it (NULL in the old rows) on open.
const SCHEMA_VERSION: u32 = 3;

/// The lock file of the database at `path`: `<db>.lock` beside the file
/// the path leads to (symbolic links followed), so every name of one
/// database finds the same lock.
pub fn lock_path(path: &Path) -> PathBuf {
    let resolved = std::fs::canonicalize(path).unwrap_or_else(|_| {
        let parent = path.parent().filter(|p| !p.as_os_str().is_empty());
        let parent = parent.map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        let parent = std::fs::canonicalize(&parent).unwrap_or(parent);
        parent.join(path.file_name().unwrap_or_default())
    });
    let mut name = resolved.into_os_string();
    name.push(".lock");
    PathBuf::from(name)
}

/// Takes the database's lock file, or says who has it.
fn lock(path: &Path) -> Result<File, StoreError> {
    let lock = lock_path(path);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock)
        .map_err(|source| StoreError::Lock {
            lock: lock.clone(),
            source,
        })?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(StoreError::InUse { lock }),
        Err(std::fs::TryLockError::Error(source)) => Err(StoreError::Lock { lock, source }),
    }
}

/// What an existing file holds, read before anything is changed.
struct Found {
    /// Whether the `observations` table exists (not in a new file).
    observations: bool,
    /// Whether it has the `tick` column (schema 3).
    tick: bool,
}

/// Reads the schema version and the observation table's shape; refuses a
/// newer or unreadable version.
fn inspect(conn: &Connection) -> Result<Found, StoreError> {
    let table = |name: &str| -> Result<bool, StoreError> {
        Ok(conn.query_row(
            "SELECT COUNT(*) > 0 FROM sqlite_master WHERE type = 'table' AND name = ?1",
            [name],
            |r| r.get(0),
        )?)
    };
    if table("meta")? {
        let version: Option<String> = conn
            .query_row("SELECT value FROM meta WHERE key = 'schema'", [], |r| {
                r.get(0)
            })
            .optional()?;
        if let Some(found) = version {
            match found.trim().parse::<u32>() {
                Ok(v) if v > SCHEMA_VERSION => return Err(StoreError::NewerSchema { found }),
                Ok(_) => {}
                Err(_) => return Err(StoreError::UnreadableSchema { found }),
            }
        }
    }
    let observations = table("observations")?;
    let tick = conn.query_row(
        "SELECT COUNT(*) > 0 FROM pragma_table_info('observations') WHERE name = 'tick'",
        [],
        |r| r.get(0),
    )?;
    Ok(Found { observations, tick })
}

/// Brings a checked file to the current schema in one transaction that
/// always writes (the schema version), so a file this process cannot
/// write is found here, at start-up.
fn migrate(conn: &mut Connection, found: &Found) -> Result<(), rusqlite::Error> {
    // WAL: readers never block the writer; FULL: a commit is on disk
    // (fsync) before it returns, so an acknowledgement survives power loss.
    conn.pragma_update(None, "journal_mode", "WAL")?;
    conn.pragma_update(None, "synchronous", "FULL")?;
    let tx = conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
    tx.execute_batch(SCHEMA)?;
    if found.observations && !found.tick {
        tx.execute("ALTER TABLE observations ADD COLUMN tick INTEGER", [])?;
    }
    tx.execute(
        "INSERT OR REPLACE INTO meta (key, value) VALUES ('schema', ?1)",
        [SCHEMA_VERSION.to_string()],
    )?;
    tx.commit()
}

impl Store {
    /// Opens (creating if needed) the database at `path` for this process
    /// alone, and returns it with every stored observation in commit order.
    ///
    /// Nothing in an existing file changes before it is checked: the lock
    /// first (another server on the file: [`StoreError::InUse`]), then the
    /// schema version, then every row against the current limits (a row
    /// over them: [`StoreError::Refused`], naming it); only then the
    /// schema is brought up to date, a write that also proves the file
    /// writable ([`StoreError::NotWritable`]).
    pub fn open(path: &Path) -> Result<(Self, Vec<StoredObservation>), StoreError> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|source| StoreError::Folder {
                path: parent.display().to_string(),
                source,
            })?;
        }
        let lock = lock(path)?;
        let mut conn = Connection::open(path)?;
        let found = inspect(&conn)?;
        let stored = if found.observations {
            load(&conn, found.tick).map_err(|e| match e {
                StoreError::Row(row) => StoreError::Refused(row),
                other => other,
            })?
        } else {
            Vec::new()
        };
        migrate(&mut conn, &found).map_err(StoreError::NotWritable)?;
        Ok((Self { conn, _lock: lock }, stored))
    }

    /// Every stored observation in commit order.
    pub fn load_all(&self) -> Result<Vec<StoredObservation>, StoreError> {
        load(&self.conn, true)
    }

    /// Inserts a group of requests' observations (`jobs[i]` rows each, in
    /// order) in one transaction. Returns, for each row, whether it was new
    /// (a resent `(agent, seq)` with the same landmarks is ignored), and for
    /// each job the conflict that refused it, if any: a job that resends a
    /// stored `(agent, seq)` with other landmarks stores nothing (its
    /// savepoint is rolled back) and all its rows read as not new. Nothing
    /// is stored when it fails.
    pub fn insert_group(
        &mut self,
        group: &[StoredObservation],
        jobs: &[usize],
    ) -> Result<(Vec<bool>, Vec<Option<SeqConflict>>), StoreError> {
        let mut tx = self.conn.transaction()?;
        let mut fresh = Vec::with_capacity(group.len());
        let mut conflicts = Vec::with_capacity(jobs.len());
        let mut rows = group.iter();
        let mut blob = Vec::new();
        for &n in jobs {
            let job: Vec<&StoredObservation> = rows.by_ref().take(n).collect();
            let mut sp = tx.savepoint()?;
            let mut flags = Vec::with_capacity(n);
            let mut conflict = None;
            {
                let mut insert = sp.prepare_cached("INSERT OR IGNORE INTO observations (agent, seq, landmarks, requests, bytes, tick) VALUES (?1, ?2, ?3, ?4, ?5, ?6)")?;
                let mut stored = sp.prepare_cached(
                    "SELECT landmarks FROM observations WHERE agent = ?1 AND seq = ?2",
                )?;
                for obs in &job {
                    encode_landmarks(&obs.landmarks, &mut blob);
                    let changed = insert.execute(params![
                        obs.agent as i64,
                        obs.seq as i64,
                        &blob,
                        obs.requests as i64,
                        obs.bytes as i64,
                        obs.tick.map(|t| t as i64)
                    ])?;
                    if changed == 0 {
                        // Resent: the same observation, or another one under its seq?
                        let have: Vec<u8> = stored
                            .query_row(params![obs.agent as i64, obs.seq as i64], |r| r.get(0))?;
                        if have != blob {
                            conflict = Some(SeqConflict {
                                agent: obs.agent,
                                seq: obs.seq,
                                stored: decode_landmarks(&have),
                                sent: obs.landmarks.clone(),
                            });
                            break;
                        }
                    }
                    flags.push(changed == 1);
                }
            }
            if conflict.is_some() {
                sp.rollback()?;
                fresh.extend(std::iter::repeat_n(false, n));
            } else {
                sp.commit()?;
                fresh.extend(flags);
            }
            conflicts.push(conflict);
        }
        tx.commit()?;
        Ok((fresh, conflicts))
    }

    /// Checkpoints the WAL into the main file and closes the connection.
    pub fn close(self) -> Result<(), StoreError> {
        self.conn
            .pragma_update(None, "wal_checkpoint", "TRUNCATE")?;
        self.conn.close().map_err(|(_, e)| StoreError::Sqlite(e))
    }
}

/// Every row of `observations` in commit order; `tick`: whether the
/// table has that column.
fn load(conn: &Connection, tick: bool) -> Result<Vec<StoredObservation>, StoreError> {
    let columns = if tick {
        SELECT_ROWS
    } else {
        SELECT_ROWS_NO_TICK
    };
    let mut stmt = conn.prepare(&format!("{columns} ORDER BY id"))?;
    let mut rows = stmt.query([])?;
    let mut out = Vec::new();
    while let Some(row) = rows.next()? {
        out.push(read_row(row)?.1);
    }
    Ok(out)
}

/// The columns [`read_row`] reads, in its order.
const SELECT_ROWS: &str =
    "SELECT id, agent, seq, landmarks, requests, bytes, tick FROM observations";
/// The same from a table without the `tick` column (schema 2).
const SELECT_ROWS_NO_TICK: &str =
    "SELECT id, agent, seq, landmarks, requests, bytes, NULL FROM observations";

/// One row of [`SELECT_ROWS`]: its id (the storage position) and the
/// observation, checked to be one this server would have stored.
fn read_row(row: &rusqlite::Row<'_>) -> Result<(i64, StoredObservation), StoreError> {
    let id: i64 = row.get(0)?;
    let agent: i64 = row.get(1)?;
    let seq: i64 = row.get(2)?;
    let blob: Vec<u8> = row.get(3)?;
    let requests: i64 = row.get(4)?;
    let bytes: i64 = row.get(5)?;
    let tick: Option<i64> = row.get(6)?;
    let refuse = |problem| {
        StoreError::Row(RowError {
            row: id,
            agent,
            seq,
            problem,
        })
    };
    let unsigned =
        |value: i64, what| u64::try_from(value).map_err(|_| refuse(RowProblem::Negative(what)));
    if !blob.len().is_multiple_of(4) {
        return Err(refuse(RowProblem::Length(blob.len())));
    }
    let landmarks = decode_landmarks(&blob);
    let checked = LandmarkComplex::validate_observation(&landmarks)
        .map_err(|e| refuse(RowProblem::Limits(e)))?;
    if checked != landmarks {
        return Err(refuse(RowProblem::NotCanonical));
    }
    let obs = StoredObservation {
        agent: unsigned(agent, "agent")?,
        seq: unsigned(seq, "seq")?,
        landmarks,
        tick: tick.map(|t| unsigned(t, "tick")).transpose()?,
        requests: unsigned(requests, "request count")?,
        bytes: unsigned(bytes, "byte count")?,
    };
    Ok((id, obs))
}

/// A connection that only reads, beside the writer's: WAL lets it read the
/// committed rows while the writer commits.
pub struct Reader {
    conn: Connection,
}

impl Reader {
    /// Opens the existing database at `path` for reading.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        use rusqlite::OpenFlags;
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        Ok(Self { conn })
    }

    /// At most `limit` observations stored after position `after`, in
    /// storage order, each with its position (positions grow with commit
    /// order; the first row's is 1 or more).
    pub fn page(
        &self,
        after: i64,
        limit: usize,
    ) -> Result<Vec<(i64, StoredObservation)>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(&format!("{SELECT_ROWS} WHERE id > ?1 ORDER BY id LIMIT ?2"))?;
        let limit = i64::try_from(limit).unwrap_or(i64::MAX);
        let mut rows = stmt.query(params![after, limit])?;
        let mut out = Vec::new();
        while let Some(row) = rows.next()? {
            out.push(read_row(row)?);
        }
        Ok(out)
    }
}

/// The `landmarks` column: sorted ids, little-endian u32 each.
fn encode_landmarks(landmarks: &[LandmarkId], blob: &mut Vec<u8>) {
    blob.clear();
    for id in landmarks {
        blob.extend_from_slice(&id.to_le_bytes());
    }
}

/// The ids of a `landmarks` column (its length checked by the caller).
fn decode_landmarks(blob: &[u8]) -> Vec<LandmarkId> {
    blob.chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[cfg(test)]
mod tests;
