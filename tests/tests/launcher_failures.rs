//! `lcx up` when things go wrong, through the real binaries:
//! - a server killed mid-run: `lcx up` exits non-zero, prints the failure
//!   it recorded, and still writes summary.json and the curve it last read;
//! - `lcx up` itself killed with SIGKILL: its children (server, sim, agents)
//!   stop by themselves instead of running on as orphans.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use lcx_tests::{bin_dir, binary, strip_ansi};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

/// `lcx up` with LCCA agents (no ONNX Runtime needed) and a target it will
/// not reach within the test, in `out`.
fn start_up(out: &Path) -> Child {
    start_up_with(out, &["--observations", "100000000"])
}

/// `lcx up` with LCCA agents and `extra` flags, in `out`.
fn start_up_with(out: &Path, extra: &[&str]) -> Child {
    Command::new(binary("lcx"))
        .args(["up", "--policy", "lcca", "--quiet", "--max-seconds", "120"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .arg("--bin-dir")
        .arg(bin_dir())
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("lcx starts")
}

/// Live (not zombie) processes whose parent is `parent`, with their command names.
fn children(parent: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // pid (comm) state ppid ...
        let Some(close) = stat.rfind(')') else {
            continue;
        };
        let comm = stat[stat.find('(').unwrap_or(0) + 1..close].to_owned();
        let rest: Vec<&str> = stat[close + 1..].split_whitespace().collect();
        if rest.len() > 1 && rest[0] != "Z" && rest[1].parse::<u32>().ok() == Some(parent) {
            out.push((pid, comm));
        }
    }
    out
}

fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            s.rfind(')')
                .is_some_and(|i| !s[i + 1..].trim_start().starts_with('Z'))
        })
        .unwrap_or(false)
}

/// A generous deadline: it only catches a run that hangs.
const HANG: Duration = Duration::from_secs(120);

/// Waits until `lcx` has started its server, sim and 4 agents, the server
/// holds a few observations, and `lcx up`'s watch has read the curve since;
/// returns the children.
fn wait_until_running(lcx: &Child, out: &Path) -> Vec<(u32, String)> {
    let deadline = Instant::now() + HANG;
    let (kids, server) = loop {
        let kids = children(lcx.id());
        let agents = kids
            .iter()
            .filter(|(_, c)| c.starts_with("lcx-agent"))
            .count();
        let server = std::fs::read_to_string(out.join("server.log"))
            .ok()
            .and_then(|log| server_url(&log));
        if let Some(server) = server
            && agents == 4
            && kids.len() >= 6
        {
            break (kids, server);
        }
        assert!(Instant::now() < deadline, "the run did not start: {kids:?}");
        std::thread::sleep(Duration::from_millis(200));
    };
    let http = reqwest::blocking::Client::builder()
        .timeout(Duration::from_secs(5))
        .build()
        .unwrap();
    let until = |what: &str, done: &dyn Fn() -> bool| {
        while !done() {
            assert!(Instant::now() < deadline, "{what} within {HANG:?}");
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    until("the server held no observations", &|| {
        observations(&http, &server) >= 5
    });
    let reads = curve_reads(&http, &server);
    until("lcx up's watch did not read the curve", &|| {
        curve_reads(&http, &server) > reads
    });
    kids
}

/// The server's URL from its log line `lcx-server listening addr=HOST:PORT`.
fn server_url(log: &str) -> Option<String> {
    let log = strip_ansi(log);
    let line = log.lines().find(|l| l.contains("lcx-server listening"))?;
    let addr = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("addr="))?;
    Some(format!("http://{addr}"))
}

/// Observations the server holds (0 while it does not answer).
fn observations(http: &reqwest::blocking::Client, server: &str) -> u64 {
    http.get(format!("{server}/healthz"))
        .send()
        .and_then(|r| r.json::<serde_json::Value>())
        .ok()
        .and_then(|h| h["observations"].as_u64())
        .unwrap_or(0)
}

/// Answered `GET /complex/curve` requests, by the server's own counter.
fn curve_reads(http: &reqwest::blocking::Client, server: &str) -> u64 {
    let text = http
        .get(format!("{server}/metrics"))
        .send()
        .and_then(|r| r.text())
        .unwrap_or_default();
    text.lines()
        .filter(|l| {
            l.starts_with("lcx_http_requests_total{")
                && l.contains(r#"route="/complex/curve""#)
                && l.contains(r#"method="GET""#)
                && l.contains(r#"status="200""#)
        })
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum::<f64>() as u64
}

/// Waits (up to [`HANG`]) until none of `kids` is alive.
fn wait_until_gone(kids: &[(u32, String)], after: &str) {
    let deadline = Instant::now() + HANG;
    loop {
        let left: Vec<&(u32, String)> = kids.iter().filter(|(pid, _)| alive(*pid)).collect();
        if left.is_empty() {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "still running {HANG:?} after {after}: {left:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn with_restart_server_a_killed_server_comes_back_and_the_run_finishes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let lcx = start_up_with(&out, &["--observations", "150", "--restart-server"]);
    let deadline = Instant::now() + HANG;
    let server = loop {
        let kids = children(lcx.id());
        let started = std::fs::read_to_string(out.join("agent-0.log"))
            .is_ok_and(|log| log.contains("registered"));
        if let Some((pid, _)) = kids.iter().find(|(_, c)| c.starts_with("lcx-server"))
            && started
        {
            break *pid;
        }
        assert!(Instant::now() < deadline, "the run did not start: {kids:?}");
        std::thread::sleep(Duration::from_millis(100));
    };
    kill(Pid::from_raw(server as i32), Signal::SIGKILL).unwrap();
    let output = lcx.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).expect("summary.json written"),
    )
    .unwrap();
    assert_eq!(summary["server_restarts"], 1, "{summary:#}");
    assert_eq!(summary["failures"], serde_json::json!([]), "{summary:#}");
    assert!(
        summary["observations"].as_u64().unwrap() >= 150,
        "{summary:#}"
    );
    // the agents' acknowledged observations all survived the kill
    for a in summary["agent_summaries"].as_array().unwrap() {
        assert_eq!(a["unacked_at_exit"], 0, "{a}");
    }
}

#[test]
fn a_killed_server_is_reported_and_the_outputs_are_still_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let lcx = start_up(&out);
    let kids = wait_until_running(&lcx, &out);
    let (server, _) = kids
        .iter()
        .find(|(_, c)| c.starts_with("lcx-server"))
        .expect("a server child");
    kill(Pid::from_raw(*server as i32), Signal::SIGKILL).unwrap();

    let output = lcx.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !output.status.success(),
        "lcx up succeeded with a dead server"
    );
    assert!(
        stderr.contains("server exited unexpectedly"),
        "the recorded failure was not printed:\n{stderr}"
    );
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).expect("summary.json written"),
    )
    .unwrap();
    let failures = summary["failures"].as_array().unwrap();
    assert!(
        failures
            .iter()
            .any(|f| f.as_str().unwrap().contains("server exited unexpectedly")),
        "{failures:?}"
    );
    assert!(
        !failures
            .iter()
            .any(|f| f.as_str().unwrap().contains('\u{1b}')),
        "colour codes in summary.json: {failures:?}"
    );
    let curve = std::fs::read_to_string(out.join("curve.csv")).expect("curve.csv written");
    assert!(
        curve.starts_with(
            "# lcx curve: drive=unity encoder=gridsensor\nobservation,c0,c1,c2,requests,bytes,b0,b1,tick\n"
        ),
        "{curve}"
    );
    assert!(
        curve.lines().count() > 2,
        "the curve read during the run was not kept:\n{curve}"
    );
    // Nothing of the run is left behind.
    wait_until_gone(&kids, "lcx exited");
}

#[test]
fn children_stop_by_themselves_when_lcx_is_killed() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut lcx = start_up(&out);
    let kids = wait_until_running(&lcx, &out);
    lcx.kill().unwrap(); // SIGKILL: no handler runs in lcx
    lcx.wait().unwrap();
    wait_until_gone(&kids, "lcx was killed");
}
