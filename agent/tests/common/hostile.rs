//! A hostile LCX server on a real loopback socket: answers that are too
//! large, that never end, that point the wrong way, or that refuse forever.
//! It counts every request it gets and every byte of a large body it hands
//! to the connection, so a test can bound what the agent asked for and what
//! it read.

use std::collections::HashSet;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use axum::Json;
use axum::body::{Body, Bytes};
use axum::extract::{Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use lcx_proto::LandmarkComplex;
use lcx_proto::complex::{Delta, Simplex};
use lcx_proto::server_api::{
    CODE_AHEAD_OF_SERVER, ComplexSnapshot, DimCounts, ObservationAck, ObservationBatch,
};

/// The size of a large answer: 400 MB, the probe's.
pub const HUGE: u64 = 400_000_000;

/// One chunk of a large answer.
const CHUNK: usize = 64 << 10;

/// A body of [`HUGE`] bytes, sent chunk by chunk as the client reads it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Huge {
    pub status: u16,
    /// Send its `Content-Length` (else chunked, the size unknown up front).
    pub announced: bool,
}

/// A [`Huge`] body with `status`, its length `announced` or not.
pub const fn huge(status: u16, announced: bool) -> Huge {
    Huge { status, announced }
}

/// How an answer to `POST /v1/observations` is spoiled (after an honest commit).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Spoil {
    /// The ack's version is behind the request's `since`.
    VersionBehind,
    /// The update starts one version after the request's `since`.
    WrongFrom,
    /// The update carries an edge whose vertices it never sent.
    MissingFace,
    /// `accepted + duplicates` is not the number of observations sent.
    CountsDoNotAdd,
}

/// What `POST /v1/observations` answers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PostMode {
    /// Commit and acknowledge.
    #[default]
    Honest,
    /// A large body, nothing committed.
    Huge(Huge),
    /// 409 `ahead_of_server`, whatever the request says.
    AheadForever,
    /// Commit honestly, then answer a spoiled ack.
    Spoiled(Spoil),
}

/// What `GET /complex?since=V` answers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GetMode {
    /// The changes after `since`, or 409 `ahead_of_server`.
    #[default]
    Honest,
    /// A large body.
    Huge(Huge),
}

/// What `POST /v1/lcca/plan` answers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PlanMode {
    /// A short route through what the robot sees.
    #[default]
    Honest,
    /// A large body.
    Huge(Huge),
}

/// Which route a request took.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    Post,
    /// `GET /complex?since=V`, with `V`.
    Get(u64),
    Plan,
}

#[derive(Default)]
pub struct Hostile {
    pub post: PostMode,
    pub get: GetMode,
    pub plan: PlanMode,
    /// Every answer (ack or page) says `more: true`.
    pub more_forever: bool,
    /// With `more_forever`: each page first adds a fresh vertex to the
    /// complex, so every page carries something new.
    pub grow_per_page: bool,
    pub complex: LandmarkComplex,
    /// (agent, seq) committed.
    pub seen: HashSet<(u64, u64)>,
    /// Committed observations, in order.
    pub stored: Vec<((u64, u64), Vec<u32>)>,
    /// Every request, in order, with when it arrived.
    pub requests: Vec<(Route, Instant)>,
    /// Bytes of each large body handed to its connection so far (sending
    /// stops when the client hangs up).
    pub produced: Vec<Arc<AtomicU64>>,
}

impl Hostile {
    /// Requests that took `route` (for `Get`, any `since`).
    pub fn count(&self, route: Route) -> usize {
        self.requests
            .iter()
            .filter(|(r, _)| match (r, route) {
                (Route::Get(_), Route::Get(_)) => true,
                _ => *r == route,
            })
            .count()
    }

    /// When each request of `route` (exactly) arrived.
    pub fn times(&self, route: Route) -> Vec<Instant> {
        self.requests
            .iter()
            .filter(|(r, _)| *r == route)
            .map(|(_, t)| *t)
            .collect()
    }

    /// When each `GET /complex?since=0` (a resync) arrived.
    pub fn resyncs(&self) -> Vec<Instant> {
        self.times(Route::Get(0))
    }

    /// The most bytes any one large body handed to its connection.
    pub fn most_produced(&self) -> u64 {
        self.produced
            .iter()
            .map(|p| p.load(Relaxed))
            .max()
            .unwrap_or(0)
    }

    fn huge(&mut self, h: Huge) -> Response {
        let produced = Arc::new(AtomicU64::new(0));
        self.produced.push(produced.clone());
        let chunks = HUGE.div_ceil(CHUNK as u64);
        let stream = futures_util::stream::unfold(0u64, move |i| {
            let produced = produced.clone();
            async move {
                if i == chunks {
                    return None;
                }
                let len = (HUGE - i * CHUNK as u64).min(CHUNK as u64) as usize;
                produced.fetch_add(len as u64, Relaxed);
                Some((Ok::<_, std::io::Error>(Bytes::from(vec![b' '; len])), i + 1))
            }
        });
        let mut resp = Response::new(Body::from_stream(stream));
        *resp.status_mut() = StatusCode::from_u16(h.status).unwrap();
        resp.headers_mut().insert(
            header::CONTENT_TYPE,
            header::HeaderValue::from_static("application/json"),
        );
        if h.announced {
            resp.headers_mut()
                .insert(header::CONTENT_LENGTH, header::HeaderValue::from(HUGE));
        }
        resp
    }

    /// Commits the batch; returns the ack an honest server would send.
    fn commit(&mut self, batch: &ObservationBatch) -> ObservationAck {
        let mut added = [0u64; 3];
        let (mut accepted, mut duplicates) = (0, 0);
        for o in &batch.observations {
            if self.seen.insert((batch.agent, o.seq)) {
                let a = self.complex.insert_observation(&o.landmarks).unwrap();
                for (sum, n) in added.iter_mut().zip(a.new) {
                    *sum += n;
                }
                let mut ids = o.landmarks.clone();
                ids.sort_unstable();
                ids.dedup();
                self.stored.push(((batch.agent, o.seq), ids));
                accepted += 1;
            } else {
                duplicates += 1;
            }
        }
        ObservationAck {
            version: self.complex.version(),
            accepted,
            duplicates,
            added: DimCounts::from(added),
            update: self.complex.delta_since(batch.since),
            more: self.more_forever,
        }
    }
}

pub type HostileShared = Arc<Mutex<Hostile>>;

fn ahead() -> Response {
    let body =
        serde_json::json!({"error": "since is ahead of the server", "code": CODE_AHEAD_OF_SERVER});
    (StatusCode::CONFLICT, Json(body)).into_response()
}

async fn post_obs(
    State(st): State<HostileShared>,
    Json(batch): Json<ObservationBatch>,
) -> Response {
    let mut s = st.lock().unwrap();
    s.requests.push((Route::Post, Instant::now()));
    match s.post {
        PostMode::Huge(h) => return s.huge(h),
        PostMode::AheadForever => return ahead(),
        _ => {}
    }
    if batch.since > s.complex.version() {
        return ahead();
    }
    let mut ack = s.commit(&batch);
    match s.post {
        PostMode::Spoiled(Spoil::VersionBehind) => ack.version = batch.since.saturating_sub(1),
        PostMode::Spoiled(Spoil::WrongFrom) => ack.update.from += 1,
        PostMode::Spoiled(Spoil::MissingFace) => {
            ack.update = Delta {
                from: batch.since,
                to: batch.since + 1,
                simplices: vec![Simplex::Edge(900_001, 900_002)],
            };
        }
        PostMode::Spoiled(Spoil::CountsDoNotAdd) => {
            ack.accepted = 0;
            ack.duplicates = 0;
        }
        _ => {}
    }
    Json(ack).into_response()
}

#[derive(serde::Deserialize)]
struct SinceQuery {
    since: Option<u64>,
}

async fn get_complex(State(st): State<HostileShared>, Query(q): Query<SinceQuery>) -> Response {
    let mut s = st.lock().unwrap();
    let since = q.since.unwrap_or(0);
    s.requests.push((Route::Get(since), Instant::now()));
    if let GetMode::Huge(h) = s.get {
        return s.huge(h);
    }
    if since > s.complex.version() {
        return ahead();
    }
    if s.more_forever && s.grow_per_page {
        let fresh = 1_000_000 + s.complex.version() as u32;
        s.complex.insert_observation(&[fresh]).unwrap();
    }
    let c = &s.complex;
    Json(ComplexSnapshot {
        version: c.version(),
        observations: c.observations(),
        counts: c.counts().into(),
        simplices: None,
        update: Some(c.delta_since(since)),
        more: s.more_forever,
    })
    .into_response()
}

#[derive(serde::Deserialize)]
struct PlanReq {
    visible: Vec<u32>,
}

async fn plan(State(st): State<HostileShared>, Json(r): Json<PlanReq>) -> Response {
    let mut s = st.lock().unwrap();
    s.requests.push((Route::Plan, Instant::now()));
    if let PlanMode::Huge(h) = s.plan {
        return s.huge(h);
    }
    let mut route: Vec<u32> = (100_000..100_011).collect();
    route.extend(r.visible.iter().copied());
    let goal = route.last().copied();
    Json(serde_json::json!({"goal": goal, "route": route, "cell_size": route.len()}))
        .into_response()
}

/// Starts the hostile server on 127.0.0.1:0 with `state`; returns its URL.
pub async fn hostile_server(state: Hostile) -> (String, HostileShared) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let state: HostileShared = Arc::new(Mutex::new(state));
    let app = axum::Router::new()
        .route("/v1/observations", post(post_obs))
        .route("/complex", get(get_complex))
        .route("/v1/lcca/plan", post(plan))
        .with_state(state.clone());
    let url = format!("http://{}", listener.local_addr().unwrap());
    tokio::spawn(async move {
        axum::serve(listener, app).await.unwrap();
    });
    (url, state)
}
