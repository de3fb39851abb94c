//! Test doubles: a fake LCX server that loses requests and answers, a fake
//! sim, and a TCP proxy that kills connections at random.
#![allow(dead_code)]

pub mod hostile;

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::Json;
use axum::extract::{Query, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use lcx_proto::LandmarkComplex;
use lcx_proto::sensor::{Scan, ScanLandmark};
use lcx_proto::server_api::{ComplexSnapshot, DimCounts, ObservationAck, ObservationBatch};
use lcx_proto::sim_api::{ActRequest, ActResponse, Pose, RegisterRequest, RegisterResponse};
use rand::{Rng, SeedableRng};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// How the fake server misbehaves, per request.
#[derive(Clone, Copy, Debug, Default)]
pub struct Faults {
    /// Answer 503 without committing.
    pub drop_before: f64,
    /// Commit, then answer 500 (the ack is lost).
    pub lose_ack: f64,
    /// Sleep this long before answering (beyond the client's timeout) with
    /// probability `hang`, committing nothing.
    pub hang: f64,
    pub hang_for: Duration,
}

#[derive(Default)]
pub struct ServerState {
    pub complex: LandmarkComplex,
    /// (agent, seq) already counted.
    pub seen: HashSet<(u64, u64)>,
    /// Landmark sets as committed, with their (agent, seq).
    pub observations: Vec<((u64, u64), Vec<u32>)>,
    pub requests: u64,
    pub failed: u64,
    pub plan_requests: u64,
    pub faults: Faults,
    pub rng: Option<rand::rngs::StdRng>,
}

pub type Shared = Arc<Mutex<ServerState>>;

#[derive(serde::Deserialize)]
struct SinceQuery {
    since: Option<u64>,
}

async fn post_obs(State(st): State<Shared>, Json(batch): Json<ObservationBatch>) -> Response {
    enum Plan {
        Drop,
        LoseAck,
        Hang(Duration),
        Ok,
    }
    let plan = {
        let mut s = st.lock().unwrap();
        s.requests += 1;
        let f = s.faults;
        let r: f64 = s.rng.as_mut().map_or(1.0, |r| r.random());
        if r < f.drop_before {
            Plan::Drop
        } else if r < f.drop_before + f.lose_ack {
            Plan::LoseAck
        } else if r < f.drop_before + f.lose_ack + f.hang {
            Plan::Hang(f.hang_for)
        } else {
            Plan::Ok
        }
    };
    match plan {
        Plan::Drop => {
            st.lock().unwrap().failed += 1;
            return (StatusCode::SERVICE_UNAVAILABLE, "{\"error\":\"dropped\"}").into_response();
        }
        Plan::Hang(d) => {
            tokio::time::sleep(d).await;
            st.lock().unwrap().failed += 1;
            return (StatusCode::SERVICE_UNAVAILABLE, "{\"error\":\"late\"}").into_response();
        }
        _ => {}
    }
    let mut s = st.lock().unwrap();
    if batch.since > s.complex.version() {
        return (StatusCode::CONFLICT, "{\"error\":\"ahead\"}").into_response();
    }
    let s = &mut *s;
    let (accepted, duplicates, added) =
        store_batch(&mut s.complex, &mut s.seen, &mut s.observations, &batch);
    if matches!(plan, Plan::LoseAck) {
        s.failed += 1;
        return (
            StatusCode::INTERNAL_SERVER_ERROR,
            "{\"error\":\"ack lost\"}",
        )
            .into_response();
    }
    let update = s.complex.delta_since(batch.since);
    Json(ObservationAck {
        version: s.complex.version(),
        accepted,
        duplicates,
        added: DimCounts::from(added),
        update,
        more: false,
    })
    .into_response()
}

async fn get_complex(State(st): State<Shared>, Query(q): Query<SinceQuery>) -> Response {
    let s = st.lock().unwrap();
    let c = &s.complex;
    let since = q.since.unwrap_or(0);
    if since > c.version() {
        return (StatusCode::CONFLICT, "{\"error\":\"ahead\"}").into_response();
    }
    Json(ComplexSnapshot {
        version: c.version(),
        observations: c.observations(),
        counts: c.counts().into(),
        simplices: None,
        update: Some(c.delta_since(since)),
        more: false,
    })
    .into_response()
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanReq {
    agent: u64,
    visible: Vec<u32>,
}

/// A stand-in LCCA planner: a 12-hop route through made-up landmarks ending
/// with what the robot sees (so the farthest route landmark in sight exists).
async fn plan(State(st): State<Shared>, Json(r): Json<PlanReq>) -> Response {
    let _ = r.agent;
    st.lock().unwrap().plan_requests += 1;
    let mut route: Vec<u32> = (100_000..100_011).collect();
    route.extend(r.visible.iter().copied());
    let goal = route.last().copied();
    Json(serde_json::json!({"goal": goal, "route": route, "cell_size": route.len()}))
        .into_response()
}

/// Starts the fake server on 127.0.0.1:0 (or on `listener`); returns its URL and state.
pub async fn fake_server(faults: Faults, seed: u64) -> (String, Shared) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    fake_server_on(listener, faults, seed).await
}

pub async fn fake_server_on(
    listener: tokio::net::TcpListener,
    faults: Faults,
    seed: u64,
) -> (String, Shared) {
    let state: Shared = Arc::new(Mutex::new(ServerState {
        faults,
        rng: Some(rand::rngs::StdRng::seed_from_u64(seed)),
        ..Default::default()
    }));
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

/// A fake sim: landmarks 0..n on a line; the agent "moves" one landmark per
/// tick, seeing a window of 4 consecutive landmarks (3 in sight), and the
/// world is done after `ticks` decisions.
#[derive(Default)]
pub struct SimState {
    pub tick: u64,
    pub ticks: u64,
    pub agents: u32,
    pub acts: u64,
    pub landmarks: u32,
    /// Answer 503 to every act after this many.
    pub fail_after: Option<u64>,
}

pub type SimShared = Arc<Mutex<SimState>>;

fn scan_at(tick: u64, n: u32) -> Scan {
    let base = (tick as u32) % n.max(1);
    let landmarks = (0..4)
        .map(|k| ScanLandmark {
            id: (base + k) % n,
            x: 2.0 + 3.0 * k as f32,
            y: 1.0 - k as f32,
            in_sight: k != 3,
        })
        .collect();
    Scan {
        landmarks,
        agents: vec![],
        agent_headings: vec![],
        obstacles: vec![],
    }
}

async fn sim_register(
    State(st): State<SimShared>,
    Json(_r): Json<RegisterRequest>,
) -> Json<RegisterResponse> {
    let mut s = st.lock().unwrap();
    s.agents += 1;
    Json(RegisterResponse {
        agent: s.agents,
        start: Pose {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        },
        scan: scan_at(s.tick, s.landmarks),
        tick: s.tick,
        decision_steps: 5,
        dt: 0.02,
        clock: "lockstep".into(),
        drive: Default::default(),
        encoder: Default::default(),
        radio: None,
    })
}

async fn sim_act(State(st): State<SimShared>, Json(r): Json<ActRequest>) -> Response {
    let mut s = st.lock().unwrap();
    if r.action.iter().any(|v| !(-1.0..=1.0).contains(v)) {
        return (
            StatusCode::BAD_REQUEST,
            "{\"error\":\"action out of range\"}",
        )
            .into_response();
    }
    if s.fail_after.is_some_and(|n| s.acts >= n) {
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            "{\"error\":\"sim is gone\"}",
        )
            .into_response();
    }
    s.acts += 1;
    s.tick += 1;
    Json(ActResponse {
        tick: s.tick,
        scan: scan_at(s.tick, s.landmarks),
        collisions: vec![],
        done: s.tick >= s.ticks,
        radio: None,
    })
    .into_response()
}

pub async fn fake_sim(ticks: u64, landmarks: u32) -> (String, SimShared) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let state: SimShared = Arc::new(Mutex::new(SimState {
        ticks,
        landmarks,
        ..Default::default()
    }));
    let app = axum::Router::new()
        .route("/v1/register", post(sim_register))
        .route("/v1/act", post(sim_act))
        .with_state(state.clone());
    let url = format!("http://{}", listener.local_addr().unwrap());
    tokio::spawn(async move {
        axum::serve(listener, app).await.unwrap();
    });
    (url, state)
}

/// The repository's models folder.
pub fn models_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("models")
}

/// A TCP proxy that kills connections at random (see [`proxy`]).
pub struct Proxy {
    pub url: String,
    /// Connections killed so far.
    pub killed: Arc<AtomicU64>,
    /// Where new connections go (`host:port`).
    pub upstream: Arc<std::sync::Mutex<String>>,
    /// Kill at random only while this is on.
    pub lossy: Arc<AtomicBool>,
}

/// The seed of the proxy's kills: `LCX_FUZZ_SEED` (a decimal u64) or a
/// fresh one, printed either way (a failing test shows it). The draws
/// replay with the seed; which chunk meets which draw still depends on
/// timing.
fn proxy_seed() -> u64 {
    let seed = match std::env::var("LCX_FUZZ_SEED") {
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("LCX_FUZZ_SEED={v:?} is not a decimal u64")),
        Err(_) => rand::random(),
    };
    println!("lossy proxy: LCX_FUZZ_SEED={seed}");
    seed
}

/// Forwards to `upstream`; each chunk in either direction kills the
/// connection with probability `p` while `lossy` is on, drawn from one
/// seeded generator ([`proxy_seed`]).
pub async fn proxy(upstream: String, p: f64) -> Proxy {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let killed = Arc::new(AtomicU64::new(0));
    let up = Arc::new(std::sync::Mutex::new(upstream));
    let lossy = Arc::new(AtomicBool::new(true));
    let draws = Arc::new(Mutex::new(rand::rngs::StdRng::seed_from_u64(proxy_seed())));
    let (k, u, l) = (killed.clone(), up.clone(), lossy.clone());
    tokio::spawn(async move {
        loop {
            let Ok((client, _)) = listener.accept().await else {
                return;
            };
            let target = u.lock().unwrap().clone();
            let (k, l, d) = (k.clone(), l.clone(), draws.clone());
            tokio::spawn(async move {
                let Ok(server) = TcpStream::connect(&target).await else {
                    return;
                };
                let (cr, cw) = client.into_split();
                let (sr, sw) = server.into_split();
                let kill = Kill {
                    p,
                    killed: k,
                    lossy: l,
                    draws: d,
                };
                let up = tokio::spawn(pump(cr, sw, kill.clone()));
                pump(sr, cw, kill).await;
                up.abort();
            });
        }
    });
    Proxy {
        url,
        killed,
        upstream: up,
        lossy,
    }
}

/// How a connection of the proxy is killed: with probability `p` per
/// chunk while `lossy` is on, drawn from `draws`.
#[derive(Clone)]
struct Kill {
    p: f64,
    killed: Arc<AtomicU64>,
    lossy: Arc<AtomicBool>,
    draws: Arc<Mutex<rand::rngs::StdRng>>,
}

/// Copies `from` to `to` chunk by chunk until either side closes, or until a
/// chunk draws the kill: then both halves are dropped without forwarding it.
async fn pump(
    mut from: tokio::net::tcp::OwnedReadHalf,
    mut to: tokio::net::tcp::OwnedWriteHalf,
    kill: Kill,
) {
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = match from.read(&mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        if kill.lossy.load(Relaxed) && kill.draws.lock().unwrap().random_bool(kill.p) {
            kill.killed.fetch_add(1, Relaxed);
            return;
        }
        if to.write_all(&buf[..n]).await.is_err() {
            return;
        }
    }
}

/// The real `lcx-server` (library) on port 0 over the database `db`: its
/// address (`host:port`), the sender that stops it, and its task.
pub async fn start_server(
    db: std::path::PathBuf,
) -> (
    String,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<()>,
) {
    start_server_with_tokens(db, None).await
}

/// [`start_server`] checking `tokens` on writes.
pub async fn start_server_with_tokens(
    db: std::path::PathBuf,
    tokens: Option<lcx_common::tokens::Tokens>,
) -> (
    String,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<()>,
) {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let h = tokio::spawn(async move {
        lcx_server::run(
            listener,
            lcx_server::Config {
                db_path: db,
                tokens,
                ..Default::default()
            },
            async move {
                let _ = rx.await;
            },
        )
        .await
        .unwrap();
    });
    (addr, tx, h)
}

/// Stores `batch` as the real server does: each (agent, seq) once, its
/// landmarks sorted and without repeats, into `complex` and `stored`.
/// Returns (accepted, duplicates, simplices added per dimension).
pub fn store_batch(
    complex: &mut LandmarkComplex,
    seen: &mut HashSet<(u64, u64)>,
    stored: &mut Vec<((u64, u64), Vec<u32>)>,
    batch: &ObservationBatch,
) -> (u64, u64, [u64; 3]) {
    let mut added = [0u64; 3];
    let (mut accepted, mut duplicates) = (0, 0);
    for o in &batch.observations {
        if seen.insert((batch.agent, o.seq)) {
            let a = complex.insert_observation(&o.landmarks).unwrap();
            for (sum, n) in added.iter_mut().zip(a.new) {
                *sum += n;
            }
            let mut ids = o.landmarks.clone();
            ids.sort_unstable();
            ids.dedup();
            stored.push(((batch.agent, o.seq), ids));
            accepted += 1;
        } else {
            duplicates += 1;
        }
    }
    (accepted, duplicates, added)
}
