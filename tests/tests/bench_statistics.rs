//! `lcx bench`'s statistics end to end: a results folder of hand-made
//! finished runs (summary.json and curve.csv with known values, 40 seeds of
//! LCCA and greedy, half of greedy's runs ending before the last budget) is
//! aggregated again by the real binary with 1, 2, 10 and 40 seeds; the
//! means, 95% CIs (Student's t), budget rows, ticks (the tick cap for a run
//! short of a budget) and ratios to LCCA in `aggregate.csv` and
//! `summary.md` are the ones computed here from the same values. Nothing
//! is run: every run of the plan is already finished.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use lcx_proto::preset::WorldPreset;
use lcx_proto::run_report::{RUN_REPORT_SCHEMA, RunReport};
use lcx_proto::server_api::Curve;
use lcx_tests::binary;

const N: u64 = 10;
const BUDGETS: [u64; 2] = [4, N];
const TICK_CAP: u64 = 1000;
const SEEDS: u64 = 40;
const POLICIES: [&str; 2] = ["lcca", "greedy"];

/// Two-sided 97.5% quantiles of Student's t for the degrees of freedom
/// used here (n - 1 for n = 2, 10, 40).
fn t975(df: usize) -> f64 {
    match df {
        1 => 12.7062,
        9 => 2.2622,
        39 => 2.0227,
        _ => unreachable!("no quantile for {df} degrees of freedom here"),
    }
}

/// Mean and half-width of the 95% CI, written out independently of the launcher's.
fn estimate(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0);
    (mean, t975(values.len() - 1) * (var / n).sqrt())
}

/// One run's observations: `len` of them; at observation `i` (1-based)
/// the counts, the tick and the requests follow the policy's formula.
struct Run {
    len: u64,
    counts: Box<dyn Fn(u64) -> [u64; 3]>,
    tick: Box<dyn Fn(u64) -> u64>,
    requests: Box<dyn Fn(u64) -> u64>,
}

fn run(policy: &str, seed: u64) -> Run {
    match policy {
        "lcca" => Run {
            len: N,
            counts: Box::new(move |i| [10 * i + seed, 4 * i + 2 * seed, i + seed]),
            tick: Box::new(move |i| 100 * i + 3 * seed),
            requests: Box::new(|i| 2 * i),
        },
        // even seeds stop after 6 observations: short of the budget N
        "greedy" => Run {
            len: if seed.is_multiple_of(2) { 6 } else { N },
            counts: Box::new(move |i| [5 * i + seed, 2 * i + seed, i]),
            tick: Box::new(move |i| 150 * i + seed),
            requests: Box::new(|i| 3 * i),
        },
        _ => unreachable!(),
    }
}

fn curve(r: &Run) -> Curve {
    let obs = 1..=r.len;
    Curve {
        observations: r.len,
        counts: obs.clone().map(|i| (r.counts)(i)).collect(),
        requests: obs.clone().map(|i| (r.requests)(i)).collect(),
        bytes: obs.clone().map(|i| 40 * i).collect(),
        b0: obs.clone().map(|_| 1).collect(),
        b1: obs.clone().map(|_| 0).collect(),
        ticks: obs.map(|i| Some((r.tick)(i))).collect(),
    }
}

fn report(policy: &str, seed: u64, r: &Run) -> RunReport {
    let last = (r.counts)(r.len);
    RunReport {
        schema: RUN_REPORT_SCHEMA,
        policy: policy.into(),
        seed,
        agents: 4,
        preset: WorldPreset::default(),
        observations: r.len,
        counts_at_target: last,
        counts_final: last,
        wall_s: 1.0,
        ticks: (r.tick)(r.len),
        ticks_at_target: Some((r.tick)(r.len)),
        requests: (r.requests)(r.len),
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
        radio: None,
    }
}

/// The results folder: every seed of both policies, finished.
fn write_fixture(out: &Path) {
    for policy in POLICIES {
        for seed in 1..=SEEDS {
            let dir = out.join(format!("runs/occ-0/{policy}/seed-{seed}"));
            std::fs::create_dir_all(&dir).unwrap();
            let r = run(policy, seed);
            let csv = format!(
                "# lcx curve: drive=unity encoder=gridsensor\n{}",
                curve(&r).to_csv()
            );
            std::fs::write(dir.join("curve.csv"), csv).unwrap();
            let json = serde_json::to_string_pretty(&report(policy, seed, &r)).unwrap();
            std::fs::write(dir.join("summary.json"), json).unwrap();
        }
    }
}

/// What one policy's `seeds` runs give at `budget`, as `aggregate.csv` names it.
fn expected(policy: &str, seeds: u64, budget: u64) -> BTreeMap<&'static str, f64> {
    let mut cols: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    let mut short = 0.0;
    for seed in 1..=seeds {
        let r = run(policy, seed);
        let at = r.len.min(budget);
        let counts = (r.counts)(at);
        for (k, name) in ["c0", "c1", "c2"].into_iter().enumerate() {
            cols.entry(name).or_default().push(counts[k] as f64);
        }
        let tick = if r.len >= budget {
            (r.tick)(budget)
        } else {
            short += 1.0;
            TICK_CAP
        };
        cols.entry("ticks").or_default().push(tick as f64);
        // mean c0 over observations 1..=budget, a short run holding its last value
        let area: u64 = (1..=at).map(|i| (r.counts)(i)[0]).sum::<u64>() + counts[0] * (budget - at);
        cols.entry("c0_auc")
            .or_default()
            .push(area as f64 / budget as f64);
        cols.entry("requests")
            .or_default()
            .push((r.requests)(at) as f64);
    }
    let mut out = BTreeMap::new();
    for (name, values) in &cols {
        let (mean, ci) = estimate(values);
        out.insert(leak(format!("{name}_mean")), mean);
        out.insert(leak(format!("{name}_ci95")), ci);
    }
    let found = out["c0_mean"] + out["c1_mean"] + out["c2_mean"];
    out.insert("requests_per_simplex", out["requests_mean"] / found);
    out.insert("runs", seeds as f64);
    out.insert("budget", budget as f64);
    out.insert("short_runs", short);
    out
}

fn leak(s: String) -> &'static str {
    Box::leak(s.into_boxed_str())
}

fn bench(out: &Path, seeds: u64) -> String {
    let output = Command::new(binary("lcx"))
        .args(["bench", "--sweep", "occupancy", "--conditions", "occ-0"])
        .args(["--policies", "lcca,greedy", "--jobs", "1"])
        .args([
            "--seeds",
            &seeds.to_string(),
            "--observations",
            &N.to_string(),
        ])
        .args([
            "--budgets",
            "4",
            "--max-ticks",
            &TICK_CAP.to_string(),
            "--out",
        ])
        .arg(out)
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .output()
        .expect("lcx runs");
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(
        output.status.success(),
        "lcx bench --seeds {seeds} failed:\n{stderr}"
    );
    stderr
}

/// `aggregate.csv` as rows of (column -> cell), by its header.
fn read_aggregate(out: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(out.join("aggregate.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), header.len(), "{l}");
            header
                .iter()
                .zip(cells)
                .map(|(h, c)| (h.to_string(), c.to_string()))
                .collect()
        })
        .collect()
}

/// The decimals `aggregate.csv` writes a column with.
fn decimals(column: &str) -> i32 {
    if column.ends_with("_vs_lcca") || column == "requests_per_simplex" {
        4
    } else if column.starts_with("c0_auc") {
        2
    } else {
        1
    }
}

fn check_aggregate(out: &Path, seeds: u64) {
    let rows = read_aggregate(out);
    assert_eq!(rows.len(), POLICIES.len() * BUDGETS.len(), "{rows:?}");
    for (row, (policy, budget)) in rows.iter().zip(
        POLICIES
            .iter()
            .flat_map(|p| BUDGETS.iter().map(move |b| (*p, *b))),
    ) {
        assert_eq!(
            (
                &row["sweep"][..],
                &row["condition"][..],
                &row["x"][..],
                &row["policy"][..]
            ),
            ("occupancy", "occ-0", "0", policy),
            "{row:?}"
        );
        let mut want = expected(policy, seeds, budget);
        let lcca = expected("lcca", seeds, budget);
        for (col, of) in [
            ("c0_vs_lcca", "c0_mean"),
            ("c1_vs_lcca", "c1_mean"),
            ("c2_vs_lcca", "c2_mean"),
            ("ticks_vs_lcca", "ticks_mean"),
            ("c0_auc_vs_lcca", "c0_auc_mean"),
        ] {
            want.insert(col, want[of] / lcca[of]);
        }
        for (col, value) in &want {
            let Some(cell) = row.get(*col) else {
                continue; // a figure the CSV does not carry (requests_ci95)
            };
            let got: f64 = cell.parse().unwrap_or_else(|_| panic!("{col} = {cell:?}"));
            let slack = 0.5 * 10f64.powi(-decimals(col)) + 1e-9;
            assert!(
                (got - value).abs() <= slack,
                "{seeds} seeds, {policy} at {budget}: {col} = {got}, expected {value:.5}\n{row:?}"
            );
        }
    }
}

fn cell(e: (f64, f64)) -> String {
    format!("{:.0} ± {:.0}", e.0, e.1)
}

fn check_summary(out: &Path, seeds: u64) {
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    let at = |p: &str, b: u64| expected(p, seeds, b);
    let e = |m: &BTreeMap<&str, f64>, k: &str| (m[&*format!("{k}_mean")], m[&*format!("{k}_ci95")]);
    let (l, g) = (at("lcca", N), at("greedy", N));
    // the table at N: every policy's counts, greedy's short runs marked
    let short = g["short_runs"] as u64;
    let mark = if short > 0 {
        format!(" ({short} short)")
    } else {
        String::new()
    };
    let row = format!(
        "| occ-0 | {} | {} | {} | {} | {} | {}{mark} |",
        cell(e(&l, "c0")),
        cell(e(&l, "c1")),
        cell(e(&l, "c2")),
        cell(e(&g, "c0")),
        cell(e(&g, "c1")),
        cell(e(&g, "c2")),
    );
    assert!(md.contains(&row), "{seeds} seeds: no row {row:?} in\n{md}");
    // the budget table: run counts, c0 and ticks at both budgets, the ratios
    let name = if short > 0 {
        format!("greedy ({seeds} runs, {short} short)")
    } else {
        format!("greedy ({seeds} runs)")
    };
    let (g4, l4) = (at("greedy", 4), at("lcca", 4));
    let lines = [
        format!(
            "| lcca ({seeds} runs) | c0 | {} | {} |",
            cell(e(&l4, "c0")),
            cell(e(&l, "c0"))
        ),
        format!(
            "| {name} | c0 | {} | {} |",
            cell(e(&g4, "c0")),
            cell(e(&g, "c0"))
        ),
        format!(
            "|  | ticks | {} | {}{} |",
            cell(e(&g4, "ticks")),
            if short > 0 { "≥" } else { "" },
            cell(e(&g, "ticks"))
        ),
        format!(
            "| greedy / lcca | c0 | {:.2} | {:.2} |",
            g4["c0_mean"] / l4["c0_mean"],
            g["c0_mean"] / l["c0_mean"]
        ),
        format!(
            "|  | ticks | {:.2} | {:.2} |",
            g4["ticks_mean"] / l4["ticks_mean"],
            g["ticks_mean"] / l["ticks_mean"]
        ),
    ];
    for line in lines {
        assert!(
            md.contains(&line),
            "{seeds} seeds: no line {line:?} in\n{md}"
        );
    }
}

#[test]
fn a_folder_of_known_runs_aggregates_to_the_expected_statistics() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sweep");
    write_fixture(&out);
    let marker = out.join("runs/occ-0/greedy/seed-2/summary.json");
    let before = std::fs::read(&marker).unwrap();
    for seeds in [1, 2, 10, 40] {
        let log = bench(&out, seeds);
        let total = 2 * seeds;
        assert!(
            log.contains(&format!("runs={total} already_done={total}")),
            "lcx bench ran something:\n{log}"
        );
        check_aggregate(&out, seeds);
        check_summary(&out, seeds);
    }
    assert_eq!(
        std::fs::read(&marker).unwrap(),
        before,
        "a finished run was rewritten"
    );
}
