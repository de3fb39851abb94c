//! What a robot run writes to files: the replica and team files at exit,
//! the observations log as it goes, the acknowledgements log's file.

use std::error::Error;
use std::io::Write;
use std::path::{Path, PathBuf};

use lcx_proto::LandmarkId;
use lcx_proto::agent_api::{ObservationRecord, ReplicaFile};

use super::RunError;

/// Writes a `--replica-out` file.
pub(super) fn write_replica_file(path: &Path, file: &ReplicaFile) -> Result<(), RunError> {
    write_json_file(path, file)
}

/// Writes `value` as the JSON of file `path`.
pub(super) fn write_json_file(path: &Path, value: &impl serde::Serialize) -> Result<(), RunError> {
    let written = serde_json::to_vec(value)
        .map_err(std::io::Error::from)
        .and_then(|body| std::fs::write(path, body));
    written.map_err(|source| RunError::Output {
        path: path.to_path_buf(),
        source,
    })
}

/// `path` opened for appending (created when missing).
pub(super) fn append_file(path: &Path) -> Result<std::fs::File, RunError> {
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|source| RunError::Output {
            path: path.to_path_buf(),
            source,
        })
}

/// The `--observations-log` file: one JSON line per queued observation.
///
/// Each line is one `write` of its own, made right after the observation is
/// queued and before the uplink can send it (the agent's runtime has one
/// thread, and nothing awaits in between): a log of an agent killed by
/// SIGKILL still holds everything it ever sent.
pub(super) struct ObservationsLog {
    path: PathBuf,
    w: std::fs::File,
}

impl ObservationsLog {
    pub(super) fn open(path: &Path) -> Result<Self, RunError> {
        let file = append_file(path)?;
        Ok(Self {
            path: path.to_path_buf(),
            w: file,
        })
    }

    /// Appends one [`ObservationRecord`] line; false (after a
    /// warning) when the file cannot be written, so the caller stops logging.
    pub(super) fn append(&mut self, agent: u64, seq: u64, landmarks: &[LandmarkId]) -> bool {
        let record = ObservationRecord {
            agent,
            landmarks: landmarks.to_vec(),
            seq,
        };
        let written = serde_json::to_vec(&record)
            .map_err(std::io::Error::from)
            .and_then(|mut line| {
                line.push(b'\n');
                self.w.write_all(&line)
            });
        match written {
            Ok(()) => true,
            Err(e) => {
                tracing::warn!(path = %self.path.display(), error = &e as &dyn Error, "cannot write the observations log; not logging further");
                false
            }
        }
    }

    pub(super) fn close(mut self) {
        let _ = self.w.flush();
    }
}
