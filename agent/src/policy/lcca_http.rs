//! LCCA's plans from the server (`POST /v1/lcca/plan`) over HTTP.

use std::time::Duration;

use super::lcca::{PLAN_TIMEOUT, Plan, PlanRequest, Planner};

/// Plans from the server over HTTP, blocking the calling decision.
///
/// The requests run on a thread of their own (with its own single-threaded
/// tokio runtime), so the decision can block on the answer whatever runtime
/// drives the robot's loop, the agent's single-threaded one included.
pub struct HttpPlanner {
    /// To the planner thread: a request and where its answer goes.
    requests: std::sync::mpsc::Sender<PlanJob>,
}

type PlanJob = (
    PlanRequest,
    std::sync::mpsc::SyncSender<Result<Plan, String>>,
);

impl HttpPlanner {
    pub fn new(server: &str) -> Self {
        let url = format!("{}/v1/lcca/plan", server.trim_end_matches('/'));
        let (tx, rx) = std::sync::mpsc::channel::<PlanJob>();
        let spawned = std::thread::Builder::new()
            .name("lcca-planner".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        for (_, reply) in rx {
                            let _ = reply.send(Err(format!("the planner has no runtime: {e}")));
                        }
                        return;
                    }
                };
                let client = reqwest::Client::new();
                for (req, reply) in rx {
                    let answer = rt.block_on(async {
                        let resp = client
                            .post(&url)
                            .timeout(PLAN_TIMEOUT)
                            .json(&req)
                            .send()
                            .await
                            .map_err(|e| crate::sim_link::chain(&e))?;
                        let status = resp.status();
                        if !status.is_success() {
                            let body = resp.text().await.unwrap_or_default();
                            return Err(format!(
                                "server answered {status}: {}",
                                body.chars().take(200).collect::<String>()
                            ));
                        }
                        resp.json::<Plan>()
                            .await
                            .map_err(|e| crate::sim_link::chain(&e))
                    });
                    let _ = reply.send(answer);
                }
            });
        if let Err(e) = spawned {
            tracing::error!(error = %e, "cannot start the LCCA planner thread; plans will fail (random walks)");
        }
        Self { requests: tx }
    }
}

impl Planner for HttpPlanner {
    fn plan(&mut self, agent: u64, visible: &[u32]) -> Result<Plan, String> {
        let (reply_tx, reply_rx) = std::sync::mpsc::sync_channel(1);
        self.requests
            .send((
                PlanRequest {
                    agent,
                    visible: visible.to_vec(),
                },
                reply_tx,
            ))
            .map_err(|_| "the planner thread is gone".to_string())?;
        let wait = || {
            reply_rx
                .recv_timeout(PLAN_TIMEOUT + Duration::from_secs(1))
                .map_err(|e| format!("no plan: {e}"))
        };
        // On a multi-threaded runtime, let its other tasks (maybe the very
        // server being asked, in tests) move off this worker while it waits.
        let multi_thread = tokio::runtime::Handle::try_current()
            .is_ok_and(|h| h.runtime_flavor() == tokio::runtime::RuntimeFlavor::MultiThread);
        if multi_thread {
            tokio::task::block_in_place(wait)?
        } else {
            wait()?
        }
    }
}
