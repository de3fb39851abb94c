//! Child processes: start a binary (optionally pinned to some CPUs), learn
//! its address from its stdout address line, keep its logs, stop it with
//! SIGTERM then SIGKILL. Used by the launcher (`lcx up`, `lcx bench`); the
//! cross-process tests share [`sigterm`] and [`crate::address::parse`].

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
use nix::unistd::Pid;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, BufReader};
use tokio::process::{Child, ChildStdout, Command};

/// Why a child could not be started or reached.
#[derive(Debug, thiserror::Error)]
pub enum ChildError {
    #[error("cannot create the log file {}", path.display())]
    CreateLog {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start {name} ({})", program.display())]
    Spawn {
        name: String,
        program: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{name} exited before listening; see {}\n{tail}", log.display())]
    ExitedBeforeListening {
        name: String,
        log: PathBuf,
        /// The last lines of its log, so the reason shows without opening it.
        tail: String,
    },
    #[error("{name} did not report its address within {within:?}; see {}", log.display())]
    NoAddress {
        name: String,
        within: Duration,
        log: PathBuf,
    },
    #[error("cannot read {name}'s output")]
    ReadOutput {
        name: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Cpus(#[from] CpuListError),
    #[error("the thread spawning a pinned child panicked")]
    PinnerPanicked,
}

/// A CPU list that cannot be used.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum CpuListError {
    #[error("an empty CPU list")]
    Empty,
    #[error("`{part}` in CPU list `{list}` is not a CPU number")]
    NotANumber { part: String, list: String },
    #[error("CPU range `{part}` in `{list}` runs backwards")]
    Backwards { part: String, list: String },
    #[error("CPU list `{0}` names no CPU")]
    NoCpu(String),
    #[error("CPU {cpu} is past the largest CPU number this system supports ({max})")]
    PastLimit { cpu: usize, max: usize },
    #[error("CPU {cpu} in `{list}` is not available to this process (available: {available:?})")]
    Unavailable {
        cpu: usize,
        list: String,
        available: Vec<usize>,
    },
}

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
    let dir = bin_dir.map(Path::to_path_buf).or_else(|| {
        std::env::current_exe()
            .ok()?
            .parent()
            .map(Path::to_path_buf)
    });
    match dir.map(|d| d.join(name)) {
        Some(p) if p.exists() => p,
        _ => PathBuf::from(name),
    }
}

impl Proc {
    /// Spawns `program args`, stderr into `log`; with `cpus`, the child and
    /// every thread it starts may run only on those CPUs.
    pub fn spawn(
        name: &str,
        program: &Path,
        args: &[String],
        log: PathBuf,
        cpus: Option<&[usize]>,
    ) -> Result<Self, ChildError> {
        let log_file = std::fs::File::create(&log).map_err(|source| ChildError::CreateLog {
            path: log.clone(),
            source,
        })?;
        let mut command = Command::new(program);
        command
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(log_file))
            // the child stops by itself if this process dies, even by SIGKILL
            .env(
                crate::shutdown::PARENT_PID_ENV,
                std::process::id().to_string(),
            )
            .kill_on_drop(true);
        let spawned = match cpus {
            None => command.spawn(),
            Some(cpus) => spawn_pinned(command, cpus)?,
        };
        let mut child = spawned.map_err(|source| ChildError::Spawn {
            name: name.to_owned(),
            program: program.to_path_buf(),
            source,
        })?;
        let stdout = child.stdout.take().map(BufReader::new);
        Ok(Self {
            name: name.to_owned(),
            child,
            log,
            stdout,
        })
    }

    /// Reads stdout lines until one holds `http://ADDR`; returns `http://ADDR`.
    pub async fn address(&mut self, within: Duration) -> Result<String, ChildError> {
        let reader = self.stdout.as_mut().expect("stdout is piped");
        let found = tokio::time::timeout(within, async {
            let mut line = String::new();
            loop {
                line.clear();
                if reader.read_line(&mut line).await? == 0 {
                    return Ok::<_, std::io::Error>(None);
                }
                if let Some(url) = crate::address::parse(&line) {
                    return Ok(Some(url.to_owned()));
                }
            }
        })
        .await;
        match found {
            Ok(Ok(Some(url))) => Ok(url),
            Ok(Ok(None)) => Err(ChildError::ExitedBeforeListening {
                name: self.name.clone(),
                log: self.log.clone(),
                tail: tail(&self.log),
            }),
            Ok(Err(source)) => Err(ChildError::ReadOutput {
                name: self.name.clone(),
                source,
            }),
            Err(_) => Err(ChildError::NoAddress {
                name: self.name.clone(),
                within,
                log: self.log.clone(),
            }),
        }
    }

    /// Exit status if it has exited.
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Sends SIGTERM.
    pub fn terminate(&self) {
        if let Some(pid) = self.child.id() {
            sigterm(pid);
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
            let _ =
                tokio::time::timeout(Duration::from_secs(1), out.read_to_string(&mut rest)).await;
        }
        (status, rest)
    }
}

/// Spawns `command` from a short-lived thread pinned to `cpus`: a child
/// inherits the affinity of the thread that forks it, so it is pinned from its
/// first instruction (setting it on the pid afterwards would race with the
/// threads the child starts, and `pre_exec` needs `unsafe`). The outer error is
/// a bad CPU list, the inner one a failed spawn.
fn spawn_pinned(
    mut command: Command,
    cpus: &[usize],
) -> Result<std::io::Result<Child>, ChildError> {
    let set = cpu_set(cpus)?;
    let runtime = tokio::runtime::Handle::current();
    let spawner = std::thread::spawn(move || {
        // the child's reaper registers with the runtime that spawns it
        let _runtime = runtime.enter();
        sched_setaffinity(Pid::from_raw(0), &set).map_err(std::io::Error::from)?;
        command.spawn()
    });
    spawner.join().map_err(|_| ChildError::PinnerPanicked)
}

/// Sends SIGTERM to `pid` (a child that already exited is no error).
pub fn sigterm(pid: u32) {
    let _ = nix::sys::signal::kill(Pid::from_raw(pid as i32), nix::sys::signal::Signal::SIGTERM);
}

fn cpu_set(cpus: &[usize]) -> Result<CpuSet, CpuListError> {
    if cpus.is_empty() {
        return Err(CpuListError::Empty);
    }
    let mut set = CpuSet::new();
    for &cpu in cpus {
        set.set(cpu).map_err(|_| CpuListError::PastLimit {
            cpu,
            max: CpuSet::count(),
        })?;
    }
    Ok(set)
}

/// The CPUs this process may run on (its affinity mask, which honours
/// `taskset` and container CPU sets), in increasing order.
pub fn available_cpus() -> Vec<usize> {
    match sched_getaffinity(Pid::from_raw(0)) {
        Ok(set) => (0..CpuSet::count())
            .filter(|&c| set.is_set(c).unwrap_or(false))
            .collect(),
        Err(_) => (0..std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1))
            .collect(),
    }
}

/// CPUs to pin a run's processes to (`lcx up --cpus 0,2`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CpuList(pub Vec<usize>);

impl std::str::FromStr for CpuList {
    type Err = CpuListError;

    fn from_str(list: &str) -> Result<Self, CpuListError> {
        parse_cpus(list).map(CpuList)
    }
}

/// Parses a CPU list such as `0`, `0,2` or `0-3,6`; every CPU must be one this
/// process may run on.
pub fn parse_cpus(list: &str) -> Result<Vec<usize>, CpuListError> {
    let mut cpus = Vec::new();
    for part in list.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let parse = |s: &str| {
            s.trim()
                .parse::<usize>()
                .map_err(|_| CpuListError::NotANumber {
                    part: s.trim().to_owned(),
                    list: list.to_owned(),
                })
        };
        match part.split_once('-') {
            Some((lo, hi)) => {
                let (lo, hi) = (parse(lo)?, parse(hi)?);
                if lo > hi {
                    return Err(CpuListError::Backwards {
                        part: part.to_owned(),
                        list: list.to_owned(),
                    });
                }
                cpus.extend(lo..=hi);
            }
            None => cpus.push(parse(part)?),
        }
    }
    if cpus.is_empty() {
        return Err(CpuListError::NoCpu(list.to_owned()));
    }
    cpus.sort_unstable();
    cpus.dedup();
    let available = available_cpus();
    if let Some(&cpu) = cpus.iter().find(|c| !available.contains(c)) {
        return Err(CpuListError::Unavailable {
            cpu,
            list: list.to_owned(),
            available,
        });
    }
    Ok(cpus)
}

/// CPUs for each of `jobs` concurrent runs on `cpus`: with at least as many
/// CPUs as jobs, each job gets its own CPUs (job i every CPU whose position is
/// i modulo `jobs`); with more jobs than CPUs, job i shares CPU i modulo the
/// CPU count. A run's processes then wake each other on one core and keep its
/// caches, instead of every run's processes migrating over every core.
pub fn job_cpus(cpus: &[usize], jobs: usize) -> Vec<Vec<usize>> {
    let jobs = jobs.max(1);
    (0..jobs)
        .map(|job| {
            if cpus.is_empty() {
                Vec::new()
            } else if jobs <= cpus.len() {
                cpus.iter()
                    .enumerate()
                    .filter(|(k, _)| k % jobs == job)
                    .map(|(_, &c)| c)
                    .collect()
            } else {
                vec![cpus[job % cpus.len()]]
            }
        })
        .collect()
}

/// The last lines of a log file, for error messages.
pub fn tail(path: &Path) -> String {
    let text = strip_ansi(&std::fs::read_to_string(path).unwrap_or_default());
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(8)..].join("\n")
}

/// `text` without ANSI escape sequences (a child's coloured log lines end up
/// in failure messages and summary.json, which are read as plain text).
pub fn strip_ansi(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if c != '\u{1b}' {
            out.push(c);
            continue;
        }
        // CSI: ESC [ parameters... final byte in @..~; other escapes: ESC + one char.
        if chars.peek() == Some(&'[') {
            chars.next();
            for c in chars.by_ref() {
                if ('@'..='~').contains(&c) {
                    break;
                }
            }
        } else {
            chars.next();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_codes_are_stripped_from_log_tails() {
        let coloured = "\u{1b}[2m2026-12-16T19:41:27Z\u{1b}[0m \u{1b}[32m INFO\u{1b}[0m \u{1b}[2mlcx::up\u{1b}[0m\u{1b}[2m:\u{1b}[0m done";
        assert_eq!(
            strip_ansi(coloured),
            "2026-12-16T19:41:27Z  INFO lcx::up: done"
        );
        assert_eq!(strip_ansi("plain, ünïcode"), "plain, ünïcode");
        let dir = std::env::temp_dir().join(format!("lcx-tail-{}", std::process::id()));
        std::fs::write(&dir, format!("{coloured}\n")).unwrap();
        assert!(!tail(&dir).contains('\u{1b}'));
        let _ = std::fs::remove_file(&dir);
    }

    #[test]
    fn cpu_lists_parse_ranges_and_refuse_what_this_process_cannot_use() {
        let first = available_cpus()[0];
        assert_eq!(parse_cpus(&format!("{first}")).unwrap(), vec![first]);
        assert_eq!(
            parse_cpus(&format!("{first}-{first}, {first}")).unwrap(),
            vec![first]
        );
        for bad in ["", " , ", "x", "1-0", "3-x", "100000"] {
            assert!(parse_cpus(bad).is_err(), "`{bad}` was accepted");
        }
        let missing = (0..4096).find(|c| !available_cpus().contains(c)).unwrap();
        let err = parse_cpus(&missing.to_string()).unwrap_err().to_string();
        assert!(err.contains("not available"), "{err}");
    }

    #[test]
    fn concurrent_jobs_get_disjoint_cpus_while_there_are_enough() {
        assert_eq!(job_cpus(&[0, 1], 2), vec![vec![0], vec![1]]);
        assert_eq!(job_cpus(&[0, 1, 2, 3], 2), vec![vec![0, 2], vec![1, 3]]);
        assert_eq!(job_cpus(&[0, 1], 1), vec![vec![0, 1]]);
        assert_eq!(job_cpus(&[4, 6], 3), vec![vec![4], vec![6], vec![4]]);
        assert_eq!(job_cpus(&[0, 1, 2], 0), vec![vec![0, 1, 2]]);
    }

    #[tokio::test]
    async fn a_pinned_child_runs_only_on_its_cpu() {
        let cpu = *available_cpus().last().unwrap();
        let dir = std::env::temp_dir().join(format!("lcx-pin-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // the child reports its own affinity as the kernel sees it
        let args = vec![
            "-c".to_string(),
            "grep Cpus_allowed_list /proc/self/status".to_string(),
        ];
        let mut child = Proc::spawn(
            "probe",
            Path::new("/bin/sh"),
            &args,
            dir.join("probe.log"),
            Some(&[cpu]),
        )
        .unwrap();
        let exit = tokio::time::timeout(Duration::from_secs(10), child.child.wait())
            .await
            .unwrap()
            .unwrap();
        let (_, out) = child.stop(Duration::from_secs(5)).await;
        assert!(exit.success(), "{out}");
        assert_eq!(
            out.split(':').nth(1).map(str::trim),
            Some(cpu.to_string().as_str()),
            "{out}"
        );
        let err = Proc::spawn(
            "probe",
            Path::new("/bin/sh"),
            &args,
            dir.join("probe.log"),
            Some(&[]),
        )
        .err()
        .unwrap();
        assert!(err.to_string().contains("empty CPU list"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
