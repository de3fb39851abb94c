//! The hostile-client probe of docs/reliability.md against a real
//! `lcx-sim serve` process (ignored by default: it runs for about a minute
//! and opens 1,200 sockets). It prints one line per probe with the sim's
//! resident memory; `LCX_SIM_BIN` names another build to probe (the figures
//! "before" are this probe against the build before the limits).
//!
//! `cargo test -p lcx-sim --test probe -- --ignored --nocapture`

mod common;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{CONTINUATION, TEXT, frame_head, ws_handshake};
use lcx_common::tokens::Tokens;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

/// A probed sim process.
struct Probed {
    child: Child,
    addr: std::net::SocketAddr,
}

impl Probed {
    /// `lcx-sim serve` with `args`; `None` when that build refuses them.
    fn start(args: &[&str]) -> Option<Probed> {
        let bin = std::env::var_os("LCX_SIM_BIN").map_or_else(
            || PathBuf::from(env!("CARGO_BIN_EXE_lcx-sim")),
            PathBuf::from,
        );
        let mut child = Command::new(bin)
            .args(["serve", "--listen", "127.0.0.1:0", "--agents", "2"])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let addr = line
            .trim()
            .rsplit(' ')
            .next()
            .and_then(|url| url.strip_prefix("http://"))
            .and_then(|a| a.parse().ok());
        let Some(addr) = addr else {
            // a build that refuses the flags prints no address line
            let _ = child.kill();
            let _ = child.wait();
            return None;
        };
        Some(Probed { child, addr })
    }

    /// Resident memory now and at its peak, MB.
    fn rss_mb(&self) -> (f64, f64) {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id()))
            .unwrap_or_default();
        let kb = |key: &str| {
            status
                .lines()
                .find_map(|l| l.strip_prefix(key))
                .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
                .unwrap_or(0.0)
        };
        (kb("VmRSS:") / 1000.0, kb("VmHWM:") / 1000.0)
    }
}

impl Drop for Probed {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// How many of `streams` the server has not closed: reading what arrived
/// (a refusal, say) finds neither the end of the stream nor an error.
fn still_open(streams: &[TcpStream]) -> usize {
    let mut buf = [0u8; 4096];
    streams
        .iter()
        .filter(|s| {
            loop {
                match s.try_read(&mut buf) {
                    Ok(0) => break false,
                    Ok(_) => continue,
                    Err(e) => break e.kind() == std::io::ErrorKind::WouldBlock,
                }
            }
        })
        .count()
}

/// 1,000 silent connections and 200 that send a request head a byte a
/// second; after 30 s, how many of each are still open.
async fn idle_and_slowloris() {
    let sim = Probed::start(&[]).unwrap();
    let (before, _) = sim.rss_mb();
    let mut idle = Vec::new();
    for _ in 0..1000 {
        idle.push(TcpStream::connect(sim.addr).await.unwrap());
    }
    let mut slow = Vec::new();
    for _ in 0..200 {
        slow.push(TcpStream::connect(sim.addr).await.unwrap());
    }
    let head = b"GET /healthz HTTP/1.1\r\nhost: sim\r\nx-pad: aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa";
    let until = Instant::now() + Duration::from_secs(30);
    let mut at = 0;
    while Instant::now() < until {
        for s in &slow {
            let _ = s.try_write(&head[at % head.len()..at % head.len() + 1]);
        }
        at += 1;
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
    let (_, peak) = sim.rss_mb();
    println!(
        "idle/slowloris: after 30 s, {} of 1000 idle and {} of 200 slowloris connections open; RSS {before:.1} -> peak {peak:.1} MB",
        still_open(&idle),
        still_open(&slow)
    );
}

/// Eight act streams, each sending 60 MiB of one message (four 15 MiB
/// frames) and never its end; the sim's peak memory.
async fn unfinished_messages() {
    let sim = Probed::start(&[]).unwrap();
    let (before, _) = sim.rss_mb();
    let chunk = vec![b' '; 15 << 20];
    let mut streams = Vec::new();
    for _ in 0..8 {
        let (mut ws, head) = ws_handshake(sim.addr, None).await;
        assert!(head.starts_with("HTTP/1.1 101"), "{head}");
        let sent = tokio::time::timeout(Duration::from_secs(20), async {
            for op in [TEXT, CONTINUATION, CONTINUATION, CONTINUATION] {
                ws.write_all(&frame_head(false, op, chunk.len() as u64))
                    .await?;
                ws.write_all(&chunk).await?;
            }
            std::io::Result::Ok(())
        })
        .await;
        streams.push((ws, matches!(sent, Ok(Ok(())))));
    }
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (now, peak) = sim.rss_mb();
    let whole = streams.iter().filter(|(_, sent)| *sent).count();
    let open: Vec<TcpStream> = streams.into_iter().map(|(s, _)| s).collect();
    println!(
        "unfinished 60 MiB messages x8: {whole} of 8 sent in full, {} streams still open; RSS {before:.1} -> {now:.1} MB, peak {peak:.1} MB",
        still_open(&open)
    );
}

/// Two clients register and never act in a world of two; a robot tries to
/// register every 0.5 s for 15 s.
async fn squatters() {
    let sim = Probed::start(&["--clock", "lockstep"]).unwrap();
    let c = reqwest::Client::new();
    let url = format!("http://{}/v1/register", sim.addr);
    for _ in 0..2 {
        let _ = c.post(&url).json(&serde_json::json!({})).send().await;
    }
    let t0 = Instant::now();
    let mut outcome = "409 (world full) for 15 s".to_owned();
    while t0.elapsed() < Duration::from_secs(15) {
        let r = c
            .post(&url)
            .json(&serde_json::json!({}))
            .send()
            .await
            .unwrap();
        if r.status().is_success() {
            outcome = format!("registered after {:.1} s", t0.elapsed().as_secs_f64());
            break;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    println!("two squatters, a robot registering: {outcome}");
}

/// Agent 0 registers with its token; another client acts for agent 0
/// with no token and with agent 1's, over HTTP.
async fn spoofed_acts() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("tokens");
    let tokens = Tokens::generate([0, 1]).unwrap();
    tokens.write(&file).unwrap();
    let with = Probed::start(&["--tokens", file.to_str().unwrap()]);
    let open = with.is_none();
    let sim = with.unwrap_or_else(|| Probed::start(&[]).unwrap());
    let c = reqwest::Client::new();
    let base = format!("http://{}", sim.addr);
    let own = format!("Bearer {}", tokens.get(0).unwrap());
    let _ = c
        .post(format!("{base}/v1/register"))
        .header("authorization", &own)
        .json(&serde_json::json!({}))
        .send()
        .await;
    let act = serde_json::json!({"agent": 0, "action": [1.0, 0.0, 0.0]});
    let mut statuses = Vec::new();
    for auth in [None, Some(format!("Bearer {}", tokens.get(1).unwrap()))] {
        let mut req = c.post(format!("{base}/v1/act")).json(&act);
        if let Some(a) = &auth {
            req = req.header("authorization", a);
        }
        statuses.push(req.send().await.unwrap().status().as_u16());
    }
    let note = if open {
        " (this build has no --tokens)"
    } else {
        ""
    };
    println!("acts for agent 0 by others (no token, agent 1's token): {statuses:?}{note}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a minute long, 1,200 sockets: run by hand for docs/reliability.md"]
async fn probe_the_sim() {
    idle_and_slowloris().await;
    unfinished_messages().await;
    squatters().await;
    spoofed_acts().await;
}
