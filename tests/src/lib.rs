//! Helpers for the cross-process tests: find the real binaries, start them
//! on port 0, learn their addresses, stop them.
//!
//! The binaries are the workspace's own debug builds (`target/debug/`);
//! `scripts/test.sh` builds them (`cargo build --workspace --bins`) before
//! running the tests. A missing binary is a clear failure, never a skip; a
//! missing tool (Chromium) is a failure under CI and a reported skip
//! elsewhere ([`skip`]).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// `target/<profile>/`, found from the test executable (`target/<profile>/deps/`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps")
        .to_path_buf()
}

/// The path of a workspace binary; panics with the command to build it.
pub fn binary(name: &str) -> PathBuf {
    let path = bin_dir().join(name);
    assert!(
        path.exists(),
        "{} is missing: run `cargo build --workspace --bins` first (scripts/test.sh does)",
        path.display()
    );
    path
}

/// The repository root (for models/).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the repo")
        .to_path_buf()
}

/// A child process killed when dropped.
pub struct Running {
    pub child: Child,
    pub url: String,
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `program args` and waits for its `... http://ADDR` stdout line.
pub fn start_listening(program: &Path, args: &[&str], log: &Path) -> Running {
    let child = Command::new(program)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(log).expect("log file"))
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", program.display()));
    // owned by a `Running` from here on, so a failed start is killed and reaped too
    let mut running = Running {
        child,
        url: String::new(),
    };
    let mut reader = BufReader::new(running.child.stdout.take().expect("piped"));
    let mut line = String::new();
    loop {
        line.clear();
        let n = reader.read_line(&mut line).expect("read stdout");
        assert!(
            n > 0,
            "{} exited before listening; log:\n{}",
            program.display(),
            std::fs::read_to_string(log).unwrap_or_default()
        );
        if let Some(url) = lcx_common::address::parse(&line) {
            running.url = url.to_owned();
            // Keep draining stdout so the child never blocks on a full pipe.
            std::thread::spawn(move || for _ in reader.lines() {});
            return running;
        }
    }
}

/// Sends SIGTERM and waits up to `grace`; then SIGKILL. Returns whether it exited 0.
pub fn terminate(child: &mut Child, grace: Duration) -> bool {
    lcx_common::child::sigterm(child.id());
    let deadline = std::time::Instant::now() + grace;
    while std::time::Instant::now() < deadline {
        if let Ok(Some(status)) = child.try_wait() {
            return status.success();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    false
}

/// Whether this is CI's run (`CI=true`, which CI sets): there every test
/// must run, and a missing tool is a failure rather than a skip.
pub fn in_ci() -> bool {
    std::env::var("CI")
        .is_ok_and(|v| matches!(v.trim().to_ascii_lowercase().as_str(), "true" | "1" | "yes"))
}

/// Says that `test` cannot run here because of `why`; the caller returns
/// right after. Under CI ([`in_ci`]) it panics with that instead. Elsewhere
/// it prints one line to stderr and appends it to the file `LCX_SKIP_LOG`
/// names, if any (`scripts/test.sh` prints that file in its final summary).
pub fn skip(test: &str, why: &str) {
    assert!(
        !in_ci(),
        "required under CI=true, but {test} cannot run: {why}"
    );
    let line = format!("SKIPPED {test}: {why}");
    eprintln!("{line}");
    if let Ok(path) = std::env::var("LCX_SKIP_LOG") {
        use std::io::Write as _;
        let written = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .and_then(|mut f| writeln!(f, "cargo test: {line}"));
        if let Err(e) = written {
            eprintln!("cannot append to LCX_SKIP_LOG={path}: {e}");
        }
    }
}

/// `text` without the terminal colour sequences (`ESC [ ... m`) the
/// binaries' logs carry.
pub fn strip_ansi(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}
