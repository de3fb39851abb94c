//! `lcx up`'s watch over a started [`Run`]: progress four times a second
//! until the target, a dead child, the time limit or a shutdown signal.

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use lcx_proto::server_api::Curve;

use crate::http::get_json;
use crate::run::Run;
use crate::settings::{PolicyChoice, Progress, RunSettings};

/// How often the watch looks.
const POLL_EVERY: Duration = Duration::from_millis(250);
/// How often the watch reads the whole curve, so that a server that dies
/// mid-run leaves a curve behind.
const CURVE_EVERY: Duration = Duration::from_secs(5);
/// How often a run without a bar logs its progress.
const LOG_EVERY: Duration = Duration::from_secs(5);

/// How the watch ended.
pub struct Watched {
    /// The server's curve as last read during the run.
    pub last_curve: Option<Curve>,
    pub failures: Vec<String>,
    /// The sim's last tick seen.
    pub ticks: u64,
    /// Stopped by a shutdown signal rather than by reaching the target.
    pub interrupted: bool,
}

/// Watches `run` until the target is reached, a child exits, time runs
/// out or a shutdown signal arrives.
pub async fn watch(run: &mut Run, started: Instant) -> Watched {
    let settings = run.settings.clone();
    let bar = progress_bar(&settings);
    let mut watched = Watched {
        last_curve: None,
        failures: Vec::new(),
        ticks: 0,
        interrupted: false,
    };
    let mut last_log = Instant::now();
    let mut curve_read = Instant::now();
    let mut stall = Stall::new(&settings);
    let shutdown = lcx_common::shutdown::signal();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => {
                watched.interrupted = true;
                break;
            }
            _ = tokio::time::sleep(POLL_EVERY) => {}
        }
        if settings.restart_server {
            watched.failures.extend(run.restart_dead_server().await);
        }
        let polled = run.poll().await;
        watched.ticks = polled.tick.unwrap_or(watched.ticks);
        // a radio world ends itself at the tick limit and its agents stop
        // there: their exits then are the run's end, not failures
        if settings.radio.is_some() && settings.ticks.is_some_and(|t| watched.ticks >= t) {
            break;
        }
        watched.failures.extend(run.exited());
        if !watched.failures.is_empty() {
            break;
        }
        if curve_read.elapsed() >= CURVE_EVERY {
            curve_read = Instant::now();
            let url = format!("{}/complex/curve", run.server_url);
            if let Some(curve) = get_json::<Curve>(&run.client, &url).await {
                watched.last_curve = Some(curve);
            }
        }
        let observations = polled.observations.unwrap_or(0);
        let rate = observations as f64 / started.elapsed().as_secs_f64().max(1e-3);
        bar.set_position(observations.min(settings.observations));
        bar.set_message(format!("tick {}  {rate:.0} obs/s", watched.ticks));
        if settings.progress == Progress::Lines && last_log.elapsed() > LOG_EVERY {
            tracing::info!(
                observations,
                ticks = watched.ticks,
                rate = format!("{rate:.0}/s"),
                "progress"
            );
            last_log = Instant::now();
        }
        if observations >= settings.observations
            || settings.ticks.is_some_and(|t| watched.ticks >= t)
        {
            break;
        }
        match polled.observations {
            Some(o) => {
                if let Some(stalled) = stall.check(o, watched.ticks) {
                    watched.failures.push(stalled);
                    break;
                }
            }
            None => stall.reset(watched.ticks),
        }
        if started.elapsed() > Duration::from_secs(settings.max_seconds) {
            watched.failures.push(format!(
                "gave up after {} s with {observations} observations",
                settings.max_seconds
            ));
            break;
        }
    }
    bar.finish_and_clear();
    watched
}

fn progress_bar(settings: &RunSettings) -> ProgressBar {
    let bar = match settings.progress {
        Progress::Bar => ProgressBar::new(settings.observations),
        Progress::Lines | Progress::Silent => ProgressBar::hidden(),
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:32}] {pos}/{len} obs  {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}

/// Whether a run still makes progress: the sim tick and the time of the
/// last new observation the server reported, against
/// [`RunSettings::stall_ticks`]. The server counts what it stored, so an
/// uplink in backoff or a restarting server looks like a team that stopped
/// observing; a stall therefore also needs [`STALL_WALL`] of wall time with
/// the server answering, and the count starts again whenever it does not.
pub struct Stall {
    limit: Option<u64>,
    policy: PolicyChoice,
    target: u64,
    observations: u64,
    since_tick: u64,
    since: Instant,
}

/// The least wall time a stall takes: longer than an agent's longest retry
/// wait and a server's restart, so neither passes for a stall.
pub const STALL_WALL: Duration = Duration::from_secs(15);

impl Stall {
    pub fn new(settings: &RunSettings) -> Self {
        Self {
            limit: settings.stall_ticks,
            policy: settings.policy.clone(),
            target: settings.observations,
            observations: 0,
            since_tick: 0,
            since: Instant::now(),
        }
    }

    /// Starts counting again from `tick`: the server did not answer, or was
    /// just started again.
    pub fn reset(&mut self, tick: u64) {
        self.since_tick = tick;
        self.since = Instant::now();
    }

    /// Takes the server's observations and the sim's tick now; the failure
    /// line once the run has gone `stall_ticks` ticks (and [`STALL_WALL`])
    /// with no new observation, saying which policy stopped and what to
    /// change.
    pub fn check(&mut self, observations: u64, tick: u64) -> Option<String> {
        if observations > self.observations || tick < self.since_tick {
            self.observations = observations;
            self.reset(tick);
            return None;
        }
        let limit = self.limit?;
        let idle = tick - self.since_tick;
        (idle >= limit && self.since.elapsed() >= STALL_WALL).then(|| {
            format!(
                "no new observation in {idle} ticks ({:.0} s of robot time) after {} of the {} observations asked for: {}",
                idle as f64 * f64::from(lcx_proto::drive::DECISION_PERIOD_S),
                self.observations,
                self.target,
                stall_hint(&self.policy)
            )
        })
    }
}

/// What a stalled run's policy does, and what to change.
fn stall_hint(policy: &PolicyChoice) -> String {
    match policy {
        PolicyChoice::Greedy => "the greedy policy observes only when a landmark it has not seen is in sight, and none is: use --policy lcca or the shipped policy, or ask for fewer --observations".into(),
        PolicyChoice::Lcca => "LCCA found nothing left to explore in reach: ask for fewer --observations".into(),
        PolicyChoice::Onnx { path, .. } => format!(
            "the policy {} stopped observing: try another policy (--policy lcca) or ask for fewer --observations",
            path.display()
        ),
    }
}
