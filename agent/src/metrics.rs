//! Per-agent metrics: counters shared by the driving loop and the uplink
//! task, latency histograms, the JSON snapshot
//! ([`lcx_proto::agent_api::MetricsSnapshot`]) and its Prometheus text
//! (through `metrics-exporter-prometheus`), served on `GET /metrics`.

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lcx_proto::agent_api::{LatencySummary, MetricsSnapshot, ServerCondition};
use metrics::Label;
use metrics_exporter_prometheus::PrometheusBuilder;
use tokio::sync::watch;

/// Counters and histograms of one agent. Cheap to update from any task.
pub struct AgentMetrics {
    pub agent: AtomicU64,
    /// Decisions taken (policy calls).
    pub decisions: AtomicU64,
    /// Sim decision ticks lived through (more than `decisions` when the
    /// policy holds its command over several ticks).
    pub ticks: AtomicU64,
    /// Times the policy chose to observe.
    pub observe_decisions: AtomicU64,
    /// Observations put into the outbox (each is sent until acknowledged).
    pub observations: AtomicU64,
    /// Observations the server acknowledged.
    pub observations_acked: AtomicU64,
    /// Observe decisions not queued because the outbox was full and the
    /// observation was redundant (same landmark set as a pending one, or
    /// already wholly in the replica).
    pub observations_dropped_redundant: AtomicU64,
    /// Observe decisions refused because the outbox was full.
    pub observations_refused_full: AtomicU64,
    /// `POST /v1/observations` requests attempted.
    pub requests: AtomicU64,
    /// Requests that failed (timeout, connection, non-2xx) and will be retried.
    pub retries: AtomicU64,
    /// Resyncs of the replica from version 0.
    pub resyncs: AtomicU64,
    /// Observations the server reported as duplicates although this agent
    /// had never sent them (agent id reused on the same database).
    pub seq_collisions: AtomicU64,
    /// Answers not taken (too large, malformed, inconsistent, no progress).
    pub answers_refused: AtomicU64,
    /// Decisions at which paging stopped at the per-decision budget.
    pub pages_deferred: AtomicU64,
    /// The last reason to distrust the server (see [`AgentMetrics::note_condition`]).
    last_condition: Mutex<Option<ServerCondition>>,
    pub bytes_up: AtomicU64,
    pub bytes_down: AtomicU64,
    /// Sim requests (register + act).
    pub sim_requests: AtomicU64,
    /// Collisions reported by the sim.
    pub collisions: AtomicU64,
    /// Replica size.
    pub replica_version: AtomicU64,
    /// The replica's Betti numbers (this robot's picture of the map: pieces
    /// and holes), to compare with the server's `/complex/homology`.
    pub replica_b0: AtomicU64,
    pub replica_b1: AtomicU64,
    pub pending: AtomicU64,
    inference_ns: Mutex<hdrhistogram::Histogram<u64>>,
    step_ns: Mutex<hdrhistogram::Histogram<u64>>,
}

impl AgentMetrics {
    /// Records the replica's version and Betti numbers.
    pub fn set_replica(&self, replica: &lcx_proto::LandmarkComplex) {
        use std::sync::atomic::Ordering::Relaxed;
        self.replica_version.store(replica.version(), Relaxed);
        if let Some(b) = replica.betti() {
            self.replica_b0.store(b.b0, Relaxed);
            self.replica_b1.store(b.b1, Relaxed);
        }
    }
}

impl Default for AgentMetrics {
    fn default() -> Self {
        Self::new()
    }
}

fn hist() -> hdrhistogram::Histogram<u64> {
    // 1 ns .. 100 s, 3 significant digits
    hdrhistogram::Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid bounds")
}

fn summarize(h: &hdrhistogram::Histogram<u64>) -> LatencySummary {
    if h.is_empty() {
        return LatencySummary::default();
    }
    LatencySummary {
        count: h.len(),
        p50_us: h.value_at_quantile(0.5) as f64 / 1e3,
        p99_us: h.value_at_quantile(0.99) as f64 / 1e3,
        max_us: h.max() as f64 / 1e3,
        mean_us: h.mean() / 1e3,
    }
}

impl AgentMetrics {
    pub fn new() -> Self {
        Self {
            agent: AtomicU64::new(0),
            decisions: AtomicU64::new(0),
            ticks: AtomicU64::new(0),
            observe_decisions: AtomicU64::new(0),
            observations: AtomicU64::new(0),
            observations_acked: AtomicU64::new(0),
            observations_dropped_redundant: AtomicU64::new(0),
            observations_refused_full: AtomicU64::new(0),
            requests: AtomicU64::new(0),
            retries: AtomicU64::new(0),
            resyncs: AtomicU64::new(0),
            seq_collisions: AtomicU64::new(0),
            answers_refused: AtomicU64::new(0),
            pages_deferred: AtomicU64::new(0),
            last_condition: Mutex::new(None),
            bytes_up: AtomicU64::new(0),
            bytes_down: AtomicU64::new(0),
            sim_requests: AtomicU64::new(0),
            collisions: AtomicU64::new(0),
            replica_version: AtomicU64::new(0),
            replica_b0: AtomicU64::new(0),
            replica_b1: AtomicU64::new(0),
            pending: AtomicU64::new(0),
            inference_ns: Mutex::new(hist()),
            step_ns: Mutex::new(hist()),
        }
    }

    pub fn add(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Relaxed);
    }

    /// Records the latest reason the agent had to distrust the server.
    pub fn note_condition(&self, condition: ServerCondition) {
        *self
            .last_condition
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = Some(condition);
    }

    /// The latest reason recorded by [`AgentMetrics::note_condition`].
    pub fn last_condition(&self) -> Option<ServerCondition> {
        *self
            .last_condition
            .lock()
            .unwrap_or_else(|e| e.into_inner())
    }

    pub fn record_inference(&self, d: Duration) {
        let ns = (d.as_nanos() as u64).clamp(1, 100_000_000_000);
        self.inference_ns
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .saturating_record(ns);
    }

    pub fn record_decision(&self, d: Duration) {
        let ns = (d.as_nanos() as u64).clamp(1, 100_000_000_000);
        self.step_ns
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .saturating_record(ns);
    }

    pub fn snapshot(&self, policy: &str) -> MetricsSnapshot {
        let g = |c: &AtomicU64| c.load(Relaxed);
        MetricsSnapshot {
            agent: g(&self.agent),
            policy: policy.to_string(),
            decisions: g(&self.decisions),
            ticks: g(&self.ticks),
            observe_decisions: g(&self.observe_decisions),
            observations: g(&self.observations),
            observations_acked: g(&self.observations_acked),
            observations_pending: g(&self.pending),
            observations_dropped_redundant: g(&self.observations_dropped_redundant),
            observations_refused_full: g(&self.observations_refused_full),
            requests: g(&self.requests),
            retries: g(&self.retries),
            resyncs: g(&self.resyncs),
            seq_collisions: g(&self.seq_collisions),
            answers_refused: g(&self.answers_refused),
            pages_deferred: g(&self.pages_deferred),
            last_server_condition: self.last_condition(),
            bytes_up: g(&self.bytes_up),
            bytes_down: g(&self.bytes_down),
            sim_requests: g(&self.sim_requests),
            collisions: g(&self.collisions),
            replica_version: g(&self.replica_version),
            replica_b0: g(&self.replica_b0),
            replica_b1: g(&self.replica_b1),
            inference: summarize(&self.inference_ns.lock().unwrap_or_else(|e| e.into_inner())),
            decision: summarize(&self.step_ns.lock().unwrap_or_else(|e| e.into_inner())),
        }
    }

    /// Prometheus text exposition (version 0.0.4) of a snapshot, labelled
    /// `agent` and `policy`; see [`prometheus_text`].
    pub fn prometheus(&self, policy: &str) -> String {
        prometheus_text(&self.snapshot(policy))
    }
}

/// The counters of the Prometheus page: name, help, value.
type Series<T> = (&'static str, &'static str, fn(&MetricsSnapshot) -> T);

const COUNTERS: &[Series<u64>] = &[
    ("lcx_agent_decisions_total", "Decisions taken.", |s| {
        s.decisions
    }),
    (
        "lcx_agent_ticks_total",
        "Sim decision ticks lived through.",
        |s| s.ticks,
    ),
    (
        "lcx_agent_observe_decisions_total",
        "Decisions to observe.",
        |s| s.observe_decisions,
    ),
    (
        "lcx_agent_observations_total",
        "Observations queued for the server.",
        |s| s.observations,
    ),
    (
        "lcx_agent_observations_acked_total",
        "Observations acknowledged by the server.",
        |s| s.observations_acked,
    ),
    (
        "lcx_agent_observations_dropped_redundant_total",
        "Redundant observations not queued while the outbox was full.",
        |s| s.observations_dropped_redundant,
    ),
    (
        "lcx_agent_observations_refused_full_total",
        "Observe decisions refused while the outbox was full.",
        |s| s.observations_refused_full,
    ),
    (
        "lcx_agent_requests_total",
        "Observation requests sent to the server.",
        |s| s.requests,
    ),
    (
        "lcx_agent_retries_total",
        "Failed observation requests (retried).",
        |s| s.retries,
    ),
    (
        "lcx_agent_resyncs_total",
        "Replica resyncs from version 0.",
        |s| s.resyncs,
    ),
    (
        "lcx_agent_seq_collisions_total",
        "Observations the server already held under this agent id but this agent never sent.",
        |s| s.seq_collisions,
    ),
    (
        "lcx_agent_answers_refused_total",
        "Server answers not taken (too large, malformed, inconsistent, a more that brings nothing).",
        |s| s.answers_refused,
    ),
    (
        "lcx_agent_pages_deferred_total",
        "Decisions at which paging stopped at the per-decision page budget.",
        |s| s.pages_deferred,
    ),
    (
        "lcx_agent_bytes_up_total",
        "Request body bytes sent to the server.",
        |s| s.bytes_up,
    ),
    (
        "lcx_agent_bytes_down_total",
        "Response body bytes received from the server.",
        |s| s.bytes_down,
    ),
    (
        "lcx_agent_sim_requests_total",
        "Requests to the sim.",
        |s| s.sim_requests,
    ),
    (
        "lcx_agent_collisions_total",
        "Collisions reported by the sim.",
        |s| s.collisions,
    ),
];

const GAUGES: &[Series<f64>] = &[
    (
        "lcx_agent_observations_pending",
        "Observations in the outbox, not yet acknowledged.",
        |s| s.observations_pending as f64,
    ),
    (
        "lcx_agent_replica_version",
        "Version of the local replica of the complex.",
        |s| s.replica_version as f64,
    ),
    (
        "lcx_agent_replica_b0",
        "Connected pieces of the local replica of the complex (its Betti number b0).",
        |s| s.replica_b0 as f64,
    ),
    (
        "lcx_agent_replica_b1",
        "Holes in the local replica of the complex (its Betti number b1).",
        |s| s.replica_b1 as f64,
    ),
    (
        "lcx_agent_inference_p50_seconds",
        "Policy inference latency, median.",
        |s| s.inference.p50_us / 1e6,
    ),
    (
        "lcx_agent_inference_p99_seconds",
        "Policy inference latency, 99th percentile.",
        |s| s.inference.p99_us / 1e6,
    ),
];

/// The gauge naming the last reason to distrust the server, as its
/// `condition` label (value 1; absent while there is none).
const CONDITION_GAUGE: (&str, &str) = (
    "lcx_agent_server_condition",
    "The last reason the agent had to distrust the server's answers, as the condition label.",
);

/// Prometheus text exposition (version 0.0.4) of `s`, rendered by
/// `metrics-exporter-prometheus`: the counters and gauges above, labelled
/// `agent` and `policy`, and the condition gauge. Each call records into a recorder of its own (not
/// the process's global one), so the page shows exactly this snapshot: no
/// series left over under the id the agent had before it registered, and
/// several agents in one process (the tests) never mix.
pub fn prometheus_text(s: &MetricsSnapshot) -> String {
    let recorder = PrometheusBuilder::new().build_recorder();
    let labels = [
        Label::new("agent", s.agent.to_string()),
        Label::new("policy", s.policy.clone()),
    ];
    metrics::with_local_recorder(&recorder, || {
        for (name, help, value) in COUNTERS {
            metrics::describe_counter!(*name, *help);
            metrics::counter!(*name, labels.iter()).absolute(value(s));
        }
        for (name, help, value) in GAUGES {
            metrics::describe_gauge!(*name, *help);
            metrics::gauge!(*name, labels.iter()).set(value(s));
        }
        if let Some(c) = s.last_server_condition {
            let (name, help) = CONDITION_GAUGE;
            let mut labels = labels.to_vec();
            labels.push(Label::new("condition", c.as_str()));
            metrics::describe_gauge!(name, help);
            metrics::gauge!(name, labels.iter()).set(1.0);
        }
    });
    recorder.handle().render()
}

/// Serves `GET /metrics` (Prometheus text) until `stop` turns true.
pub async fn serve(
    listener: tokio::net::TcpListener,
    metrics: Arc<AgentMetrics>,
    policy: String,
    mut stop: watch::Receiver<bool>,
) -> std::io::Result<()> {
    use axum::routing::get;
    let app = axum::Router::new().route(
        "/metrics",
        get(move || {
            let m = metrics.clone();
            let p = policy.clone();
            async move {
                (
                    [(
                        axum::http::header::CONTENT_TYPE,
                        "text/plain; version=0.0.4",
                    )],
                    m.prometheus(&p),
                )
            }
        }),
    );
    axum::serve(listener, app)
        .with_graceful_shutdown(async move {
            let _ = stop.wait_for(|s| *s).await;
        })
        .await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapshot_and_prometheus() {
        let m = AgentMetrics::new();
        AgentMetrics::add(&m.decisions, 3);
        for us in [10u64, 20, 30, 1000] {
            m.record_inference(Duration::from_micros(us));
        }
        let s = m.snapshot("greedy");
        assert_eq!(s.decisions, 3);
        assert_eq!(s.inference.count, 4);
        assert!((s.inference.p50_us - 20.0).abs() < 0.1, "{:?}", s.inference);
        let text = m.prometheus("greedy");
        assert!(
            text.contains("lcx_agent_decisions_total{agent=\"0\",policy=\"greedy\"} 3"),
            "{text}"
        );
        assert!(
            text.contains("# TYPE lcx_agent_decisions_total counter\n"),
            "{text}"
        );
        assert!(text.contains("# HELP lcx_agent_decisions_total Decisions taken.\n"));
        assert!(text.contains("# TYPE lcx_agent_inference_p50_seconds gauge\n"));
        assert!(
            text.contains("lcx_agent_inference_p50_seconds{agent=\"0\",policy=\"greedy\"} 0.00002"),
            "{text}"
        );
        // every series once, nothing else
        let series: Vec<&str> = text
            .lines()
            .filter(|l| l.starts_with("lcx_agent_"))
            .collect();
        assert_eq!(series.len(), COUNTERS.len() + GAUGES.len(), "{text}");
        // a fresh page per render: the id set at registration replaces 0
        m.agent.store(7, Relaxed);
        let text = m.prometheus("greedy");
        assert!(!text.contains("agent=\"0\""), "{text}");
        assert!(text.contains("lcx_agent_decisions_total{agent=\"7\",policy=\"greedy\"} 3"));
        // label values are escaped by the exporter
        assert!(m.prometheus("a\"b").contains("policy=\"a\\\"b\""));
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"decisions\":3"));
        assert!(json.contains("\"last_server_condition\":null"), "{json}");
    }

    #[test]
    fn the_last_server_condition_is_a_labelled_gauge() {
        let m = AgentMetrics::new();
        assert!(!m.prometheus("greedy").contains(CONDITION_GAUGE.0));
        m.note_condition(ServerCondition::BadDelta);
        m.note_condition(ServerCondition::AheadOfServer);
        AgentMetrics::add(&m.resyncs, 2);
        let text = m.prometheus("greedy");
        assert!(
            text.contains("lcx_agent_server_condition{agent=\"0\",policy=\"greedy\",condition=\"ahead_of_server\"} 1"),
            "{text}"
        );
        assert!(!text.contains("bad_delta"), "{text}");
        assert!(text.contains("lcx_agent_resyncs_total{agent=\"0\",policy=\"greedy\"} 2"));
        let s = m.snapshot("greedy");
        assert_eq!(
            s.last_server_condition,
            Some(ServerCondition::AheadOfServer)
        );
        let json = serde_json::to_string(&s).unwrap();
        assert!(
            json.contains("\"last_server_condition\":\"ahead_of_server\""),
            "{json}"
        );
    }
}
