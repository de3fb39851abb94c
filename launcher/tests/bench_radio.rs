//! `lcx bench --comms radio`, the range sweep, without processes: its
//! conditions and the flags refused at settings time, and its aggregate
//! from run folders made by hand (fake summary.json and curve.csv).

use clap::Parser;
use lcx::bench::radio::{self, Group, RadioRun, checkpoints, measure};
use lcx::bench::{BenchSettings, Plan, run_dir, sweep_conditions};
use lcx::cli::BenchArgs;
use lcx::settings::{Obstacles, PolicyChoice};
use lcx_proto::preset::WorldPreset;
use lcx_proto::radio::RadioSettings;
use lcx_proto::run_report::{RUN_REPORT_SCHEMA, RadioReport, RunReport};
use lcx_proto::server_api::Curve;

#[derive(Parser)]
enum Lcx {
    Bench(BenchArgs),
}

fn settings(extra: &[&str]) -> Result<BenchSettings, String> {
    let mut argv = vec!["lcx", "bench"];
    argv.extend_from_slice(extra);
    let Ok(Lcx::Bench(args)) = Lcx::try_parse_from(argv) else {
        panic!("each flag alone is in range: {extra:?}");
    };
    args.settings().map_err(|e| e.to_string())
}

fn labels(s: &BenchSettings) -> Vec<String> {
    sweep_conditions(s).into_iter().map(|c| c.label).collect()
}

#[test]
fn the_range_sweep_has_a_condition_per_range_at_22_7_percent() {
    let s = settings(&["--comms", "radio"]).unwrap();
    assert_eq!(
        labels(&s),
        ["range-20", "range-40", "range-80", "range-inf"]
    );
    for c in sweep_conditions(&s) {
        assert_eq!(c.obstacles, Obstacles::Occupancy(0.227));
        assert_eq!(c.destroy, 0.0);
    }
    assert_eq!(s.policies, ["learned", "greedy"]);
    let sweep = s.radio.expect("a range sweep");
    assert_eq!(sweep.ticks, 6000);
    assert_eq!(sweep.radio.loss, lcx_proto::radio::DEFAULT_LOSS);

    let quick = settings(&["--comms", "radio", "--quick"]).unwrap();
    assert_eq!(labels(&quick), ["range-40", "range-inf"]);
    assert_eq!(quick.seeds, None, "--quick's 2 seeds, as without radio");

    let given = settings(&[
        "--comms",
        "radio",
        "--quick",
        "--radio-ranges",
        "12.5,inf",
        "--radio-ticks",
        "2000",
        "--radio-loss",
        "0.3",
    ])
    .unwrap();
    assert_eq!(labels(&given), ["range-12.5", "range-inf"]);
    let sweep = given.radio.unwrap();
    assert_eq!((sweep.ticks, sweep.radio.loss), (2000, 0.3));
}

#[test]
fn global_comms_keep_the_sweeps_and_policies_they_had() {
    let s = settings(&[]).unwrap();
    assert!(s.radio.is_none());
    assert_eq!(s.policies, ["learned", "lcca", "greedy"]);
    assert_eq!(labels(&s).len(), 12);
    assert_eq!(labels(&settings(&["--quick"]).unwrap()).len(), 3);
}

#[test]
fn flags_that_would_change_nothing_or_cannot_run_are_refused() {
    for (argv, says) in [
        (
            &["--radio-ranges", "20,inf"][..],
            "--radio-ranges needs --comms radio",
        ),
        (
            &["--radio-ticks", "100"][..],
            "--radio-ticks needs --comms radio",
        ),
        (
            &["--radio-loss", "0.2"][..],
            "--radio-loss needs --comms radio",
        ),
        (
            &["--comms", "radio", "--policies", "learned,lcca"][..],
            "lcca plans on the server",
        ),
        (
            &["--comms", "radio", "--radio-range", "20"][..],
            "takes --radio-ranges",
        ),
        (
            &["--comms", "radio", "--sweep", "occupancy"][..],
            "sweeps the radio range",
        ),
    ] {
        let e = settings(argv).unwrap_err();
        assert!(e.contains(says), "{argv:?}: {e}");
    }
}

fn curve(c0: &[u64], ticks: &[u64]) -> Curve {
    Curve {
        observations: c0.len() as u64,
        counts: c0.iter().map(|&c| [c, 2 * c, 3 * c]).collect(),
        requests: vec![1; c0.len()],
        bytes: vec![1; c0.len()],
        ticks: ticks.iter().map(|&t| Some(t)).collect(),
        ..Curve::default()
    }
}

fn report(curve: &Curve, union_c0: u64) -> RunReport {
    let last = curve.counts.last().copied().unwrap_or([0; 3]);
    RunReport {
        schema: RUN_REPORT_SCHEMA,
        policy: "greedy".into(),
        seed: 1,
        agents: 4,
        preset: WorldPreset::default(),
        observations: curve.observations,
        counts_at_target: last,
        counts_final: last,
        wall_s: 1.0,
        ticks: 2000,
        ticks_at_target: None,
        requests: 0,
        retries: 0,
        bytes_up: 0,
        bytes_down: 0,
        agent_summaries: Vec::new(),
        topology: None,
        server_restarts: 0,
        faults: None,
        world: None,
        warnings: Vec::new(),
        failures: Vec::new(),
        radio: Some(RadioReport {
            settings: RadioSettings::default(),
            union_observations: 2 * curve.observations,
            union_counts: [union_c0, 2 * union_c0, 3 * union_c0],
            replica_observations: vec![1; 4],
            replica_counts: vec![[1, 0, 0]; 4],
            base_not_in_union: 0,
            messages_sent: 10,
            bytes_sent: 400,
            frames_received: 30,
            contacts: 6,
            base_contacts: 2,
            relayed: 3,
            bytes_per_observation: 40.0,
        }),
    }
}

#[test]
fn the_csv_has_a_row_per_range_policy_and_checkpoint() {
    let conditions = radio::range_conditions(&[40.0, f32::INFINITY]);
    let points = checkpoints(2000);
    let groups: Vec<Group> = conditions
        .iter()
        .flat_map(|c| ["learned", "greedy"].map(|p| (c, p)))
        .map(|(condition, policy)| {
            let runs: Vec<RadioRun> = [(&[2, 5, 9][..], 10), (&[4, 6][..], 8)]
                .into_iter()
                .map(|(c0, union)| {
                    let curve = curve(c0, &[100, 600, 1900][..c0.len()]);
                    let report = report(&curve, union);
                    RadioRun { curve, report }
                })
                .collect();
            Group {
                condition,
                policy,
                measured: measure(&runs, &points),
            }
        })
        .collect();
    let csv = radio::csv(&groups);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], radio::CSV_HEADER.trim_end());
    assert!(lines[0].starts_with("range,range_m,policy,runs,tick,base_c0_mean,"));
    assert_eq!(lines.len(), 1 + 2 * 2 * points.len(), "{csv}");
    let width = lines[0].split(',').count();
    assert!(lines.iter().all(|l| l.split(',').count() == width), "{csv}");
    // at 500: 2 and 4; at 1000: 5 and 6; the end: 9 of 10 and 6 of 8
    assert!(
        lines[1].starts_with("range-40,40,learned,2,500,3.0,"),
        "{csv}"
    );
    assert!(
        lines[2].starts_with("range-40,40,learned,2,1000,5.5,"),
        "{csv}"
    );
    assert!(
        lines[12].starts_with("range-inf,inf,learned,2,2000,7.5,"),
        "{csv}"
    );
    let share = groups[0].measured.share_c0.mean;
    assert!((share - (0.9 + 0.75) / 2.0).abs() < 1e-9, "{share}");
    assert_eq!(groups[0].measured.contacts.mean, 6.0);

    let table = radio::table(&groups, &points);
    assert!(
        table.contains("| range | policy | runs | base c0 @2000 |"),
        "{table}"
    );
    assert_eq!(table.lines().count(), 2 + groups.len(), "{table}");
}

#[test]
fn the_aggregate_reads_the_run_folders_and_writes_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let s = settings(&[
        "--comms",
        "radio",
        "--quick",
        "--radio-ticks",
        "2000",
        "--policies",
        "greedy",
        "--out",
        dir.path().to_str().unwrap(),
    ])
    .unwrap();
    let plan = Plan {
        conditions: sweep_conditions(&s),
        policies: vec![PolicyChoice::Greedy],
        seeds: 2,
    };
    for c in &plan.conditions {
        for seed in 1..=2u64 {
            let run = run_dir(&s.out, &c.label, "greedy", seed);
            std::fs::create_dir_all(&run).unwrap();
            let c0: Vec<u64> = (1..=40).map(|i| i * seed).collect();
            let ticks: Vec<u64> = (1..=40).map(|i| i * 50).collect();
            let curve = curve(&c0, &ticks);
            let report = report(&curve, 50 * seed);
            std::fs::write(run.join("curve.csv"), curve.to_csv()).unwrap();
            let json = serde_json::to_string(&report).unwrap();
            std::fs::write(run.join("summary.json"), json).unwrap();
        }
    }
    radio::aggregate(&s, &plan, s.radio.as_ref().unwrap()).unwrap();
    for file in [
        "radio-aggregate.csv",
        "radio-summary.md",
        "radio-base-c0-ticks.png",
        "radio-union-vs-base.png",
        "command.txt",
    ] {
        assert!(dir.path().join(file).exists(), "{file}");
    }
    let csv = std::fs::read_to_string(dir.path().join("radio-aggregate.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 2 * 4, "{csv}");
    let md = std::fs::read_to_string(dir.path().join("radio-summary.md")).unwrap();
    assert!(md.contains("| range-40 | greedy | 2 |"), "{md}");
}
