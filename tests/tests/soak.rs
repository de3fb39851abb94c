//! The short soak of README's test command: `lcx soak` over the real
//! binaries (debug builds) with 30% of requests and 30% of answers dropped,
//! delays and resets, the server SIGKILLed and restarted twice, an agent
//! SIGKILLed and replaced; then nothing acknowledged may be missing, the
//! server's complex must be the complex of what it stored, and every
//! replica a prefix of the server's log. The long soak is
//! `scripts/soak.sh` (docs/reliability.md).

use std::process::Command;

use lcx_tests::{bin_dir, binary};

fn soak(agents: u32, observations: u32) -> serde_json::Value {
    let out = tempfile::tempdir().unwrap();
    let status = Command::new(binary("lcx"))
        .args([
            "soak",
            "--server-kills",
            "2",
            "--agent-kills",
            "1",
            "--max-seconds",
            "240",
        ])
        .args([
            "--agents",
            &agents.to_string(),
            "--observations",
            &observations.to_string(),
        ])
        .arg("--out")
        .arg(out.path())
        .arg("--bin-dir")
        .arg(bin_dir())
        .status()
        .expect("lcx runs");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.path().join("soak.json")).expect("soak.json"))
            .unwrap();
    assert!(status.success(), "the soak failed: {report:#}");
    report
}

fn check(report: &serde_json::Value, observations: u64) {
    assert_eq!(report["failures"], serde_json::json!([]), "{report:#}");
    assert_eq!(report["lost"], 0, "{report:#}");
    assert_eq!(report["panics"], 0, "{report:#}");
    assert_eq!(
        (
            report["server_kills"].as_u64(),
            report["agent_kills"].as_u64()
        ),
        (Some(2), Some(1))
    );
    let stored = report["stored"].as_u64().unwrap();
    assert!(stored >= observations, "{report:#}");
    assert_eq!(
        stored,
        report["logged"].as_u64().unwrap() - report["died_in_outbox"].as_u64().unwrap(),
        "{report:#}"
    );
    // the faults really happened
    let c = &report["proxy"]["counters"];
    for key in [
        "dropped_requests",
        "dropped_responses",
        "resets",
        "duplicates",
    ] {
        assert!(c[key].as_u64().unwrap() > 0, "no {key}: {report:#}");
    }
}

#[test]
fn four_agents_under_drops_resets_and_kills_lose_nothing() {
    check(&soak(4, 400), 400);
}

#[test]
fn thirty_two_agents_under_drops_resets_and_kills_lose_nothing() {
    check(&soak(32, 600), 600);
}
