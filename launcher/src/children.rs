//! Child processes of a run: start a binary, learn its address from its
//! first stdout line, keep its logs, stop it with SIGTERM then SIGKILL.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use anyhow::{Context, bail};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, BufReader};
use tokio::process::{Child, ChildStdout, Command};

/// One running child.
pub struct Proc {
    /// Human name for reports ("server", "sim", "agent-2").
    pub name: String,
    pub child: Child,
    /// Its stderr (logs) go here.
    pub log: PathBuf,
    /// The rest of its stdout, read at exit (agents print a JSON summary).
    stdout: Option<BufReader<ChildStdout>>,
}

/// Finds `name` next to the running launcher (target/release/), else on PATH.
pub fn binary(bin_dir: Option<&Path>, name: &str) -> PathBuf {
    let dir = bin_dir.map(Path::to_path_buf).or_else(|| std::env::current_exe().ok()?.parent().map(Path::to_path_buf));
    match dir.map(|d| d.join(name)) {
        Some(p) if p.exists() => p,
        _ => PathBuf::from(name),
    }
}

impl Proc {
    /// Spawns `program args`, stderr into `log`.
    pub fn spawn(name: &str, program: &Path, args: &[String], log: PathBuf) -> anyhow::Result<Self> {
        let log_file = std::fs::File::create(&log).with_context(|| format!("cannot create {}", log.display()))?;
        let mut child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(log_file))
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("cannot start {} ({}); build it with `cargo build --release`", name, program.display()))?;
        let stdout = child.stdout.take().map(BufReader::new);
        Ok(Self { name: name.to_owned(), child, log, stdout })
    }

    /// Reads stdout lines until one holds `http://ADDR`; returns `http://ADDR`.
    pub async fn address(&mut self, within: Duration) -> anyhow::Result<String> {
        let reader = self.stdout.as_mut().expect("stdout is piped");
        let found = tokio::time::timeout(within, async {
            let mut line = String::new();
            loop {
                line.clear();
                if reader.read_line(&mut line).await? == 0 {
                    return Ok::<_, std::io::Error>(None);
                }
                if let Some(at) = line.find("http://") {
                    return Ok(Some(line[at..].trim().to_owned()));
                }
            }
        })
        .await;
        match found {
            Ok(Ok(Some(url))) => Ok(url),
            Ok(Ok(None)) => bail!("{} exited before listening; see {}\n{}", self.name, self.log.display(), tail(&self.log)),
            Ok(Err(e)) => Err(e).context(format!("reading {}'s output", self.name)),
            Err(_) => bail!("{} did not report its address within {within:?}; see {}", self.name, self.log.display()),
        }
    }

    /// Exit status if it has exited.
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Sends SIGTERM.
    pub fn terminate(&self) {
        if let Some(pid) = self.child.id() {
            let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), nix::sys::signal::Signal::SIGTERM);
        }
    }

    /// Waits up to `grace` after SIGTERM, then kills; returns the status and
    /// whatever it printed on stdout since its address line.
    pub async fn stop(&mut self, grace: Duration) -> (Option<std::process::ExitStatus>, String) {
        if self.exited().is_none() {
            self.terminate();
        }
        let status = match tokio::time::timeout(grace, self.child.wait()).await {
            Ok(s) => s.ok(),
            Err(_) => {
                tracing::warn!(child = %self.name, "did not stop within {grace:?}; killing");
                let _ = self.child.kill().await;
                None
            }
        };
        let mut rest = String::new();
        if let Some(mut out) = self.stdout.take() {
            let _ = tokio::time::timeout(Duration::from_secs(1), out.read_to_string(&mut rest)).await;
        }
        (status, rest)
    }
}

/// The last lines of a log file, for error messages.
pub fn tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(8)..].join("\n")
}
