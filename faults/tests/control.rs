//! The control API changes the faults of a running proxy; the binary
//! announces both addresses and stops on SIGTERM.

mod support;

use std::time::Duration;

use lcx_common::child::Proc;
use lcx_faults::FaultsStatus;
use support::{Proxy, Upstream, client};

async fn status(control_url: &str) -> FaultsStatus {
    let answer = client()
        .get(format!("{control_url}/faults"))
        .send()
        .await
        .unwrap();
    assert_eq!(answer.status(), 200);
    answer.json().await.unwrap()
}

async fn put(control_url: &str, spec: &str) -> reqwest::Response {
    client()
        .put(format!("{control_url}/faults"))
        .body(spec.to_owned())
        .send()
        .await
        .unwrap()
}

#[tokio::test]
async fn a_change_through_the_control_api_applies_to_the_next_request() {
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "none", 5).await;
    let at_start = status(&proxy.control_url).await;
    assert_eq!(at_start.config, "none");
    assert_eq!(at_start.seed, 5);
    assert_eq!(client().get(&proxy.url).send().await.unwrap().status(), 201);

    let answer = put(&proxy.control_url, "drop-req=1").await;
    assert_eq!(answer.status(), 200);
    let changed: FaultsStatus = answer.json().await.unwrap();
    assert_eq!(changed.config, "drop-req=1");
    assert!(client().get(&proxy.url).send().await.is_err());
    assert_eq!(upstream.hits(), 1);

    // a bad list is refused with its reason and changes nothing
    let answer = put(&proxy.control_url, "drop-req=1,bogus=2").await;
    assert_eq!(answer.status(), 400);
    let reason = answer.text().await.unwrap();
    assert!(reason.contains("unknown fault `bogus`"), "{reason}");
    let answer = put(&proxy.control_url, "dup=3").await;
    assert_eq!(answer.status(), 400);
    assert_eq!(status(&proxy.control_url).await.config, "drop-req=1");

    assert_eq!(put(&proxy.control_url, "none").await.status(), 200);
    assert_eq!(client().get(&proxy.url).send().await.unwrap().status(), 201);
    let end = status(&proxy.control_url).await;
    assert_eq!(end.config, "none");
    let c = end.counters;
    assert_eq!((c.requests, c.dropped_requests, c.answered), (3, 1, 2));
    assert_eq!(proxy.faults.config().to_string(), "none");
}

#[tokio::test]
async fn the_control_api_answers_404_and_405_elsewhere() {
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "none", 5).await;
    let answer = client()
        .get(format!("{}/nothing", proxy.control_url))
        .send()
        .await
        .unwrap();
    assert_eq!(answer.status(), 404);
    let answer = client()
        .post(format!("{}/faults", proxy.control_url))
        .send()
        .await
        .unwrap();
    assert_eq!(answer.status(), 405);
    assert_eq!(answer.headers()["allow"], "GET, PUT");
}

#[tokio::test]
async fn the_binary_announces_proxies_is_controlled_and_stops_on_sigterm() {
    let upstream = Upstream::start().await;
    let logs = tempfile::tempdir().unwrap();
    let args: Vec<String> = [
        "--listen",
        "127.0.0.1:0",
        "--upstream",
        &upstream.addr.to_string(),
        "--faults",
        "delay=1ms",
        "--control",
        "127.0.0.1:0",
        "--seed",
        "11",
    ]
    .map(String::from)
    .to_vec();
    let mut proc = Proc::spawn(
        "lcx-faults",
        env!("CARGO_BIN_EXE_lcx-faults").as_ref(),
        &args,
        logs.path().join("lcx-faults.log"),
        None,
    )
    .unwrap();
    let within = Duration::from_secs(10);
    let proxy_url = proc.address(within).await.unwrap();
    let control_url = proc.address(within).await.unwrap();
    assert_ne!(proxy_url, control_url);

    assert_eq!(client().get(&proxy_url).send().await.unwrap().status(), 201);
    let before = status(&control_url).await;
    assert_eq!((before.config.as_str(), before.seed), ("delay=1ms", 11));
    assert_eq!(put(&control_url, "reset=1").await.status(), 200);
    assert!(client().get(&proxy_url).send().await.is_err());
    assert_eq!(upstream.hits(), 1);

    let (exit, _) = proc.stop(within).await;
    assert!(exit.is_some_and(|s| s.success()), "{exit:?}");
    let log = std::fs::read_to_string(logs.path().join("lcx-faults.log")).unwrap();
    assert!(log.contains("faults changed"), "{log}");
}

#[test]
fn the_binary_refuses_a_bad_fault_list_with_the_reason() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lcx-faults"))
        .args(["--upstream", "127.0.0.1:9", "--faults", "drop-req=2"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("not a probability between 0 and 1"),
        "{stderr}"
    );
}
