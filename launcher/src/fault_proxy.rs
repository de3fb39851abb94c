//! A run's `lcx-faults` proxy between the agents and the server (`lcx up
//! --faults`, `lcx soak`), turned off before the agents' final flush so that
//! the run ends with everything acknowledged, and its counters kept for the
//! report.

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use lcx_common::child::Proc;
use lcx_proto::faults_api::{FaultConfig, FaultsStatus};

/// A running proxy and its control address.
pub struct FaultProxy {
    pub proc: Proc,
    /// Where the agents send their server requests.
    pub url: String,
    /// The control API (`GET`/`PUT /faults`).
    control: String,
}

impl FaultProxy {
    /// Starts `lcx-faults` in front of `upstream` (`host:port`) with `spec`.
    pub async fn start(
        program: &Path,
        spec: &FaultConfig,
        upstream: &str,
        seed: u64,
        log: std::path::PathBuf,
        cpus: Option<&[usize]>,
    ) -> anyhow::Result<Self> {
        let argv = crate::command_lines::faults(upstream, &spec.to_string(), seed);
        let mut proc = Proc::spawn("faults", program, &argv, log, cpus)
            .context("build lcx-faults with `cargo build --release`")?;
        let url = proc.address(Duration::from_secs(30)).await?;
        let control = proc.address(Duration::from_secs(5)).await?;
        Ok(Self { proc, url, control })
    }

    /// Sets the faults (e.g. [`FaultConfig::NONE`]); returns the status after.
    pub async fn set(
        &self,
        client: &reqwest::Client,
        config: &FaultConfig,
    ) -> anyhow::Result<FaultsStatus> {
        let resp = client
            .put(format!("{}/faults", self.control))
            .body(config.to_string())
            .send()
            .await?
            .error_for_status()?;
        Ok(resp.json().await?)
    }

    /// The setting and the counters now.
    pub async fn status(&self, client: &reqwest::Client) -> anyhow::Result<FaultsStatus> {
        let resp = client
            .get(format!("{}/faults", self.control))
            .send()
            .await?
            .error_for_status()?;
        Ok(resp.json().await?)
    }
}
