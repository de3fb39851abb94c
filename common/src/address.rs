//! The address line: a server bound to port 0 tells its parent where it is.
//!
//! Each server prints exactly one line `NAME listening on http://ADDR` on
//! stdout once it accepts connections; launchers and tests read stdout until
//! they see it. Both ends live here so they cannot drift apart.

use std::fmt::Display;
use std::io::Write;

/// Prints `NAME listening on http://ADDR` on stdout and flushes it (stdout
/// is a pipe when a parent reads it, so it is block-buffered).
pub fn announce(name: &str, addr: impl Display) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{name} listening on http://{addr}");
    let _ = out.flush();
}

/// The `http://ADDR` of an address line, if `line` is one.
pub fn parse(line: &str) -> Option<&str> {
    line.find("http://").map(|at| line[at..].trim())
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_line_announced_parses_back_to_its_url() {
        let line = format!("lcx-sim listening on http://{}\n", "127.0.0.1:4711");
        assert_eq!(super::parse(&line), Some("http://127.0.0.1:4711"));
        assert_eq!(super::parse("map: 1199 landmarks"), None);
    }
}
