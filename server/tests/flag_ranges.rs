//! Every numeric flag of `lcx-server` at the edges of its range: the values
//! inside are taken as given, the ones outside are refused at parse time
//! with a message naming the flag and the range, the range is in the flag's
//! `--help`, and a flag's environment variable goes through the same check.

use clap::{CommandFactory, Parser};
use lcx_server::cli::Args;

/// `(flag, value, accepted)`.
const CASES: &[(&str, &str, bool)] = &[
    ("--max-connections", "1", true),
    ("--max-connections", "1048576", true),
    ("--max-connections", "0", false),
    ("--max-connections", "1048577", false),
    ("--max-connections", "-1", false),
    ("--reserved-connections", "0", true),
    ("--reserved-connections", "1048575", true),
    ("--reserved-connections", "1048576", false),
    ("--reserved-connections", "-1", false),
    ("--head-timeout-s", "0.5", true),
    ("--head-timeout-s", "86400", true),
    ("--head-timeout-s", "0", false),
    ("--head-timeout-s", "86401", false),
    ("--head-timeout-s", "-10", false),
    ("--head-timeout-s", "NaN", false),
    ("--body-timeout-s", "10", true),
    ("--body-timeout-s", "0", false),
    ("--body-timeout-s", "inf", false),
    ("--write-timeout-s", "1", true),
    ("--write-timeout-s", "0", false),
    ("--write-timeout-s", "1e6", false),
    ("--create-tokens", "1", true),
    ("--create-tokens", "4096", true),
    ("--create-tokens", "0", false),
    ("--create-tokens", "4097", false),
    ("--create-tokens", "-4", false),
];

/// The range each flag's refusal and help name.
fn range(flag: &str) -> &'static str {
    match flag {
        "--max-connections" => "1 to 1048576",
        "--reserved-connections" => "0 to 1048575",
        "--head-timeout-s" | "--body-timeout-s" | "--write-timeout-s" => "(0, 86400]",
        "--create-tokens" => "1 to 4096",
        other => panic!("no range for {other}"),
    }
}

/// `lcx-server FLAG VALUE` (`--create-tokens` needs `--tokens`).
fn argv<'a>(flag: &'a str, value: &'a str) -> Vec<&'a str> {
    let mut argv = vec!["lcx-server", flag, value];
    if flag == "--create-tokens" {
        argv.extend(["--tokens", "data/tokens"]);
    }
    argv
}

#[test]
fn every_numeric_flag_takes_its_range_and_refuses_the_rest() {
    let mut wrong = Vec::new();
    for &(flag, value, accepted) in CASES {
        let parsed = Args::try_parse_from(argv(flag, value));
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
    let cli = Args::command();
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
fn accepted_values_reach_the_limits_unchanged() {
    let args = Args::try_parse_from([
        "lcx-server",
        "--max-connections",
        "64",
        "--reserved-connections",
        "8",
        "--head-timeout-s",
        "0.5",
        "--write-timeout-s",
        "86400",
    ])
    .unwrap();
    let limits = args.limits().unwrap();
    assert_eq!(
        (limits.max_connections, limits.reserved_connections),
        (64, 8)
    );
    assert_eq!(limits.head_timeout, std::time::Duration::from_millis(500));
    assert_eq!(limits.body_timeout, std::time::Duration::from_secs(10));
    assert_eq!(limits.write_timeout, std::time::Duration::from_secs(86_400));
    // the default keeps an eighth
    let args = Args::try_parse_from(["lcx-server", "--max-connections", "1"]).unwrap();
    assert_eq!(args.limits().unwrap().reserved_connections, 0);
}

#[test]
fn reserving_every_connection_for_the_agents_is_refused() {
    let args = Args::try_parse_from([
        "lcx-server",
        "--max-connections",
        "8",
        "--reserved-connections",
        "8",
    ])
    .unwrap();
    let e = args.limits().unwrap_err().to_string();
    assert!(e.contains("--reserved-connections (8)"), "{e}");
}

#[test]
fn an_environment_variable_out_of_range_is_refused_as_its_flag_would_be() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lcx-server"))
        .env("LCX_MAX_CONNECTIONS", "0")
        .args(["--listen", "127.0.0.1:0", "--db"])
        .arg(dir.path().join("lcx.db"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "clap's usage error");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--max-connections") && stderr.contains("1 to 1048576"),
        "{stderr}"
    );
    assert!(
        !dir.path().join("lcx.db").exists(),
        "it opened the database"
    );
}
