//! Every numeric flag of `lcx-sim scenario`, `grid` and `serve` at the
//! edges of its range: the values inside are taken as given, the ones
//! outside are refused at parse time with a message naming the flag and
//! the range, and the range is in the flag's `--help`; the radio's flags
//! make the radio's settings and are refused without `--comms radio`.

use clap::{CommandFactory, Parser};
use lcx_sim::cli::{Cli, Cmd};

/// The flags every case of `grid` needs.
const GRID_NEEDS: &[&str] = &["--x", "0", "--y", "0", "--png", "g.png"];

/// `(subcommand, flag, value, accepted)`.
const CASES: &[(&str, &str, &str, bool)] = &[
    ("scenario", "--seed", "0", true),
    ("scenario", "--seed", "18446744073709551615", true),
    ("scenario", "--seed", "18446744073709551616", false),
    ("scenario", "--seed", "-1", false),
    ("scenario", "--obstacles", "0", true),
    ("scenario", "--obstacles", "200", true),
    ("scenario", "--obstacles", "201", false),
    ("scenario", "--obstacles", "-3", false),
    ("scenario", "--occupancy", "0", true),
    ("scenario", "--occupancy", "0.227", true),
    ("scenario", "--occupancy", "0.89", true),
    ("scenario", "--occupancy", "0.9", false),
    ("scenario", "--occupancy", "2", false),
    ("scenario", "--occupancy", "22.7", false),
    ("scenario", "--occupancy", "-0.5", false),
    ("scenario", "--occupancy", "NaN", false),
    ("scenario", "--destroy", "0", true),
    ("scenario", "--destroy", "1", true),
    ("scenario", "--destroy", "1.01", false),
    ("scenario", "--destroy", "-0.1", false),
    ("scenario", "--destroy", "inf", false),
    ("scenario", "--footprints", "1", true),
    ("scenario", "--footprints", "20,23,15", true),
    ("scenario", "--footprints", "20,0.5", false),
    ("scenario", "--footprints", "-20", false),
    ("scenario", "--footprints", "inf", false),
    ("scenario", "--starts", "1", true),
    ("scenario", "--starts", "64", true),
    ("scenario", "--starts", "0", false),
    ("scenario", "--starts", "65", false),
    ("scenario", "--scale", "0.1", true),
    ("scenario", "--scale", "20", true),
    ("scenario", "--scale", "0", false),
    ("scenario", "--scale", "20.5", false),
    ("scenario", "--scale", "-3", false),
    ("grid", "--x", "-104", true),
    ("grid", "--x", "NaN", false),
    ("grid", "--y", "inf", false),
    ("grid", "--heading", "-150", true),
    ("grid", "--heading", "-inf", false),
    ("grid", "--cell-px", "1", true),
    ("grid", "--cell-px", "64", true),
    ("grid", "--cell-px", "0", false),
    ("grid", "--cell-px", "65", false),
    ("grid", "--starts", "65", false),
    ("serve", "--agents", "1", true),
    ("serve", "--agents", "64", true),
    ("serve", "--agents", "0", false),
    ("serve", "--agents", "65", false),
    ("serve", "--agents", "-1", false),
    ("serve", "--timeout", "0.05", true),
    ("serve", "--timeout", "86400", true),
    ("serve", "--timeout", "0", false),
    ("serve", "--timeout", "86401", false),
    ("serve", "--timeout", "-2", false),
    ("serve", "--timeout", "NaN", false),
    ("serve", "--max-ticks", "1", true),
    ("serve", "--max-ticks", "0", false),
    ("serve", "--max-ticks", "-5", false),
    ("serve", "--solver-iterations", "1", true),
    ("serve", "--solver-iterations", "100", true),
    ("serve", "--solver-iterations", "0", false),
    ("serve", "--solver-iterations", "101", false),
    ("serve", "--wait-for", "0", true),
    ("serve", "--wait-for", "64", true),
    ("serve", "--wait-for", "65", false),
    ("serve", "--wait-for", "-1", false),
    ("serve", "--max-connections", "1", true),
    ("serve", "--max-connections", "1048576", true),
    ("serve", "--max-connections", "0", false),
    ("serve", "--max-connections", "1048577", false),
    ("serve", "--head-timeout", "0.5", true),
    ("serve", "--head-timeout", "0", false),
    ("serve", "--head-timeout", "1e9", false),
    ("serve", "--body-timeout", "86400", true),
    ("serve", "--body-timeout", "0", false),
    ("serve", "--write-timeout", "10", true),
    ("serve", "--write-timeout", "-10", false),
    ("serve", "--seed", "-1", false),
    ("serve", "--occupancy", "2", false),
    ("serve", "--radio-range", "40", true),
    ("serve", "--radio-range", "100000", true),
    ("serve", "--radio-range", "inf", true),
    ("serve", "--radio-range", "0", false),
    ("serve", "--radio-range", "-5", false),
    ("serve", "--radio-range", "100001", false),
    ("serve", "--radio-range", "NaN", false),
    ("serve", "--radio-obstacle-factor", "0", true),
    ("serve", "--radio-obstacle-factor", "1", true),
    ("serve", "--radio-obstacle-factor", "1.5", false),
    ("serve", "--radio-obstacle-factor", "-0.1", false),
    ("serve", "--radio-loss", "0", true),
    ("serve", "--radio-loss", "0.99", true),
    ("serve", "--radio-loss", "1", false),
    ("serve", "--radio-loss", "-0.1", false),
    ("serve", "--radio-bytes-per-tick", "1", true),
    ("serve", "--radio-bytes-per-tick", "1048576", true),
    ("serve", "--radio-bytes-per-tick", "0", false),
    ("serve", "--radio-bytes-per-tick", "1048577", false),
    ("serve", "--base", "-10.5,20", true),
    ("serve", "--base", "10", false),
    ("serve", "--base", "1,2,3", false),
    ("serve", "--base", "inf,0", false),
];

/// The range each flag's refusal and help name.
fn range(flag: &str) -> &'static str {
    match flag {
        "--seed" => "0 to 18446744073709551615",
        "--obstacles" => "0 to 200",
        "--occupancy" => "[0, 0.9)",
        "--destroy" => "[0, 1]",
        "--footprints" => "1 m or more",
        "--starts" | "--agents" => "1 to 64",
        "--scale" => "(0, 20]",
        "--x" | "--y" | "--heading" => "finite",
        "--cell-px" => "1 to 64",
        "--timeout" | "--head-timeout" | "--body-timeout" | "--write-timeout" => "(0, 86400]",
        "--max-ticks" => "1 or more",
        "--solver-iterations" => "1 to 100",
        "--wait-for" => "0 to 64",
        "--max-connections" => "1 to 1048576",
        "--radio-range" => "(0, 100000]",
        "--radio-obstacle-factor" => "[0, 1]",
        "--radio-loss" => "[0, 1)",
        "--radio-bytes-per-tick" => "1 to 1048576",
        "--base" => "X,Y",
        other => panic!("no range for {other}"),
    }
}

/// `lcx-sim COMMAND FLAG VALUE` with what the command needs besides.
fn argv<'a>(command: &'a str, flag: &'a str, value: &'a str) -> Vec<&'a str> {
    let mut argv = vec!["lcx-sim", command];
    if command == "grid" {
        argv.extend(GRID_NEEDS);
        if let Some(at) = argv.iter().position(|a| *a == flag) {
            argv.drain(at..at + 2);
        }
    }
    argv.extend([flag, value]);
    argv
}

#[test]
fn every_numeric_flag_takes_its_range_and_refuses_the_rest() {
    let mut wrong = Vec::new();
    for &(command, flag, value, accepted) in CASES {
        let parsed = Cli::try_parse_from(argv(command, flag, value));
        match (&parsed, accepted) {
            (Ok(_), true) => {}
            (Err(e), false) => {
                let text = e.to_string();
                // a refusal names the flag and its range, not some other complaint
                if !text.contains(flag) || !text.contains(range(flag)) {
                    wrong.push(format!(
                        "{command} {flag} {value}: refused without naming {flag} and {}: {text}",
                        range(flag)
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
fn every_numeric_flag_has_its_range_in_its_help() {
    let mut cli = Cli::command();
    let mut wrong = Vec::new();
    for &(command, flag, _, _) in CASES {
        let sub = cli.find_subcommand_mut(command).unwrap();
        let arg = sub
            .get_arguments()
            .find(|a| a.get_long() == flag.strip_prefix("--"))
            .unwrap_or_else(|| panic!("{command} has no {flag}"));
        let help = arg.get_help().map(ToString::to_string).unwrap_or_default();
        if !help.contains(range(flag)) {
            wrong.push(format!(
                "{command} {flag}: {:?} not in {help:?}",
                range(flag)
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn accepted_values_reach_the_scenario_and_the_limits_unchanged() {
    let Ok(Cli {
        cmd: Cmd::Serve(args),
    }) = Cli::try_parse_from([
        "lcx-sim",
        "serve",
        "--occupancy",
        "0.3",
        "--destroy",
        "0.25",
        "--starts",
        "64",
        "--seed",
        "7",
        "--footprints",
        "1,30",
        "--head-timeout",
        "0.5",
    ])
    else {
        panic!("parses");
    };
    let scen = args.scen.config();
    assert_eq!(scen.obstacles, lcx_sim::ObstacleSpec::Occupancy(0.3));
    assert_eq!((scen.destroy, scen.agents, scen.seed), (0.25, 64, 7));
    assert_eq!(scen.footprints, [1.0, 30.0]);
    scen.validate().unwrap();
    let limits = args.limits.limits();
    assert_eq!(limits.head_timeout, std::time::Duration::from_millis(500));
}

#[test]
fn a_percentage_for_an_occupancy_is_refused_with_the_fraction_to_write() {
    let Err(e) = Cli::try_parse_from(["lcx-sim", "scenario", "--occupancy", "22.7"]) else {
        panic!("22.7 is refused");
    };
    assert!(e.to_string().contains("write 0.227"), "{e}");
}

#[test]
fn waiting_for_more_agents_than_may_register_is_refused() {
    let parse = |wait: &str| match Cli::try_parse_from([
        "lcx-sim",
        "serve",
        "--agents",
        "4",
        "--wait-for",
        wait,
    ]) {
        Ok(Cli {
            cmd: Cmd::Serve(args),
        }) => args,
        _ => panic!("each flag alone is in range"),
    };
    parse("4").check().unwrap();
    let e = parse("5").check().unwrap_err();
    assert!(e.to_string().contains("--wait-for 5"), "{e}");
}

#[test]
fn the_binary_refuses_a_value_out_of_range_before_doing_anything() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lcx-sim"))
        .args(["serve", "--listen", "127.0.0.1:0", "--agents", "65"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "clap's usage error");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--agents") && stderr.contains("1 to 64"),
        "{stderr}"
    );
    assert!(out.stdout.is_empty(), "announced something");
}

/// `lcx-sim serve` with these flags after `serve`.
fn serve_args(flags: &[&str]) -> lcx_sim::cli::ServeArgs {
    let argv = ["lcx-sim", "serve"].iter().chain(flags);
    match Cli::try_parse_from(argv) {
        Ok(Cli {
            cmd: Cmd::Serve(args),
        }) => args,
        Err(e) => panic!("{flags:?}: {e}"),
        Ok(_) => unreachable!(),
    }
}

#[test]
fn the_radio_flags_make_the_radio_and_need_comms_radio() {
    use lcx_proto::radio::RadioSettings;

    assert_eq!(serve_args(&[]).radio.settings().unwrap(), None);
    assert_eq!(
        serve_args(&["--comms", "radio"]).radio.settings().unwrap(),
        Some(RadioSettings::default())
    );
    let given = serve_args(&[
        "--comms",
        "radio",
        "--radio-range",
        "inf",
        "--radio-obstacle-factor",
        "0",
        "--radio-loss",
        "0.25",
        "--radio-bytes-per-tick",
        "64",
        "--base=-10.5,20",
    ]);
    assert_eq!(
        given.radio.settings().unwrap(),
        Some(RadioSettings {
            range_m: None,
            obstacle_factor: 0.0,
            loss: 0.25,
            bytes_per_tick: 64,
            base: [-10.5, 20.0],
        })
    );
    for (flag, value) in [
        ("--radio-range", "20"),
        ("--radio-obstacle-factor", "1"),
        ("--radio-loss", "0"),
        ("--radio-bytes-per-tick", "10"),
        ("--base", "1,1"),
    ] {
        let args = serve_args(&[flag, value]);
        let e = args.check().unwrap_err().to_string();
        assert_eq!(e, format!("{flag} needs --comms radio"));
        let args = serve_args(&["--comms", "global", flag, value]);
        assert!(args.check().is_err(), "{flag} with --comms global");
        serve_args(&["--comms", "radio", flag, value])
            .check()
            .unwrap();
    }
    let Err(e) = Cli::try_parse_from(["lcx-sim", "serve", "--comms", "mesh"]) else {
        panic!("an unknown --comms is refused");
    };
    assert!(e.to_string().contains("expected global or radio"), "{e}");
}
