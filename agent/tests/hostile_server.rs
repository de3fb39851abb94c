//! The agent against a server it must not trust: answers past the size
//! cap, answers that always say `more`, a 409 `ahead_of_server` forever,
//! acks with wrong versions, deltas that do not apply, counts that do not
//! add up. Each costs the agent bounded memory (what it reads of an answer)
//! and a bounded request rate (per decision, or per backoff window), while
//! it keeps its outbox and keeps deciding.

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::fake_sim;
use common::hostile::{
    GetMode, Hostile, HostileShared, PlanMode, PostMode, Route, Spoil, assert_backs_off,
    greedy_run, hostile_server, huge, series, set, wait_until,
};
use lcx_agent::answer::{AnswerError, MAX_ANSWER_BYTES};
use lcx_agent::metrics::AgentMetrics;
use lcx_agent::outbox::{MAX_REPLICA_SIMPLICES, Outbox};
use lcx_agent::policy::lcca::{PlanError, Planner};
use lcx_agent::policy::lcca_http::HttpPlanner;
use lcx_agent::uplink::{PAGES_PER_DECISION, Uplink, UplinkConfig};
use lcx_proto::LandmarkComplex;
use lcx_proto::agent_api::{ServerCondition, StopReason};
use lcx_proto::server_api::MAX_DELTA_SIMPLICES;

/// The agent's cap on what it reads of one answer.
const CAP: u64 = MAX_ANSWER_BYTES as u64;
/// Pages the agent pulls per decision at most.
const PAGES: usize = PAGES_PER_DECISION as usize;
/// What a large body may have handed to the connection beyond what the
/// agent read: the loopback socket's buffers on both sides and the server's
/// own.
const SOCKET_SLACK: u64 = 24 << 20;
/// What the agent may read of an answer past the cap: the chunk that
/// crossed it (at most the HTTP client's read buffer).
const CHUNK_SLACK: u64 = 1 << 20;
/// The most an honest answer of these tests is.
const SMALL_ANSWER: u64 = 64 << 10;

fn uplink_config(url: &str, base_ms: u64, max_ms: u64) -> UplinkConfig {
    let mut c = UplinkConfig::new(url);
    // long enough that a body is read whole, where the agent would
    c.request_timeout = Duration::from_secs(10);
    c.backoff_base = Duration::from_millis(base_ms);
    c.backoff_max = Duration::from_millis(max_ms);
    c
}

/// Answers of 400 MB (announced or chunked, as a success, an error, or a
/// page) cost the agent at most the cap each, fail the exchange (retried
/// with backoff), and leave the outbox whole; an honest server then gets
/// everything once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn answers_past_the_size_cap_are_refused_without_being_read_whole() {
    oversize_case(PostMode::Huge(huge(200, false)), GetMode::Honest).await;
    oversize_case(PostMode::Huge(huge(200, true)), GetMode::Honest).await;
    oversize_case(PostMode::Huge(huge(503, false)), GetMode::Honest).await;
    oversize_case(PostMode::Honest, GetMode::Huge(huge(200, false))).await;
}

/// One case of the test above: three observations against `post` and `get`.
async fn oversize_case(post: PostMode, get: GetMode) {
    let what = format!("{post:?} {get:?}");
    let (url, state) = hostile_server(Hostile {
        post,
        get,
        // an honest ack that says `more`, so the agent asks for a page
        more_forever: get != GetMode::Honest,
        ..Default::default()
    })
    .await;
    let metrics = Arc::new(AgentMetrics::new());
    let uplink = Uplink::start(Outbox::new(1), uplink_config(&url, 5, 50), metrics.clone());
    for i in 0..3u32 {
        uplink.push(&[i, i + 1]);
    }
    let route = if post == PostMode::Honest {
        Route::Get(0)
    } else {
        Route::Post
    };
    let asked = wait_until(Duration::from_secs(60), || {
        state.lock().unwrap().count(route) >= 3 && metrics.snapshot("t").retries >= 3
    })
    .await;
    assert!(
        asked,
        "{what}: the large answers were not asked for 3 times in 60 s"
    );
    assert_read_within_cap(&what, &state, &metrics);
    let snap = metrics.snapshot("t");
    if post == PostMode::Huge(huge(503, false)) {
        // an error's body is cut at its own cap; the status is what counts
        assert_eq!(snap.answers_refused, 0, "{what}");
    } else {
        assert!(snap.answers_refused >= 3, "{what}: {snap:?}");
        assert_eq!(
            snap.last_server_condition,
            Some(ServerCondition::AnswerTooLarge),
            "{what}"
        );
    }
    if post != PostMode::Honest {
        assert_eq!(uplink.with_outbox(|ob| ob.pending_len()), 3, "{what}");
        let posts = state.lock().unwrap().times(Route::Post);
        assert_backs_off(
            &what,
            &posts,
            Duration::from_millis(5),
            Duration::from_millis(50),
        );
    }
    set(&state, |s| {
        s.post = PostMode::Honest;
        s.get = GetMode::Honest;
        s.more_forever = false;
    });
    let delivered = wait_until(Duration::from_secs(60), || {
        uplink.with_outbox(|ob| ob.pending_len() == 0) && state.lock().unwrap().stored.len() == 3
    })
    .await;
    assert!(
        delivered,
        "{what}: the outbox did not drain once the server was honest"
    );
    assert_eq!(uplink.shutdown(Duration::from_secs(2)).await, 0);
}

/// What the agent read of the large answers: at most the cap (and the
/// chunk that crossed it) of each, and the connection was handed little
/// more before it hung up.
fn assert_read_within_cap(what: &str, state: &HostileShared, metrics: &AgentMetrics) {
    let (attempts, most, others) = {
        let s = state.lock().unwrap();
        let attempts = s.produced.len() as u64;
        (
            attempts,
            s.most_produced(),
            s.requests.len() as u64 - attempts,
        )
    };
    assert!(
        most <= CAP + SOCKET_SLACK,
        "{what}: one answer handed {most} bytes to the agent's connection (cap {CAP})"
    );
    let snap = metrics.snapshot("t");
    println!(
        "{what}: {attempts} answers, at most {most} bytes of one handed over, {} read",
        snap.bytes_down
    );
    assert!(
        snap.bytes_down <= attempts * (CAP + CHUNK_SLACK) + others * SMALL_ANSWER,
        "{what}: the agent read {} bytes of {attempts} large answers and {others} others",
        snap.bytes_down
    );
}

/// LCCA's plan answers past the cap (a success or an error) fail the plan
/// without being read whole; an honest planner then answers.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plan_answer_past_the_size_cap_fails_the_plan_without_being_read_whole() {
    for body in [huge(200, false), huge(200, true), huge(500, false)] {
        let (url, state) = hostile_server(Hostile {
            plan: PlanMode::Huge(body),
            ..Default::default()
        })
        .await;
        let mut planner = HttpPlanner::new(&url, Default::default());
        let (answer, mut planner) =
            tokio::task::spawn_blocking(move || (planner.plan(1, &[3, 4]), planner))
                .await
                .unwrap();
        let refused = match answer {
            Err(PlanError::Answer(AnswerError::TooLarge { .. })) => body.status == 200,
            Err(PlanError::Status { status, .. }) => status == body.status && status != 200,
            _ => false,
        };
        assert!(refused, "{body:?}: {answer:?}");
        let most = state.lock().unwrap().most_produced();
        println!("plan {body:?}: at most {most} bytes handed over");
        assert!(
            most <= CAP + SOCKET_SLACK,
            "{body:?}: the plan answer handed {most} bytes to the planner's connection (cap {CAP})"
        );
        set(&state, |s| s.plan = PlanMode::Honest);
        let plan = tokio::task::spawn_blocking(move || planner.plan(1, &[3, 4]))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(plan.route.last(), Some(&4));
    }
}

/// Every answer says `more: true`, with something new on each page or with
/// nothing: the agent pulls at most a few pages per decision, decides on,
/// and every observation is acknowledged.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_that_always_says_more_gets_a_few_pages_per_decision() {
    for grow in [false, true] {
        let (url, state) = hostile_server(Hostile {
            more_forever: true,
            grow_per_page: u32::from(grow),
            ..Default::default()
        })
        .await;
        let (s, _) = greedy_run(&url, &state, 300).await;
        let m = &s.metrics;
        assert_eq!(
            (s.stop, m.decisions),
            (StopReason::MaxDecisions, 300),
            "grow {grow}"
        );
        let st = state.lock().unwrap();
        let pages = st.count(Route::Get(0));
        println!(
            "more forever, grow {grow}: {pages} pages, {} requests for {} decisions; {} deferred, {} refused",
            st.requests.len(),
            m.decisions,
            m.pages_deferred,
            m.answers_refused
        );
        assert!(
            pages <= PAGES * (m.decisions as usize + 1),
            "grow {grow}: {pages} pages for {} decisions",
            m.decisions
        );
        assert_eq!(s.unacked_at_exit, 0, "grow {grow}");
        assert_eq!(st.stored.len() as u64, m.observations, "grow {grow}");
        assert_eq!(m.observations_acked, m.observations, "grow {grow}");
        assert!(m.observations >= 45, "grow {grow}: {m:?}");
        if grow {
            // every page brought something: the budget ended each decision's paging
            assert!(m.pages_deferred > 0, "{m:?}");
            assert!(
                m.replica_version <= pages as u64 + st.complex.version(),
                "{m:?}"
            );
        } else {
            // a `more` that brings nothing is refused, and retried with backoff
            assert!(m.answers_refused > 0, "{m:?}");
            assert_eq!(m.last_server_condition, Some(ServerCondition::NoProgress));
        }
    }
}

/// Pages without end, each with a page's worth of new simplices: the
/// replica fills to its cap and no further, paging stops there, the run
/// decides on, and every observation is acknowledged.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_endless_complex_fills_the_replica_to_its_cap_and_no_further() {
    let (url, state) = hostile_server(Hostile {
        more_forever: true,
        grow_per_page: MAX_DELTA_SIMPLICES as u32,
        complex: LandmarkComplex::without_homology(),
        ..Default::default()
    })
    .await;
    let (s, _) = greedy_run(&url, &state, 300).await;
    let m = &s.metrics;
    assert_eq!((s.stop, m.decisions), (StopReason::MaxDecisions, 300));
    assert_eq!(m.replica_version, MAX_REPLICA_SIMPLICES);
    assert_eq!(m.last_server_condition, Some(ServerCondition::ReplicaFull));
    let st = state.lock().unwrap();
    let pages = st.count(Route::Get(0));
    // the pages it takes to fill the cap, and at most one decision's more
    let to_fill = MAX_REPLICA_SIMPLICES.div_ceil(MAX_DELTA_SIMPLICES as u64) as usize;
    println!(
        "endless complex: {pages} pages, replica {} simplices, server {}",
        m.replica_version,
        st.complex.version()
    );
    assert!(
        pages <= to_fill + PAGES,
        "{pages} pages, {to_fill} fill the replica"
    );
    let answers = (pages + st.count(Route::Post)) as u64;
    assert!(m.bytes_down <= answers * CAP, "{m:?}");
    assert_eq!(s.unacked_at_exit, 0);
    assert_eq!(st.stored.len() as u64, m.observations);
    assert_eq!(m.observations_acked, m.observations);
}

/// 409 `ahead_of_server` to every post: resyncs back off (each gap at
/// least the backoff's floor), the observations stay in the outbox, and an
/// honest server then gets each once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ahead_of_server_forever_costs_resyncs_that_back_off() {
    let (url, state) = hostile_server(Hostile {
        post: PostMode::AheadForever,
        ..Default::default()
    })
    .await;
    let metrics = Arc::new(AgentMetrics::new());
    let (base, max) = (Duration::from_millis(20), Duration::from_millis(320));
    let uplink = Uplink::start(
        Outbox::new(1),
        uplink_config(&url, 20, 320),
        metrics.clone(),
    );
    for i in 0..5u32 {
        uplink.push(&[i, i + 1]);
    }
    let seen = wait_until(Duration::from_secs(60), || {
        state.lock().unwrap().resyncs().len() >= 8
    })
    .await;
    let (resyncs, posts) = {
        let s = state.lock().unwrap();
        (s.resyncs(), s.count(Route::Post))
    };
    assert!(seen, "only {} resyncs in 60 s", resyncs.len());
    println!(
        "ahead forever: {} resyncs, {posts} posts over {:?}",
        resyncs.len(),
        resyncs[resyncs.len() - 1] - resyncs[0]
    );
    assert_backs_off("resyncs", &resyncs, base, max);
    // one post (answered 409) per resync, and the first
    assert!(
        posts <= resyncs.len() + 1,
        "{posts} posts for {} resyncs",
        resyncs.len()
    );
    assert_eq!(uplink.with_outbox(|ob| ob.pending_len()), 5);
    let snap = metrics.snapshot("t");
    assert!(snap.resyncs >= 8);
    assert_eq!(
        snap.last_server_condition,
        Some(ServerCondition::AheadOfServer)
    );
    set(&state, |s| s.post = PostMode::Honest);
    let delivered = wait_until(Duration::from_secs(60), || {
        state.lock().unwrap().stored.len() == 5
    })
    .await;
    assert!(delivered);
    assert_eq!(uplink.shutdown(Duration::from_secs(2)).await, 0);
}

/// An ack whose counts do not add up to what was sent acknowledges nothing:
/// the observations stay in the outbox and are resent with backoff.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_ack_whose_counts_do_not_add_up_acknowledges_nothing() {
    let (url, state) = hostile_server(Hostile {
        post: PostMode::Spoiled(Spoil::CountsDoNotAdd),
        ..Default::default()
    })
    .await;
    let metrics = Arc::new(AgentMetrics::new());
    let uplink = Uplink::start(
        Outbox::new(1),
        uplink_config(&url, 10, 160),
        metrics.clone(),
    );
    for i in 0..5u32 {
        uplink.push(&[i, i + 1]);
    }
    let seen = wait_until(Duration::from_secs(60), || {
        state.lock().unwrap().count(Route::Post) >= 6
    })
    .await;
    assert!(seen);
    assert_eq!(uplink.with_outbox(|ob| ob.pending_len()), 5);
    let posts = state.lock().unwrap().times(Route::Post);
    assert_backs_off(
        "posts",
        &posts,
        Duration::from_millis(10),
        Duration::from_millis(160),
    );
    set(&state, |s| s.post = PostMode::Honest);
    assert!(
        wait_until(Duration::from_secs(60), || uplink
            .with_outbox(|ob| ob.pending_len() == 0))
        .await
    );
    assert_eq!(state.lock().unwrap().stored.len(), 5);
    // what the refused acks counted is resent, not taken as another agent's
    assert_eq!(metrics.snapshot("t").seq_collisions, 0);
    assert_eq!(uplink.shutdown(Duration::from_secs(2)).await, 0);
}

/// Acks with a version behind the request, an update that starts elsewhere,
/// or a delta that does not apply: each costs a resync, the resyncs back off,
/// the run decides on, and nothing is lost.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn spoiled_acks_cost_backed_off_resyncs_and_lose_nothing() {
    for (spoil, condition) in [
        (Spoil::VersionBehind, ServerCondition::WrongVersion),
        (Spoil::WrongFrom, ServerCondition::WrongVersion),
        (Spoil::MissingFace, ServerCondition::BadDelta),
    ] {
        let (url, state) = hostile_server(Hostile {
            post: PostMode::Spoiled(spoil),
            ..Default::default()
        })
        .await;
        let (s, decided_at) = greedy_run(&url, &state, 300).await;
        let m = &s.metrics;
        assert_eq!(
            (s.stop, m.decisions),
            (StopReason::MaxDecisions, 300),
            "{spoil:?}"
        );
        assert_eq!(s.unacked_at_exit, 0, "{spoil:?}");
        assert_eq!(m.last_server_condition, Some(condition), "{spoil:?}");
        let st = state.lock().unwrap();
        assert_eq!(st.stored.len() as u64, m.observations, "{spoil:?}");
        let resyncs = st.resyncs();
        assert!(!resyncs.is_empty(), "{spoil:?}: never resynced");
        assert_eq!(m.resyncs, resyncs.len() as u64, "{spoil:?}");
        // while deciding (the final flush retries at short intervals until its deadline)
        println!(
            "{spoil:?}: {} resyncs, {} requests, {} observations, all acknowledged",
            resyncs.len(),
            st.requests.len(),
            m.observations
        );
        let deciding: Vec<Instant> = resyncs.into_iter().filter(|t| *t < decided_at).collect();
        assert_backs_off(
            &format!("{spoil:?}"),
            &deciding,
            Duration::from_millis(50),
            Duration::from_secs(5),
        );
        assert!(st.count(Route::Get(0)) <= PAGES * (m.decisions as usize + 1));
    }
}

/// The binary against a 409 `ahead_of_server` forever: its `/metrics` and
/// its summary line count the resyncs and name the condition, decisions go
/// on, nothing is counted as acknowledged, and the resync log line is rate
/// limited.
#[test]
fn the_binary_reports_resyncs_and_logs_them_sparingly() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (sim, server, state) = rt.block_on(async {
        let (sim, _) = fake_sim(u64::MAX, 40).await;
        let (server, state) = hostile_server(Hostile {
            post: PostMode::AheadForever,
            ..Default::default()
        })
        .await;
        (sim, server, state)
    });
    let metrics_addr = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().to_string()
    };
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_lcx-agent"))
        .args(["--policy", "greedy", "--sim", &sim, "--server", &server])
        .args(["--sim-transport", "http", "--metrics-listen", &metrics_addr])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let page = || {
        rt.block_on(async {
            reqwest::get(format!("http://{metrics_addr}/metrics"))
                .await
                .ok()?
                .text()
                .await
                .ok()
        })
        .unwrap_or_default()
    };
    let t = Instant::now();
    let mut last = String::new();
    while series(&last, "lcx_agent_resyncs_total") < 6 && t.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(100));
        last = page();
    }
    let before = series(&last, "lcx_agent_decisions_total");
    std::thread::sleep(Duration::from_millis(300));
    let later = page();
    let pid = child.id().to_string();
    let killed = std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap();
    assert!(killed.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        series(&last, "lcx_agent_resyncs_total") >= 6,
        "{last}\n{stderr}"
    );
    assert!(
        series(&later, "lcx_agent_decisions_total") > before,
        "decisions stopped: {later}"
    );
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    let resyncs = v["resyncs"].as_u64().unwrap();
    assert!(resyncs >= 6, "{v}");
    assert_eq!(v["observations_acked"], 0, "{v}");
    assert!(v["unacked_at_exit"].as_u64().unwrap() > 0, "{v}");
    assert_eq!(
        resyncs as usize,
        state.lock().unwrap().resyncs().len(),
        "{v}"
    );
    let lines = stderr.lines().filter(|l| l.contains("resync")).count();
    println!(
        "binary, ahead forever: {resyncs} resyncs, {lines} resync lines, {} decisions",
        v["decisions"]
    );
    let allowed = (resyncs as f64).log2().floor() as usize + 2;
    assert!(
        lines <= allowed,
        "{lines} resync lines for {resyncs} resyncs (at most {allowed}):\n{stderr}"
    );
    drop(rt);
}
