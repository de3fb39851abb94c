//! A hostile LCX server on a real loopback socket: answers that are too
//! large, that never end, that point the wrong way, or that refuse forever.
//! It counts every request it gets and every byte of a large body it hands
//! to the connection, so a test can bound what the agent asked for and what
//! it read. Below it, what the tests against it share (waits, the backoff
//! check, a greedy run against the fake sim).

use std::collections::HashSet;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use tokio::sync::watch;

use super::fake_sim;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Json;
use axum::body::{Body, Bytes};
use axum::extract::{Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use lcx_agent::metrics::AgentMetrics;
use lcx_agent::policy::greedy::GreedyPolicy;
use lcx_agent::runner::{RunConfig, run};
use lcx_proto::LandmarkComplex;
use lcx_proto::agent_api::RunSummary;
use lcx_proto::complex::{Delta, Simplex};
use lcx_proto::server_api::{
    CODE_AHEAD_OF_SERVER, ComplexSnapshot, DimCounts, MAX_DELTA_SIMPLICES, ObservationAck,
    ObservationBatch,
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
    /// With `more_forever`: each page first adds this many fresh vertices
    /// to the complex, so every page carries something new.
    pub grow_per_page: u32,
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
        let (accepted, duplicates, added) =
            super::store_batch(&mut self.complex, &mut self.seen, &mut self.stored, batch);
        let (update, cut) = page_since(&self.complex, batch.since);
        ObservationAck {
            version: self.complex.version(),
            accepted,
            duplicates,
            added: DimCounts::from(added),
            update,
            more: self.more_forever || cut,
        }
    }
}

/// The changes after `since`, cut to a page as the real server cuts them;
/// whether it was cut.
fn page_since(complex: &LandmarkComplex, since: u64) -> (Delta, bool) {
    let mut update = complex.delta_since(since);
    let cut = update.simplices.len() > MAX_DELTA_SIMPLICES;
    update.simplices.truncate(MAX_DELTA_SIMPLICES);
    update.to = update.from + update.simplices.len() as u64;
    (update, cut)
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
    if s.more_forever {
        for _ in 0..s.grow_per_page {
            let fresh = 1_000_000 + s.complex.version() as u32;
            s.complex.insert_observation(&[fresh]).unwrap();
        }
    }
    let c = &s.complex;
    let (update, cut) = page_since(c, since);
    Json(ComplexSnapshot {
        version: c.version(),
        observations: c.observations(),
        counts: c.counts().into(),
        simplices: None,
        update: Some(update),
        more: s.more_forever || cut,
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

// What the tests against this server share.

/// Waits (at most `limit`, polling) until `f` holds; returns whether it did.
pub async fn wait_until(limit: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t = Instant::now();
    while t.elapsed() < limit {
        if f() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    f()
}

/// Each gap between consecutive `times` is at least the shortest wait an
/// exponential backoff (`base` doubling to `max`, jitter x [0.5, 1]) allows
/// after as many failures in a row: a lower bound, which a slow machine only
/// makes easier to meet.
pub fn assert_backs_off(what: &str, times: &[Instant], base: Duration, max: Duration) {
    for (k, pair) in times.windows(2).enumerate() {
        let floor = base.saturating_mul(1 << k.min(20)).min(max).mul_f64(0.45);
        let gap = pair[1] - pair[0];
        assert!(
            gap >= floor,
            "{what}: gap {k} was {gap:?}, the backoff allows no less than {floor:?} ({} in all)",
            times.len()
        );
    }
}

/// Changes the server's behaviour.
pub fn set(state: &HostileShared, f: impl FnOnce(&mut Hostile)) {
    f(&mut state.lock().unwrap());
}

/// A run of `decisions` against the fake sim `sim` and `server`.
pub fn quick(sim: &str, server: &str, decisions: u64) -> RunConfig {
    let mut c = RunConfig::new(sim, server);
    c.max_decisions = Some(decisions);
    c.server_timeout = Duration::from_millis(500);
    c.final_flush = Duration::from_secs(10);
    c
}

/// A lockstep greedy run of `decisions` against `server`, at most 60 s;
/// its summary, and when the sim answered its last act (the final flush
/// comes after).
pub async fn greedy_run(
    server: &str,
    state: &HostileShared,
    decisions: u64,
) -> (RunSummary, Instant) {
    let (sim, sim_state) = fake_sim(u64::MAX, 50).await;
    let (_tx, rx) = watch::channel(false);
    let metrics = Arc::new(AgentMetrics::new());
    let watcher = tokio::spawn(async move {
        let t = Instant::now();
        while sim_state.lock().unwrap().acts < decisions && t.elapsed() < Duration::from_secs(60) {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        Instant::now()
    });
    let ran = tokio::time::timeout(
        Duration::from_secs(60),
        run(
            quick(&sim, server, decisions),
            Box::new(GreedyPolicy::new(1)),
            metrics.clone(),
            rx,
        ),
    )
    .await;
    let Ok(ran) = ran else {
        let s = state.lock().unwrap();
        panic!(
            "{decisions} decisions not done in 60 s: {} made, {} requests ({} pages)",
            metrics.decisions.load(Relaxed),
            s.requests.len(),
            s.count(Route::Get(0)),
        );
    };
    (ran.unwrap(), watcher.await.unwrap())
}

/// The value of the series `name` on a Prometheus page (0 when absent).
pub fn series(page: &str, name: &str) -> u64 {
    page.lines()
        .find(|l| l.starts_with(name))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}
