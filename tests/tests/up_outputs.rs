//! `lcx up`'s run folder through the real binaries: `curve.csv`,
//! `curve.png`, `topology.png`, `complex.json`, `world.json` and
//! `summary.json` exist and agree with each other and with what the server
//! and the sim said (the complex's counts and Betti numbers, the world's
//! obstacles and holes). Two runs cover the flags no other test runs:
//! `--drive bounded --encoder lcx` with `models/policy-bounded.onnx`, and
//! `--clock realtime --ticks N --no-hold` with LCCA agents.

use std::path::Path;
use std::process::Command;

use lcx_proto::drive::{DECISION_STEPS, PHYSICS_DT_S};
use lcx_proto::holes::obstacle_topology;
use lcx_proto::run_report::RunReport;
use lcx_proto::server_api::{ComplexSnapshot, Curve};
use lcx_proto::sim_api::WorldState;
use lcx_proto::{Delta, LandmarkComplex, Simplex};
use lcx_tests::{bin_dir, binary, repo_root};

fn up(out: &Path, args: &[&str]) -> RunReport {
    let output = Command::new(binary("lcx"))
        .args([
            "up",
            "--quiet",
            "--seed",
            "2",
            "--obstacles",
            "6",
            "--max-seconds",
            "300",
        ])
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

fn read<T: serde::de::DeserializeOwned>(out: &Path, name: &str) -> T {
    let text = std::fs::read_to_string(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn assert_png(out: &Path, name: &str) {
    let bytes = std::fs::read(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert!(
        bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 5_000,
        "{name} is not a drawn picture ({} bytes)",
        bytes.len()
    );
}

/// The complex of `complex.json`, rebuilt as a replica from its simplices
/// (faces first): refused if it is not a closed complex.
fn rebuilt(snapshot: &ComplexSnapshot) -> LandmarkComplex {
    let all = snapshot
        .simplices
        .as_ref()
        .expect("complex.json lists the simplices");
    let simplices: Vec<Simplex> = [&all.d0, &all.d1, &all.d2]
        .into_iter()
        .flatten()
        .map(|ids| Simplex::from_ids(ids).expect("a simplex"))
        .collect();
    let mut c = LandmarkComplex::new();
    c.apply_delta(&Delta {
        from: 0,
        to: simplices.len() as u64,
        simplices,
    })
    .expect("complex.json is closed under faces, each simplex once");
    c
}

/// Everything in the run folder agrees; returns the curve.
fn check_outputs(out: &Path, report: &RunReport) -> Curve {
    assert!(report.failures.is_empty(), "{:?}", report.failures);
    let curve_text = std::fs::read_to_string(out.join("curve.csv")).expect("curve.csv");
    let curve = Curve::from_csv(&curve_text).expect("curve.csv reads back");
    assert!(!curve.counts.is_empty(), "no observation in the curve");
    // the curve runs up to the target; its last row is the report's counts there
    assert_eq!(curve.counts.last().copied(), Some(report.counts_at_target));
    // complex.json is the server's complex at the end: the report's final counts
    let snapshot: ComplexSnapshot = read(out, "complex.json");
    let counts: [u64; 3] = snapshot.counts.into();
    assert_eq!(
        counts, report.counts_final,
        "complex.json against summary.json"
    );
    assert_eq!(snapshot.observations, report.observations);
    let complex = rebuilt(&snapshot);
    assert_eq!(
        complex.counts(),
        counts,
        "complex.json's simplices against its counts"
    );
    // the world the sim ran: its obstacles and holes as summary.json reports them
    let world: WorldState = read(out, "world.json");
    let facts = report.world.expect("summary.json describes the world");
    assert_eq!(facts.obstacles, world.obstacles.len() as u64);
    assert_eq!(facts.landmarks, world.landmarks.len() as u64);
    let topology = report
        .topology
        .expect("summary.json has the topology figures");
    assert_eq!(
        topology.world,
        obstacle_topology(&world.arena, &world.obstacles)
    );
    // the saved complex has the Betti numbers the server reported at the end
    let b = complex.betti().expect("tracked by default");
    assert_eq!(
        [b.b0, b.b1],
        topology.betti_final,
        "complex.json's Betti numbers"
    );
    assert_png(out, "curve.png");
    assert_png(out, "topology.png");
    curve
}

#[test]
fn the_bounded_preset_with_its_policy_writes_outputs_that_agree() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bounded");
    let model = repo_root().join("models/policy-bounded.onnx");
    let report = up(
        &out,
        &[
            "--drive",
            "bounded",
            "--encoder",
            "lcx",
            "--observations",
            "60",
            "--policy",
            model.to_str().unwrap(),
        ],
    );
    assert_eq!(
        (
            report.preset.drive.to_string(),
            report.preset.encoder.to_string()
        ),
        ("bounded".to_owned(), "lcx".to_owned())
    );
    assert!(
        report.policy.ends_with("policy-bounded.onnx"),
        "{}",
        report.policy
    );
    let curve = check_outputs(&out, &report);
    assert_eq!(curve.counts.len(), 60, "the curve stops at the target");
    let text = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    assert_eq!(
        text.lines().next(),
        Some("# lcx curve: drive=bounded encoder=lcx")
    );
}

#[test]
fn a_realtime_run_stops_at_its_tick_limit_and_no_hold_decides_every_tick() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("realtime");
    const TICKS: u64 = 40;
    let report = up(
        &out,
        &[
            "--policy",
            "lcca",
            "--clock",
            "realtime",
            "--ticks",
            &TICKS.to_string(),
            "--no-hold",
            "--observations",
            "100000",
        ],
    );
    check_outputs(&out, &report);
    // it ended at the tick limit, far from the observation target
    assert!(report.ticks >= TICKS, "stopped at tick {}", report.ticks);
    assert!(report.observations < 100_000);
    let world: WorldState = read(&out, "world.json");
    assert_eq!(world.clock, "realtime");
    // realtime: the ticks took at least their world time
    let tick_s = f64::from(PHYSICS_DT_S) * f64::from(DECISION_STEPS);
    assert!(
        report.wall_s >= TICKS as f64 * tick_s,
        "{TICKS} ticks of {tick_s} s in {} s",
        report.wall_s
    );
    // --no-hold: every agent decided at every tick it lived through
    assert_eq!(report.agent_summaries.len(), 4);
    for s in &report.agent_summaries {
        let m = &s.metrics;
        assert!(
            m.ticks > 0 && m.decisions + 1 >= m.ticks,
            "agent {}: {} decisions over {} ticks",
            m.agent,
            m.decisions,
            m.ticks
        );
    }
}
