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
//!
//! The LCCA curve is also compared with a committed one,
//! `tests/fixtures/lockstep-lcca-seed4.csv`, so that "the same on any
//! machine" is checked across machines, not only between two runs on one.
//! A change that means to change the run rewrites it:
//! `LCX_WRITE_FIXTURES=1 cargo test -p lcx-tests --test lockstep_determinism`.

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

/// The first line where `a` and `b` differ, both sides shown.
fn first_difference(a: &str, b: &str, names: [&str; 2]) -> String {
    a.lines()
        .zip(b.lines())
        .enumerate()
        .find(|(_, (x, y))| x != y)
        .map(|(i, (x, y))| format!("line {}: {}: {x}\n{}: {y}", i + 1, names[0], names[1]))
        .unwrap_or_else(|| "one curve is longer".into())
}

/// Returns the pinned run's curve.csv.
fn same_run_pinned_and_delayed(policy: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let (pinned, delayed) = (dir.path().join("pinned"), dir.path().join("delayed"));
    let a = up(policy, &pinned, &["--cpus", "0"]);
    let b = up(policy, &delayed, &["--faults", "delay=5ms,jitter=10ms"]);
    let curve_a = std::fs::read_to_string(pinned.join("curve.csv")).unwrap();
    let curve_b = std::fs::read_to_string(delayed.join("curve.csv")).unwrap();
    let rows = curve_a.lines().filter(|l| !l.starts_with('#')).count() - 1;
    assert_eq!(rows.to_string(), TARGET, "the curve stops at the target");
    if curve_a != curve_b {
        let first = first_difference(&curve_a, &curve_b, ["pinned", "delayed"]);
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
    curve_a
}

#[test]
fn lcca_runs_are_byte_identical_pinned_and_with_a_slow_server_and_to_the_committed_curve() {
    let curve = same_run_pinned_and_delayed("lcca");
    let fixture = repo_root().join("tests/fixtures/lockstep-lcca-seed4.csv");
    if std::env::var_os("LCX_WRITE_FIXTURES").is_some() {
        std::fs::write(&fixture, &curve).unwrap();
        eprintln!("wrote {}", fixture.display());
    }
    let committed =
        std::fs::read_to_string(&fixture).unwrap_or_else(|e| panic!("{}: {e}", fixture.display()));
    if curve != committed {
        let first = first_difference(&committed, &curve, ["committed", "this machine"]);
        panic!(
            "the lockstep LCCA run differs from the committed curve {}; first difference\n{first}",
            fixture.display()
        );
    }
}

#[test]
fn shipped_policy_runs_are_byte_identical_pinned_and_with_a_slow_server() {
    let model = repo_root().join("models/policy.onnx");
    same_run_pinned_and_delayed(model.to_str().unwrap());
}
