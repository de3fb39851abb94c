//! `lcx-faults`: a fault-injecting HTTP/1.1 proxy for soak tests. It stands
//! between clients (the agents) and an upstream (`lcx-server`) and, request
//! by request, drops, delays, resets or duplicates what passes, at rates
//! that can be changed while it runs.
//!
//! ```text
//! lcx-faults --listen 127.0.0.1:0 --upstream 127.0.0.1:7700 \
//!     --faults drop-req=0.3,drop-resp=0.3,delay=20ms,reset=0.05 \
//!     --control 127.0.0.1:0 --seed 7
//! ```
//!
//! # The fault list
//!
//! [`FaultConfig`] parses and writes the form
//! `drop-req=0.3,drop-resp=0.3,delay=20ms,jitter=5ms,reset=0.05,dup=0.1`:
//! each key at most once, any order, a missing key meaning never (or no
//! delay); `none` or the empty string is no faults. Probabilities are in
//! `[0, 1]`; durations are a number and a unit (`ns`, `us`, `ms`, `s`;
//! `1.5s` is fine), at most an hour. Errors ([`FaultConfigError`]) name the
//! item at fault.
//!
//! # What happens to one request
//!
//! The proxy reads the request whole (head and body), then draws its fate
//! from the setting in force at that moment, in this order:
//!
//! 1. `reset`: the client's connection is aborted: SO_LINGER 0, then
//!    close, so the client gets a TCP RST (reads fail with "connection
//!    reset"). Not forwarded.
//! 2. `drop-req`: the client's connection is closed (FIN) without an
//!    answer; the client reads end of stream where the answer should be.
//!    Not forwarded: the upstream never sees it.
//! 3. `delay` plus a uniform `[0, jitter]`: waited before forwarding.
//! 4. Forwarded: method, path and query, the end-to-end headers (the
//!    hop-by-hop ones, RFC 9110 section 7.6.1, and those `Connection`
//!    names are dropped; `Host` is kept as the client sent it) and the body.
//! 5. `dup`: once the first answer's head is in, its body is read and thrown
//!    away (for at most a second: an endless stream is cut) and the same
//!    request is sent again; the client gets the second answer.
//! 6. `drop-resp`: the upstream's answer is read and thrown away (for at
//!    most a second, as above) and the client's connection closed (FIN)
//!    without an answer: the upstream did the work, the client cannot know.
//! 7. Otherwise the answer goes back unchanged: status, end-to-end headers,
//!    body. The body is streamed as it arrives, not buffered, so
//!    `/complex/stream` (server-sent events) passes through live.
//!
//! An upstream that cannot be reached is answered `502` by the proxy. A
//! connection closed by a fault takes any further requests pipelined on it
//! with it; clients reconnect.
//!
//! # Decisions and bounds
//!
//! - **Randomness.** One ChaCha8 generator, seeded ([`Faults::new`]), serves
//!   every connection; each request draws exactly five numbers whatever the
//!   setting, so the `n`-th request to be decided meets the same numbers
//!   in every run with that seed. With one client sending one request at a
//!   time the fault pattern is reproducible; with concurrent clients it is
//!   as reproducible as the order in which their requests arrive.
//! - **Changes** ([`Faults::set`], or `PUT /faults`) apply from the next
//!   request decided; each change is logged (`tracing`, info), as is the
//!   setting at start.
//! - **Upstream connections** are pooled (hyper-util's client, HTTP/1.1,
//!   keep-alive, `TCP_NODELAY`), not one per client connection: a fault on
//!   the client side closes no upstream connection, except an endless
//!   answer cut after its second of reading.
//! - **Request bodies** are buffered, at most [`MAX_BODY`] (2 MiB); a
//!   larger one is answered `413` by the proxy (after reading and discarding
//!   up to 8 MiB of it, so the client reads the answer rather than a reset)
//!   and not forwarded. A body must arrive within 30 s (`408`), a head within
//!   30 s; trailers are dropped. Answers are never buffered.
//! - **Not supported:** HTTP/2, TLS, `CONNECT`, protocol upgrades
//!   (WebSocket: the `Upgrade` header is hop-by-hop and is dropped, so the
//!   upstream answers the request as a plain one). The proxy is for the
//!   request/response API and event streams over HTTP/1.1.
//! - **Stopping.** [`run`] and [`serve_control`] stop accepting when their
//!   `shutdown` future resolves, let open connections finish their request
//!   in flight for up to 5 s, then cut the rest.
//!
//! # Counters
//!
//! [`Faults::counters`] (and `GET /faults`) say what was done:
//! [`Counters`] documents how they add up (every request ends in exactly
//! one of too large, reset, dropped or forwarded; the upstream receives
//! `forwarded + duplicates`).
//!
//! # The control API
//!
//! A second listener ([`serve_control`]; the binary's `--control ADDR`):
//! `GET /faults` answers a [`FaultsStatus`] as JSON,
//! `{"config":"drop-req=0.3,delay=20ms","seed":7,"counters":{"requests":12,...}}`;
//! `PUT /faults` takes the fault list in the form above as its body (plain
//! text) and answers the status after the change, or `400` with the reason
//! as text, changing nothing.
//!
//! # The binary
//!
//! `lcx-faults --listen ADDR --upstream ADDR [--faults LIST] [--control
//! ADDR] [--seed N]` prints `lcx-faults listening on http://ADDR` on stdout
//! once the proxy accepts, then, with `--control`,
//! `lcx-faults-control listening on http://ADDR` (in that order: a parent
//! reading the first address line gets the proxy), and stops on SIGINT,
//! SIGTERM, SIGHUP or its launcher's death. Without `--seed` it picks one
//! and logs it, so a run can be repeated.

mod control;
mod handle;
mod proxy;
mod serve;

pub use control::serve_control;
pub use handle::Faults;
pub use lcx_proto::faults_api::{
    Counters, FaultConfig, FaultConfigError, FaultsStatus, KEYS, MAX_DELAY,
};
pub use proxy::{MAX_BODY, run};
pub use serve::ProxyError;
