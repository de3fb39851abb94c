//! The `lcx-agent` binary and the in-process runner against a fake sim and a
//! lossy fake server.

mod common;

use std::process::Command;
use std::sync::Arc;
use std::time::Duration;

use common::{Faults, fake_server, fake_sim, models_dir, start_server, start_server_with_tokens};
use lcx_agent::metrics::AgentMetrics;
use lcx_agent::policy::greedy::GreedyPolicy;
use lcx_agent::policy::onnx::{OnnxOptions, OnnxPolicy};
use lcx_agent::policy::{Action, ActionMask, Policy, PolicyError, Sensed};
use lcx_agent::runner::{RunConfig, RunError, run};
use lcx_proto::agent_api::StopReason;
use tokio::sync::watch;

const BIN: &str = env!("CARGO_BIN_EXE_lcx-agent");

fn closed_port_url() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("http://{}", l.local_addr().unwrap())
}

#[test]
fn missing_model_file_exits_non_zero_with_a_message() {
    let out = Command::new(BIN)
        .args([
            "--policy",
            "/nonexistent/model.onnx",
            "--sim",
            &closed_port_url(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/model.onnx") && err.contains("does not exist"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn wrong_shaped_model_exits_non_zero_naming_the_tensor_and_shapes() {
    let model = models_dir().join("test-wrong-shape.onnx");
    let out = Command::new(BIN)
        .args([
            "--policy",
            model.to_str().unwrap(),
            "--sim",
            &closed_port_url(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("obs_0")
            && err.contains("[batch, 4, 20, 20]")
            && err.contains("[batch, 4, 30, 30]"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn missing_onnx_runtime_says_how_to_get_it() {
    let model = models_dir().join("test-policy.onnx");
    let dir = tempfile::tempdir().unwrap();
    // from a folder with no .venv above it, and a copy of the binary outside the repo
    let exe = dir.path().join("lcx-agent");
    // a hard link is cheap and keeps its own path for current_exe(); copy across file systems
    if std::fs::hard_link(BIN, &exe).is_err() {
        std::fs::copy(BIN, &exe).unwrap();
    }
    let out = Command::new(&exe)
        .current_dir(dir.path())
        .env_remove("ORT_DYLIB_PATH")
        .args([
            "--policy",
            model.to_str().unwrap(),
            "--sim",
            &closed_port_url(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("scripts/setup-python.sh")
            && err.contains("pip install onnxruntime==1.31.1")
            && err.contains("ORT_DYLIB_PATH"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // a bad ORT_DYLIB_PATH is reported as such
    let out = Command::new(&exe)
        .current_dir(dir.path())
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so.1.31.1")
        .args([
            "--policy",
            model.to_str().unwrap(),
            "--sim",
            &closed_port_url(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("ORT_DYLIB_PATH=/nonexistent/libonnxruntime.so.1.31.1"),
        "{err}"
    );
    // a file that is not a library
    let fake = dir.path().join("libonnxruntime.so.1.31.1");
    std::fs::write(&fake, b"nope").unwrap();
    let out = Command::new(&exe)
        .current_dir(dir.path())
        .env("ORT_DYLIB_PATH", &fake)
        .args([
            "--policy",
            model.to_str().unwrap(),
            "--sim",
            &closed_port_url(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("loading ONNX Runtime from") && !err.contains("panicked"),
        "{err}"
    );
}

#[test]
fn unreachable_sim_exits_non_zero_after_retries() {
    let out = Command::new(BIN)
        .args([
            "--policy",
            "greedy",
            "--sim",
            &closed_port_url(),
            "--register-attempts",
            "3",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("lcx-agent: error: the sim at ")
            && last.contains("unreachable after 3 attempts: "),
        "{err}"
    );
    // each cause once
    assert_eq!(last.matches("Connection refused").count(), 1, "{last}");
}

/// A policy whose every decision fails as a broken model run would.
struct FailingInference;

impl Policy for FailingInference {
    fn name(&self) -> &str {
        "failing"
    }
    fn decide(&mut self, _: &Sensed<'_>, _: ActionMask) -> Result<Action, PolicyError> {
        Err(PolicyError::Inference(ort::Error::new(
            "Non-zero status code returned while running Conv node",
        )))
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failing_inference_ends_the_run_with_each_cause_once() {
    // ort::Error::new needs ONNX Runtime loaded
    lcx_agent::runtime::environment().unwrap();
    let (sim, _sim_state) = fake_sim(10_000, 50).await;
    let (server, _server_state) = fake_server(Faults::default(), 1).await;
    let (_tx, rx) = watch::channel(false);
    let e = run(
        quick(&sim, &server, 100),
        Box::new(FailingInference),
        Arc::new(AgentMetrics::new()),
        rx,
    )
    .await
    .unwrap_err();
    assert!(matches!(e, RunError::Policy(_)), "{e:?}");
    // as the binary prints it (anyhow's chain, `{:#}`)
    assert_eq!(
        format!("{:#}", anyhow::Error::from(e)),
        "the policy failed: inference failed: Non-zero status code returned while running Conv node"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lcca_run_observes_once_per_segment() {
    let (sim, _sim_state) = fake_sim(10_000, 50).await;
    let (server, server_state) = fake_server(Faults::default(), 1).await;
    let metrics = Arc::new(AgentMetrics::new());
    let policy = lcx_agent::PolicySpec::Lcca
        .build(&OnnxOptions::default(), 3, Some(&server))
        .unwrap();
    let (_tx, rx) = watch::channel(false);
    let s = run(quick(&sim, &server, 6000), policy, metrics, rx)
        .await
        .unwrap();
    assert_eq!(s.metrics.policy, "lcca");
    let st = server_state.lock().unwrap();
    assert_eq!(st.observations.len() as u64, s.metrics.observations);
    // 6000 decisions of 0.1 s; segments last 0.5 .. 50 s
    assert!(s.metrics.observations >= 12, "{:?}", s.metrics);
    assert!(st.plan_requests > 0, "never asked for a plan");
}

fn quick(sim: &str, server: &str, n: u64) -> RunConfig {
    let mut c = RunConfig::new(sim, server);
    c.max_decisions = Some(n);
    c.server_timeout = Duration::from_millis(300);
    c.final_flush = Duration::from_secs(10);
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn greedy_run_delivers_every_observation_through_a_lossy_server() {
    let (sim, sim_state) = fake_sim(10_000, 50).await;
    let faults = Faults {
        drop_before: 0.3,
        lose_ack: 0.2,
        hang: 0.0,
        hang_for: Duration::ZERO,
    };
    let (server, server_state) = fake_server(faults, 7).await;
    let metrics = Arc::new(AgentMetrics::new());
    let (_tx, rx) = watch::channel(false);
    let s = run(
        quick(&sim, &server, 200),
        Box::new(GreedyPolicy::new(1)),
        metrics.clone(),
        rx,
    )
    .await
    .unwrap();
    assert_eq!(s.stop, StopReason::MaxDecisions);
    assert_eq!(s.metrics.decisions, 200);
    assert_eq!(sim_state.lock().unwrap().acts, 200);
    assert_eq!(s.unacked_at_exit, 0);
    let st = server_state.lock().unwrap();
    assert!(st.failed > 0);
    // greedy observes whenever an undetected landmark is in sight: a new
    // landmark enters the window each tick until all 50 were seen
    assert!(s.metrics.observations >= 45, "{:?}", s.metrics);
    assert_eq!(st.observations.len() as u64, s.metrics.observations);
    assert_eq!(s.metrics.observations_acked, s.metrics.observations);
    // every landmark in sight got into the complex
    assert_eq!(st.complex.counts()[0], 50);
    // the replica is a subset of the server's complex
    assert!(s.replica_counts[0] <= 50);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn onnx_run_ends_when_the_sim_is_done() {
    let (sim, _sim_state) = fake_sim(60, 30).await;
    let (server, server_state) = fake_server(Faults::default(), 1).await;
    let metrics = Arc::new(AgentMetrics::new());
    let policy = OnnxPolicy::load(
        models_dir().join("test-policy.onnx"),
        &OnnxOptions::default(),
    )
    .unwrap();
    let (_tx, rx) = watch::channel(false);
    let s = run(quick(&sim, &server, 1000), Box::new(policy), metrics, rx)
        .await
        .unwrap();
    assert_eq!(s.stop, StopReason::SimDone);
    assert_eq!(s.metrics.decisions, 60);
    assert!(s.metrics.inference.count == 60 && s.metrics.inference.p50_us > 0.0);
    assert_eq!(
        server_state.lock().unwrap().observations.len() as u64,
        s.metrics.observations
    );
    assert!(s.metrics.observations > 0, "the test model never observed");
}

#[test]
fn binary_runs_stops_on_sigterm_and_prints_one_json_summary() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (sim, server) = rt.block_on(async {
        let (sim, _) = fake_sim(u64::MAX, 40).await;
        let (server, _) = fake_server(Faults::default(), 1).await;
        (sim, server)
    });
    let model = models_dir().join("test-policy.onnx");
    let metrics_addr = closed_port_url().trim_start_matches("http://").to_string();
    let child = Command::new(BIN)
        .args([
            "--policy",
            model.to_str().unwrap(),
            "--sim",
            &sim,
            "--server",
            &server,
            "--stochastic",
            "--metrics-listen",
            &metrics_addr,
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // wait (bounded) until it has made some decisions, read from its /metrics
    let t = std::time::Instant::now();
    let decisions = |body: &str| -> u64 {
        body.lines()
            .find(|l| l.starts_with("lcx_agent_decisions_total"))
            .and_then(|l| l.rsplit(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    loop {
        let body = rt
            .block_on(async {
                reqwest::get(format!("http://{metrics_addr}/metrics"))
                    .await
                    .ok()?
                    .text()
                    .await
                    .ok()
            })
            .unwrap_or_default();
        if decisions(&body) > 20 {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "no decisions after 60 s: {body}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // SIGTERM
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "{stdout}");
    let v: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    assert_eq!(v["event"], "agent_summary");
    assert_eq!(v["stop"], "shutdown");
    assert!(v["decisions"].as_u64().unwrap() > 10, "{v}");
    assert_eq!(v["unacked_at_exit"], 0);
    assert_eq!(v["observations"], v["observations_acked"]);
    assert!(v["inference"]["p99_us"].as_f64().unwrap() > 0.0);
    drop(rt);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_endpoint_serves_prometheus_text() {
    let metrics = Arc::new(AgentMetrics::new());
    AgentMetrics::add(&metrics.decisions, 5);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (tx, rx) = watch::channel(false);
    let h = tokio::spawn(lcx_agent::metrics::serve(
        listener,
        metrics,
        "greedy".into(),
        rx,
    ));
    let body = reqwest::get(format!("http://{addr}/metrics"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        body.contains("lcx_agent_decisions_total{agent=\"0\",policy=\"greedy\"} 5"),
        "{body}"
    );
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

#[test]
fn a_sim_lost_mid_run_exits_non_zero_after_flushing_and_printing_the_summary() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (sim, server, server_state) = rt.block_on(async {
        let (sim, sim_state) = fake_sim(u64::MAX, 40).await;
        sim_state.lock().unwrap().fail_after = Some(100);
        let (server, server_state) = fake_server(Faults::default(), 1).await;
        (sim, server, server_state)
    });
    let out = Command::new(BIN)
        .args([
            "--policy",
            "greedy",
            "--sim",
            &sim,
            "--server",
            &server,
            "--sim-give-up",
            "0.5",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stderr.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("lcx-agent: error: the sim at ")
            && last.contains(" s in a row: sim answered 503"),
        "{stderr}"
    );
    assert_eq!(last.matches("503").count(), 1, "{last}");
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(v["stop"], "sim_lost");
    assert_eq!(v["decisions"], 101);
    assert_eq!(v["unacked_at_exit"], 0);
    assert_eq!(
        server_state.lock().unwrap().observations.len() as u64,
        v["observations"].as_u64().unwrap()
    );
    drop(rt);
}

/// Someone else holds this agent's seqs with other landmarks (docs/reliability.md, D4):
/// the agent must fail, not count its refused observations as acknowledged.
#[test]
fn pre_claimed_seqs_end_the_run_as_an_error_with_nothing_counted_as_acknowledged() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (sim, server, stop_server) = rt.block_on(async {
        let (sim, _) = fake_sim(u64::MAX, 40).await;
        let (addr, stop, _task) = start_server(dir.path().join("lcx.db")).await;
        let server = format!("http://{addr}");
        // A hostile client claims agent 7's first 50 seqs.
        let client = reqwest::Client::new();
        for seq in 1..=50u64 {
            let body = serde_json::json!({"agent": 7, "observations": [{"seq": seq, "landmarks": [900_000 + seq]}]});
            let resp = client.post(format!("{server}/v1/observations")).json(&body).send().await.unwrap();
            assert_eq!(resp.status(), 200);
        }
        (sim, server, stop)
    });
    let out = run_agent(
        &[
            "--policy",
            "greedy",
            "--sim",
            &sim,
            "--server",
            &server,
            "--agent-id",
            "7",
        ],
        &[],
    );
    assert!(!out.status.success(), "the agent exited 0");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stderr.lines().last().unwrap_or_default();
    assert!(last.contains("refused") && last.contains("seq"), "{stderr}");
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(v["stop"], "server_refused");
    assert_eq!(
        v["observations_acked"], 0,
        "refused observations counted as acknowledged: {v}"
    );
    assert!(v["unacked_at_exit"].as_u64().unwrap() > 0, "{v}");
    let _ = stop_server.send(());
    drop(rt);
}

/// Runs the agent binary with `args` and `envs` until it exits (at most 60 s).
fn run_agent(args: &[&str], envs: &[(&str, &str)]) -> std::process::Output {
    let mut child = Command::new(BIN)
        .args(args)
        .envs(envs.iter().copied())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while child.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            panic!("the agent did not end its run");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn against_a_server_with_tokens_an_agent_posts_with_its_own_and_only_with_it() {
    use lcx_common::tokens::Tokens;
    let rt = tokio::runtime::Runtime::new().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let tokens = Tokens::generate([7, 8]).unwrap();
    let file = dir.path().join("tokens");
    tokens.write(&file).unwrap();
    let (sim, server, stop_server) = rt.block_on(async {
        let (sim, _) = fake_sim(u64::MAX, 40).await;
        let (addr, stop, _task) =
            start_server_with_tokens(dir.path().join("lcx.db"), Some(tokens.clone())).await;
        (sim, format!("http://{addr}"), stop)
    });
    let base = ["--policy", "greedy", "--sim", &sim, "--server", &server];
    let with = |extra: &[&'static str]| -> Vec<&str> {
        base.iter().copied().chain(extra.iter().copied()).collect()
    };
    // no token: refused, nothing counted as acknowledged, non-zero exit
    let out = run_agent(&with(&["--agent-id", "7"]), &[]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("401"), "{stderr}");
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(
        (v["stop"].as_str(), v["observations_acked"].as_u64()),
        (Some("server_refused"), Some(0)),
        "{v}"
    );
    // agent 8 with agent 7's token: refused as posting as another agent
    let out = run_agent(
        &with(&["--agent-id", "8"]),
        &[("LCX_TOKEN", tokens.get(7).unwrap())],
    );
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("403") && stderr.contains("belongs to agent 7"),
        "{stderr}"
    );
    // its own token, from the file by its id: observations acknowledged
    let file_arg = file.display().to_string();
    let mut args = with(&["--agent-id", "7", "--max-decisions", "300"]);
    args.extend(["--tokens-file", &file_arg]);
    let out = run_agent(&args, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert!(v["observations_acked"].as_u64().unwrap() > 0, "{v}");
    // an id the file does not hold: a clear error before any request
    let mut args = with(&["--agent-id", "9"]);
    args.extend(["--tokens-file", &file_arg]);
    let out = run_agent(&args, &[]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no token for agent 9"), "{stderr}");
    let _ = stop_server.send(());
    drop(rt);
}
