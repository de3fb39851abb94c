//! The sim's radio (`--comms radio`, docs/sim.md "The radio"): reach and
//! obstacles, seeded loss and its determinism, the budget, the 422s, the
//! inbox's cap, `wake.radio_change`, the base station, `/world`'s radio,
//! global mode's unchanged answers, and the act stream over a real socket.

use std::time::Duration;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use lcx_proto::radio::{BURST_TICKS, RadioSettings};
use lcx_proto::sim_api::{
    ActRequest, ActResponse, LandmarkInfo, MAX_INBOX_FRAMES, MAX_RADIO_MESSAGES, Pose, RadioFrame,
    RadioInbox, Rect, RegisterRequest, WakeOn,
};
use lcx_proto::team::{TeamMessage, VersionVector};
use lcx_sim::WorldConfig;
use lcx_sim::scenario::MapFile;
use lcx_sim::server::{Clock, ServerConfig, SimServer, app};
use tower::ServiceExt;

/// A 120 m square arena centred on the origin, robots standing at
/// `starts` (heading +x), these obstacles, one landmark in a corner.
fn map(seed: u64, starts: &[[f32; 2]], obstacles: Vec<Rect>) -> MapFile {
    MapFile {
        seed,
        arena: Rect {
            x_min: -60.0,
            y_min: -60.0,
            x_max: 60.0,
            y_max: 60.0,
        },
        landmark_mode: Default::default(),
        footprints: vec![15.0],
        destroy: 0.0,
        starts: starts
            .iter()
            .map(|p| Pose {
                x: p[0],
                y: p[1],
                theta: 0.0,
            })
            .collect(),
        landmarks: vec![LandmarkInfo {
            id: 0,
            x: -55.0,
            y: 55.0,
            destroyed: false,
        }],
        obstacles,
    }
}

/// Lossless radio settings of range `range` (factor 0.5, 1024 B/tick, base at the origin).
fn radio(range: f32) -> RadioSettings {
    RadioSettings {
        range_m: Some(range),
        loss: 0.0,
        ..RadioSettings::default()
    }
}

fn config(radio: Option<RadioSettings>, agents: usize) -> ServerConfig {
    ServerConfig {
        clock: Clock::Lockstep,
        timeout: Duration::from_secs(5),
        max_agents: agents,
        world: WorldConfig::bounded(),
        radio,
        ..Default::default()
    }
}

/// A lockstep radio world with every start pose registered.
async fn world(m: MapFile, settings: RadioSettings) -> SimServer {
    let n = m.starts.len();
    let s = SimServer::new(m, config(Some(settings), n));
    for k in 0..n {
        let reg = s.register(RegisterRequest::default()).await.unwrap();
        assert_eq!(reg.agent, k as u32);
        let link = reg.radio.expect("a radio world lends a radio");
        assert_eq!(link.bytes_per_tick, settings.bytes_per_tick);
        assert_eq!(link.burst_ticks, BURST_TICKS);
    }
    s
}

fn wall(x0: f32, y0: f32, x1: f32, y1: f32) -> Rect {
    Rect {
        x_min: x0,
        y_min: y0,
        x_max: x1,
        y_max: y1,
    }
}

/// A digest naming origin `origin` at seq `seq`: small, and telling
/// messages apart.
fn digest(origin: u64, seq: u64) -> TeamMessage {
    TeamMessage::Digest {
        have: VersionVector::from(vec![[origin, seq]]),
    }
}

/// A digest of `origins` origins (its JSON about 12 bytes per origin).
fn big_digest(origins: u64) -> TeamMessage {
    TeamMessage::Digest {
        have: VersionVector::from((0..origins).map(|o| [o + 100, 1]).collect::<Vec<_>>()),
    }
}

fn json_len(m: &TeamMessage) -> u32 {
    serde_json::to_vec(m).unwrap().len() as u32
}

fn still(agent: u32, messages: Vec<TeamMessage>) -> ActRequest {
    ActRequest {
        radio: messages,
        ..ActRequest::new(agent, [0.0; 3])
    }
}

fn inbox(r: &ActResponse) -> &RadioInbox {
    r.radio
        .as_ref()
        .expect("a radio world's answer has a radio")
}

/// One lockstep tick: every agent acts at once with its messages.
async fn tick(s: &SimServer, messages: Vec<Vec<TeamMessage>>) -> Vec<ActResponse> {
    let acts = messages.into_iter().enumerate().map(|(k, m)| {
        let s = s.clone();
        tokio::spawn(async move { s.act(still(k as u32, m)).await.unwrap() })
    });
    let mut out = Vec::new();
    for a in acts.collect::<Vec<_>>() {
        out.push(a.await.unwrap());
    }
    out
}

#[tokio::test]
async fn robots_in_range_hear_each_other_and_get_the_frames_next_tick() {
    let s = world(map(1, &[[-10.0, 0.0], [10.0, 0.0]], vec![]), radio(40.0)).await;
    let first = tick(&s, vec![vec![digest(0, 1)], vec![]]).await;
    for (k, r) in first.iter().enumerate() {
        assert_eq!(r.tick, 1);
        assert_eq!(inbox(r).heard, vec![1 - k as u32], "agent {k}");
    }
    assert_eq!(
        inbox(&first[1]).frames,
        vec![RadioFrame {
            from: 0,
            tick: 0,
            message: digest(0, 1),
        }]
    );
    assert!(
        inbox(&first[0]).frames.is_empty(),
        "a sender does not hear itself"
    );
    // drained: the next answer has nothing new
    let second = tick(&s, vec![vec![], vec![]]).await;
    assert!(second.iter().all(|r| inbox(r).frames.is_empty()));

    let far = world(map(1, &[[-30.0, 0.0], [30.0, 0.0]], vec![]), radio(40.0)).await;
    let r = tick(&far, vec![vec![digest(0, 1)], vec![digest(1, 1)]]).await;
    for a in &r {
        assert!(inbox(a).heard.is_empty() && inbox(a).frames.is_empty());
    }
    let w = far.world_state().radio.unwrap();
    assert!(w.links.is_empty());
    assert_eq!(
        (w.counters.sent_messages, w.counters.delivered_frames),
        (2, 0)
    );
}

/// Whether two robots `apart` metres apart across `walls` hear each other.
async fn hear_across(apart: f32, walls: Vec<Rect>, settings: RadioSettings) -> bool {
    let h = apart / 2.0;
    let s = world(map(1, &[[-h, 0.0], [h, 0.0]], walls), settings).await;
    let r = tick(&s, vec![vec![digest(0, 1)], vec![]]).await;
    let heard = !inbox(&r[1]).heard.is_empty();
    assert_eq!(
        heard,
        inbox(&r[1]).frames.len() == 1,
        "heard iff the frame came"
    );
    heard
}

#[tokio::test]
async fn an_obstacle_between_cuts_the_range_by_its_factor() {
    let one = || vec![wall(-1.0, -8.0, 1.0, 8.0)];
    let two = || vec![wall(-6.0, -8.0, -4.0, 8.0), wall(4.0, -8.0, 6.0, 8.0)];
    let two_in_one = || vec![wall(-1.0, -8.0, 1.0, 8.0); 2];
    let s = radio(40.0);
    assert!(hear_across(25.0, vec![], s).await);
    assert!(hear_across(19.0, one(), s).await, "20 m through one wall");
    assert!(!hear_across(25.0, one(), s).await);
    assert!(!hear_across(15.0, two(), s).await, "10 m through two walls");
    assert!(
        hear_across(9.0, two_in_one(), s).await,
        "two walls in one place are two"
    );
    assert!(!hear_across(11.0, two_in_one(), s).await);
    // a wall beside the line is not between
    assert!(hear_across(25.0, vec![wall(-1.0, 3.0, 1.0, 8.0)], s).await);
    let opaque = RadioSettings {
        obstacle_factor: 0.0,
        ..s
    };
    assert!(
        !hear_across(6.0, one(), opaque).await,
        "a factor of 0: blocked"
    );
    assert!(hear_across(39.0, vec![], opaque).await);
    let unlimited = RadioSettings {
        range_m: None,
        ..opaque
    };
    assert!(
        hear_across(100.0, one(), unlimited).await,
        "no range: no walls"
    );
}

/// Agent 1's frames over `ticks` ticks of agent 0 sending 8 messages a
/// tick, in a world of seed `seed` with loss 0.5.
async fn lossy_run(seed: u64, ticks: u64) -> (Vec<RadioFrame>, u64) {
    let settings = RadioSettings {
        loss: 0.5,
        bytes_per_tick: 4096,
        ..radio(40.0)
    };
    let s = world(map(seed, &[[-10.0, 0.0], [10.0, 0.0]], vec![]), settings).await;
    let mut frames = Vec::new();
    for t in 0..ticks {
        let burst = (0..MAX_RADIO_MESSAGES as u64)
            .map(|i| digest(t, i + 1))
            .collect();
        let r = tick(&s, vec![burst, vec![]]).await;
        frames.extend(inbox(&r[1]).frames.iter().cloned());
    }
    let c = s.world_state().radio.unwrap().counters;
    assert_eq!(c.sent_messages, ticks * MAX_RADIO_MESSAGES as u64);
    assert_eq!(c.delivered_frames + c.lost_frames, c.sent_messages);
    assert_eq!(c.delivered_frames, frames.len() as u64);
    (frames, c.lost_frames)
}

#[tokio::test]
async fn loss_drops_about_half_and_a_run_is_a_function_of_its_seed() {
    let (frames, lost) = lossy_run(5, 50).await;
    assert!((150..=250).contains(&lost), "lost {lost} of 400");
    // the frames of a tick in their senders' order
    let keys: Vec<_> = frames
        .iter()
        .map(|f| (f.tick, json_len(&f.message)))
        .collect();
    assert!(
        frames.windows(2).all(|w| w[0].tick <= w[1].tick),
        "{keys:?}"
    );
    let (again, _) = lossy_run(5, 50).await;
    assert_eq!(frames, again, "the same seed, the same frames");
    let (other, _) = lossy_run(6, 50).await;
    assert_ne!(frames, other, "another seed, other losses");
}

/// Agent 1's frames when agents 0 and 2 send at each tick and act in the
/// order `first, second` (agent 1 acts last).
async fn heard_in_order(first: u32, second: u32) -> Vec<RadioFrame> {
    let m = map(3, &[[-10.0, 0.0], [0.0, 0.0], [10.0, 0.0]], vec![]);
    let s = world(m, radio(40.0)).await;
    let mut frames = Vec::new();
    let mut sent = 0;
    for t in 0..5 {
        let mut waiting = Vec::new();
        for k in [first, second] {
            let msgs = vec![digest(u64::from(k), t + 1), digest(u64::from(k), t + 100)];
            waiting.push(tokio::spawn({
                let s = s.clone();
                async move { s.act(still(k, msgs)).await }
            }));
            // this act is in before the next one is sent
            sent += 2;
            while s.world_state().radio.unwrap().counters.sent_messages < sent {
                tokio::task::yield_now().await;
            }
        }
        let r = s.act(still(1, vec![])).await.unwrap();
        frames.extend(inbox(&r).frames.iter().cloned());
        for w in waiting {
            w.await.unwrap().unwrap();
        }
    }
    frames
}

#[tokio::test]
async fn frames_go_in_sender_order_whatever_order_the_acts_came_in() {
    let a = heard_in_order(0, 2).await;
    let b = heard_in_order(2, 0).await;
    assert_eq!(a.len(), 20);
    assert_eq!(a, b);
    let from: Vec<_> = a.iter().take(4).map(|f| f.from).collect();
    assert_eq!(from, vec![0, 0, 2, 2]);
}

#[tokio::test]
async fn the_budget_refuses_what_does_not_fit_and_refills_each_tick() {
    let settings = RadioSettings {
        bytes_per_tick: 100,
        ..radio(40.0)
    };
    let cap = 100 * BURST_TICKS;
    let s = world(map(1, &[[-10.0, 0.0], [10.0, 0.0]], vec![]), settings).await;
    let big = big_digest(30);
    let small = digest(0, 1);
    let (b, m) = (json_len(&big), json_len(&small));
    assert!(3 * b <= cap && 4 * b > cap && 3 * b + m <= cap, "{b} {m}");
    let burst = vec![
        big.clone(),
        big.clone(),
        big.clone(),
        big.clone(),
        small.clone(),
    ];
    let r = tick(&s, vec![burst, vec![]]).await;
    let sender = inbox(&r[0]);
    assert_eq!(
        sender.refused, 1,
        "the fourth does not fit, the small one does"
    );
    assert_eq!(sender.budget, cap - 3 * b - m + 100);
    let frames = &inbox(&r[1]).frames;
    assert_eq!(frames.len(), 4);
    assert_eq!(frames[3].message, small);
    // one tick's worth per tick, up to BURST_TICKS ticks' worth
    let r = tick(&s, vec![vec![], vec![]]).await;
    assert_eq!(inbox(&r[0]).budget, cap - 3 * b - m + 200);
    assert_eq!(inbox(&r[0]).refused, 0, "refusals are counted once");
    for _ in 0..BURST_TICKS {
        tick(&s, vec![vec![], vec![]]).await;
    }
    let r = tick(&s, vec![vec![], vec![]]).await;
    assert_eq!(inbox(&r[0]).budget, cap);
    assert_eq!(inbox(&r[1]).budget, cap);
    let c = s.world_state().radio.unwrap().counters;
    assert_eq!((c.sent_messages, c.refused_messages), (4, 1));
    assert_eq!(c.sent_bytes, u64::from(3 * b + m));
}

async fn call(app: axum::Router, method: &str, uri: &str, body: String) -> (StatusCode, String) {
    let req = Request::builder()
        .method(method)
        .uri(uri)
        .header("content-type", "application/json")
        .body(Body::from(body))
        .unwrap();
    let res = app.oneshot(req).await.unwrap();
    let status = res.status();
    let bytes = res.into_body().collect().await.unwrap().to_bytes();
    (status, String::from_utf8(bytes.to_vec()).unwrap())
}

#[tokio::test]
async fn too_many_too_large_or_bad_messages_are_refused_and_the_act_not_applied() {
    let one = world(map(1, &[[-10.0, 0.0]], vec![]), radio(40.0)).await;
    // one observation past the most a message carries
    let items: Vec<_> = (1..=257)
        .map(|seq| serde_json::json!({"origin": 0, "seq": seq, "landmarks": [1]}))
        .collect();
    let bad_observations: TeamMessage =
        serde_json::from_value(serde_json::json!({"kind": "observations", "items": items}))
            .unwrap();
    let cases = [
        (
            vec![digest(0, 1); MAX_RADIO_MESSAGES + 1],
            "at most 8 radio messages",
        ),
        (
            vec![digest(0, 1), big_digest(2000)],
            "radio message 1 is longer than",
        ),
        (vec![bad_observations], "radio message 0: 257 observations"),
    ];
    for (messages, says) in cases {
        let act = ActRequest {
            radio: messages,
            ..ActRequest::new(0, [1.0, 0.0, 0.0])
        };
        let (status, body) = call(
            app(one.clone()),
            "POST",
            "/v1/act",
            serde_json::to_string(&act).unwrap(),
        )
        .await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
        assert!(body.contains(says), "{body}");
    }
    let w = one.world_state();
    assert_eq!(w.tick, 0, "nothing advanced");
    assert_eq!(w.agents[0].action, [0.0; 3], "the action was not taken");
    assert_eq!(w.radio.unwrap().counters.sent_messages, 0);

    let global = SimServer::new(map(1, &[[-10.0, 0.0]], vec![]), config(None, 1));
    global.register(RegisterRequest::default()).await.unwrap();
    let e = global.act(still(0, vec![digest(0, 1)])).await.unwrap_err();
    assert_eq!(e.status(), StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(
        e.message(),
        "radio messages need a world served with --comms radio"
    );
    assert_eq!(global.tick(), 0);
}

#[tokio::test]
async fn a_full_inbox_drops_the_oldest_and_counts_them() {
    let s = world(map(1, &[[-10.0, 0.0], [10.0, 0.0]], vec![]), radio(40.0)).await;
    let hold = 40;
    let holder = {
        let s = s.clone();
        tokio::spawn(async move {
            s.act(ActRequest {
                hold,
                ..still(1, vec![])
            })
            .await
            .unwrap()
        })
    };
    for t in 0..u64::from(hold) {
        let burst = (0..MAX_RADIO_MESSAGES as u64)
            .map(|i| digest(t, i + 1))
            .collect();
        s.act(still(0, burst)).await.unwrap();
    }
    let r = holder.await.unwrap();
    assert_eq!(r.tick, u64::from(hold));
    let got = inbox(&r);
    let sent = u64::from(hold) * MAX_RADIO_MESSAGES as u64;
    assert_eq!(got.frames.len(), MAX_INBOX_FRAMES);
    assert_eq!(u64::from(got.overflowed), sent - MAX_INBOX_FRAMES as u64);
    // the newest kept: the last frame is the last sent
    assert_eq!(
        got.frames.last().unwrap().message,
        digest(u64::from(hold) - 1, 8)
    );
    assert_eq!(
        got.frames[0].tick,
        (sent as usize - MAX_INBOX_FRAMES) as u64 / 8
    );
    let c = s.world_state().radio.unwrap().counters;
    assert_eq!(c.overflowed_frames, sent - MAX_INBOX_FRAMES as u64);
    // counted once
    let r = tick(&s, vec![vec![], vec![]]).await;
    assert_eq!(inbox(&r[1]).overflowed, 0);
}

fn radio_hold(agent: u32, hold: u32, action: [f32; 3]) -> ActRequest {
    ActRequest {
        hold,
        wake: WakeOn {
            radio_change: true,
            ..WakeOn::default()
        },
        ..ActRequest::new(agent, action)
    }
}

#[tokio::test]
async fn a_radio_change_hold_wakes_when_a_frame_arrives() {
    let s = world(map(1, &[[-10.0, 0.0], [10.0, 0.0]], vec![]), radio(40.0)).await;
    let holder = {
        let s = s.clone();
        tokio::spawn(async move { s.act(radio_hold(1, 200, [0.0; 3])).await.unwrap() })
    };
    for _ in 0..5 {
        s.act(still(0, vec![])).await.unwrap();
    }
    assert!(!holder.is_finished(), "nothing changed yet");
    s.act(still(0, vec![digest(0, 1)])).await.unwrap();
    let r = holder.await.unwrap();
    assert_eq!(r.tick, 6, "woken at the tick the frame arrived");
    assert_eq!(inbox(&r).frames.len(), 1);
    assert_eq!(inbox(&r).heard, vec![0]);
}

#[tokio::test]
async fn a_radio_change_hold_wakes_when_a_peer_goes_out_of_reach() {
    // agent 0 drives off along +x at 2 m/s: 20 m more takes about 10 s (100 ticks)
    let s = world(map(1, &[[10.0, 0.0], [-10.0, 0.0]], vec![]), radio(30.0)).await;
    let holder = {
        let s = s.clone();
        tokio::spawn(async move { s.act(radio_hold(1, 1000, [0.0; 3])).await.unwrap() })
    };
    let mut apart_at = None;
    for _ in 0..200 {
        let r = s.act(ActRequest::new(0, [1.0, 0.0, 0.0])).await.unwrap();
        if s.world_state().radio.unwrap().links.is_empty() {
            apart_at = Some(r.tick);
            break;
        }
    }
    let apart_at = apart_at.expect("agent 0 drove out of reach");
    let r = tokio::time::timeout(Duration::from_secs(5), holder)
        .await
        .expect("the hold ended")
        .unwrap();
    assert_eq!(r.tick, apart_at, "woken at the tick the link broke");
    assert!(inbox(&r).heard.is_empty());
    let x = s.world_state().agents[0].pose.x;
    assert!(
        x > 20.0 && x < 20.5,
        "woken as agent 0 went out of reach, at x {x}"
    );
}

#[tokio::test]
async fn the_base_station_is_in_reach_as_the_model_says() {
    let walls = vec![wall(-1.0, 10.0, 1.0, 30.0)];
    let starts = [[10.0, 0.0], [45.0, 0.0], [-3.0, 38.0], [-20.0, 20.0]];
    let opaque = RadioSettings {
        obstacle_factor: 0.0,
        base: [0.0, 0.0],
        ..radio(40.0)
    };
    let s = world(map(1, &starts, walls), opaque).await;
    let r = tick(&s, vec![vec![]; 4]).await;
    let base: Vec<bool> = r.iter().map(|a| inbox(a).base).collect();
    // 10 m; 45 m is out; 38 m is in range but behind the wall; 28 m in the open
    assert_eq!(base, vec![true, false, false, true]);
    let w = s.world_state().radio.unwrap();
    assert_eq!(w.base_reach, vec![0, 3]);
    assert_eq!(w.settings, opaque);
    // in reach: 0-1 35 m, 0-3 36 m, 2-3 25 m; out: 0-2 40.2 m, 1-2 and 1-3 over 60 m
    assert_eq!(w.links, vec![[0, 1], [0, 3], [2, 3]]);
    assert_eq!(w.counters.contacts, 3);
}

#[tokio::test]
async fn a_global_world_answers_without_a_radio_field() {
    let s = SimServer::new(
        map(1, &[[-10.0, 0.0], [10.0, 0.0]], vec![]),
        config(None, 2),
    );
    let (st, reg) = call(app(s.clone()), "POST", "/v1/register", "{}".into()).await;
    assert_eq!(st, StatusCode::OK);
    let (st, _) = call(app(s.clone()), "POST", "/v1/register", "{}".into()).await;
    assert_eq!(st, StatusCode::OK);
    let act = |k: u32| {
        let body = serde_json::to_string(&ActRequest {
            wake: WakeOn {
                radio_change: true,
                ..WakeOn::default()
            },
            ..ActRequest::new(k, [0.0; 3])
        })
        .unwrap();
        call(app(s.clone()), "POST", "/v1/act", body)
    };
    let (a, b) = tokio::join!(act(0), act(1));
    let (_, world) = call(app(s.clone()), "GET", "/world", String::new()).await;
    for body in [reg, a.1, b.1, world] {
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert!(v.get("radio").is_none(), "{body}");
        assert!(v.get("tick").is_some(), "{body}");
    }
}

/// The next text message of an act stream (pings and pongs skipped).
async fn next_text<S>(ws: &mut S) -> String
where
    S: futures_util::Stream<
            Item = Result<
                tokio_tungstenite::tungstenite::Message,
                tokio_tungstenite::tungstenite::Error,
            >,
        > + Unpin,
{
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

/// Two robots on act streams over TCP trade digests each tick; `/world`
/// counts what the radio carried.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robots_on_act_streams_trade_messages_over_a_real_socket() {
    use futures_util::SinkExt;
    use tokio_tungstenite::tungstenite::Message;

    let m = map(1, &[[-10.0, 0.0], [10.0, 0.0]], vec![]);
    let sim = SimServer::new(m, config(Some(radio(40.0)), 2));
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let handle = tokio::spawn(lcx_sim::server::run(listener, sim.clone(), async move {
        let _ = rx.await;
    }));
    let c = reqwest::Client::new();
    let url = format!("{}/v1/stream", base.replace("http://", "ws://"));
    let mut robots = Vec::new();
    for k in 0..2u32 {
        let reg: serde_json::Value = c
            .post(format!("{base}/v1/register"))
            .json(&RegisterRequest::default())
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(reg["agent"], k);
        assert_eq!(reg["radio"]["bytes_per_tick"], 1024);
        let (ws, _) = tokio_tungstenite::connect_async(url.as_str())
            .await
            .unwrap();
        robots.push(ws);
    }
    let ticks = 10u64;
    let drive = move |k: u32, mut ws: tokio_tungstenite::WebSocketStream<_>| async move {
        let mut heard = Vec::new();
        for t in 0..ticks {
            let act = still(k, vec![digest(u64::from(k), t + 1)]);
            ws.send(Message::text(serde_json::to_string(&act).unwrap()))
                .await
                .unwrap();
            let r: ActResponse = serde_json::from_str(&next_text(&mut ws).await).unwrap();
            assert_eq!(r.tick, t + 1);
            assert_eq!(inbox(&r).heard, vec![1 - k]);
            heard.extend(inbox(&r).frames.iter().cloned());
        }
        let _ = ws.close(None).await;
        heard
    };
    let second = robots.pop().unwrap();
    let first = robots.pop().unwrap();
    let (a, b) = tokio::join!(drive(0, first), drive(1, second));
    for (k, frames) in [a, b].into_iter().enumerate() {
        let other = 1 - k as u64;
        let want: Vec<_> = (0..ticks)
            .map(|t| RadioFrame {
                from: other as u32,
                tick: t,
                message: digest(other, t + 1),
            })
            .collect();
        assert_eq!(frames, want, "agent {k}");
    }
    let w: serde_json::Value = c
        .get(format!("{base}/world"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let radio = &w["radio"];
    assert_eq!(radio["links"], serde_json::json!([[0, 1]]));
    assert_eq!(radio["base_reach"], serde_json::json!([0, 1]));
    let counters = &radio["counters"];
    assert_eq!(counters["sent_messages"], 2 * ticks);
    assert_eq!(counters["delivered_frames"], 2 * ticks);
    assert_eq!(counters["contacts"], 1);
    let _ = stop.send(());
    handle.await.unwrap().unwrap();
}

/// Realtime: a frame sent at one tick is in the receiver's answer at a
/// later one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn realtime_frames_arrive_at_the_next_tick() {
    let m = map(1, &[[-10.0, 0.0], [10.0, 0.0]], vec![]);
    let s = SimServer::new(
        m,
        ServerConfig {
            clock: Clock::Realtime,
            ..config(Some(radio(40.0)), 2)
        },
    );
    let clock = tokio::spawn(s.clone().clock_loop());
    s.register(RegisterRequest::default()).await.unwrap();
    s.register(RegisterRequest::default()).await.unwrap();
    let sent = s.act(still(0, vec![digest(0, 1)])).await.unwrap();
    let mut got = Vec::new();
    for _ in 0..3 {
        let r = s.act(still(1, vec![])).await.unwrap();
        got.extend(inbox(&r).frames.iter().cloned());
    }
    clock.abort();
    assert_eq!(got.len(), 1, "{got:?}");
    assert!(got[0].tick < sent.tick);
    assert_eq!(got[0].message, digest(0, 1));
}
