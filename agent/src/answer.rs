//! Reading a server's answer with a size cap, for the uplink and the LCCA
//! planner: the body is read chunk by chunk and never past the cap, so a
//! server that answers without end costs the agent at most the cap.

use lcx_proto::server_api::MAX_DELTA_SIMPLICES;

/// Most bytes the agent reads of a successful answer (an ack, a page of
/// `GET /complex`, a plan): 4 MiB. The largest answer the protocol allows is
/// a page of [`MAX_DELTA_SIMPLICES`] triangles of ten-digit ids, about
/// 570 KB of JSON ([`LARGEST_PAGE_BYTES`]); the cap leaves seven times that.
/// A larger answer fails its exchange, and the rest of it is never read.
pub const MAX_ANSWER_BYTES: usize = 4 << 20;

/// Most bytes the agent reads of an error's body: 64 KiB. The server's
/// errors are one JSON object of a sentence and a code (the longest, a
/// `seq_conflict`, names two lists of at most 24 landmarks: under 1 KB).
/// A longer body is cut there; the status still counts.
pub const MAX_ERROR_BODY_BYTES: usize = 64 << 10;

/// The JSON size of the largest page the protocol allows: `{"from":..,"to":..,
/// "simplices":[..]}` of [`MAX_DELTA_SIMPLICES`] triangles
/// `[2147483647,2147483647,2147483647]` and their commas, the ack's other
/// fields (twenty-digit numbers) around it.
pub const LARGEST_PAGE_BYTES: usize = MAX_DELTA_SIMPLICES * 35 + 512;

const _: () = assert!(MAX_ANSWER_BYTES >= 4 * LARGEST_PAGE_BYTES);

/// Why an answer could not be read.
#[derive(Debug, thiserror::Error)]
pub enum AnswerError {
    #[error(transparent)]
    Http(#[from] reqwest::Error),
    /// The answer announced, or sent, more than the cap; what was read of it
    /// is `read` bytes (0 when its `Content-Length` said so up front).
    #[error("the answer is larger than {limit} bytes (the agent stopped reading it)")]
    TooLarge { limit: usize, read: usize },
}

impl AnswerError {
    /// Bytes read of the answer before it failed.
    pub fn bytes_read(&self) -> usize {
        match self {
            AnswerError::TooLarge { read, .. } => *read,
            AnswerError::Http(_) => 0,
        }
    }
}

/// An answer read within its cap.
#[derive(Debug)]
pub struct Answer {
    pub status: reqwest::StatusCode,
    /// The body; for an error status at most [`MAX_ERROR_BODY_BYTES`] of it.
    pub body: Vec<u8>,
}

/// Reads `resp`: a success's body whole, up to [`MAX_ANSWER_BYTES`] (past
/// that, [`AnswerError::TooLarge`]), an error's first
/// [`MAX_ERROR_BODY_BYTES`]. Dropping the rest closes the connection.
pub async fn read_answer(mut resp: reqwest::Response) -> Result<Answer, AnswerError> {
    let status = resp.status();
    if !status.is_success() {
        let mut body = Vec::new();
        while body.len() < MAX_ERROR_BODY_BYTES {
            let Some(chunk) = resp.chunk().await? else {
                break;
            };
            let room = MAX_ERROR_BODY_BYTES - body.len();
            body.extend_from_slice(&chunk[..chunk.len().min(room)]);
        }
        return Ok(Answer { status, body });
    }
    let limit = MAX_ANSWER_BYTES;
    let announced = resp.content_length().unwrap_or(0);
    if announced > limit as u64 {
        return Err(AnswerError::TooLarge { limit, read: 0 });
    }
    let mut body = Vec::with_capacity(announced as usize);
    while let Some(chunk) = resp.chunk().await? {
        let read = body.len() + chunk.len();
        if read > limit {
            return Err(AnswerError::TooLarge { limit, read });
        }
        body.extend_from_slice(&chunk);
    }
    Ok(Answer { status, body })
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcx_proto::complex::{Delta, MAX_LANDMARK_ID, Simplex};
    use lcx_proto::server_api::{DimCounts, ObservationAck};

    #[test]
    fn the_largest_page_the_protocol_allows_fits_the_cap_with_room() {
        let top = MAX_LANDMARK_ID;
        let ack = ObservationAck {
            version: u64::MAX,
            accepted: u64::MAX,
            duplicates: u64::MAX,
            added: DimCounts::from([u64::MAX; 3]),
            update: Delta {
                from: u64::MAX - MAX_DELTA_SIMPLICES as u64,
                to: u64::MAX,
                simplices: vec![Simplex::Triangle(top - 2, top - 1, top); MAX_DELTA_SIMPLICES],
            },
            more: true,
        };
        let len = serde_json::to_vec(&ack).unwrap().len();
        assert!(len <= LARGEST_PAGE_BYTES, "{len}");
        assert!(MAX_ANSWER_BYTES >= 4 * len);
    }
}
