//! Logging set-up shared by the binaries.

/// Installs the global `tracing` subscriber: human-readable lines on stderr
/// (stdout is kept for the lines other programs parse: the address line,
/// summaries), filtered by `RUST_LOG`, `info` when it is unset or invalid.
///
/// Call once, first thing in `main`. A second call (a test harness that
/// already installed one) is ignored rather than a panic.
pub fn init() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
