//! Every numeric flag of `lcx-agent` at the edges of its range: the values
//! inside are taken as given, the ones outside are refused at parse time
//! with a message naming the flag and the range, the range is in the flag's
//! `--help`, and a flag's environment variable goes through the same check.

use clap::{CommandFactory, Parser};
use lcx_agent::cli::Cli;

/// `(flag, value, accepted)`.
const CASES: &[(&str, &str, bool)] = &[
    ("--until-observations", "1", true),
    ("--until-observations", "0", false),
    ("--until-observations", "-5", false),
    ("--max-decisions", "1", true),
    ("--max-decisions", "18446744073709551615", true),
    ("--max-decisions", "0", false),
    ("--max-decisions", "-1", false),
    ("--agent-id", "0", true),
    ("--agent-id", "9223372036854775807", true),
    ("--agent-id", "9223372036854775808", false),
    ("--agent-id", "-1", false),
    ("--seed", "0", true),
    ("--seed", "18446744073709551615", true),
    ("--seed", "18446744073709551616", false),
    ("--seed", "-1", false),
    ("--register-attempts", "1", true),
    ("--register-attempts", "10000", true),
    ("--register-attempts", "0", false),
    ("--register-attempts", "10001", false),
    ("--settle-limit", "0", true),
    ("--settle-limit", "86400", true),
    ("--settle-limit", "86401", false),
    ("--settle-limit", "-1", false),
    ("--settle-limit", "NaN", false),
    ("--sim-timeout", "0.1", true),
    ("--sim-timeout", "86400", true),
    ("--sim-timeout", "0", false),
    ("--sim-timeout", "1e9", false),
    ("--sim-timeout", "inf", false),
    ("--sim-give-up", "0.5", true),
    ("--sim-give-up", "0", false),
    ("--sim-give-up", "-30", false),
    ("--server-timeout", "2", true),
    ("--server-timeout", "0", false),
    ("--server-timeout", "86401", false),
    ("--final-flush", "0", true),
    ("--final-flush", "30", true),
    ("--final-flush", "-5", false),
    ("--final-flush", "90000", false),
    ("--log-every", "0.5", true),
    ("--log-every", "0", false),
    ("--log-every", "abc", false),
    ("--threads", "1", true),
    ("--threads", "256", true),
    ("--threads", "0", false),
    ("--threads", "257", false),
];

/// The range each flag's refusal and help name.
fn range(flag: &str) -> &'static str {
    match flag {
        "--until-observations" | "--max-decisions" => "1 or more",
        "--agent-id" => "0 to 9223372036854775807",
        "--seed" => "0 to 18446744073709551615",
        "--register-attempts" => "1 to 10000",
        "--settle-limit" | "--final-flush" => "[0, 86400]",
        "--sim-timeout" | "--sim-give-up" | "--server-timeout" | "--log-every" => "(0, 86400]",
        "--threads" => "1 to 256",
        other => panic!("no range for {other}"),
    }
}

#[test]
fn every_numeric_flag_takes_its_range_and_refuses_the_rest() {
    let mut wrong = Vec::new();
    for &(flag, value, accepted) in CASES {
        let parsed = Cli::try_parse_from(["lcx-agent", flag, value]);
        match (&parsed, accepted) {
            (Ok(_), true) => {}
            (Err(e), false) => {
                let text = e.to_string();
                // a refusal names the flag and its range, not some other complaint
                if !text.contains(flag) || !text.contains(range(flag)) {
                    wrong.push(format!(
                        "{flag} {value}: refused without naming {flag} and {}: {text}",
                        range(flag)
                    ));
                }
            }
            (Ok(_), false) => wrong.push(format!("{flag} {value}: accepted")),
            (Err(e), true) => wrong.push(format!("{flag} {value}: refused: {e}")),
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn every_numeric_flag_has_its_range_in_its_help() {
    let cli = Cli::command();
    let mut wrong = Vec::new();
    for &(flag, _, _) in CASES {
        let arg = cli
            .get_arguments()
            .find(|a| a.get_long() == flag.strip_prefix("--"))
            .unwrap_or_else(|| panic!("no {flag}"));
        let help = arg.get_help().map(ToString::to_string).unwrap_or_default();
        if !help.contains(range(flag)) {
            wrong.push(format!("{flag}: {:?} not in {help:?}", range(flag)));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn accepted_values_reach_the_flags_unchanged() {
    let cli = Cli::try_parse_from([
        "lcx-agent",
        "--settle-limit",
        "0",
        "--final-flush",
        "30",
        "--sim-give-up",
        "0.5",
        "--agent-id",
        "7",
        "--max-decisions",
        "300",
        "--threads",
        "2",
    ])
    .unwrap();
    assert_eq!(
        (cli.settle_limit, cli.final_flush, cli.sim_give_up),
        (0.0, 30.0, 0.5)
    );
    assert_eq!(
        (cli.agent_id, cli.max_decisions, cli.threads),
        (Some(7), Some(300), 2)
    );
}

#[test]
fn an_environment_variable_out_of_range_is_refused_as_its_flag_would_be() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lcx-agent"))
        .env("LCX_OBSERVATIONS", "0")
        .args(["--sim", "http://127.0.0.1:9", "--register-attempts", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "clap's usage error");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--until-observations") && stderr.contains("1 or more"),
        "{stderr}"
    );
    assert!(!stderr.contains("registering"), "it ran: {stderr}");
}
