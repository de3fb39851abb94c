//! Sim server: HTTP surface (in-process `oneshot`) and lockstep behaviour
//! over a real port-0 socket.

use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use lcx_proto::sim_api::{
    ActRequest, ActResponse, ErrorBody, Health, RegisterRequest, RegisterResponse, WakeOn,
    WorldState,
};
use lcx_sim::server::{Clock, ServerConfig, SimServer, app};
use lcx_sim::{MapFile, ObstacleSpec, ScenarioConfig, WorldConfig};
use tower::ServiceExt;

fn map() -> MapFile {
    MapFile::generate(&ScenarioConfig {
        seed: 9,
        obstacles: ObstacleSpec::Count(10),
        destroy: 0.2,
        ..Default::default()
    })
    .unwrap()
}

/// The server's defaults in the bounded world (the bounded drive, the `lcx`
/// layout): what these tests' poses, contacts and scans are written for.
fn bounded() -> ServerConfig {
    ServerConfig {
        world: WorldConfig::bounded(),
        ..Default::default()
    }
}

fn server(clock: Clock, timeout_ms: u64) -> SimServer {
    SimServer::new(
        map(),
        ServerConfig {
            clock,
            timeout: Duration::from_millis(timeout_ms),
            max_agents: 4,
            ..bounded()
        },
    )
}

async fn call(
    app: axum::Router,
    method: &str,
    uri: &str,
    body: &str,
) -> (StatusCode, serde_json::Value) {
    let req = Request::builder()
        .method(method)
        .uri(uri)
        .header("content-type", "application/json")
        .body(Body::from(body.to_string()))
        .unwrap();
    let res = app.oneshot(req).await.unwrap();
    let status = res.status();
    let bytes = res.into_body().collect().await.unwrap().to_bytes();
    let v = serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null);
    (status, v)
}

#[tokio::test]
async fn register_world_health_and_errors() {
    let s = server(Clock::Lockstep, 2000);
    let (st, v) = call(app(s.clone()), "POST", "/v1/register", r#"{"name":"r0"}"#).await;
    assert_eq!(st, StatusCode::OK);
    let reg: RegisterResponse = serde_json::from_value(v).unwrap();
    assert_eq!(reg.agent, 0);
    assert_eq!(reg.tick, 0);
    assert_eq!(reg.decision_steps, 5);
    assert!(!reg.scan.landmarks.is_empty());
    // the scan is body-frame: no field carries a global pose
    let raw = serde_json::to_value(&reg.scan).unwrap();
    assert!(raw.get("pose").is_none() && raw.get("x").is_none());
    let m = map();
    assert_eq!((reg.start.x, reg.start.y), (m.starts[0].x, m.starts[0].y));

    let (st, v) = call(app(s.clone()), "GET", "/world", "").await;
    assert_eq!(st, StatusCode::OK);
    let w: WorldState = serde_json::from_value(v).unwrap();
    assert_eq!(w.agents.len(), 1);
    assert_eq!(w.landmarks.len(), m.landmarks.len());
    assert_eq!(w.obstacles.len(), 10);
    assert!(w.landmarks.iter().any(|l| l.destroyed));

    let (st, v) = call(app(s.clone()), "GET", "/healthz", "").await;
    assert_eq!(st, StatusCode::OK);
    let h: Health = serde_json::from_value(v).unwrap();
    assert_eq!((h.status.as_str(), h.agents), ("ok", 1));

    for (uri, body, want) in [
        ("/v1/register", "{not json", StatusCode::BAD_REQUEST),
        (
            "/v1/register",
            r#"{"nme":"x"}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (
            "/v1/act",
            r#"{"agent":0,"action":[0,0]}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (
            "/v1/act",
            r#"{"agent":0,"action":[0,0,0],"extra":1}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (
            "/v1/act",
            r#"{"agent":7,"action":[0,0,0]}"#,
            StatusCode::NOT_FOUND,
        ),
        (
            "/v1/act",
            r#"{"agent":-1,"action":[0,0,0]}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        ("/nope", "", StatusCode::NOT_FOUND),
    ] {
        let (st, v) = call(app(s.clone()), "POST", uri, body).await;
        assert_eq!(st, want, "{uri} {body}: {v}");
        let e: ErrorBody = serde_json::from_value(v).unwrap();
        assert!(!e.error.is_empty());
    }
    // full world: 409
    for _ in 0..3 {
        assert_eq!(
            call(app(s.clone()), "POST", "/v1/register", "{}").await.0,
            StatusCode::OK
        );
    }
    let (st, _) = call(app(s.clone()), "POST", "/v1/register", "{}").await;
    assert_eq!(st, StatusCode::CONFLICT);
}

async fn spawn(
    s: SimServer,
) -> (
    String,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<std::io::Result<()>>,
) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let h = tokio::spawn(lcx_sim::server::run(listener, s, async move {
        let _ = rx.await;
    }));
    (format!("http://{addr}"), tx, h)
}

async fn post<T: serde::de::DeserializeOwned>(
    c: &reqwest::Client,
    url: String,
    body: &impl serde::Serialize,
) -> T {
    let r = c.post(url).json(body).send().await.unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    r.json().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn lockstep_advances_when_all_act_and_times_out_dead_agents() {
    let s = server(Clock::Lockstep, 300);
    let (base, stop, handle) = spawn(s.clone()).await;
    let c = reqwest::Client::new();
    let a: RegisterResponse = post(
        &c,
        format!("{base}/v1/register"),
        &RegisterRequest {
            name: Some("a".into()),
            ..Default::default()
        },
    )
    .await;
    let b: RegisterResponse = post(
        &c,
        format!("{base}/v1/register"),
        &RegisterRequest::default(),
    )
    .await;
    assert_eq!((a.agent, b.agent), (0, 1));
    // both act: each round advances exactly one tick
    for round in 1..=5u64 {
        let (qa, qb) = (
            ActRequest::new(0, [1.0, 0.0, 0.0]),
            ActRequest::new(1, [1.0, 0.0, 5.0]),
        );
        let fa = post::<ActResponse>(&c, format!("{base}/v1/act"), &qa);
        let fb = post::<ActResponse>(&c, format!("{base}/v1/act"), &qb);
        let (ra, rb) = tokio::join!(fa, fb);
        assert_eq!((ra.tick, rb.tick), (round, round));
        assert!(!ra.done);
    }
    assert_eq!(s.world_state().step, 25);
    // agent 1 goes silent: agent 0 is answered after about the timeout, and
    // agent 1 is stopped
    let t = Instant::now();
    let r: ActResponse = post(
        &c,
        format!("{base}/v1/act"),
        &ActRequest::new(0, [0.0, 0.0, 0.0]),
    )
    .await;
    let waited = t.elapsed();
    assert_eq!(r.tick, 6);
    // not before the 300 ms timeout; the upper bound only catches a hang
    assert!(
        waited >= Duration::from_millis(200) && waited < Duration::from_secs(30),
        "{waited:?}"
    );
    let w = s.world_state();
    assert!(!w.agents[1].live);
    assert_eq!(w.agents[1].action, [0.0; 3]);
    // once stopped, agent 0 alone drives the clock at full speed: 20 ticks
    // in less time than 20 timeouts of a world still waiting for agent 1
    let t = Instant::now();
    for k in 7..=26u64 {
        let r: ActResponse = post(
            &c,
            format!("{base}/v1/act"),
            &ActRequest::new(0, [0.5, 0.0, 0.0]),
        )
        .await;
        assert_eq!(r.tick, k);
    }
    assert!(
        t.elapsed() < 20 * Duration::from_millis(300),
        "{:?}",
        t.elapsed()
    );
    // agent 1 comes back: live again, the world waits for it again
    // (agent 1 acts first: agent 0 is live and owes an action, so the world waits)
    let c1 = c.clone();
    let b1 = base.clone();
    let fb = tokio::spawn(async move {
        post::<ActResponse>(&c1, format!("{b1}/v1/act"), &ActRequest::new(1, [0.0; 3])).await
    });
    wait_for(|| s.world_state().agents[1].live).await;
    assert_eq!(s.tick(), 26);
    let ra: ActResponse = post(&c, format!("{base}/v1/act"), &ActRequest::new(0, [0.0; 3])).await;
    let rb = fb.await.unwrap();
    assert_eq!((ra.tick, rb.tick), (27, 27));
    assert!(s.world_state().agents[1].live);
    let _ = stop.send(());
    handle.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn collisions_are_reported_to_the_agent() {
    let s = server(Clock::Lockstep, 2000);
    let (base, stop, handle) = spawn(s.clone()).await;
    let c = reqwest::Client::new();
    let _a: RegisterResponse = post(
        &c,
        format!("{base}/v1/register"),
        &RegisterRequest::default(),
    )
    .await;
    // start pose is 5 m from both walls facing the centre: back into the corner
    let mut events = Vec::new();
    for _ in 0..40 {
        let r: ActResponse = post(
            &c,
            format!("{base}/v1/act"),
            &ActRequest::new(0, [-1.0, 0.0, 0.0]),
        )
        .await;
        events.extend(r.collisions);
    }
    assert!(!events.is_empty());
    assert!(
        events
            .iter()
            .all(|e| e.with == lcx_proto::sim_api::ContactWith::Wall),
        "{events:?}"
    );
    let _ = stop.send(());
    handle.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn realtime_clock_runs_at_50_hz() {
    let s = server(Clock::Realtime, 2000);
    let (base, stop, handle) = spawn(s.clone()).await;
    let c = reqwest::Client::new();
    let _a: RegisterResponse = post(
        &c,
        format!("{base}/v1/register"),
        &RegisterRequest::default(),
    )
    .await;
    let mut last = 0;
    let (t0, steps0) = (Instant::now(), s.world_state().step);
    // about a second of decisions (10 Hz): each answered at a later tick
    for _ in 0..10 {
        let r: ActResponse = post(
            &c,
            format!("{base}/v1/act"),
            &ActRequest::new(0, [1.0, 0.0, 0.0]),
        )
        .await;
        assert!(r.tick > last);
        last = r.tick;
    }
    let (el, steps) = (t0.elapsed().as_secs_f64(), s.world_state().step - steps0);
    // 50 physics steps per second, bounded both ways (a 5 Hz or a 100 Hz
    // clock fails; the slack is for a loaded machine, where late ticks are
    // skipped rather than run in a burst)
    let rate = steps as f64 / el;
    assert!(
        (30.0..=70.0).contains(&rate),
        "{steps} steps in {el:.2} s: {rate:.1} per second"
    );
    let _ = stop.send(());
    handle.await.unwrap().unwrap();
}

#[tokio::test]
async fn max_ticks_ends_the_world() {
    let s = SimServer::new(
        map(),
        ServerConfig {
            max_ticks: Some(3),
            ..bounded()
        },
    );
    s.register(RegisterRequest::default()).await.unwrap();
    for t in 1..=3u64 {
        let r = s.act(ActRequest::new(0, [1.0, 0.0, 0.0])).await.unwrap();
        assert_eq!(r.tick, t);
        assert_eq!(r.done, t == 3);
    }
    let (st, v) = call(
        app(s.clone()),
        "POST",
        "/v1/act",
        r#"{"agent":0,"action":[0,0,0]}"#,
    )
    .await;
    assert_eq!(st, StatusCode::CONFLICT, "{v}");
    assert!(s.world_state().done);
    assert_eq!(s.world_state().step, 15);
}

#[tokio::test]
async fn lockstep_waits_for_the_expected_agents_before_the_first_tick() {
    let s = SimServer::new(
        map(),
        ServerConfig {
            wait_for: 2,
            timeout: std::time::Duration::from_secs(5),
            ..bounded()
        },
    );
    let first = s
        .register(lcx_proto::sim_api::RegisterRequest::default())
        .await
        .unwrap();
    // Agent 0 acts alone: the world must not advance while agent 1 is missing.
    let early = tokio::spawn({
        let s = s.clone();
        async move {
            s.act(lcx_proto::sim_api::ActRequest::new(
                first.agent,
                [1.0, 0.0, 0.0],
            ))
            .await
        }
    });
    // once agent 0's act has reached the world, tick 0 must still hold
    wait_for(|| s.world_state().agents[0].action == [1.0, 0.0, 0.0]).await;
    assert_eq!(
        s.tick(),
        0,
        "tick 0 advanced before the second agent registered"
    );
    assert!(!early.is_finished());
    let second = s
        .register(lcx_proto::sim_api::RegisterRequest::default())
        .await
        .unwrap();
    let late = s
        .act(lcx_proto::sim_api::ActRequest::new(second.agent, [0.0; 3]))
        .await
        .unwrap();
    assert_eq!(late.tick, 1);
    assert_eq!(early.await.unwrap().unwrap().tick, 1);
}

fn dist_to_nearest_box(w: &WorldState, x: f32, y: f32) -> f32 {
    let a = w.arena;
    let walls = (x - a.x_min)
        .min(a.x_max - x)
        .min(y - a.y_min)
        .min(a.y_max - y);
    w.obstacles.iter().fold(walls, |d, o| {
        let dx = (o.x_min - x).max(0.0).max(x - o.x_max);
        let dy = (o.y_min - y).max(0.0).max(y - o.y_max);
        d.min((dx * dx + dy * dy).sqrt())
    })
}

#[tokio::test]
async fn a_hold_is_one_request_with_the_physics_of_acting_every_tick() {
    let action = [1.0, 0.2, 0.3];
    let held = SimServer::new(map(), bounded());
    held.register(RegisterRequest::default()).await.unwrap();
    let r = held
        .act(ActRequest {
            hold: 40,
            ..ActRequest::new(0, action)
        })
        .await
        .unwrap();
    assert_eq!(r.tick, 40);
    let stepped = SimServer::new(map(), bounded());
    stepped.register(RegisterRequest::default()).await.unwrap();
    for _ in 0..40 {
        stepped.act(ActRequest::new(0, action)).await.unwrap();
    }
    let (a, b) = (held.world_state(), stepped.world_state());
    assert_eq!(a.tick, 40);
    assert_eq!(a.step, b.step);
    assert_eq!(a.agents[0].pose, b.agents[0].pose);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_runs_the_other_agents_through_a_hold() {
    let s = SimServer::new(
        map(),
        ServerConfig {
            timeout: Duration::from_secs(5),
            ..bounded()
        },
    );
    s.register(RegisterRequest::default()).await.unwrap();
    s.register(RegisterRequest::default()).await.unwrap();
    let holder = tokio::spawn({
        let s = s.clone();
        async move {
            s.act(ActRequest {
                hold: 10,
                ..ActRequest::new(0, [1.0, 0.0, 0.0])
            })
            .await
            .unwrap()
        }
    });
    for t in 1..=10u64 {
        let r = s.act(ActRequest::new(1, [0.5, 0.0, 0.0])).await.unwrap();
        assert_eq!(
            r.tick, t,
            "the other agent steps every tick during the hold"
        );
    }
    let r = holder.await.unwrap();
    assert_eq!(r.tick, 10, "the holder is answered when its hold ends");
    // now both must act again for tick 10 -> 11
    let next = tokio::spawn({
        let s = s.clone();
        async move { s.act(ActRequest::new(0, [0.0; 3])).await.unwrap() }
    });
    wait_for(|| s.world_state().agents[0].action == [0.0; 3]).await;
    assert_eq!(s.tick(), 10, "tick 10 advanced without agent 1");
    assert!(!next.is_finished());
    assert_eq!(s.act(ActRequest::new(1, [0.0; 3])).await.unwrap().tick, 11);
    assert_eq!(next.await.unwrap().tick, 11);
}

#[tokio::test]
async fn wake_conditions_end_a_hold_early() {
    // backing into the start corner: the wall comes within reach
    let s = SimServer::new(map(), bounded());
    s.register(RegisterRequest::default()).await.unwrap();
    let w = s.world_state();
    let p = w.agents[0].pose;
    let d0 = dist_to_nearest_box(&w, p.x, p.y);
    assert!(d0 > 2.0, "start pose {p:?} is {d0} m from a box");
    let within = d0 - 1.0;
    let wake = WakeOn {
        obstacle_within_m: Some(within),
        ..WakeOn::default()
    };
    let r = s
        .act(ActRequest {
            hold: 5000,
            wake,
            ..ActRequest::new(0, [-1.0, 0.0, 0.0])
        })
        .await
        .unwrap();
    assert!(r.tick < 5000, "the hold ran to its end");
    let w = s.world_state();
    let p = w.agents[0].pose;
    let d = dist_to_nearest_box(&w, p.x, p.y);
    assert!(
        d <= within + 1e-3 && d > within - 0.3,
        "woke at {d} m, asked for {within} m, tick {}",
        r.tick
    );

    // driving forward: a new landmark comes within range
    let s = SimServer::new(map(), bounded());
    let reg = s.register(RegisterRequest::default()).await.unwrap();
    let before: Vec<u32> = reg.scan.landmarks.iter().map(|l| l.id).collect();
    let wake = WakeOn {
        landmark_enters_range: true,
        ..WakeOn::default()
    };
    let r = s
        .act(ActRequest {
            hold: 5000,
            wake,
            ..ActRequest::new(0, [1.0, 0.0, 0.0])
        })
        .await
        .unwrap();
    assert!(r.tick < 5000, "no landmark came within range");
    assert!(
        r.scan.landmarks.iter().any(|l| !before.contains(&l.id)),
        "woke at tick {} without a new landmark",
        r.tick
    );
    // the same hold with every landmark known to the agent is not woken by any
    let s3 = SimServer::new(map(), bounded());
    s3.register(RegisterRequest::default()).await.unwrap();
    let mut known = Vec::new();
    for l in &s3.world_state().landmarks {
        lcx_proto::sim_api::bitset_insert(&mut known, l.id);
    }
    let all_known = ActRequest {
        hold: 300,
        wake,
        known_landmarks: known,
        ..ActRequest::new(0, [1.0, 0.0, 0.0])
    };
    assert_eq!(s3.act(all_known).await.unwrap().tick, 300);
    // one tick earlier nothing new was in range: a hold of r.tick - 1 ticks runs to its end
    let s2 = SimServer::new(map(), bounded());
    s2.register(RegisterRequest::default()).await.unwrap();
    if r.tick > 1 {
        let r2 = s2
            .act(ActRequest {
                hold: (r.tick - 1) as u32,
                wake,
                ..ActRequest::new(0, [1.0, 0.0, 0.0])
            })
            .await
            .unwrap();
        assert_eq!(r2.tick, r.tick - 1);
    }
}

#[tokio::test]
async fn bad_holds_are_refused() {
    let s = server(Clock::Lockstep, 2000);
    s.register(RegisterRequest::default()).await.unwrap();
    for body in [
        r#"{"agent":0,"action":[0,0,0],"hold":0}"#,
        r#"{"agent":0,"action":[0,0,0],"hold":10001}"#,
        r#"{"agent":0,"action":[0,0,0],"hold":-3}"#,
        r#"{"agent":0,"action":[0,0,0],"hold":5,"wake":{"obstacle_within_m":-1}}"#,
        r#"{"agent":0,"action":[0,0,0],"hold":5,"wake":{"landmark_enters_range":1}}"#,
        r#"{"agent":0,"action":[0,0,0],"hold":5,"wake":{"soon":true}}"#,
        r#"{"agent":0,"action":[0,0,0],"hold":5,"known_landmarks":[-1]}"#,
    ] {
        let (st, v) = call(app(s.clone()), "POST", "/v1/act", body).await;
        assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY, "{body}: {v}");
    }
    assert_eq!(s.tick(), 0, "a refused act must not advance the world");
}

/// A client's end of the act stream over TCP.
type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The next text message of an act stream (pings and pongs skipped).
async fn next_text(ws: &mut Ws) -> String {
    use futures_util::StreamExt;
    use tokio_tungstenite::tungstenite::Message;
    loop {
        match ws
            .next()
            .await
            .expect("stream open")
            .expect("no stream error")
        {
            Message::Text(t) => return t.to_string(),
            Message::Ping(_) | Message::Pong(_) => continue,
            other => panic!("unexpected message {other:?}"),
        }
    }
}

/// A lockstep world with one agent that acted `action` with each of `holds`
/// in turn (in-process calls), and the answers.
async fn acted(action: [f32; 3], holds: &[u32]) -> (SimServer, Vec<ActResponse>) {
    let reference = server(Clock::Lockstep, 2000);
    reference
        .register(RegisterRequest::default())
        .await
        .unwrap();
    let mut answers = Vec::new();
    for &hold in holds {
        answers.push(
            reference
                .act(ActRequest {
                    hold,
                    ..ActRequest::new(0, action)
                })
                .await
                .unwrap(),
        );
    }
    (reference, answers)
}

/// The WebSocket stream answers acts in order with the same bodies as
/// `POST /v1/act`, refuses a bad message with its status and stays open.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_act_stream_matches_http_acts_and_survives_bad_messages() {
    use futures_util::SinkExt;
    use lcx_proto::sim_api::StreamError;
    use tokio_tungstenite::tungstenite::Message;

    let action = [1.0, -0.3, 0.4];
    // reference: the same acts on a second world
    let (reference, want) = acted(action, &[1, 7, 1]).await;

    let s = server(Clock::Lockstep, 2000);
    let (base, stop, handle) = spawn(s.clone()).await;
    let c = reqwest::Client::new();
    let _: RegisterResponse = post(
        &c,
        format!("{base}/v1/register"),
        &RegisterRequest::default(),
    )
    .await;
    let url = format!("{}/v1/stream", base.replace("http://", "ws://"));
    let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    let mut got = Vec::new();
    for (k, hold) in [1, 7, 1].into_iter().enumerate() {
        if k == 1 {
            // bad messages between good ones: a clear status each, nothing advances
            for (bad, status) in [
                ("not json", 422),
                (r#"{"agent":0,"action":[0,0,0],"hold":0}"#, 422),
                (r#"{"agent":9,"action":[0,0,0]}"#, 404),
            ] {
                ws.send(Message::text(bad)).await.unwrap();
                let e: StreamError = serde_json::from_str(&next_text(&mut ws).await).unwrap();
                assert_eq!(e.status, status, "{bad}: {}", e.error);
                assert!(!e.error.is_empty());
            }
            assert_eq!(s.tick(), 1, "a refused act must not advance the world");
        }
        let req = ActRequest {
            hold,
            ..ActRequest::new(0, action)
        };
        ws.send(Message::text(serde_json::to_string(&req).unwrap()))
            .await
            .unwrap();
        got.push(serde_json::from_str::<ActResponse>(&next_text(&mut ws).await).unwrap());
    }
    assert_eq!(
        got.iter().map(|r| r.tick).collect::<Vec<_>>(),
        vec![1, 8, 9]
    );
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(
            serde_json::to_value(g).unwrap(),
            serde_json::to_value(w).unwrap()
        );
    }
    assert_eq!(
        s.world_state().agents[0].pose,
        reference.world_state().agents[0].pose
    );
    let _ = ws.close(None).await;
    let _ = stop.send(());
    handle.await.unwrap().unwrap();
}

/// The same world over TCP and over the Unix socket: an agent registered over
/// HTTP acts on the Unix socket's stream and on TCP HTTP in lockstep.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_unix_socket_serves_the_same_world_as_the_tcp_port() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;

    let s = server(Clock::Lockstep, 2000);
    let (base, stop, handle) = spawn(s.clone()).await;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sim.sock");
    let unix = tokio::net::UnixListener::bind(&path).unwrap();
    let (stop_unix, stopped) = tokio::sync::oneshot::channel::<()>();
    let unix_handle = tokio::spawn(lcx_sim::server::run_unix(unix, s.clone(), async {
        let _ = stopped.await;
    }));

    let c = reqwest::Client::new();
    let a: RegisterResponse = post(
        &c,
        format!("{base}/v1/register"),
        &RegisterRequest::default(),
    )
    .await;
    let b: RegisterResponse = post(
        &c,
        format!("{base}/v1/register"),
        &RegisterRequest::default(),
    )
    .await;
    let io = tokio::net::UnixStream::connect(&path).await.unwrap();
    let (mut ws, _) = tokio_tungstenite::client_async("ws://localhost/v1/stream", io)
        .await
        .unwrap();
    for tick in 1..=3u64 {
        // agent a on the Unix socket, agent b over TCP: the tick needs both
        let req = ActRequest::new(a.agent, [1.0, 0.0, 0.0]);
        ws.send(Message::text(serde_json::to_string(&req).unwrap()))
            .await
            .unwrap();
        let over_tcp: ActResponse = post(
            &c,
            format!("{base}/v1/act"),
            &ActRequest::new(b.agent, [0.0, 1.0, 0.0]),
        )
        .await;
        let over_unix: ActResponse = loop {
            if let Message::Text(t) = ws.next().await.unwrap().unwrap() {
                break serde_json::from_str(t.as_str()).unwrap();
            }
        };
        assert_eq!((over_unix.tick, over_tcp.tick), (tick, tick));
    }
    assert_eq!(s.tick(), 3);
    let _ = ws.close(None).await;
    let _ = stop_unix.send(());
    let _ = stop.send(());
    unix_handle.await.unwrap().unwrap();
    handle.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_turn_answers_come_in_id_order_within_a_tick() {
    let s = SimServer::new(
        map(),
        ServerConfig {
            wait_for: 2,
            timeout: Duration::from_secs(5),
            ..bounded()
        },
    );
    let in_turn = RegisterRequest {
        in_turn: true,
        ..Default::default()
    };
    let act = |agent: u32| {
        let s = s.clone();
        tokio::spawn(async move {
            let req = ActRequest {
                in_turn: true,
                ..ActRequest::new(agent, [0.5, 0.0, 0.0])
            };
            s.act(req).await.unwrap()
        })
    };
    s.register(in_turn.clone()).await.unwrap();
    // agent 1's registration waits until agent 0 has acted for tick 0
    let second = tokio::spawn({
        let s = s.clone();
        let req = in_turn.clone();
        async move { s.register(req).await.unwrap() }
    });
    tokio::time::sleep(Duration::from_millis(150)).await;
    assert!(
        !second.is_finished(),
        "agent 1 registered before agent 0 acted"
    );
    let zero = act(0);
    assert_eq!(second.await.unwrap().tick, 0);
    // agent 1 acts: tick 1; agent 0 is answered, agent 1 waits for agent 0's next act
    let one = act(1);
    assert_eq!(zero.await.unwrap().tick, 1);
    tokio::time::sleep(Duration::from_millis(150)).await;
    assert!(
        !one.is_finished(),
        "agent 1 was answered at tick 1 before agent 0 acted for it"
    );
    let zero = act(0);
    assert_eq!(one.await.unwrap().tick, 1);
    // an agent on hold does not hold up the ones above it
    let one = act(1);
    assert_eq!(zero.await.unwrap().tick, 2);
    let holding = tokio::spawn({
        let s = s.clone();
        async move {
            let req = ActRequest {
                in_turn: true,
                hold: 5,
                ..ActRequest::new(0, [0.0; 3])
            };
            s.act(req).await.unwrap()
        }
    });
    assert_eq!(one.await.unwrap().tick, 2);
    for t in 3..=6 {
        assert_eq!(act(1).await.unwrap().tick, t);
    }
    // the hold ends at tick 7: agent 0 is due again and goes first
    let one = act(1);
    assert_eq!(holding.await.unwrap().tick, 7);
    let zero = act(0);
    assert_eq!(one.await.unwrap().tick, 7);
    drop(zero);
}

/// Waits until `done` holds (checked every few ms); the deadline only
/// catches a hang.
async fn wait_for(done: impl Fn() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !done() {
        assert!(Instant::now() < deadline, "not within 30 s");
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
}
