//! Every numeric flag of `lcx up`, `lcx bench` and `lcx soak` at the edges
//! of its range: the values inside are taken as given, the ones outside are
//! refused at parse time with a message, never run as another experiment.

use clap::Parser;
use lcx::cli::{BenchArgs, SoakArgs, UpArgs};

#[derive(Parser)]
enum Lcx {
    Up(UpArgs),
    Bench(BenchArgs),
    Soak(SoakArgs),
}

/// `(subcommand, flag, value, accepted)`.
const CASES: &[(&str, &str, &str, bool)] = &[
    ("up", "--seed", "0", true),
    ("up", "--seed", "18446744073709550", true),
    ("up", "--seed", "18446744073709551", false),
    ("up", "--seed", "-1", false),
    ("up", "--obstacles", "0", true),
    ("up", "--obstacles", "200", true),
    ("up", "--obstacles", "201", false),
    ("up", "--obstacles", "100000", false),
    ("up", "--occupancy", "0.227", true),
    ("up", "--occupancy", "0.89", true),
    ("up", "--occupancy", "0", false),
    ("up", "--occupancy", "0.9", false),
    ("up", "--occupancy", "2", false),
    ("up", "--occupancy", "22.7", false),
    ("up", "--occupancy", "-0.5", false),
    ("up", "--occupancy", "NaN", false),
    ("up", "--destroy", "0", true),
    ("up", "--destroy", "1", true),
    ("up", "--destroy", "1.01", false),
    ("up", "--destroy", "-0.1", false),
    ("up", "--destroy", "inf", false),
    ("up", "--agents", "1", true),
    ("up", "--agents", "64", true),
    ("up", "--agents", "0", false),
    ("up", "--agents", "65", false),
    ("up", "--observations", "1", true),
    ("up", "--observations", "0", false),
    ("up", "--observations", "-5", false),
    ("up", "--ticks", "1", true),
    ("up", "--ticks", "0", false),
    ("up", "--max-seconds", "1", true),
    ("up", "--max-seconds", "0", false),
    ("up", "--stall-ticks", "1", true),
    ("up", "--stall-ticks", "0", false),
    ("up", "--radio-range", "40", true),
    ("up", "--radio-range", "100000", true),
    ("up", "--radio-range", "inf", true),
    ("up", "--radio-range", "0", false),
    ("up", "--radio-range", "-5", false),
    ("up", "--radio-range", "100001", false),
    ("up", "--radio-range", "NaN", false),
    ("up", "--radio-obstacle-factor", "0", true),
    ("up", "--radio-obstacle-factor", "1", true),
    ("up", "--radio-obstacle-factor", "1.5", false),
    ("up", "--radio-obstacle-factor", "-0.1", false),
    ("up", "--radio-loss", "0", true),
    ("up", "--radio-loss", "0.99", true),
    ("up", "--radio-loss", "1", false),
    ("up", "--radio-loss", "-0.1", false),
    ("up", "--radio-bytes-per-tick", "1", true),
    ("up", "--radio-bytes-per-tick", "1048576", true),
    ("up", "--radio-bytes-per-tick", "0", false),
    ("up", "--radio-bytes-per-tick", "1048577", false),
    ("up", "--base", "-10.5,20", true),
    ("up", "--base", "10", false),
    ("up", "--base", "1,2,3", false),
    ("up", "--base", "inf,0", false),
    ("bench", "--seeds", "1", true),
    ("bench", "--seeds", "0", false),
    ("bench", "--observations", "1", true),
    ("bench", "--observations", "0", false),
    ("bench", "--jobs", "1", true),
    ("bench", "--jobs", "0", false),
    ("bench", "--max-seconds", "0", false),
    ("bench", "--max-ticks", "1", true),
    ("bench", "--max-ticks", "0", false),
    ("bench", "--budgets", "1,250", true),
    ("bench", "--budgets", "0,250", false),
    ("bench", "--budgets", "100,-1", false),
    ("bench", "--radio-ranges", "20,40,80,inf", true),
    ("bench", "--radio-ranges", "inf", true),
    ("bench", "--radio-ranges", "100000", true),
    ("bench", "--radio-ranges", "0", false),
    ("bench", "--radio-ranges", "40,0", false),
    ("bench", "--radio-ranges", "-20", false),
    ("bench", "--radio-ranges", "100001", false),
    ("bench", "--radio-ticks", "1", true),
    ("bench", "--radio-ticks", "0", false),
    ("bench", "--radio-ticks", "-1", false),
    ("bench", "--radio-loss", "1", false),
    ("soak", "--agents", "1", true),
    ("soak", "--agents", "0", false),
    ("soak", "--agents", "65", false),
    ("soak", "--observations", "1", true),
    ("soak", "--observations", "0", false),
    ("soak", "--server-kills", "0", true),
    ("soak", "--server-kills", "100", true),
    ("soak", "--server-kills", "101", false),
    ("soak", "--agent-kills", "60", true),
    ("soak", "--agent-kills", "61", false),
    ("soak", "--seed", "18446744073709551", false),
    ("soak", "--max-seconds", "0", false),
    ("soak", "--stall-ticks", "0", false),
];

#[test]
fn every_numeric_flag_takes_its_range_and_refuses_the_rest() {
    let mut wrong = Vec::new();
    for &(command, flag, value, accepted) in CASES {
        let parsed = Lcx::try_parse_from(["lcx", command, flag, value]);
        match (&parsed, accepted) {
            (Ok(_), true) => {}
            (Err(e), false) => {
                let text = e.to_string();
                // a refusal names the flag, not some other complaint
                if !text.contains(flag) {
                    wrong.push(format!(
                        "{command} {flag} {value}: refused without naming the flag: {text}"
                    ));
                }
            }
            (Ok(_), false) => wrong.push(format!("{command} {flag} {value}: accepted")),
            (Err(e), true) => wrong.push(format!("{command} {flag} {value}: refused: {e}")),
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn accepted_values_reach_the_settings_unchanged() {
    let Ok(Lcx::Up(args)) = Lcx::try_parse_from([
        "lcx",
        "up",
        "--policy",
        "lcca",
        "--occupancy",
        "0.3",
        "--destroy",
        "0.25",
        "--agents",
        "64",
        "--seed",
        "7",
    ]) else {
        panic!("parses");
    };
    let (settings, _) = args.settings().unwrap();
    assert_eq!(settings.obstacles, lcx::settings::Obstacles::Occupancy(0.3));
    assert_eq!(
        (settings.destroy, settings.agents, settings.seed),
        (0.25, 64, 7)
    );
}

#[test]
fn radio_settings_need_radio_comms_and_a_policy_that_plans_on_board() {
    let parse = |extra: &[&str]| {
        let mut argv = vec!["lcx", "up"];
        argv.extend_from_slice(extra);
        let Ok(Lcx::Up(args)) = Lcx::try_parse_from(argv) else {
            panic!("each flag alone is in range: {extra:?}");
        };
        args.settings().map(|(s, _)| s).map_err(|e| e.to_string())
    };
    let e = parse(&["--radio-range", "20"]).unwrap_err();
    assert!(e.contains("--radio-range needs --comms radio"), "{e}");
    let e = parse(&["--comms", "radio", "--policy", "lcca"]).unwrap_err();
    assert!(e.contains("lcca plans on the server"), "{e}");
    let s = parse(&[
        "--comms",
        "radio",
        "--policy",
        "greedy",
        "--radio-range",
        "inf",
        "--base=-3,4",
    ])
    .unwrap();
    let radio = s.radio.expect("radio mode");
    assert_eq!((radio.range_m, radio.base), (None, [-3.0, 4.0]));
    assert_eq!(radio.loss, lcx_proto::radio::DEFAULT_LOSS);
    assert_eq!(
        s.ticks,
        Some(lcx::cli::RADIO_RUN_TICKS),
        "a radio run ends at its tick limit"
    );
    assert_eq!(s.stall_ticks, None);
    let global = parse(&["--policy", "greedy"]).unwrap();
    assert!(global.radio.is_none() && global.ticks.is_none());
}

#[test]
fn a_percentage_for_an_occupancy_is_refused_with_the_fraction_to_write() {
    let Err(e) = Lcx::try_parse_from(["lcx", "up", "--occupancy", "22.7"]) else {
        panic!("22.7 is refused");
    };
    assert!(e.to_string().contains("write 0.227"), "{e}");
}

#[test]
fn a_soak_with_more_robots_than_a_world_takes_is_refused() {
    let Ok(Lcx::Soak(args)) =
        Lcx::try_parse_from(["lcx", "soak", "--agents", "60", "--agent-kills", "5"])
    else {
        panic!("each flag alone is in range");
    };
    let e = args.settings().unwrap_err();
    assert!(e.to_string().contains("at most 64"), "{e}");
}
