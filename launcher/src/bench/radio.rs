//! The range sweep of `lcx bench --comms radio`: one condition per radio
//! range (`range-20`, ..., `range-inf`) at 22.7% occupancy, each run lasting
//! a fixed number of ticks, and its aggregate: what the base station (the
//! server) knew at tick checkpoints, against what the team as a whole
//! knew at the end.
//!
//! Writes into the results folder:
//! - `radio-aggregate.csv`: per range, policy and checkpoint, the
//!   base-known counts, then the end-of-run figures (the union of the
//!   robots' replicas, the base's share of it, contacts, radio bytes per
//!   observation, relayed observations), mean and 95% CI over seeds;
//! - `radio-summary.md`: the table per range and policy;
//! - `radio-base-c0-ticks.png`: base-known c0 against ticks, a panel per
//!   policy, a line and its 95% band per range;
//! - `radio-union-vs-base.png`: base and union c0 at the end, bars with CI.

use std::fmt::Write as _;
use std::path::Path;

use lcx_proto::radio::RadioSettings;
use lcx_proto::run_report::RunReport;
use lcx_proto::server_api::Curve;

use super::aggregate::read_curve;
use super::budget::Estimate;
use super::{BenchSettings, Condition, Plan, Sweep, finished_report, run_dir};
use crate::settings::{Obstacles, RunSettings};
use crate::stats::mean_ci;

mod plots;

/// The ranges of the sweep, metres (`inf`: unlimited).
pub const DEFAULT_RANGES: [f32; 4] = [20.0, 40.0, 80.0, f32::INFINITY];
/// The ranges of `--quick`.
pub const QUICK_RANGES: [f32; 2] = [40.0, f32::INFINITY];
/// Ticks each run lasts unless `--radio-ticks` says otherwise.
pub const DEFAULT_TICKS: u64 = 6000;
/// Ticks between two checkpoints of the aggregate.
pub const CHECKPOINT_EVERY: u64 = 500;
/// Obstacle occupancy of every run of the sweep.
pub const OCCUPANCY: f64 = 0.227;
/// The policies when none are named (LCCA plans on the server, out of
/// reach under radio).
pub const DEFAULT_POLICIES: [&str; 2] = ["learned", "greedy"];
/// No observation target: a run of the sweep ends at its tick limit.
const NO_OBSERVATION_TARGET: u64 = u64::MAX;

/// What a range sweep is told beside the sweep's own settings.
#[derive(Debug, Clone)]
pub struct RangeSweep {
    /// The radio of every run; each condition sets its range.
    pub radio: RadioSettings,
    /// Ranges in metres, `f32::INFINITY` for unlimited (empty:
    /// [`DEFAULT_RANGES`], or [`QUICK_RANGES`] with `--quick`).
    pub ranges: Vec<f32>,
    /// Ticks each run lasts (the last checkpoint).
    pub ticks: u64,
}

impl RangeSweep {
    /// The ranges swept, each once, in the order given.
    pub fn ranges(&self, quick: bool) -> Vec<f32> {
        let given: &[f32] = match (self.ranges.is_empty(), quick) {
            (false, _) => &self.ranges,
            (true, false) => &DEFAULT_RANGES,
            (true, true) => &QUICK_RANGES,
        };
        let mut out: Vec<f32> = Vec::new();
        for &r in given {
            if !out.contains(&r) {
                out.push(r);
            }
        }
        out
    }
}

/// `range-20`, `range-12.5`, `range-inf`: a range's condition label.
pub fn range_label(range: f32) -> String {
    if range.is_finite() {
        format!("range-{range}")
    } else {
        "range-inf".into()
    }
}

/// One condition per range, all at [`OCCUPANCY`] with no destruction.
pub fn range_conditions(ranges: &[f32]) -> Vec<Condition> {
    ranges
        .iter()
        .map(|&r| Condition {
            sweep: Sweep::Range,
            label: range_label(r),
            x: f64::from(r),
            obstacles: Obstacles::Occupancy(OCCUPANCY),
            destroy: 0.0,
            radio_range: Some(r),
        })
        .collect()
}

/// A run of the sweep at `range`: `run` with the sweep's radio at that
/// range, ending at the sweep's tick limit (no observation target, no
/// stall detection).
pub fn run_settings(mut run: RunSettings, sweep: &RangeSweep, range: f32) -> RunSettings {
    run.radio = Some(RadioSettings {
        range_m: range.is_finite().then_some(range),
        ..sweep.radio
    });
    run.ticks = Some(sweep.ticks);
    run.observations = NO_OBSERVATION_TARGET;
    run.stall_ticks = None;
    run
}

/// The checkpoints up to `ticks`: every [`CHECKPOINT_EVERY`] ticks, and
/// `ticks` itself last.
pub fn checkpoints(ticks: u64) -> Vec<u64> {
    let mut out: Vec<u64> = (1..=ticks / CHECKPOINT_EVERY)
        .map(|i| i * CHECKPOINT_EVERY)
        .collect();
    if out.last() != Some(&ticks) {
        out.push(ticks);
    }
    out
}

/// The counts the base knew at `tick`: the server's curve after its
/// longest run of observations, in the order it stored them, all made at
/// or before `tick` (an observation whose tick is unknown does not end
/// it); 0 before the first. Robots carry observations to the base late
/// (out of reach, relayed), so the curve's ticks need not rise; the curve
/// holds no arrival tick, and every observation stored after one made
/// past `tick` arrived past it.
pub fn base_counts_at(curve: &Curve, tick: u64) -> [u64; 3] {
    let made_by = |i: usize| {
        curve
            .ticks
            .get(i)
            .copied()
            .flatten()
            .is_none_or(|t| t <= tick)
    };
    let n = (0..curve.counts.len()).take_while(|&i| made_by(i)).count();
    n.checked_sub(1).map_or([0; 3], |i| curve.counts[i])
}

/// One finished run of the sweep: the server's curve and the run's report.
pub struct RadioRun {
    pub curve: Curve,
    pub report: RunReport,
}

/// One range and policy measured over its runs.
#[derive(Debug, Clone)]
pub struct Measured {
    pub runs: usize,
    /// `(tick, [c0, c1, c2] known at the base)` per checkpoint.
    pub base: Vec<(u64, [Estimate; 3])>,
    /// The base's counts at the end of the run.
    pub base_end: [Estimate; 3],
    /// The union of the robots' replicas at the end.
    pub union_end: [Estimate; 3],
    /// Base c0 over union c0 at the end, per run.
    pub share_c0: Estimate,
    pub contacts: Estimate,
    pub base_contacts: Estimate,
    pub bytes_per_observation: Estimate,
    pub relayed: Estimate,
}

fn estimate(values: &[f64]) -> Estimate {
    let (mean, ci95) = mean_ci(values);
    Estimate { mean, ci95 }
}

/// The estimates of `k`-simplices, for k = 0, 1, 2, of `counts`.
fn estimates(counts: &[[u64; 3]]) -> [Estimate; 3] {
    [0, 1, 2].map(|k| estimate(&counts.iter().map(|c| c[k] as f64).collect::<Vec<_>>()))
}

/// `runs` of one range and policy at each checkpoint and at the end. A run
/// whose report has no radio part counts at the checkpoints only.
pub fn measure(runs: &[RadioRun], checkpoints: &[u64]) -> Measured {
    let base = checkpoints
        .iter()
        .map(|&t| {
            let at: Vec<[u64; 3]> = runs.iter().map(|r| base_counts_at(&r.curve, t)).collect();
            (t, estimates(&at))
        })
        .collect();
    let ends: Vec<[u64; 3]> = runs
        .iter()
        .map(|r| r.curve.counts.last().copied().unwrap_or([0; 3]))
        .collect();
    let radio: Vec<(&RadioRun, &lcx_proto::run_report::RadioReport)> = runs
        .iter()
        .filter_map(|r| r.report.radio.as_ref().map(|radio| (r, radio)))
        .collect();
    let of = |f: &dyn Fn(&RadioRun, &lcx_proto::run_report::RadioReport) -> f64| {
        estimate(&radio.iter().map(|(r, x)| f(r, x)).collect::<Vec<_>>())
    };
    let base_c0 = |r: &RadioRun| r.curve.counts.last().map_or(0, |c| c[0]) as f64;
    Measured {
        runs: runs.len(),
        base,
        base_end: estimates(&ends),
        union_end: estimates(
            &radio
                .iter()
                .map(|(_, x)| x.union_counts)
                .collect::<Vec<_>>(),
        ),
        share_c0: of(&|r, x| {
            if x.union_counts[0] > 0 {
                base_c0(r) / x.union_counts[0] as f64
            } else {
                f64::NAN
            }
        }),
        contacts: of(&|_, x| x.contacts as f64),
        base_contacts: of(&|_, x| x.base_contacts as f64),
        bytes_per_observation: of(&|_, x| x.bytes_per_observation),
        relayed: of(&|_, x| x.relayed as f64),
    }
}

/// One range and policy of the sweep, measured.
pub struct Group<'a> {
    pub condition: &'a Condition,
    pub policy: &'a str,
    pub measured: Measured,
}

/// The `radio-aggregate.csv` header. The `end_` columns are the same on
/// every checkpoint of a range and policy: the figures at the run's end.
pub const CSV_HEADER: &str = "range,range_m,policy,runs,tick,\
base_c0_mean,base_c0_ci95,base_c1_mean,base_c1_ci95,base_c2_mean,base_c2_ci95,\
end_base_c0_mean,end_base_c0_ci95,end_union_c0_mean,end_union_c0_ci95,\
end_union_c1_mean,end_union_c1_ci95,end_union_c2_mean,end_union_c2_ci95,\
end_base_share_c0_mean,end_base_share_c0_ci95,end_contacts_mean,end_contacts_ci95,\
end_base_contacts_mean,end_base_contacts_ci95,\
end_bytes_per_observation_mean,end_bytes_per_observation_ci95,\
end_relayed_mean,end_relayed_ci95\n";

/// A range in metres as the CSV writes it (`inf` for unlimited).
fn range_m(condition: &Condition) -> String {
    match condition.radio_range {
        Some(r) if r.is_finite() => r.to_string(),
        _ => "inf".into(),
    }
}

/// `mean,ci95` of `e` with `decimals`.
fn pair(e: &Estimate, decimals: usize) -> String {
    format!("{:.decimals$},{:.decimals$}", e.mean, e.ci95)
}

/// `radio-aggregate.csv`: [`CSV_HEADER`], then a row per group and checkpoint.
pub fn csv(groups: &[Group]) -> String {
    let mut out = String::from(CSV_HEADER);
    for g in groups {
        let m = &g.measured;
        let mut end = vec![pair(&m.base_end[0], 1)];
        end.extend(m.union_end.iter().map(|e| pair(e, 1)));
        end.push(pair(&m.share_c0, 4));
        end.push(pair(&m.contacts, 1));
        end.push(pair(&m.base_contacts, 1));
        end.push(pair(&m.bytes_per_observation, 2));
        end.push(pair(&m.relayed, 1));
        let end = end.join(",");
        for (tick, counts) in &m.base {
            let base: Vec<String> = counts.iter().map(|e| pair(e, 1)).collect();
            let _ = writeln!(
                out,
                "{},{},{},{},{tick},{},{end}",
                g.condition.label,
                range_m(g.condition),
                g.policy,
                m.runs,
                base.join(",")
            );
        }
    }
    out
}

/// `mean ± ci` with `decimals`, or `–` without runs.
fn cell(e: &Estimate, decimals: usize) -> String {
    if e.mean.is_nan() {
        "–".into()
    } else {
        format!("{:.decimals$} ± {:.decimals$}", e.mean, e.ci95)
    }
}

/// The checkpoints the summary's table shows: 2000 and 4000 where they lie
/// before the last, then the last.
fn table_ticks(checkpoints: &[u64]) -> Vec<u64> {
    let last = checkpoints.last().copied().unwrap_or(0);
    let mut out: Vec<u64> = [2000, 4000]
        .into_iter()
        .filter(|t| *t < last && checkpoints.contains(t))
        .collect();
    out.push(last);
    out
}

/// The table of `radio-summary.md`: a row per range and policy.
pub fn table(groups: &[Group], checkpoints: &[u64]) -> String {
    let ticks = table_ticks(checkpoints);
    let mut md = String::from("| range | policy | runs |");
    let mut rule = String::from("|---|---|---|");
    for t in &ticks {
        let _ = write!(md, " base c0 @{t} |");
        rule.push_str("---|");
    }
    md.push_str(
        " base c0 at end | union c0 at end | base share of union c0 | contacts | relayed | radio bytes/obs. |\n",
    );
    rule.push_str("---|---|---|---|---|---|\n");
    md.push_str(&rule);
    for g in groups {
        let m = &g.measured;
        let _ = write!(md, "| {} | {} | {} |", g.condition.label, g.policy, m.runs);
        for t in &ticks {
            let at = m.base.iter().find(|(tick, _)| tick == t);
            let _ = write!(md, " {} |", at.map_or("–".into(), |(_, c)| cell(&c[0], 0)));
        }
        let _ = writeln!(
            md,
            " {} | {} | {} | {} | {} | {} |",
            cell(&m.base_end[0], 0),
            cell(&m.union_end[0], 0),
            cell(&m.share_c0, 2),
            cell(&m.contacts, 0),
            cell(&m.relayed, 0),
            cell(&m.bytes_per_observation, 1)
        );
    }
    md
}

/// The finished runs of one range and policy, in seed order.
fn read_runs(out: &Path, c: &Condition, policy: &str, seeds: u64) -> anyhow::Result<Vec<RadioRun>> {
    let mut runs = Vec::new();
    for seed in 1..=seeds {
        let dir = run_dir(out, &c.label, policy, seed);
        if let Some(report) = finished_report(&dir) {
            runs.push(RadioRun {
                curve: read_curve(&dir)?,
                report,
            });
        }
    }
    Ok(runs)
}

/// Writes every output of the range sweep from the finished runs in its folder.
pub fn aggregate(settings: &BenchSettings, plan: &Plan, sweep: &RangeSweep) -> anyhow::Result<()> {
    let points = checkpoints(sweep.ticks);
    let mut groups = Vec::new();
    let mut runs_of = Vec::new();
    for c in &plan.conditions {
        for p in &plan.policies {
            let runs = read_runs(&settings.out, c, p.label(), plan.seeds)?;
            groups.push(Group {
                condition: c,
                policy: p.label(),
                measured: measure(&runs, &points),
            });
            runs_of.push(runs);
        }
    }
    let series: Vec<plots::Series> = groups
        .iter()
        .zip(&runs_of)
        .map(|(g, runs)| plots::Series {
            range: &g.condition.label,
            policy: g.policy,
            curves: runs.iter().map(|r| &r.curve).collect(),
        })
        .collect();
    plots::base_vs_ticks(
        &settings.out.join("radio-base-c0-ticks.png"),
        &series,
        sweep.ticks,
    )?;
    plots::union_vs_base(&settings.out.join("radio-union-vs-base.png"), &groups)?;
    std::fs::write(settings.out.join("radio-aggregate.csv"), csv(&groups))?;
    let md = summary(settings, sweep, &groups, &points);
    std::fs::write(settings.out.join("radio-summary.md"), md)?;
    let command: Vec<String> = std::env::args().collect();
    std::fs::write(settings.out.join("command.txt"), command.join(" ") + "\n")?;
    Ok(())
}

/// `radio-summary.md`: what was run, the table and the plots.
fn summary(
    settings: &BenchSettings,
    sweep: &RangeSweep,
    groups: &[Group],
    points: &[u64],
) -> String {
    let r = &sweep.radio;
    format!(
        "# Radio range sweep\n\n\
         4 agents, {:.1}% obstacle occupancy, lockstep, drive `{}`, encoder `{}`, {} ticks per run; \
         radio: range factor {} per obstacle crossed, frame loss {}, {} bytes per robot per tick, \
         base station at ({}, {}). Mean ± 95% CI over seeds (Student's t). Produced by \
         `lcx bench --comms radio{}` (command line in `command.txt`).\n\n\
         Base c0 @T: the 0-simplices the base station (the server) held from observations made at \
         or before tick T (the server's curve up to the first observation it stored that was made \
         later: robots carry observations to the base late, so this is what reached it by T at \
         most). At end: after the run's last tick. The union is every observation of the robots' \
         team replicas at the end, whether or not it reached the base; the base's share is its c0 \
         over the union's, per run. Contacts: a peer coming into hearing, all robots together; \
         relayed: peers' observations robots carried to the base that it stored as new; radio \
         bytes per observation the team made. Per checkpoint in `radio-aggregate.csv`.\n\n\
         {}\n![base-known c0 against ticks](radio-base-c0-ticks.png)\n\n\
         ![base and union c0 at the end](radio-union-vs-base.png)\n",
        OCCUPANCY * 100.0,
        settings.preset.drive,
        settings.preset.encoder,
        sweep.ticks,
        r.obstacle_factor,
        r.loss,
        r.bytes_per_tick,
        r.base[0],
        r.base[1],
        if settings.quick { " --quick" } else { "" },
        table(groups, points)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(counts: &[u64], ticks: &[Option<u64>]) -> Curve {
        Curve {
            observations: counts.len() as u64,
            counts: counts.iter().map(|&c| [c, c + 1, c + 2]).collect(),
            ticks: ticks.to_vec(),
            ..Curve::default()
        }
    }

    #[test]
    fn base_counts_hold_the_last_observation_made_by_the_tick() {
        let c = curve(&[1, 3, 4], &[Some(100), Some(250), Some(900)]);
        assert_eq!(base_counts_at(&c, 0), [0; 3]);
        assert_eq!(base_counts_at(&c, 99), [0; 3]);
        assert_eq!(base_counts_at(&c, 100), [1, 2, 3]);
        assert_eq!(base_counts_at(&c, 249), [1, 2, 3]);
        assert_eq!(base_counts_at(&c, 250), [3, 4, 5]);
        assert_eq!(base_counts_at(&c, 900), [4, 5, 6]);
        assert_eq!(base_counts_at(&c, 10_000), [4, 5, 6]);
        assert_eq!(base_counts_at(&Curve::default(), 500), [0; 3]);
    }

    #[test]
    fn an_observation_stored_after_a_later_one_counts_from_that_one_on() {
        // the third, made at 120, reached the base after one made at 700
        let c = curve(&[1, 2, 3, 5], &[Some(100), Some(700), Some(120), None]);
        assert_eq!(base_counts_at(&c, 500), [1, 2, 3]);
        assert_eq!(base_counts_at(&c, 700), [5, 6, 7]);
    }

    #[test]
    fn checkpoints_every_500_ticks_end_at_the_run_length() {
        assert_eq!(checkpoints(2000), [500, 1000, 1500, 2000]);
        assert_eq!(checkpoints(1200), [500, 1000, 1200]);
        assert_eq!(checkpoints(300), [300]);
        assert_eq!(table_ticks(&checkpoints(6000)), [2000, 4000, 6000]);
        assert_eq!(table_ticks(&checkpoints(2000)), [2000]);
        assert_eq!(table_ticks(&checkpoints(3000)), [2000, 3000]);
    }

    #[test]
    fn labels_name_the_range_in_metres_or_inf() {
        assert_eq!(range_label(20.0), "range-20");
        assert_eq!(range_label(12.5), "range-12.5");
        assert_eq!(range_label(f32::INFINITY), "range-inf");
        let sweep = RangeSweep {
            radio: RadioSettings::default(),
            ranges: vec![80.0, 20.0, 80.0],
            ticks: 10,
        };
        assert_eq!(sweep.ranges(true), [80.0, 20.0]);
    }

    #[test]
    fn a_run_ends_at_the_sweeps_tick_limit_with_its_range() {
        let sweep = RangeSweep {
            radio: RadioSettings {
                loss: 0.2,
                ..RadioSettings::default()
            },
            ranges: Vec::new(),
            ticks: 1234,
        };
        let s = run_settings(RunSettings::default(), &sweep, f32::INFINITY);
        let radio = s.radio.unwrap();
        assert_eq!((radio.range_m, radio.loss), (None, 0.2));
        assert_eq!((s.ticks, s.stall_ticks), (Some(1234), None));
        let s = run_settings(RunSettings::default(), &sweep, 20.0);
        assert_eq!(s.radio.unwrap().range_m, Some(20.0));
    }
}
