//! A lockstep run is a function of its seed, binaries and policy: `lcx up`
//! twice with one seed, once with every process pinned to one CPU and once
//! unpinned with a fault proxy that delays every server request by 5-15 ms,
//! writes byte-identical curve.csv files (counts, communication and the tick
//! of every observation) and the same ticks to the target.
//!
//! Without the agents settling their exchanges before acting and the sim
//! answering them in id order, the delayed run's agents decide on replicas
//! that miss their last answers, and the two curves part within a few
//! dozen observations.

use std::path::Path;
use std::process::Command;

use lcx_tests::{binary, repo_root};

const TARGET: &str = "150";

fn up(policy: &str, out: &Path, extra: &[&str]) -> serde_json::Value {
    let output = Command::new(binary("lcx"))
        .args(["up", "--quiet", "--seed", "4", "--observations", TARGET])
        .args(["--policy", policy, "--out"])
        .arg(out)
        .args(extra)
        .output()
        .expect("lcx runs");
    assert!(
        output.status.success(),
        "lcx up {extra:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&output.stderr),
        String::from_utf8_lossy(&output.stdout)
    );
    let summary = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    serde_json::from_str(&summary).expect("summary.json parses")
}

fn same_run_pinned_and_delayed(policy: &str) {
    let dir = tempfile::tempdir().unwrap();
    let (pinned, delayed) = (dir.path().join("pinned"), dir.path().join("delayed"));
    let a = up(policy, &pinned, &["--cpus", "0"]);
    let b = up(policy, &delayed, &["--faults", "delay=5ms,jitter=10ms"]);
    let curve_a = std::fs::read_to_string(pinned.join("curve.csv")).unwrap();
    let curve_b = std::fs::read_to_string(delayed.join("curve.csv")).unwrap();
    let rows = curve_a.lines().filter(|l| !l.starts_with('#')).count() - 1;
    assert_eq!(rows.to_string(), TARGET, "the curve stops at the target");
    if curve_a != curve_b {
        let first = curve_a
            .lines()
            .zip(curve_b.lines())
            .find(|(x, y)| x != y)
            .map(|(x, y)| format!("pinned: {x}\ndelayed: {y}"))
            .unwrap_or_else(|| "one curve is longer".into());
        panic!("{policy}: the curves differ; first difference\n{first}");
    }
    assert_eq!(a["ticks_at_target"], b["ticks_at_target"]);
    assert!(a["ticks_at_target"].as_u64().is_some_and(|t| t > 0), "{a}");
    // the delay did reach the agents' requests
    assert!(
        b["faults"]["counters"]["delayed"].as_u64().unwrap_or(0) > 0,
        "the proxy delayed nothing: {}",
        b["faults"]
    );
}

#[test]
fn lcca_runs_are_byte_identical_pinned_and_with_a_slow_server() {
    same_run_pinned_and_delayed("lcca");
}

#[test]
fn shipped_policy_runs_are_byte_identical_pinned_and_with_a_slow_server() {
    let model = repo_root().join("models/policy.onnx");
    same_run_pinned_and_delayed(model.to_str().unwrap());
}
