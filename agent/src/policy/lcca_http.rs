//! LCCA's plans from the server (`POST /v1/lcca/plan`) over HTTP.

use std::sync::Arc;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::Duration;

use super::lcca::{PLAN_TIMEOUT, Plan, PlanError, PlanRequest, Planner};
use crate::answer::read_answer;
use crate::auth::{SharedToken, with_token};

/// Plans from the server over HTTP, blocking the calling decision.
///
/// The requests run on a thread of their own (with its own single-threaded
/// tokio runtime), so the decision can block on the answer whatever runtime
/// drives the robot's loop, the agent's single-threaded one included.
pub struct HttpPlanner {
    /// To the planner thread: a request and where its answer goes.
    requests: mpsc::Sender<PlanJob>,
}

type PlanJob = (PlanRequest, mpsc::SyncSender<Result<Plan, PlanError>>);

/// How long a decision waits for the planner thread's answer.
const PLAN_WAIT: Duration = PLAN_TIMEOUT.saturating_add(Duration::from_secs(1));

impl HttpPlanner {
    /// Plans from `server`, sending `token` once it is set.
    pub fn new(server: &str, token: SharedToken) -> Self {
        let url = format!("{}/v1/lcca/plan", server.trim_end_matches('/'));
        let (tx, rx) = mpsc::channel::<PlanJob>();
        let spawned = std::thread::Builder::new()
            .name("lcca-planner".into())
            .spawn(move || serve_plans(&url, &token, rx));
        if let Err(e) = spawned {
            tracing::error!(
                error = &e as &dyn std::error::Error,
                "cannot start the LCCA planner thread; plans will fail (random walks)"
            );
        }
        Self { requests: tx }
    }
}

/// The planner thread: answers each job with one request to `url`.
fn serve_plans(url: &str, token: &SharedToken, jobs: mpsc::Receiver<PlanJob>) {
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            let e = Arc::new(e);
            for (_, reply) in jobs {
                let _ = reply.send(Err(PlanError::NoRuntime(e.clone())));
            }
            return;
        }
    };
    let client = reqwest::Client::new();
    for (req, reply) in jobs {
        let _ = reply.send(rt.block_on(request_plan(&client, url, token, &req)));
    }
}

async fn request_plan(
    client: &reqwest::Client,
    url: &str,
    token: &SharedToken,
    req: &PlanRequest,
) -> Result<Plan, PlanError> {
    let resp = with_token(client.post(url), token)
        .timeout(PLAN_TIMEOUT)
        .json(req)
        .send()
        .await?;
    // within the caps: a plan is a route of landmark ids, far below them
    let answer = read_answer(resp).await?;
    if !answer.status.is_success() {
        let body = String::from_utf8_lossy(&answer.body);
        return Err(PlanError::Status {
            status: answer.status.as_u16(),
            body: body.chars().take(200).collect(),
        });
    }
    Ok(serde_json::from_slice::<Plan>(&answer.body)?)
}

impl Planner for HttpPlanner {
    fn plan(&mut self, agent: u64, visible: &[u32]) -> Result<Plan, PlanError> {
        let (reply_tx, reply_rx) = mpsc::sync_channel(1);
        self.requests
            .send((
                PlanRequest {
                    agent,
                    visible: visible.to_vec(),
                },
                reply_tx,
            ))
            .map_err(|_| PlanError::ThreadGone)?;
        let wait = || match reply_rx.recv_timeout(PLAN_WAIT) {
            Ok(answer) => answer,
            Err(RecvTimeoutError::Timeout) => Err(PlanError::NoAnswer(PLAN_WAIT)),
            Err(RecvTimeoutError::Disconnected) => Err(PlanError::ThreadGone),
        };
        // On a multi-threaded runtime, let its other tasks (maybe the very
        // server being asked, in tests) move off this worker while it waits.
        let multi_thread = tokio::runtime::Handle::try_current()
            .is_ok_and(|h| h.runtime_flavor() == tokio::runtime::RuntimeFlavor::MultiThread);
        if multi_thread {
            tokio::task::block_in_place(wait)
        } else {
            wait()
        }
    }
}
