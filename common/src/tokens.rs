//! Per-agent tokens: the file the server checks requests against and the
//! agents take their own token from.
//!
//! One line per agent, `<agent id> <token>`; blank lines and lines starting
//! with `#` are ignored. A token is 16 to 128 characters of `A-Z a-z 0-9 _ -`.
//! An agent id appears once, and so does a token (two agents sharing one
//! could post as each other).

use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Shortest and longest token accepted.
pub const MIN_TOKEN_LEN: usize = 16;
pub const MAX_TOKEN_LEN: usize = 128;

/// Why a tokens file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum TokensError {
    #[error("cannot read the tokens file {path}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write the tokens file {path}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} line {line}: {problem}")]
    Line {
        path: PathBuf,
        line: usize,
        problem: String,
    },
    #[error("{path} holds no token")]
    Empty { path: PathBuf },
    #[error("{path} holds no token for agent {agent}")]
    NoTokenFor { path: PathBuf, agent: u64 },
    #[error("cannot read random bytes for new tokens")]
    Random(#[source] std::io::Error),
}

/// The agents' tokens, by agent id.
#[derive(Clone, Default, PartialEq, Eq)]
pub struct Tokens {
    by_agent: HashMap<u64, String>,
}

impl std::fmt::Debug for Tokens {
    /// Never prints a token.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut agents: Vec<_> = self.by_agent.keys().collect();
        agents.sort();
        f.debug_struct("Tokens").field("agents", &agents).finish()
    }
}

/// Checks one token's form.
pub fn check_token(token: &str) -> Result<(), String> {
    if !(MIN_TOKEN_LEN..=MAX_TOKEN_LEN).contains(&token.len()) {
        return Err(format!(
            "a token has {MIN_TOKEN_LEN} to {MAX_TOKEN_LEN} characters, this one {}",
            token.len()
        ));
    }
    if let Some(c) = token
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        return Err(format!("a token holds only A-Z a-z 0-9 _ -, not {c:?}"));
    }
    Ok(())
}

impl Tokens {
    /// Reads and checks a tokens file.
    pub fn load(path: &Path) -> Result<Self, TokensError> {
        let text = std::fs::read_to_string(path).map_err(|source| TokensError::Read {
            path: path.to_owned(),
            source,
        })?;
        let tokens = Self::parse(&text, path)?;
        if tokens.by_agent.is_empty() {
            return Err(TokensError::Empty {
                path: path.to_owned(),
            });
        }
        Ok(tokens)
    }

    /// Parses a tokens file's text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, TokensError> {
        let mut by_agent = HashMap::new();
        let mut owners: HashMap<&str, u64> = HashMap::new();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let problem = |problem: String| TokensError::Line {
                path: path.to_owned(),
                line: i + 1,
                problem,
            };
            let mut words = line.split_whitespace();
            let (Some(agent), Some(token), None) = (words.next(), words.next(), words.next())
            else {
                return Err(problem("expected `<agent id> <token>`".into()));
            };
            let agent: u64 = agent
                .parse()
                .map_err(|_| problem(format!("agent id {agent:?} is not a whole number")))?;
            check_token(token).map_err(problem)?;
            if let Some(other) = owners.insert(token, agent) {
                return Err(problem(format!("agents {other} and {agent} share a token")));
            }
            if by_agent.insert(agent, token.to_owned()).is_some() {
                return Err(problem(format!("agent {agent} has a second token")));
            }
        }
        Ok(Self { by_agent })
    }

    /// New random tokens (128 bits each, from the system's random source)
    /// for `agents`.
    pub fn generate(agents: impl IntoIterator<Item = u64>) -> Result<Self, TokensError> {
        use std::io::Read as _;
        let mut random = std::fs::File::open("/dev/urandom").map_err(TokensError::Random)?;
        let mut by_agent = HashMap::new();
        for agent in agents {
            let mut bytes = [0u8; 16];
            random.read_exact(&mut bytes).map_err(TokensError::Random)?;
            let token: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
            by_agent.insert(agent, token);
        }
        Ok(Self { by_agent })
    }

    /// Writes the file (owner-only permissions), agents in id order.
    pub fn write(&self, path: &Path) -> Result<(), TokensError> {
        let err = |source| TokensError::Write {
            path: path.to_owned(),
            source,
        };
        let mut agents: Vec<_> = self.by_agent.iter().collect();
        agents.sort();
        let mut text = String::from("# lcx agent tokens: <agent id> <token>\n");
        for (agent, token) in agents {
            text.push_str(&format!("{agent} {token}\n"));
        }
        let mut options = std::fs::OpenOptions::new();
        options.write(true).create(true).truncate(true);
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
        let mut file = options.open(path).map_err(err)?;
        file.write_all(text.as_bytes()).map_err(err)
    }

    /// The token of `agent`.
    pub fn get(&self, agent: u64) -> Option<&str> {
        self.by_agent.get(&agent).map(String::as_str)
    }

    /// The token of `agent`, or an error naming the file.
    pub fn for_agent(&self, agent: u64, path: &Path) -> Result<&str, TokensError> {
        self.get(agent).ok_or_else(|| TokensError::NoTokenFor {
            path: path.to_owned(),
            agent,
        })
    }

    /// The agent a token belongs to, comparing every byte of every stored
    /// token (no early exit that would time how much of a guess matched).
    pub fn agent_of(&self, token: &str) -> Option<u64> {
        let mut found = None;
        for (agent, known) in &self.by_agent {
            if constant_time_eq(known.as_bytes(), token.as_bytes()) {
                found = Some(*agent);
            }
        }
        found
    }

    pub fn len(&self) -> usize {
        self.by_agent.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_agent.is_empty()
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Tokens, TokensError> {
        Tokens::parse(text, Path::new("tokens"))
    }

    #[test]
    fn a_file_round_trips_and_names_each_agent() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tokens");
        let tokens = Tokens::generate([0, 1, 2, 3]).unwrap();
        tokens.write(&path).unwrap();
        let back = Tokens::load(&path).unwrap();
        assert_eq!(back, tokens);
        let t2 = back.get(2).unwrap();
        assert_eq!(t2.len(), 32);
        assert_eq!(back.agent_of(t2), Some(2));
        assert_eq!(back.agent_of("0123456789abcdef0123456789abcdef"), None);
        assert!(!format!("{back:?}").contains(t2), "Debug prints no token");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o600);
        }
    }

    #[test]
    fn bad_lines_are_refused_with_their_line_number() {
        let ok = "abcdefghijklmnop";
        for (text, needle) in [
            ("1\n", "line 1: expected"),
            (
                &format!("# c\n\nx {ok}\n") as &str,
                "line 3: agent id \"x\"",
            ),
            ("1 short\n", "16 to 128"),
            ("1 abcdefghijklmnop!\n", "not '!'"),
            (&format!("1 {ok}\n2 {ok}\n"), "line 2: agents 1 and 2 share"),
            (&format!("1 {ok}\n1 {ok}x\n"), "second token"),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains(needle), "{text:?}: {e}");
        }
        let dir = tempfile::tempdir().unwrap();
        let empty = dir.path().join("empty");
        std::fs::write(&empty, "# nothing\n").unwrap();
        assert!(
            Tokens::load(&empty)
                .unwrap_err()
                .to_string()
                .contains("no token")
        );
        let missing = dir.path().join("missing");
        assert!(
            Tokens::load(&missing)
                .unwrap_err()
                .to_string()
                .contains("cannot read")
        );
    }
}
