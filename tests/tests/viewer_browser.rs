//! The live viewer in a real browser: `lcx up --viewer` with four LCCA
//! agents, the page opened in headless Chromium (driven over the DevTools
//! protocol, on a WebSocket), and checked as a user would look at it:
//! - the counts on the page grow while the run goes on;
//! - what the page shows equals the server's complex at the same version;
//! - after a reload mid-run the page draws the current state again;
//! - a screenshot is saved (`target/viewer-screenshot.png`, or
//!   `$LCX_VIEWER_SCREENSHOT`).
//!
//! `LCX_VIEWER_URL=http://localhost:7700/viewer?sim=http://localhost:7100`
//! checks a running viewer instead (a `docker compose` run's).
//!
//! The README's screenshot comes from this test on a real run of the shipped
//! policy: `LCX_VIEWER_POLICY=models/policy.onnx LCX_VIEWER_BIN_DIR=target/release
//! LCX_VIEWER_WAIT_S=5 LCX_VIEWER_SCREENSHOT=docs/viewer.png cargo test -p lcx-tests
//! --test viewer_browser` (after `cargo build --release`).
//!
//! Without Chromium it fails under `CI=true` and is skipped elsewhere, with
//! one line in `scripts/test.sh`'s final summary (see `lcx_tests::skip`;
//! `scripts/test.sh` installs Debian's `chromium` where it can).

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use lcx_tests::bin_dir;
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

fn chromium() -> Option<String> {
    if let Ok(path) = std::env::var("LCX_CHROMIUM") {
        return Some(path);
    }
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find_map(|name| {
            let found = Command::new("which").arg(name).output().ok()?;
            found
                .status
                .success()
                .then(|| String::from_utf8_lossy(&found.stdout).trim().to_owned())
        })
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Kills the child when dropped (the test may fail half-way).
struct Guard(Child);
impl Drop for Guard {
    fn drop(&mut self) {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(self.0.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        );
        let deadline = Instant::now() + Duration::from_secs(15);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// One DevTools connection to the page.
struct Page {
    socket: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
    next_id: u64,
}

impl Page {
    async fn call(&mut self, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let msg = json!({"id": id, "method": method, "params": params}).to_string();
        self.socket.send(Message::text(msg)).await.unwrap();
        loop {
            let reply = tokio::time::timeout(Duration::from_secs(30), self.socket.next())
                .await
                .expect("DevTools answered within 30 s")
                .expect("the DevTools socket is open")
                .unwrap();
            let Message::Text(text) = reply else { continue };
            let v: Value = serde_json::from_str(text.as_str()).unwrap();
            if v["id"] == id {
                assert!(v.get("error").is_none(), "{method} failed: {v}");
                return v["result"].clone();
            }
        }
    }

    /// Evaluates a JavaScript expression that returns a JSON string.
    async fn eval(&mut self, expression: &str) -> Value {
        let r = self
            .call(
                "Runtime.evaluate",
                json!({"expression": expression, "returnByValue": true}),
            )
            .await;
        let text = r["result"]["value"].as_str().unwrap_or("null").to_owned();
        serde_json::from_str(&text).unwrap_or(Value::Null)
    }

    /// The viewer's state and the numbers its page shows.
    async fn shown(&mut self) -> Value {
        self.eval(
            "JSON.stringify({state: window.lcxViewer || null, \
             text: ['version','c0','c1','c2','observations'].map(id => (document.getElementById(id)||{}).textContent)})",
        )
        .await
    }
}

/// The page has every page of the log it asked for: its counts describe the
/// version it shows.
fn caught_up(shown: &Value) -> bool {
    let state = &shown["state"];
    state["version"].as_u64().is_some() && state["version"] == state["countsAt"]
}

/// Counts per dimension among the first `version` simplices of the server's log.
async fn server_counts_at(server: &str, version: u64) -> [u64; 3] {
    let delta: Value = reqwest::get(format!("{server}/complex?since=0"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let mut counts = [0u64; 3];
    for s in delta["update"]["simplices"]
        .as_array()
        .unwrap()
        .iter()
        .take(version as usize)
    {
        counts[s.as_array().unwrap().len() - 1] += 1;
    }
    counts
}

fn counts_of(state: &Value) -> [u64; 3] {
    let c = state["counts"].as_array().unwrap();
    [
        c[0].as_u64().unwrap(),
        c[1].as_u64().unwrap(),
        c[2].as_u64().unwrap(),
    ]
}

/// The page agrees with the server at the version it shows, numbers included.
async fn assert_consistent(server: &str, shown: &Value) {
    let state = &shown["state"];
    let version = state["version"].as_u64().unwrap();
    let counts = counts_of(state);
    assert_eq!(
        counts,
        server_counts_at(server, version).await,
        "the page's counts at version {version} differ from the server's"
    );
    let text: Vec<String> = shown["text"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap_or("").to_owned())
        .collect();
    assert_eq!(text[0], version.to_string(), "shown version");
    for k in 0..3 {
        assert_eq!(text[k + 1], counts[k].to_string(), "shown c{k}");
    }
}

/// Base64 (standard alphabet) to bytes.
fn base64_decode(text: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let digits: Vec<u8> = text
        .bytes()
        .filter(|&c| c != b'=' && !c.is_ascii_whitespace())
        .map(value)
        .collect();
    let mut out = Vec::with_capacity(digits.len() * 3 / 4);
    for chunk in digits.chunks(4) {
        let mut n = 0u32;
        for (i, &d) in chunk.iter().enumerate() {
            n |= u32::from(d) << (18 - 6 * i);
        }
        out.extend_from_slice(&n.to_be_bytes()[1..chunk.len()]);
    }
    out
}

/// `lcx up --viewer` (LCCA agents by default, `LCX_VIEWER_POLICY` and
/// `LCX_VIEWER_BIN_DIR` to change) and the URL it prints.
fn start_lcx_up(dir: &std::path::Path) -> (String, Guard) {
    let bins = std::env::var("LCX_VIEWER_BIN_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| bin_dir());
    let policy = std::env::var("LCX_VIEWER_POLICY").unwrap_or_else(|_| "lcca".into());
    let mut lcx = Command::new(bins.join("lcx"))
        .args([
            "up",
            "--viewer",
            "--quiet",
            "--observations",
            "100000000",
            "--max-seconds",
            "240",
        ])
        .args(["--policy", &policy])
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--bin-dir")
        .arg(&bins)
        .current_dir(lcx_tests::repo_root())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("lcx starts");
    let stdout = lcx.stdout.take().unwrap();
    let guard = Guard(lcx);
    let url = BufReader::new(stdout)
        .lines()
        .map_while(Result::ok)
        .find_map(|l| {
            l.strip_prefix("live viewer: ")
                .map(|u| u.split_whitespace().next().unwrap().to_owned())
        })
        .expect("lcx up --viewer printed the viewer's URL");
    (url, guard)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_viewer_shows_the_servers_complex_live_and_resumes_after_a_reload() {
    let Some(chrome) = chromium() else {
        lcx_tests::skip(
            "viewer_browser",
            "no Chromium found (install Debian's `chromium`, or set LCX_CHROMIUM); the viewer was not tested in a browser",
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // LCX_VIEWER_URL: check a viewer that is already running (e.g. a
    // `docker compose` run's) instead of starting `lcx up --viewer`.
    let (url, _lcx) = match std::env::var("LCX_VIEWER_URL") {
        Ok(url) => (url, None),
        Err(_) => {
            let (url, guard) = start_lcx_up(dir.path());
            (url, Some(guard))
        }
    };
    let server = url.split("/viewer").next().unwrap().to_owned();

    let port = free_port();
    let profile = dir.path().join("chromium-profile");
    let chrome = Command::new(chrome)
        .args([
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
        ])
        .arg(format!("--remote-debugging-port={port}"))
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("--window-size=1360,900")
        .arg(&url)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromium starts");
    let _chrome = Guard(chrome);

    // The page's DevTools socket.
    let deadline = Instant::now() + Duration::from_secs(60);
    let ws_url = loop {
        let targets: Option<Value> =
            match reqwest::get(format!("http://127.0.0.1:{port}/json/list")).await {
                Ok(r) => r.json().await.ok(),
                Err(_) => None,
            };
        if let Some(found) = targets
            .as_ref()
            .and_then(|t| t.as_array())
            .and_then(|pages| {
                pages
                    .iter()
                    .find(|p| {
                        p["type"] == "page"
                            && p["url"].as_str().is_some_and(|u| u.contains("/viewer"))
                    })
                    .and_then(|p| p["webSocketDebuggerUrl"].as_str().map(str::to_owned))
            })
        {
            break found;
        }
        assert!(
            Instant::now() < deadline,
            "Chromium's DevTools did not list the viewer page"
        );
        tokio::time::sleep(Duration::from_millis(300)).await;
    };
    let (socket, _) = tokio_tungstenite::connect_async(ws_url.as_str())
        .await
        .unwrap();
    let mut page = Page { socket, next_id: 0 };

    // The counts grow while the run goes on.
    let mut first = 0;
    let deadline = Instant::now() + Duration::from_secs(120);
    let shown = loop {
        let shown = page.shown().await;
        let c0 = shown["state"]["counts"][0].as_u64().unwrap_or(0);
        if !caught_up(&shown) {
            // still paging through the log: the counts describe an earlier version
        } else if first == 0 && c0 > 0 {
            first = c0;
        } else if first > 0 && c0 > first {
            break shown;
        }
        assert!(
            Instant::now() < deadline,
            "the page's counts did not grow: {shown}"
        );
        tokio::time::sleep(Duration::from_millis(300)).await;
    };
    assert_eq!(shown["state"]["connected"], true, "{shown}");
    assert_consistent(&server, &shown).await;
    let before_reload = shown["state"]["version"].as_u64().unwrap();

    // Reload mid-run: the page draws the current state again and goes on.
    page.call("Page.reload", json!({})).await;
    let deadline = Instant::now() + Duration::from_secs(60);
    let shown = loop {
        let shown = page.shown().await;
        let v = shown["state"]["version"].as_u64().unwrap_or(0);
        if shown["state"]["events"].as_u64().unwrap_or(0) > 0
            && v > before_reload
            && caught_up(&shown)
        {
            break shown;
        }
        assert!(
            Instant::now() < deadline,
            "the reloaded page did not catch up past {before_reload}: {shown}"
        );
        tokio::time::sleep(Duration::from_millis(300)).await;
    };
    assert_consistent(&server, &shown).await;
    // The world is drawn too: the sim's ground truth reaches the page (it
    // polls /world four times a second; the reloaded page may not have yet).
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let world = page
            .eval("JSON.stringify(document.getElementById('tick').textContent)")
            .await;
        if world.as_str().is_some_and(|t| t.parse::<u64>().is_ok()) {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no sim tick on the page: {world}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }

    // A screenshot of the live page.
    let wait: u64 = std::env::var("LCX_VIEWER_WAIT_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    tokio::time::sleep(Duration::from_secs(wait)).await;
    let shot = page
        .call(
            "Page.captureScreenshot",
            json!({"format": "png", "captureBeyondViewport": true}),
        )
        .await;
    let png = base64_decode(shot["data"].as_str().unwrap());
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "not a real screenshot ({} bytes)",
        png.len()
    );
    let path = std::env::var("LCX_VIEWER_SCREENSHOT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| bin_dir().join("..").join("viewer-screenshot.png"));
    std::fs::write(&path, png).unwrap();
    eprintln!("screenshot: {}", path.display());
}
