//! What the socket-level server tests share: a real server on port 0 over
//! a temporary database, and the means to stop it.

#![allow(dead_code)] // each test binary uses its own part

use std::net::SocketAddr;

/// A running server on port 0 and the means to stop it.
pub struct Running {
    pub addr: SocketAddr,
    pub stop: tokio::sync::oneshot::Sender<()>,
    pub task: tokio::task::JoinHandle<Result<(), lcx_server::ServerError>>,
    pub _dir: tempfile::TempDir,
}

impl Running {
    /// Stops the server and waits until it has closed its database.
    pub async fn stop(self) {
        let _ = self.stop.send(());
        self.task.await.unwrap().unwrap();
    }
}

/// Starts `lcx_server::run` with `config` (its database moved into a
/// temporary folder).
pub async fn start_with(config: lcx_server::Config) -> Running {
    let dir = tempfile::tempdir().unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let config = lcx_server::Config {
        db_path: dir.path().join("lcx.db"),
        ..config
    };
    let task = tokio::spawn(lcx_server::run(listener, config, async {
        let _ = stop_rx.await;
    }));
    Running {
        addr,
        stop,
        task,
        _dir: dir,
    }
}

/// [`start_with`] the default configuration.
pub async fn start() -> Running {
    start_with(lcx_server::Config::default()).await
}

/// How long a started binary may take to announce itself or exit.
pub const START_DEADLINE: std::time::Duration = std::time::Duration::from_secs(60);

/// The real `lcx-server` binary, started on port 0.
pub struct Binary {
    pub child: std::process::Child,
    /// `127.0.0.1:PORT` from its address line.
    pub addr: String,
    /// Its stderr so far (the log), collected by a thread.
    pub log: std::sync::Arc<std::sync::Mutex<String>>,
}

/// What starting the binary came to.
pub enum Started {
    /// It printed its address line.
    Serving(Binary),
    /// It exited without one: its exit status, stdout and stderr.
    Exited {
        status: std::process::ExitStatus,
        stdout: String,
        stderr: String,
    },
}

impl Started {
    /// The serving binary; panics with its output when it exited.
    pub fn serving(self) -> Binary {
        match self {
            Started::Serving(b) => b,
            Started::Exited {
                status,
                stdout,
                stderr,
            } => panic!("lcx-server exited ({status}) without serving:\n{stdout}\n{stderr}"),
        }
    }

    /// The exit of a binary that must not serve; panics when it serves.
    pub fn exited(self) -> (std::process::ExitStatus, String, String) {
        match self {
            Started::Exited {
                status,
                stdout,
                stderr,
            } => (status, stdout, stderr),
            Started::Serving(mut b) => {
                let _ = b.child.kill();
                let _ = b.child.wait();
                panic!(
                    "lcx-server served on {} when it must refuse:\n{}",
                    b.addr,
                    b.log.lock().unwrap()
                )
            }
        }
    }
}

/// Starts `lcx-server --listen 127.0.0.1:0 --db DB ARGS` and waits (at
/// most [`START_DEADLINE`]) for its address line or its exit.
pub fn start_binary(db: &std::path::Path, args: &[&str]) -> Started {
    use std::io::{BufRead, BufReader, Read};
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_lcx-server"))
        .args(["--listen", "127.0.0.1:0", "--db"])
        .arg(db)
        .args(args)
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("lcx-server starts");
    let log = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let mut stderr = child.stderr.take().unwrap();
    let collected = std::sync::Arc::clone(&log);
    let stderr_done = std::thread::spawn(move || {
        let mut chunk = [0u8; 4096];
        while let Ok(n) = stderr.read(&mut chunk) {
            if n == 0 {
                break;
            }
            collected
                .lock()
                .unwrap()
                .push_str(&String::from_utf8_lossy(&chunk[..n]));
        }
    });
    let (lines_tx, lines_rx) = std::sync::mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if lines_tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = std::time::Instant::now() + START_DEADLINE;
    let mut printed = String::new();
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        match lines_rx.recv_timeout(left) {
            Ok(line) => {
                if let Some(url) = lcx_common::address::parse(&line) {
                    let addr = url.trim_start_matches("http://").to_owned();
                    return Started::Serving(Binary { child, addr, log });
                }
                printed.push_str(&line);
                printed.push('\n');
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                let status = child.wait().unwrap();
                let _ = stderr_done.join();
                let stderr = log.lock().unwrap().clone();
                return Started::Exited {
                    status,
                    stdout: printed,
                    stderr,
                };
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                let _ = child.kill();
                panic!("lcx-server neither served nor exited within {START_DEADLINE:?}");
            }
        }
    }
}

impl Binary {
    /// SIGKILLs the server and reaps it.
    pub fn kill(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// SIGTERMs the server and waits (at most [`START_DEADLINE`]) for its exit.
    pub fn stop(mut self) -> std::process::ExitStatus {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let deadline = std::time::Instant::now() + START_DEADLINE;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            if std::time::Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("lcx-server did not stop on SIGTERM");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }

    /// The log so far.
    pub fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }
}

impl Drop for Binary {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One request on a connection of its own (`Connection: close` added to
/// `head`'s headers): the status and the body, read until the server
/// closes (at most 30 s).
pub async fn exchange(addr: &str, head: &str, body: &[u8]) -> (u16, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut conn = tokio::net::TcpStream::connect(addr).await.unwrap();
    let mut request = format!(
        "{}\r\nhost: {addr}\r\nconnection: close\r\ncontent-length: {}\r\n\r\n",
        head.trim_end(),
        body.len()
    )
    .into_bytes();
    request.extend_from_slice(body);
    conn.write_all(&request).await.unwrap();
    let mut answer = Vec::new();
    tokio::time::timeout(
        std::time::Duration::from_secs(30),
        conn.read_to_end(&mut answer),
    )
    .await
    .expect("answered and closed within 30 s")
    .unwrap();
    split_answer(&answer)
}

/// The status and body of one raw HTTP/1.1 answer (`content-length` or
/// `chunked`, as the server sent it).
pub fn split_answer(answer: &[u8]) -> (u16, String) {
    let text = String::from_utf8_lossy(answer).into_owned();
    let status = text
        .get(9..12)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no status line in {text:?}"));
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let chunked = head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked");
    if !chunked {
        return (status, body.to_owned());
    }
    let mut out = String::new();
    let mut rest = body;
    while let Some((size, after)) = rest.split_once("\r\n") {
        let Ok(n) = usize::from_str_radix(size.trim(), 16) else {
            break;
        };
        if n == 0 || after.len() < n {
            break;
        }
        out.push_str(&after[..n]);
        rest = after[n..].trim_start_matches("\r\n");
    }
    (status, out)
}

/// The token of `agent` in a tokens file (`<agent> <token>` lines).
pub fn token_of(tokens_file: &std::path::Path, agent: u64) -> String {
    std::fs::read_to_string(tokens_file)
        .unwrap()
        .lines()
        .filter_map(|l| l.split_once(' '))
        .find(|(a, _)| a.trim() == agent.to_string())
        .map(|(_, t)| t.trim().to_owned())
        .expect("the agent has a token")
}
