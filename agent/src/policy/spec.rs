//! Which policy to run, as the command line names it, and building it.

use std::path::PathBuf;

use super::Policy;
use super::greedy::GreedyPolicy;
use super::lcca::LccaPolicy;
use super::lcca_http::HttpPlanner;
use super::onnx::{OnnxOptions, OnnxPolicy};
use super::onnx_layout::ModelError;
use crate::auth::SharedToken;

/// Which policy to run, as given on the command line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PolicySpec {
    /// An ONNX model file.
    Onnx(PathBuf),
    /// The greedy baseline.
    Greedy,
    /// The LCCA frontier baseline (docs/design.md#9-baselines, [`super::lcca`]): plans from the
    /// server's `POST /v1/lcca/plan`.
    Lcca,
}

impl std::str::FromStr for PolicySpec {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s {
            "greedy" => PolicySpec::Greedy,
            "lcca" => PolicySpec::Lcca,
            path => PolicySpec::Onnx(PathBuf::from(path)),
        })
    }
}

/// Errors building a policy from a [`PolicySpec`].
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("the `lcca` policy needs the server URL")]
    LccaNeedsServer,
}

impl PolicySpec {
    /// Builds the policy. `seed` drives the baselines' randomness; `server`
    /// is the server's base URL (LCCA plans come from it).
    pub fn build(
        &self,
        options: &OnnxOptions,
        seed: u64,
        server: Option<&str>,
    ) -> Result<Box<dyn Policy>, BuildError> {
        self.build_with_token(options, seed, server, &SharedToken::default())
    }

    /// [`PolicySpec::build`] for a server that checks tokens: LCCA's plan
    /// requests carry `token` once it is set.
    pub fn build_with_token(
        &self,
        options: &OnnxOptions,
        seed: u64,
        server: Option<&str>,
        token: &SharedToken,
    ) -> Result<Box<dyn Policy>, BuildError> {
        Ok(match self {
            PolicySpec::Onnx(path) => Box::new(OnnxPolicy::load(path, options)?),
            PolicySpec::Greedy => Box::new(GreedyPolicy::new(seed)),
            PolicySpec::Lcca => {
                let server = server.ok_or(BuildError::LccaNeedsServer)?;
                Box::new(LccaPolicy::new(
                    Box::new(HttpPlanner::new(server, token.clone())),
                    seed,
                ))
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_parses() {
        assert_eq!("greedy".parse::<PolicySpec>().unwrap(), PolicySpec::Greedy);
        assert_eq!("lcca".parse::<PolicySpec>().unwrap(), PolicySpec::Lcca);
        assert_eq!(
            "m.onnx".parse::<PolicySpec>().unwrap(),
            PolicySpec::Onnx("m.onnx".into())
        );
    }
}
