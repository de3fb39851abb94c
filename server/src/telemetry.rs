//! Prometheus metrics: request counters and latency histograms through the
//! `metrics` facade, plus gauges of the complex rendered from the state at
//! scrape time (so several servers in one test process never mix them up).

use std::fmt::Write as _;
use std::sync::OnceLock;
use std::time::Instant;

use axum::extract::{MatchedPath, Request};
use axum::middleware::Next;
use axum::response::Response;
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

use crate::ingest::Global;

static HANDLE: OnceLock<Option<PrometheusHandle>> = OnceLock::new();

/// Latency buckets in seconds, from 50 us to 2.5 s.
const LATENCY_BUCKETS: &[f64] = &[
    0.00005, 0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0,
    2.5,
];

/// Installs the process-wide recorder once. If another recorder is already
/// installed (an embedding program's), ours stays off and `/metrics` shows
/// only the complex gauges.
pub fn init() {
    HANDLE.get_or_init(|| {
        let builder = PrometheusBuilder::new()
            .set_buckets_for_metric(Matcher::Suffix("duration_seconds".into()), LATENCY_BUCKETS)
            .and_then(|b| {
                b.set_buckets_for_metric(
                    Matcher::Full("lcx_commit_group_jobs".into()),
                    &[1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0, 512.0],
                )
            });
        let recorder = match builder {
            Ok(b) => b.build_recorder(),
            Err(e) => {
                tracing::warn!(error = %e, "metrics recorder not built");
                return None;
            }
        };
        let handle = recorder.handle();
        match metrics::set_global_recorder(recorder) {
            Ok(()) => Some(handle),
            Err(_) => None,
        }
    });
}

/// Longest request target (path and query) answered normally; longer gets a
/// JSON 414. Far below hyper's own limit, whose answers have no body.
pub const MAX_URI_BYTES: usize = 8 * 1024;

/// Most header bytes (names and values) answered normally; more gets a JSON 431.
pub const MAX_HEADER_BYTES: usize = 16 * 1024;

/// Refuses oversized request targets and headers with the project's JSON
/// error body (and counts them), before routing reads anything else.
pub async fn limit_request_head(req: Request, next: Next) -> Response {
    use axum::http::StatusCode;
    use axum::response::IntoResponse;
    let uri_len = req.uri().path_and_query().map_or(0, |p| p.as_str().len());
    let header_len: usize = req
        .headers()
        .iter()
        .map(|(k, v)| k.as_str().len() + v.len())
        .sum();
    let refusal = if uri_len > MAX_URI_BYTES {
        Some((
            StatusCode::URI_TOO_LONG,
            format!("the request target is {uri_len} bytes; at most {MAX_URI_BYTES} are accepted"),
        ))
    } else if header_len > MAX_HEADER_BYTES {
        Some((
            StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            format!("the headers are {header_len} bytes; at most {MAX_HEADER_BYTES} are accepted"),
        ))
    } else {
        None
    };
    match refusal {
        Some((status, message)) => {
            count_unrouted(req.method(), status);
            crate::AppError::Rejected { status, message }.into_response()
        }
        None => next.run(req).await,
    }
}

/// Counts a request answered before or without a route (404, 405, 414, 431)
/// under `route="unmatched"`.
pub fn count_unrouted(method: &axum::http::Method, status: axum::http::StatusCode) {
    metrics::counter!(
        "lcx_http_requests_total",
        "method" => method.as_str().to_owned(),
        "route" => "unmatched",
        "status" => status.as_u16().to_string()
    )
    .increment(1);
}

/// Counts a request hyper answered by itself because it could not parse
/// it (see [`crate::connection`]): `method="unparsed"`, `route="unmatched"`.
pub fn count_unparsed(status: u16) {
    metrics::counter!(
        "lcx_http_requests_total",
        "method" => "unparsed",
        "route" => "unmatched",
        "status" => status.to_string()
    )
    .increment(1);
}

/// Counts every request by route and status and records its latency.
pub async fn track(req: Request, next: Next) -> Response {
    let started = Instant::now();
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_owned())
        .unwrap_or_else(|| "unmatched".into());
    let method = req.method().as_str().to_owned();
    let response = next.run(req).await;
    let status = response.status().as_u16().to_string();
    metrics::counter!("lcx_http_requests_total", "method" => method.clone(), "route" => route.clone(), "status" => status)
        .increment(1);
    metrics::histogram!("lcx_http_request_duration_seconds", "method" => method, "route" => route)
        .record(started.elapsed().as_secs_f64());
    response
}

/// The Prometheus text page: recorder output plus the complex's gauges.
pub fn render(global: &Global) -> String {
    let mut out = HANDLE
        .get()
        .and_then(|h| h.as_ref())
        .map(|h| h.render())
        .unwrap_or_default();
    let c = global.complex.counts();
    let _ = writeln!(
        out,
        "# HELP lcx_complex_simplices Simplices in the global complex, by dimension."
    );
    let _ = writeln!(out, "# TYPE lcx_complex_simplices gauge");
    for (dim, n) in c.iter().enumerate() {
        let _ = writeln!(out, "lcx_complex_simplices{{dim=\"{dim}\"}} {n}");
    }
    let _ = writeln!(
        out,
        "# HELP lcx_complex_observations Distinct observations merged into the complex."
    );
    let _ = writeln!(out, "# TYPE lcx_complex_observations gauge");
    let _ = writeln!(
        out,
        "lcx_complex_observations {}",
        global.complex.observations()
    );
    let _ = writeln!(
        out,
        "# HELP lcx_complex_version Version (change-log length) of the complex."
    );
    let _ = writeln!(out, "# TYPE lcx_complex_version gauge");
    let _ = writeln!(out, "lcx_complex_version {}", global.complex.version());
    if let Some(b) = global.complex.betti() {
        let _ = writeln!(
            out,
            "# HELP lcx_complex_betti Betti numbers of the global complex over Z/2 (0: pieces, 1: holes)."
        );
        let _ = writeln!(out, "# TYPE lcx_complex_betti gauge");
        let _ = writeln!(out, "lcx_complex_betti{{dim=\"0\"}} {}", b.b0);
        let _ = writeln!(out, "lcx_complex_betti{{dim=\"1\"}} {}", b.b1);
    }
    let _ = writeln!(
        out,
        "# HELP lcx_agents Agents that have sent at least one observation."
    );
    let _ = writeln!(out, "# TYPE lcx_agents gauge");
    let _ = writeln!(out, "lcx_agents {}", global.agent_observations.len());
    out
}
