//! `lcx up --comms radio` through the real binaries: robots that reach
//! each other and the base only within radio range. Every observation a
//! robot made is in its own team replica, the base (the server) holds
//! nothing the robots' union does not, with the same landmarks; with an
//! unlimited, lossless radio the base ends with everything; and a lockstep
//! radio run is a function of its seed (the same curve and the same team
//! replicas, tags apart, pinned to one CPU and with a slow server).

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

use lcx_proto::agent_api::{ObservationRecord, TeamFile};
use lcx_proto::run_report::RunReport;
use lcx_proto::server_api::{ComplexSnapshot, Curve};
use lcx_tests::{bin_dir, binary, repo_root};

const AGENTS: u32 = 4;

fn up(out: &Path, args: &[&str]) -> RunReport {
    let output = Command::new(binary("lcx"))
        .args([
            "up",
            "--quiet",
            "--comms",
            "radio",
            "--seed",
            "2",
            "--obstacles",
            "6",
        ])
        .args(["--ticks", "900", "--max-seconds", "300", "--agents"])
        .arg(AGENTS.to_string())
        .args(args)
        .arg("--out")
        .arg(out)
        .arg("--bin-dir")
        .arg(bin_dir())
        .current_dir(repo_root())
        .output()
        .expect("lcx runs");
    assert!(
        output.status.success(),
        "lcx up {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&output.stderr),
        String::from_utf8_lossy(&output.stdout)
    );
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json is a RunReport")
}

fn team(out: &Path, i: u32) -> TeamFile {
    let path = out.join(format!("agent-{i}.team.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn logged(out: &Path, i: u32) -> Vec<ObservationRecord> {
    let path = out.join(format!("agent-{i}.jsonl"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// `(origin, seq) -> landmarks` of every observation the team replicas hold.
fn union(out: &Path) -> HashMap<(u64, u64), Vec<u32>> {
    let mut all = HashMap::new();
    for i in 0..AGENTS {
        for o in team(out, i).observations {
            let before = all.insert((o.origin, o.seq), o.landmarks.clone());
            assert!(
                before.is_none_or(|b| b == o.landmarks),
                "replicas disagree on {o:?}"
            );
        }
    }
    all
}

fn base_observations(out: &Path) -> u64 {
    let text = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    Curve::from_csv(&text).unwrap().observations
}

#[test]
fn every_observation_stays_in_its_robots_replica_and_the_base_invents_none() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let report = up(&out, &["--policy", "learned"]);
    let radio = report
        .radio
        .as_ref()
        .expect("summary.json has the radio part");
    for i in 0..AGENTS {
        let replica = team(&out, i);
        let held: HashMap<_, _> = replica
            .observations
            .iter()
            .map(|o| ((o.origin, o.seq), o.landmarks.clone()))
            .collect();
        let own = logged(&out, i);
        assert!(!own.is_empty(), "agent {i} observed nothing");
        for o in &own {
            let mut landmarks = o.landmarks.clone();
            landmarks.sort_unstable();
            landmarks.dedup();
            assert_eq!(
                held.get(&(o.agent, o.seq)),
                Some(&landmarks),
                "agent {i} lost its own {o:?}"
            );
        }
    }
    let union = union(&out);
    assert_eq!(radio.union_observations, union.len() as u64);
    assert_eq!(
        radio.base_not_in_union, 0,
        "the base holds observations no robot made"
    );
    let complex: ComplexSnapshot =
        serde_json::from_str(&std::fs::read_to_string(out.join("complex.json")).unwrap()).unwrap();
    assert!(complex.observations <= union.len() as u64);
    for d in 0..3 {
        assert!(radio.union_counts[d] >= report.counts_final[d], "{radio:?}");
    }
    assert!(
        radio.messages_sent > 0 && radio.frames_received > 0,
        "nobody met: {radio:?}"
    );
}

#[test]
fn with_an_unlimited_lossless_radio_the_base_ends_with_everything() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let report = up(
        &out,
        &[
            "--policy",
            "greedy",
            "--radio-range",
            "inf",
            "--radio-loss",
            "0",
        ],
    );
    let radio = report.radio.expect("radio part");
    assert_eq!(
        base_observations(&out),
        radio.union_observations,
        "{radio:?}"
    );
    assert_eq!(report.counts_final, radio.union_counts);
    for (i, counts) in radio.replica_counts.iter().enumerate() {
        assert!(counts[0] > 0, "agent {i} knows nothing");
    }
}

#[test]
fn a_lockstep_radio_run_is_a_function_of_its_seed() {
    let dir = tempfile::tempdir().unwrap();
    let (pinned, delayed) = (dir.path().join("pinned"), dir.path().join("delayed"));
    up(&pinned, &["--policy", "learned", "--cpus", "0"]);
    up(
        &delayed,
        &["--policy", "learned", "--faults", "delay=5ms,jitter=10ms"],
    );
    let curve = |d: &Path| std::fs::read_to_string(d.join("curve.csv")).unwrap();
    assert_eq!(curve(&pinned), curve(&delayed), "the base's curves differ");
    // the tags differ: each run gives its robots fresh tokens
    let untagged = |mut file: TeamFile| {
        file.observations.iter_mut().for_each(|o| o.tag = None);
        file
    };
    for i in 0..AGENTS {
        let (a, b) = (untagged(team(&pinned, i)), untagged(team(&delayed, i)));
        assert!(!a.observations.is_empty(), "agent {i} holds nothing");
        assert_eq!(a, b, "agent {i}'s team replicas differ");
    }
}
