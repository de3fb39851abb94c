//! `lcx bench --quick` through the real binaries: every output file is
//! produced, the aggregate agrees with the per-run curves, and a second
//! invocation resumes instead of redoing finished runs.

use std::process::Command;
use std::time::SystemTime;

use lcx_tests::{binary, strip_ansi};

const OBS: usize = 40;

fn run_bench(out: &std::path::Path) -> String {
    let output = Command::new(binary("lcx"))
        .args([
            "bench",
            "--quick",
            "--policies",
            "lcca,greedy",
            "--observations",
            &OBS.to_string(),
            "--out",
        ])
        .arg(out)
        .env("RUST_LOG", "info")
        .output()
        .expect("lcx runs");
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(
        output.status.success(),
        "lcx bench failed:\n{stderr}\n{}",
        String::from_utf8_lossy(&output.stdout)
    );
    stderr
}

#[test]
fn quick_sweep_writes_consistent_csvs_and_plots_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sweep");
    run_bench(&out);

    let aggregate = std::fs::read_to_string(out.join("aggregate.csv")).unwrap();
    let rows: Vec<Vec<&str>> = aggregate
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 6, "3 conditions x 2 policies:\n{aggregate}");
    for row in &rows {
        let (condition, policy, runs, budget) = (row[1], row[3], row[4], row[5]);
        assert_eq!(runs, "2", "two seeds per condition: {row:?}");
        // the budgets below --observations are none here: one row at OBS
        assert_eq!(budget, OBS.to_string(), "{row:?}");
        // The aggregate's c0 mean is the mean of the runs' c0 at OBS observations.
        let mut c0 = Vec::new();
        let mut ticks = Vec::new();
        for seed in 1..=2 {
            let curve = std::fs::read_to_string(
                out.join(format!("runs/{condition}/{policy}/seed-{seed}/curve.csv")),
            )
            .unwrap();
            let mut lines: Vec<&str> = curve.lines().collect();
            // the first line names the world's preset (the bench's default, the paper's)
            assert_eq!(
                lines.remove(0),
                "# lcx curve: drive=unity encoder=gridsensor"
            );
            assert_eq!(lines[0], "observation,c0,c1,c2,requests,bytes,b0,b1,tick");
            assert!(
                lines.len() > OBS,
                "run {condition}/{policy}/{seed} stopped early: {} rows",
                lines.len() - 1
            );
            let at: Vec<f64> = lines[OBS].split(',').map(|x| x.parse().unwrap()).collect();
            assert_eq!(at[0] as usize, OBS);
            assert!(
                at[1] > 0.0 && at[4] > 0.0,
                "no landmark found or no request counted: {at:?}"
            );
            assert!(at[6] >= 1.0, "the map has no piece at all (b0 = {})", at[6]);
            c0.push(at[1]);
            ticks.push(at[8]);
        }
        let mean = (c0[0] + c0[1]) / 2.0;
        let reported: f64 = row[6].parse().unwrap();
        assert!(
            (reported - mean).abs() < 0.051,
            "aggregate c0 {reported} != mean of runs {mean} for {row:?}"
        );
        // the ticks to the budget are the mean of the runs' tick column there
        let mean_ticks = (ticks[0] + ticks[1]) / 2.0;
        let reported: f64 = row[12].parse().unwrap();
        assert!(
            mean_ticks > 0.0 && (reported - mean_ticks).abs() < 0.051,
            "aggregate ticks {reported} != mean of runs {mean_ticks} for {row:?}"
        );
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        summary.contains("## occupancy sweep") && summary.contains("## destruction sweep"),
        "{summary}"
    );
    assert!(
        summary.contains("## Budget curves") && summary.contains("| lcca (2 runs"),
        "{summary}"
    );
    // The topology section: one row per run, the world's holes from its
    // obstacles (none in the empty arena), b1 from the curve.
    assert!(summary.contains("## Topology"), "{summary}");
    let topology = std::fs::read_to_string(out.join("topology.csv")).unwrap();
    let rows: Vec<Vec<&str>> = topology
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(
        rows.len(),
        12,
        "3 conditions x 2 policies x 2 seeds:\n{topology}"
    );
    for row in &rows {
        let (condition, obstacles, holes) = (row[0], row[2], row[4]);
        if condition == "occ-0" {
            assert_eq!((obstacles, holes), ("0", "0"), "{row:?}");
        } else {
            assert!(obstacles.parse::<u64>().unwrap() > 0, "{row:?}");
        }
        assert!(
            holes.parse::<u64>().unwrap() <= obstacles.parse().unwrap(),
            "{row:?}"
        );
    }
    for png in [
        "occ-0-topology.png",
        "pl-0.2-topology.png",
        "occupancy-at-40.png",
        "destruction-at-40.png",
        "occ-0-curves.png",
        "occ-0-curves-ticks.png",
        "occ-0.227-curves.png",
        "pl-0.2-curves.png",
    ] {
        let bytes = std::fs::read(out.join(png)).unwrap_or_else(|_| panic!("{png} missing"));
        assert!(
            bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000,
            "{png} is not a real plot"
        );
    }

    // A second run finds everything done and redoes nothing.
    let marker = out.join("runs/occ-0/lcca/seed-1/summary.json");
    let before: SystemTime = std::fs::metadata(&marker).unwrap().modified().unwrap();
    let log = strip_ansi(&run_bench(&out));
    let sweep_line = log
        .lines()
        .find(|l| l.contains(" sweep ") || l.ends_with(" sweep"))
        .unwrap_or_else(|| panic!("no sweep line:\n{log}"));
    assert!(
        sweep_line.contains("runs=12") && sweep_line.contains("already_done=12"),
        "resume not reported as 12 of 12 runs done: {sweep_line}\n{log}"
    );
    assert!(
        !log.contains("run finished"),
        "a run was started on a finished folder:\n{log}"
    );
    assert_eq!(
        std::fs::metadata(&marker).unwrap().modified().unwrap(),
        before,
        "a finished run was redone"
    );
}
