//! Who is calling: the agent the request's bearer token names, when the sim
//! takes tokens (`lcx-sim serve --tokens FILE`, the server's tokens file).

use axum::extract::{Request, State};
use axum::http::HeaderMap;
use axum::http::header::AUTHORIZATION;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use lcx_common::tokens::Tokens;

use super::{ApiError, SimServer};

/// The agent a request's token names (`None`: the sim takes no tokens, and
/// anyone may act for any agent). In every request of the agents' routes.
#[derive(Clone, Copy, Debug)]
pub(super) struct Caller(pub(super) Option<u64>);

impl Caller {
    /// Refuses an act for another agent than the token's.
    pub(super) fn may_act_for(self, agent: u32) -> Result<(), ApiError> {
        match self.0 {
            Some(own) if own != u64::from(agent) => Err(ApiError::WrongAgent {
                token_agent: own,
                agent,
            }),
            _ => Ok(()),
        }
    }
}

/// The caller of a request with these headers: the agent of its
/// `Authorization: Bearer <token>` (the scheme in any case), or a 401.
fn caller(tokens: Option<&Tokens>, headers: &HeaderMap) -> Result<Caller, ApiError> {
    let Some(tokens) = tokens else {
        return Ok(Caller(None));
    };
    let refuse = |why: &str| ApiError::Unauthorized(why.to_owned());
    let value = headers
        .get(AUTHORIZATION)
        .ok_or_else(|| refuse("no Authorization header"))?;
    let value = value
        .to_str()
        .map_err(|_| refuse("the Authorization header is not text"))?;
    let token = value
        .trim()
        .split_once(' ')
        .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
        .map(|(_, token)| token.trim())
        .ok_or_else(|| refuse("the Authorization header is not `Bearer <token>`"))?;
    let agent = tokens
        .agent_of(token)
        .ok_or_else(|| refuse("the token is not one of this sim's"))?;
    Ok(Caller(Some(agent)))
}

/// Middleware of the agents' routes: puts the [`Caller`] in the request,
/// or answers 401 before the body is read.
pub(super) async fn authenticate(
    State(s): State<SimServer>,
    mut req: Request,
    next: Next,
) -> Response {
    match caller(s.cfg.tokens.as_ref(), req.headers()) {
        Ok(c) => {
            req.extensions_mut().insert(c);
            next.run(req).await
        }
        Err(e) => e.into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scheme_is_read_in_any_case_and_the_token_names_the_agent() {
        let token = "0123456789abcdef0123456789abcdef";
        let tokens = Tokens::parse(&format!("3 {token}\n"), std::path::Path::new("t")).unwrap();
        let with = |value: &str| {
            let mut h = HeaderMap::new();
            h.insert(AUTHORIZATION, value.parse().unwrap());
            caller(Some(&tokens), &h).map(|c| c.0)
        };
        for scheme in ["Bearer", "bearer", "BEARER", "bEaReR"] {
            assert_eq!(with(&format!("{scheme} {token}")).unwrap(), Some(3));
        }
        for bad in [
            format!("Basic {token}"),
            token.to_owned(),
            "Bearer 0123456789abcdef0123456789abcdee".to_owned(),
        ] {
            assert!(with(&bad).is_err(), "{bad}");
        }
        assert!(caller(Some(&tokens), &HeaderMap::new()).is_err());
        assert_eq!(caller(None, &HeaderMap::new()).unwrap().0, None);
        assert!(Caller(Some(3)).may_act_for(3).is_ok());
        assert!(Caller(Some(3)).may_act_for(2).is_err());
        assert!(Caller(None).may_act_for(2).is_ok());
    }
}
