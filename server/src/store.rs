//! The durable store: every accepted observation as one row of an embedded
//! SQLite database (WAL mode, `synchronous = FULL`), in commit order.
//!
//! The complex is not stored; it is a pure function of the observations in
//! commit order, so the server rebuilds the identical complex (same simplices,
//! same change log, same versions) by replaying them on start.

use std::path::Path;

use lcx_proto::LandmarkId;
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
    #[error("row {row} holds a corrupt landmark list ({len} bytes)")]
    Corrupt { row: i64, len: usize },
    #[error(
        "the database has schema {found}, newer than this server's {SCHEMA_VERSION}: use a newer lcx-server"
    )]
    NewerSchema { found: String },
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

/// The SQLite connection; owned by the writer thread.
pub struct Store {
    conn: Connection,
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

impl Store {
    /// Opens (creating if needed) the database at `path`.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|source| StoreError::Folder {
                path: parent.display().to_string(),
                source,
            })?;
        }
        let conn = Connection::open(path)?;
        // WAL: readers never block the writer; FULL: a commit is on disk
        // (fsync) before it returns, so an acknowledgement survives power loss.
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.execute_batch(SCHEMA)?;
        let version: Option<String> = conn
            .query_row("SELECT value FROM meta WHERE key = 'schema'", [], |r| {
                r.get(0)
            })
            .optional()?;
        // an unreadable version counts as newer than any
        let known = version
            .as_deref()
            .map(|v| v.parse::<u32>().unwrap_or(u32::MAX));
        if let Some(found) = &version
            && known > Some(SCHEMA_VERSION)
        {
            return Err(StoreError::NewerSchema {
                found: found.clone(),
            });
        }
        let has_tick: bool = conn.query_row(
            "SELECT COUNT(*) > 0 FROM pragma_table_info('observations') WHERE name = 'tick'",
            [],
            |r| r.get(0),
        )?;
        if !has_tick {
            conn.execute("ALTER TABLE observations ADD COLUMN tick INTEGER", [])?;
        }
        if known != Some(SCHEMA_VERSION) {
            conn.execute(
                "INSERT OR REPLACE INTO meta (key, value) VALUES ('schema', ?1)",
                [SCHEMA_VERSION.to_string()],
            )?;
        }
        Ok(Self { conn })
    }

    /// Every stored observation in commit order.
    pub fn load_all(&self) -> Result<Vec<StoredObservation>, StoreError> {
        let mut stmt = self.conn.prepare(&format!("{SELECT_ROWS} ORDER BY id"))?;
        let mut rows = stmt.query([])?;
        let mut out = Vec::new();
        while let Some(row) = rows.next()? {
            out.push(read_row(row)?.1);
        }
        Ok(out)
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

/// The columns [`read_row`] reads, in its order.
const SELECT_ROWS: &str =
    "SELECT id, agent, seq, landmarks, requests, bytes, tick FROM observations";

/// One row of [`SELECT_ROWS`]: its id (the storage position) and the observation.
fn read_row(row: &rusqlite::Row<'_>) -> Result<(i64, StoredObservation), StoreError> {
    let id: i64 = row.get(0)?;
    let agent: i64 = row.get(1)?;
    let seq: i64 = row.get(2)?;
    let blob: Vec<u8> = row.get(3)?;
    let requests: i64 = row.get(4)?;
    let bytes: i64 = row.get(5)?;
    let tick: Option<i64> = row.get(6)?;
    if !blob.len().is_multiple_of(4) {
        return Err(StoreError::Corrupt {
            row: id,
            len: blob.len(),
        });
    }
    let obs = StoredObservation {
        agent: agent as u64,
        seq: seq as u64,
        landmarks: decode_landmarks(&blob),
        tick: tick.map(|t| t as u64),
        requests: requests as u64,
        bytes: bytes as u64,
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
mod tests {
    use super::*;

    #[test]
    fn observations_survive_reopening_in_commit_order_and_resends_are_ignored() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nested/lcx.db");
        let a = StoredObservation {
            agent: 1,
            seq: 0,
            landmarks: vec![3, 9],
            tick: Some(7),
            requests: 1,
            bytes: 80,
        };
        let b = StoredObservation {
            agent: 2,
            seq: 0,
            landmarks: vec![],
            tick: None,
            requests: 2,
            bytes: 150,
        };
        {
            let mut store = Store::open(&path).unwrap();
            assert_eq!(
                store.insert_group(&[a.clone(), b.clone()], &[2]).unwrap(),
                (vec![true, true], vec![None])
            );
            assert_eq!(
                store.insert_group(std::slice::from_ref(&a), &[1]).unwrap(),
                (vec![false], vec![None])
            );
            // The same (agent, seq) with other landmarks: that job stores
            // nothing, the next job of the group is stored.
            let other = StoredObservation {
                landmarks: vec![9],
                ..a.clone()
            };
            let c = StoredObservation {
                agent: 3,
                ..b.clone()
            };
            let d = StoredObservation {
                agent: 4,
                ..b.clone()
            };
            let (fresh, conflicts) = store
                .insert_group(&[c.clone(), other, d.clone()], &[2, 1])
                .unwrap();
            assert_eq!(fresh, vec![false, false, true]);
            assert_eq!(
                conflicts[0]
                    .as_ref()
                    .map(|c| (c.seq, c.stored.clone(), c.sent.clone())),
                Some((a.seq, a.landmarks.clone(), vec![9]))
            );
            assert_eq!(conflicts[1], None);
            store.close().unwrap();
        }
        let store = Store::open(&path).unwrap();
        let stored = store.load_all().unwrap();
        assert_eq!(stored[..2], [a, b]);
        assert_eq!(
            stored.len(),
            3,
            "the conflicting job's other row was rolled back"
        );
    }

    #[test]
    fn a_reader_pages_the_committed_rows_while_the_writer_holds_the_database() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lcx.db");
        let mut store = Store::open(&path).unwrap();
        let rows: Vec<StoredObservation> = (0..5)
            .map(|seq| StoredObservation {
                agent: seq % 2,
                seq,
                landmarks: vec![seq as u32, 40],
                tick: Some(seq * 3),
                requests: 1,
                bytes: 10,
            })
            .collect();
        store.insert_group(&rows[..3], &[3]).unwrap();
        let reader = Reader::open(&path).unwrap();
        let first = reader.page(0, 2).unwrap();
        assert_eq!(
            first.iter().map(|(_, o)| o.clone()).collect::<Vec<_>>(),
            rows[..2]
        );
        // committed after the reader opened: the next page sees it
        store.insert_group(&rows[3..], &[2]).unwrap();
        let rest = reader.page(first[1].0, 10).unwrap();
        assert_eq!(
            rest.iter().map(|(_, o)| o.clone()).collect::<Vec<_>>(),
            rows[2..]
        );
        assert!(first[0].0 < first[1].0 && first[1].0 < rest[0].0);
        assert!(reader.page(rest[2].0, 10).unwrap().is_empty());
        store.close().unwrap();
        assert!(Reader::open(&dir.path().join("missing.db")).is_err());
    }

    #[test]
    fn a_version_2_database_gains_the_tick_column_and_keeps_its_rows() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.db");
        {
            let conn = Connection::open(&path).unwrap();
            conn.execute_batch(
                "CREATE TABLE observations (id INTEGER PRIMARY KEY, agent INTEGER NOT NULL, \
                 seq INTEGER NOT NULL, landmarks BLOB NOT NULL, requests INTEGER NOT NULL, \
                 bytes INTEGER NOT NULL, UNIQUE (agent, seq));
                 CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
                 INSERT INTO meta VALUES ('schema', '2');
                 INSERT INTO observations (agent, seq, landmarks, requests, bytes)
                 VALUES (1, 0, X'0300000009000000', 1, 80);",
            )
            .unwrap();
        }
        let mut store = Store::open(&path).unwrap();
        let new = StoredObservation {
            agent: 1,
            seq: 1,
            landmarks: vec![4],
            tick: Some(12),
            requests: 2,
            bytes: 160,
        };
        store
            .insert_group(std::slice::from_ref(&new), &[1])
            .unwrap();
        store.close().unwrap();
        let store = Store::open(&path).unwrap();
        let rows = store.load_all().unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(
            (rows[0].landmarks.clone(), rows[0].tick),
            (vec![3, 9], None)
        );
        assert_eq!(rows[1], new);
    }

    #[test]
    fn a_database_from_a_newer_server_is_refused_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("new.db");
        Store::open(&path).unwrap().close().unwrap();
        Connection::open(&path)
            .unwrap()
            .execute("UPDATE meta SET value = '9' WHERE key = 'schema'", [])
            .unwrap();
        let err = Store::open(&path).err().expect("refused");
        assert!(err.to_string().contains("schema 9"), "{err}");
    }
}
