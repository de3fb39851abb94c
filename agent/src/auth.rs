//! The agent's token for a server (and a sim) started with `--tokens`: given
//! directly (`--token`, `LCX_TOKEN`) or read from the tokens file's line for
//! this agent's id (`--tokens-file`, `LCX_TOKENS_FILE`). With `--agent-id`
//! (the launcher and the compose file always pass it) the id is known before
//! registration, and the token is read then and sent with it: a sim with
//! tokens registers an agent only with its token. Without `--agent-id` the
//! id is the one the sim assigns, so the token is read only after
//! registration (a sim with tokens refuses that registration).

use std::path::Path;
use std::sync::Arc;

use lcx_common::tokens::{Tokens, TokensError};

/// This agent's token, set once it is known; shared by the uplink and the
/// LCCA planner. Unset: requests go without `Authorization`.
pub type SharedToken = Arc<std::sync::OnceLock<String>>;

/// Adds `Authorization: Bearer <token>` when the agent has a token.
pub fn with_token(
    request: reqwest::RequestBuilder,
    token: &SharedToken,
) -> reqwest::RequestBuilder {
    match token.get() {
        Some(t) => request.bearer_auth(t),
        None => request,
    }
}

/// Sets `token` from the tokens file's line for `agent`, unless a token was
/// given directly.
pub fn resolve(
    token: &SharedToken,
    tokens_file: Option<&Path>,
    agent: u64,
) -> Result<(), TokensError> {
    if token.get().is_some() {
        return Ok(());
    }
    if let Some(path) = tokens_file {
        let tokens = Tokens::load(path)?;
        let _ = token.set(tokens.for_agent(agent, path)?.to_owned());
    }
    Ok(())
}
