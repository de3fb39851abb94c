//! A property-driven HTTP fuzzer against the router (docs/reliability.md): random
//! methods, real and garbage paths, query strings, headers (content types
//! in odd cases, huge values), and bodies (random bytes, valid observation
//! batches, batches with wrong types, huge and negative numbers, unknown,
//! missing and repeated fields, deep nesting, and byte-level mutations of
//! valid batches), sent with `oneshot` to one server on a temporary
//! database, in sequence.
//!
//! Every answer is checked against a model fed only by the batches the
//! server answered 200:
//! - no panic, and no status >= 500 but the documented 503s;
//! - every 4xx/5xx (but to HEAD) has a JSON body with an `"error"` string;
//! - `POST /v1/observations` gets exactly the status the documented rules
//!   give (413, 415, 400, 422, 409 ahead/conflict, 200), and a 200 counts
//!   what the model counts; every other route gets a status from its
//!   documented set, and its 200 agrees with the model;
//! - after every request the server's complex has the model's version and
//!   observations; after the run, `GET /complex`, the whole change log and
//!   the complex rebuilt from the database on a reopen equal the model, and
//!   `/healthz` answers.
//!
//! `LCX_FUZZ_CASES` inputs (default [`DEFAULT_CASES`]; an input is 1 to 6
//! requests), from `LCX_FUZZ_SEED` or a fresh seed (printed):
//!
//! ```sh
//! LCX_FUZZ_CASES=5000 cargo test --release -p lcx-server --test fuzz_http -- --nocapture
//! ```

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};
use std::time::Duration;

use axum::body::Body;
use axum::http::{HeaderName, HeaderValue, Method, Request, Uri, header};
use http_body_util::BodyExt;
use lcx_proto::complex::{MAX_LANDMARK_ID, MAX_OBSERVATION_LANDMARKS};
use lcx_proto::server_api::{
    DEFAULT_OBSERVATION_PAGE, MAX_AGENT_ID, MAX_BATCH_OBSERVATIONS, MAX_BODY_BYTES, MAX_SEQ,
    ObservationBatch, ObservationPage,
};
use lcx_proto::{LandmarkComplex, LandmarkId};
use lcx_server::telemetry::{MAX_HEADER_BYTES, MAX_URI_BYTES};
use lcx_server::{Config, Server, app};
use proptest::prelude::*;
use proptest::test_runner::{Config as RunnerConfig, RngAlgorithm, TestRng, TestRunner};
use serde_json::Value;
use tower::ServiceExt;

/// Inputs when `LCX_FUZZ_CASES` is not set (a few seconds in a debug build).
const DEFAULT_CASES: u32 = 256;

/// `LCX_FUZZ_CASES`, or [`DEFAULT_CASES`] when it is not set; panics on 0
/// or on a value that is not a number (no setting passes without trying).
fn cases() -> u32 {
    match std::env::var("LCX_FUZZ_CASES") {
        Err(_) => DEFAULT_CASES,
        Ok(v) => match v.trim().parse() {
            Ok(n) if n > 0 => n,
            _ => panic!("LCX_FUZZ_CASES={v:?}: give a number of inputs of 1 or more"),
        },
    }
}

/// `LCX_FUZZ_SEED`, or a fresh seed when it is not set; panics on a value
/// that is not a decimal u64.
fn seed() -> u64 {
    match std::env::var("LCX_FUZZ_SEED") {
        Err(_) => {
            use std::hash::{BuildHasher, RandomState};
            RandomState::new().hash_one("fuzz_http")
        }
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("LCX_FUZZ_SEED={v:?} is not a decimal u64")),
    }
}

// ---------------------------------------------------------------- routes

/// The real routes and the methods they answer (HEAD with GET).
const ROUTES: &[(&str, &str)] = &[
    ("/v1/observations", "POST"),
    ("/complex", "GET"),
    ("/complex/curve", "GET"),
    ("/complex/homology", "GET"),
    ("/complex/stream", "GET"),
    ("/observations", "GET"),
    ("/viewer", "GET"),
    ("/v1/lcca/plan", "POST"),
    ("/healthz", "GET"),
    ("/metrics", "GET"),
];

const METHODS: &[&str] = &[
    "GET", "POST", "PUT", "DELETE", "PATCH", "HEAD", "OPTIONS", "TRACE", "CONNECT", "FUZZ", "get",
];

// ---------------------------------------------------------------- request specs

/// `since` of a batch, resolved against the model's version when sent.
#[derive(Clone, Debug)]
enum Since {
    Omitted,
    Zero,
    Current,
    Behind(u64),
    Ahead(u64),
    Raw(u64),
}

#[derive(Clone, Debug)]
struct BatchSpec {
    agent: u64,
    batch: Option<u64>,
    since: Since,
    observations: Vec<(u64, Vec<LandmarkId>)>,
}

/// A token-level change to a batch's JSON text.
#[derive(Clone, Debug)]
enum Tweak {
    /// Replace a top-level field's value with a raw token.
    Field(usize, &'static str),
    /// Replace an observation's `seq` (false) or `landmarks` (true).
    ObsField(prop::sample::Index, bool, &'static str),
    /// Replace one landmark id.
    Landmark(prop::sample::Index, prop::sample::Index, &'static str),
    /// Leave a top-level field out.
    Drop(usize),
    /// Write a top-level field twice.
    Repeat(usize),
    /// An unknown top-level field, or one inside an observation.
    Unknown(bool),
}

/// Values of the wrong type, at or past the ends of the ranges.
const TOKENS: &[&str] = &[
    "-1",
    "-0",
    "0.5",
    "1e3",
    "1e999",
    "-1e999",
    "2147483647",
    "2147483648",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "340282366920938463463374607431768211456",
    "null",
    "true",
    "\"1\"",
    "\"\"",
    "[]",
    "{}",
    "[1,2]",
    "[[1]]",
    "{\"seq\":0,\"landmarks\":[]}",
    "NaN",
    "Infinity",
    "0x10",
    "01",
    "\"\\u0000\"",
    "\"\\ud800\"",
];

/// A byte-level change to a body.
#[derive(Clone, Debug)]
enum ByteMut {
    Delete(prop::sample::Index, usize),
    Duplicate(prop::sample::Index, usize),
    Replace(prop::sample::Index, u8),
    Insert(prop::sample::Index, &'static str),
    Truncate(prop::sample::Index),
}

#[derive(Clone, Debug)]
enum BodySpec {
    Empty,
    Batch(BatchSpec),
    Tweaked(BatchSpec, Vec<Tweak>),
    Mutated(BatchSpec, Vec<ByteMut>),
    Plan(u64, Vec<LandmarkId>, Vec<ByteMut>),
    Random(Vec<u8>),
    /// `depth` opening brackets (or braces), closed or not.
    Deep(usize, bool, bool),
    /// A batch at the limits: observations and landmarks per observation,
    /// each at or one past its cap.
    AtLimits(bool, bool),
    /// More than `MAX_BODY_BYTES`.
    Oversize(usize),
    /// A body the server answered 200 before, sent again (a resend).
    Resend(prop::sample::Index),
}

#[derive(Clone, Debug)]
enum PathSpec {
    Route(usize),
    Mangled(usize, u8),
    Garbage(String),
    Long(usize),
}

#[derive(Clone, Debug)]
enum QueryValue {
    Num(u64),
    Current,
    Ahead,
    Huge,
    Negative,
    Plus,
    Empty,
    Percent,
    Word(&'static str),
}

#[derive(Clone, Debug)]
enum QuerySpec {
    Pairs(Vec<(&'static str, QueryValue)>),
    Raw(String),
}

#[derive(Clone, Debug)]
struct ReqSpec {
    method: &'static str,
    path: PathSpec,
    query: Option<QuerySpec>,
    content_type: Option<&'static str>,
    headers: Vec<(&'static str, Vec<u8>)>,
    body: BodySpec,
}

// ---------------------------------------------------------------- strategies

fn small_ids() -> impl Strategy<Value = Vec<LandmarkId>> {
    prop_oneof![
        30 => prop::collection::vec(0u32..30, 0..6),
        1 => prop::collection::vec(
            prop_oneof![Just(MAX_LANDMARK_ID), Just(MAX_LANDMARK_ID + 1), Just(u32::MAX)],
            1..3
        ),
        1 => (0u32..3).prop_map(|d| (200..200 + MAX_OBSERVATION_LANDMARKS as u32 - 1 + d).collect()),
    ]
}

fn since() -> impl Strategy<Value = Since> {
    prop_oneof![
        3 => Just(Since::Omitted),
        2 => Just(Since::Zero),
        3 => Just(Since::Current),
        1 => (1u64..20).prop_map(Since::Behind),
        1 => (1u64..3).prop_map(Since::Ahead),
        1 => any::<u64>().prop_map(Since::Raw),
    ]
}

fn batch_spec() -> impl Strategy<Value = BatchSpec> {
    (
        prop_oneof![30 => 0u64..4, 1 => Just(MAX_AGENT_ID), 1 => Just(MAX_AGENT_ID + 1), 1 => any::<u64>()],
        prop::option::of(0u64..100),
        since(),
        prop_oneof![
            1 => Just(vec![]),
            12 => prop::collection::vec(
                (
                    // few seqs collide (a fresh pair each), some do (duplicates, conflicts)
                    prop_oneof![
                        24 => 0u64..1_000_000,
                        6 => 0u64..24,
                        1 => Just(MAX_SEQ),
                        1 => Just(MAX_SEQ + 1)
                    ],
                    small_ids(),
                ),
                1..5,
            ),
        ],
    )
        .prop_map(|(agent, batch, since, observations)| BatchSpec {
            agent,
            batch,
            since,
            observations,
        })
}

fn token() -> impl Strategy<Value = &'static str> {
    prop::sample::select(TOKENS)
}

fn tweak() -> impl Strategy<Value = Tweak> {
    prop_oneof![
        (0usize..4, token()).prop_map(|(f, t)| Tweak::Field(f, t)),
        (any::<prop::sample::Index>(), any::<bool>(), token())
            .prop_map(|(i, l, t)| Tweak::ObsField(i, l, t)),
        (
            any::<prop::sample::Index>(),
            any::<prop::sample::Index>(),
            token()
        )
            .prop_map(|(i, j, t)| Tweak::Landmark(i, j, t)),
        (0usize..4).prop_map(Tweak::Drop),
        (0usize..4).prop_map(Tweak::Repeat),
        any::<bool>().prop_map(Tweak::Unknown),
    ]
}

fn byte_mut() -> impl Strategy<Value = ByteMut> {
    let at = any::<prop::sample::Index>();
    prop_oneof![
        (at.clone(), 1usize..8).prop_map(|(a, n)| ByteMut::Delete(a, n)),
        (at.clone(), 1usize..16).prop_map(|(a, n)| ByteMut::Duplicate(a, n)),
        (at.clone(), any::<u8>()).prop_map(|(a, b)| ByteMut::Replace(a, b)),
        (
            at.clone(),
            prop_oneof![
                token(),
                prop::sample::select(&["{", "}", "[", "]", ",", ":", "\"", "\\", " "][..])
            ]
        )
            .prop_map(|(a, t)| ByteMut::Insert(a, t)),
        at.prop_map(ByteMut::Truncate),
    ]
}

fn body_spec() -> impl Strategy<Value = BodySpec> {
    prop_oneof![
        1 => Just(BodySpec::Empty),
        12 => batch_spec().prop_map(BodySpec::Batch),
        4 => (batch_spec(), prop::collection::vec(tweak(), 1..3))
            .prop_map(|(b, t)| BodySpec::Tweaked(b, t)),
        4 => (batch_spec(), prop::collection::vec(byte_mut(), 1..4))
            .prop_map(|(b, m)| BodySpec::Mutated(b, m)),
        2 => (0u64..6, prop::collection::vec(0u32..30, 0..4), prop::collection::vec(byte_mut(), 0..2))
            .prop_map(|(a, v, m)| BodySpec::Plan(a, v, m)),
        2 => prop::collection::vec(any::<u8>(), 0..256).prop_map(BodySpec::Random),
        1 => (1usize..200_000, any::<bool>(), any::<bool>()).prop_map(|(d, b, c)| BodySpec::Deep(d, b, c)),
        1 => (any::<bool>(), any::<bool>()).prop_map(|(o, l)| BodySpec::AtLimits(o, l)),
        1 => (1usize..4096).prop_map(BodySpec::Oversize),
        3 => any::<prop::sample::Index>().prop_map(BodySpec::Resend),
    ]
}

fn path_spec() -> impl Strategy<Value = PathSpec> {
    prop_oneof![
        // the batch decoder is the main target: half the requests go there
        16 => Just(PathSpec::Route(0)),
        16 => (0..ROUTES.len()).prop_map(PathSpec::Route),
        2 => (0..ROUTES.len(), 0u8..8).prop_map(|(r, k)| PathSpec::Mangled(r, k)),
        1 => "/[a-zA-Z0-9._~%/!$&'()*+,;=:@-]{0,40}".prop_map(PathSpec::Garbage),
        1 => (MAX_URI_BYTES - 40..MAX_URI_BYTES + 200).prop_map(PathSpec::Long),
    ]
}

fn query_value() -> impl Strategy<Value = QueryValue> {
    prop_oneof![
        4 => (0u64..40).prop_map(QueryValue::Num),
        3 => Just(QueryValue::Current),
        1 => Just(QueryValue::Ahead),
        1 => Just(QueryValue::Huge),
        1 => Just(QueryValue::Negative),
        1 => Just(QueryValue::Plus),
        1 => Just(QueryValue::Empty),
        1 => Just(QueryValue::Percent),
        2 => prop::sample::select(&["json", "csv", "JSON", "xml", "", "%00", "0"][..]).prop_map(QueryValue::Word),
    ]
}

fn query_spec() -> impl Strategy<Value = QuerySpec> {
    let key = prop::sample::select(
        &[
            "since", "since", "limit", "format", "after", "x", "SINCE", "",
        ][..],
    );
    prop_oneof![
        6 => prop::collection::vec((key, query_value()), 0..3).prop_map(QuerySpec::Pairs),
        1 => "[a-zA-Z0-9=&%+._~-]{0,30}".prop_map(QuerySpec::Raw),
    ]
}

const CONTENT_TYPES: &[&str] = &[
    "application/json",
    "application/json",
    "APPLICATION/JSON",
    "Application/Json; charset=utf-8",
    "application/json;charset=UTF-8",
    " application/json ",
    "application/vnd.lcx+json",
    "application/JSONX",
    "application/jsonp",
    "application/",
    "text/json",
    "text/plain",
    "multipart/form-data; boundary=x",
    "",
    ";",
    "application/json\u{7f}",
];

fn header_value() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        8 => "[ -~]{0,40}".prop_map(String::into_bytes),
        4 => (0u64..3_000_000).prop_map(|n| n.to_string().into_bytes()),
        // obs-text (0x80..=0xff) is a valid header value, control bytes are not
        3 => prop::collection::vec(prop_oneof![0x20u8..0x7f, 0x80u8..=0xff, Just(b'\t')], 0..40),
        1 => prop::collection::vec(any::<u8>(), 0..8),
        1 => (MAX_HEADER_BYTES - 64..MAX_HEADER_BYTES + 64).prop_map(|n| vec![b'a'; n]),
    ]
}

fn req_spec() -> impl Strategy<Value = ReqSpec> {
    let header_name = prop::sample::select(
        &[
            "accept",
            "content-length",
            "last-event-id",
            "x-fuzz",
            "transfer-encoding",
            "content-encoding",
            "host",
            "content-type",
            "expect",
        ][..],
    );
    (
        prop_oneof![6 => Just(None), 1 => prop::sample::select(METHODS).prop_map(Some)],
        path_spec(),
        prop::option::weighted(0.4, query_spec()),
        prop_oneof![
            12 => Just(Some("application/json")),
            4 => prop::sample::select(CONTENT_TYPES).prop_map(Some),
            1 => Just(None),
        ],
        prop::collection::vec((header_name, header_value()), 0..3),
        body_spec(),
    )
        .prop_map(|(method, path, query, content_type, headers, body)| {
            // the plan route mostly gets plan requests
            let body = match (&path, body) {
                (PathSpec::Route(6), BodySpec::Batch(b)) => {
                    let visible = b
                        .observations
                        .first()
                        .map(|o| o.1.clone())
                        .unwrap_or_default();
                    BodySpec::Plan(b.agent, visible, Vec::new())
                }
                (_, body) => body,
            };
            // mostly the route's own method, so most requests get past routing
            let method = method.unwrap_or(match &path {
                PathSpec::Route(r) | PathSpec::Mangled(r, _) => ROUTES[*r].1,
                _ => "GET",
            });
            ReqSpec {
                method,
                path,
                query,
                content_type,
                headers,
                body,
            }
        })
}

// ---------------------------------------------------------------- rendering

fn render_batch(b: &BatchSpec, version: u64, tweaks: &[Tweak]) -> String {
    let since = match b.since {
        Since::Omitted => None,
        Since::Zero => Some(0),
        Since::Current => Some(version),
        Since::Behind(k) => Some(version.saturating_sub(k)),
        Since::Ahead(k) => Some(version + k),
        Since::Raw(n) => Some(n),
    };
    let mut observations: Vec<(String, String, bool)> = b
        .observations
        .iter()
        .map(|(seq, ids)| {
            let ids: Vec<String> = ids.iter().map(u32::to_string).collect();
            (seq.to_string(), format!("[{}]", ids.join(",")), false)
        })
        .collect();
    let mut fields: Vec<(String, Option<String>)> = vec![
        ("agent".into(), Some(b.agent.to_string())),
        ("batch".into(), b.batch.map(|n| n.to_string())),
        ("since".into(), since.map(|n| n.to_string())),
        ("observations".into(), None),
    ];
    let mut repeat = Vec::new();
    let mut unknown_top = false;
    let mut dropped = Vec::new();
    let mut obs_override = None;
    for t in tweaks {
        match t {
            Tweak::Field(3, tok) => obs_override = Some(tok.to_string()),
            Tweak::Field(f, tok) => fields[*f].1 = Some(tok.to_string()),
            Tweak::ObsField(i, landmarks, tok) if !observations.is_empty() => {
                let k = i.index(observations.len());
                let o = &mut observations[k];
                if *landmarks {
                    o.1 = tok.to_string();
                } else {
                    o.0 = tok.to_string();
                }
            }
            Tweak::Landmark(i, j, tok) if !observations.is_empty() => {
                let k = i.index(observations.len());
                let ids = &b.observations[k].1;
                if !ids.is_empty() {
                    let mut parts: Vec<String> = ids.iter().map(u32::to_string).collect();
                    parts[j.index(ids.len())] = tok.to_string();
                    observations[k].1 = format!("[{}]", parts.join(","));
                }
            }
            Tweak::ObsField(..) | Tweak::Landmark(..) => {}
            Tweak::Drop(f) => dropped.push(*f),
            Tweak::Repeat(f) => repeat.push(*f),
            Tweak::Unknown(true) => unknown_top = true,
            Tweak::Unknown(false) => {
                if let Some(o) = observations.first_mut() {
                    o.2 = true;
                }
            }
        }
    }
    let obs_text = obs_override.unwrap_or_else(|| {
        let items: Vec<String> = observations
            .iter()
            .map(|(seq, lm, extra)| {
                let extra = if *extra { ",\"pose\":[0,0]" } else { "" };
                format!("{{\"seq\":{seq},\"landmarks\":{lm}{extra}}}")
            })
            .collect();
        format!("[{}]", items.join(","))
    });
    fields[3].1 = Some(obs_text);
    let mut parts = Vec::new();
    for (i, (name, value)) in fields.iter().enumerate() {
        let Some(value) = value else { continue };
        if dropped.contains(&i) {
            continue;
        }
        parts.push(format!("\"{name}\":{value}"));
        if repeat.contains(&i) {
            parts.push(format!("\"{name}\":{value}"));
        }
    }
    if unknown_top {
        parts.push("\"robot\":\"r2\"".into());
    }
    format!("{{{}}}", parts.join(","))
}

fn mutate(mut bytes: Vec<u8>, muts: &[ByteMut]) -> Vec<u8> {
    for m in muts {
        let n = bytes.len();
        let at = |i: &prop::sample::Index| if n == 0 { 0 } else { i.index(n) };
        match m {
            ByteMut::Delete(i, k) => {
                let a = at(i);
                bytes.drain(a..(a + k).min(n));
            }
            ByteMut::Duplicate(i, k) => {
                let a = at(i);
                let piece = bytes[a..(a + k).min(n)].to_vec();
                bytes.splice(a..a, piece);
            }
            ByteMut::Replace(i, b) if n > 0 => bytes[at(i)] = *b,
            ByteMut::Replace(..) => {}
            ByteMut::Insert(i, t) => {
                let a = at(i);
                bytes.splice(a..a, t.bytes());
            }
            ByteMut::Truncate(i) => bytes.truncate(at(i)),
        }
    }
    bytes
}

fn render_body(b: &BodySpec, version: u64, accepted: &[Vec<u8>]) -> Vec<u8> {
    match b {
        BodySpec::Resend(i) if !accepted.is_empty() => accepted[i.index(accepted.len())].clone(),
        BodySpec::Resend(_) => Vec::new(),
        BodySpec::Empty => Vec::new(),
        BodySpec::Batch(s) => render_batch(s, version, &[]).into_bytes(),
        BodySpec::Tweaked(s, t) => render_batch(s, version, t).into_bytes(),
        BodySpec::Mutated(s, m) => mutate(render_batch(s, version, &[]).into_bytes(), m),
        BodySpec::Plan(agent, visible, m) => mutate(
            serde_json::json!({"agent": agent, "visible": visible})
                .to_string()
                .into_bytes(),
            m,
        ),
        BodySpec::Random(bytes) => bytes.clone(),
        BodySpec::Deep(depth, braces, closed) => {
            let (open, close) = if *braces {
                ("{\"a\":", "}")
            } else {
                ("[", "]")
            };
            let mut s = open.repeat(*depth);
            if *closed {
                s.push('1');
                s.push_str(&close.repeat(*depth));
            }
            s.into_bytes()
        }
        BodySpec::AtLimits(over_obs, over_ids) => {
            let n = MAX_BATCH_OBSERVATIONS + usize::from(*over_obs);
            let k = MAX_OBSERVATION_LANDMARKS as u32 + u32::from(*over_ids);
            let obs: Vec<Value> = (0..n)
                .map(|i| serde_json::json!({"seq": 1000 + i, "landmarks": (500..500 + k).collect::<Vec<_>>()}))
                .collect();
            serde_json::json!({"agent": 9, "observations": obs})
                .to_string()
                .into_bytes()
        }
        BodySpec::Oversize(extra) => {
            let mut s = String::from("{\"agent\":1,\"observations\":[{\"seq\":0,\"landmarks\":[");
            while s.len() <= MAX_BODY_BYTES + extra {
                s.push_str("1,");
            }
            s.push_str("1]}]}");
            s.into_bytes()
        }
    }
}

fn render_query(q: &QuerySpec, version: u64) -> String {
    match q {
        QuerySpec::Raw(s) => s.clone(),
        QuerySpec::Pairs(pairs) => {
            let parts: Vec<String> = pairs
                .iter()
                .map(|(k, v)| {
                    let v = match v {
                        QueryValue::Num(n) => n.to_string(),
                        QueryValue::Current => version.to_string(),
                        QueryValue::Ahead => (version + 1).to_string(),
                        QueryValue::Huge => "99999999999999999999999".into(),
                        QueryValue::Negative => "-1".into(),
                        QueryValue::Plus => "+1".into(),
                        QueryValue::Empty => String::new(),
                        QueryValue::Percent => "%31".into(),
                        QueryValue::Word(w) => (*w).into(),
                    };
                    format!("{k}={v}")
                })
                .collect();
            parts.join("&")
        }
    }
}

fn render_path(p: &PathSpec) -> String {
    match p {
        PathSpec::Route(r) => ROUTES[*r].0.into(),
        PathSpec::Mangled(r, kind) => {
            let p = ROUTES[*r].0;
            match kind {
                0 => format!("{p}/"),
                1 => p.to_uppercase(),
                2 => format!("/{p}"),
                3 => p.replacen('/', "/./", 1),
                4 => format!("/%{:02X}{}", p.as_bytes()[1], &p[2..]),
                5 => format!("{p}/extra"),
                6 => format!("{p}%00"),
                _ => format!("{p}%E2%80%AE"),
            }
        }
        PathSpec::Garbage(s) => s.clone(),
        PathSpec::Long(n) => format!("/{}", "a".repeat(*n)),
    }
}

// ---------------------------------------------------------------- the model

/// What the server should hold: the batches it answered 200, replayed.
struct Model {
    complex: LandmarkComplex,
    stored: HashMap<(u64, u64), Vec<LandmarkId>>,
}

/// What the documented rules say a batch does.
enum Verdict {
    Status(u16),
    /// Accepted: the rows (sorted, de-duplicated ids) and whether each is new.
    Accept {
        since: u64,
        rows: Vec<(u64, u64, Vec<LandmarkId>)>,
        fresh: Vec<bool>,
    },
}

impl Model {
    /// The verdict on a JSON body for `POST /v1/observations`, after the
    /// body and content-type checks.
    fn judge_batch(&self, body: &[u8]) -> Verdict {
        let batch: ObservationBatch = match serde_json::from_slice(body) {
            Ok(b) => b,
            Err(e) if e.classify() == serde_json::error::Category::Data => {
                return Verdict::Status(422);
            }
            Err(_) => return Verdict::Status(400),
        };
        if batch.observations.is_empty()
            || batch.observations.len() > MAX_BATCH_OBSERVATIONS
            || batch.agent > MAX_AGENT_ID
        {
            return Verdict::Status(422);
        }
        let mut rows = Vec::new();
        // each seq's landmarks where the batch first names it
        let mut in_batch: HashMap<u64, Vec<LandmarkId>> = HashMap::new();
        for o in &batch.observations {
            if o.seq > MAX_SEQ || o.landmarks.iter().any(|&id| id > MAX_LANDMARK_ID) {
                return Verdict::Status(422);
            }
            let mut ids = o.landmarks.clone();
            ids.sort_unstable();
            ids.dedup();
            if ids.len() > MAX_OBSERVATION_LANDMARKS {
                return Verdict::Status(422);
            }
            // one seq twice with other landmarks: a malformed batch
            if in_batch.get(&o.seq).is_some_and(|first| *first != ids) {
                return Verdict::Status(422);
            }
            in_batch.entry(o.seq).or_insert_with(|| ids.clone());
            rows.push((batch.agent, o.seq, ids));
        }
        if batch.since > self.complex.version() {
            return Verdict::Status(409);
        }
        let mut seen: HashMap<(u64, u64), &Vec<LandmarkId>> = HashMap::new();
        let mut fresh = Vec::new();
        for (agent, seq, ids) in &rows {
            let key = (*agent, *seq);
            match self.stored.get(&key).or(seen.get(&key).copied()) {
                Some(have) if have != ids => return Verdict::Status(409),
                Some(_) => fresh.push(false),
                None => {
                    seen.insert(key, ids);
                    fresh.push(true);
                }
            }
        }
        Verdict::Accept {
            since: batch.since,
            rows,
            fresh,
        }
    }

    fn apply(&mut self, rows: &[(u64, u64, Vec<LandmarkId>)], fresh: &[bool]) -> [u64; 3] {
        let mut added = [0; 3];
        for ((agent, seq, ids), new) in rows.iter().zip(fresh) {
            if *new {
                self.stored.insert((*agent, *seq), ids.clone());
                let a = self.complex.insert_observation(ids).unwrap();
                for (sum, n) in added.iter_mut().zip(a.new) {
                    *sum += n;
                }
            }
        }
        added
    }
}

fn is_json_content_type(ct: Option<&HeaderValue>) -> bool {
    ct.and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|m| {
            let m = m.trim().to_ascii_lowercase();
            m == "application/json" || (m.starts_with("application/") && m.ends_with("+json"))
        })
}

// ---------------------------------------------------------------- the harness

struct Harness {
    rt: tokio::runtime::Runtime,
    dir: tempfile::TempDir,
    server: Option<Server>,
    model: Model,
    /// Answers by route (`-` for no route) and status.
    statuses: BTreeMap<(&'static str, u16), u64>,
    requests: u64,
    inputs: u64,
    unbuildable: u64,
    /// Bodies answered 200 (the last [`KEEP_ACCEPTED`]), for resends.
    accepted: Vec<Vec<u8>>,
}

const KEEP_ACCEPTED: usize = 64;

/// A built request and what the oracle needs to know about it.
struct Built {
    req: Request<Body>,
    method: Method,
    path: String,
    route: Option<(&'static str, &'static str)>,
    body: Vec<u8>,
    query: Option<String>,
}

impl Harness {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let server = open(&dir);
        Self {
            rt: tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .unwrap(),
            dir,
            server: Some(server),
            model: Model {
                complex: LandmarkComplex::new(),
                stored: HashMap::new(),
            },
            statuses: BTreeMap::new(),
            requests: 0,
            inputs: 0,
            unbuildable: 0,
            accepted: Vec::new(),
        }
    }

    fn build(&self, spec: &ReqSpec) -> Option<Built> {
        let version = self.model.complex.version();
        let path = render_path(&spec.path);
        let query = spec.query.as_ref().map(|q| render_query(q, version));
        let target = match &query {
            Some(q) => format!("{path}?{q}"),
            None => path.clone(),
        };
        let uri: Uri = target.parse().ok()?;
        let method = Method::from_bytes(spec.method.as_bytes()).ok()?;
        let body = render_body(&spec.body, version, &self.accepted);
        let mut req = Request::builder().method(method.clone()).uri(uri);
        if let Some(ct) = spec.content_type {
            req = req.header(header::CONTENT_TYPE, HeaderValue::from_str(ct).ok()?);
        }
        for (name, value) in &spec.headers {
            let value = HeaderValue::from_bytes(value).ok()?;
            req = req.header(HeaderName::from_static(name), value);
        }
        let req = req.body(Body::from(body.clone())).ok()?;
        let route = ROUTES.iter().find(|(p, _)| *p == path).copied();
        Some(Built {
            req,
            method,
            path,
            route,
            body,
            query,
        })
    }

    fn server(&self) -> &Server {
        self.server.as_ref().unwrap()
    }

    /// Sends one request and checks its answer.
    fn send(&mut self, spec: &ReqSpec) -> Result<(), TestCaseError> {
        let Some(built) = self.build(spec) else {
            self.unbuildable += 1;
            return Ok(());
        };
        self.requests += 1;
        let headers = built.req.headers().clone();
        let head_bytes: usize = headers
            .iter()
            .map(|(k, v)| k.as_str().len() + v.len())
            .sum();
        let target_len = built
            .req
            .uri()
            .path_and_query()
            .map_or(0, |p| p.as_str().len());
        let method = built.method.clone();
        let router = app(self.server().state());
        let is_stream = built.path == "/complex/stream";
        let (status, content_type, bytes) = self.rt.block_on(async {
            let resp = router
                .oneshot(built.req)
                .await
                .expect("the router is infallible");
            let status = resp.status().as_u16();
            let ct = resp.headers().get(header::CONTENT_TYPE).cloned();
            let body = resp.into_body();
            let bytes = if is_stream && status == 200 {
                first_event(body).await
            } else {
                tokio::time::timeout(Duration::from_secs(30), body.collect())
                    .await
                    .expect("an answer's body arrives")
                    .map(|c| c.to_bytes().to_vec())
                    .unwrap_or_default()
            };
            (status, ct, bytes)
        });
        let route_name = built.route.map_or("-", |r| r.0);
        *self.statuses.entry((route_name, status)).or_default() += 1;
        let what = || {
            format!(
                "{} {}{} -> {status}: {}",
                method,
                built.path,
                built
                    .query
                    .as_deref()
                    .map(|q| format!("?{q}"))
                    .unwrap_or_default(),
                String::from_utf8_lossy(&bytes[..bytes.len().min(300)])
            )
        };
        let body: Option<Value> = serde_json::from_slice(&bytes).ok();
        // no 5xx but the documented 503s
        prop_assert!(status < 500 || status == 503, "{}", what());
        if status >= 400 && method != Method::HEAD {
            let ok = body
                .as_ref()
                .and_then(|b| b.get("error"))
                .and_then(Value::as_str)
                .is_some_and(|e| !e.is_empty());
            prop_assert!(ok, "no JSON error body: {}", what());
            prop_assert!(
                content_type
                    .as_ref()
                    .is_some_and(|c| c == "application/json"),
                "error without a JSON content type: {}",
                what()
            );
        }
        // the head limits come first
        if target_len > MAX_URI_BYTES {
            prop_assert_eq!(status, 414, "{}", what());
            return self.check_unchanged();
        }
        if head_bytes > MAX_HEADER_BYTES {
            prop_assert_eq!(status, 431, "{}", what());
            return self.check_unchanged();
        }
        let Some((_, route_method)) = built.route else {
            prop_assert_eq!(status, 404, "{}", what());
            return self.check_unchanged();
        };
        let allowed =
            method.as_str() == route_method || (route_method == "GET" && method == Method::HEAD);
        if !allowed {
            prop_assert_eq!(status, 405, "{}", what());
            return self.check_unchanged();
        }
        let ctx = Answer {
            status,
            body: body.as_ref(),
            raw: &bytes,
            head: method == Method::HEAD,
            what: &what,
        };
        match built.path.as_str() {
            "/v1/observations" => self.check_post(&headers, &built.body, ctx)?,
            "/v1/lcca/plan" => check_plan(&headers, &built.body, ctx)?,
            _ => self.check_get(&built.path, built.query.as_deref(), &headers, ctx)?,
        }
        self.check_unchanged()
    }

    /// The server holds what the model holds.
    fn check_unchanged(&self) -> Result<(), TestCaseError> {
        let global = self.server().state();
        let global = global.global();
        prop_assert_eq!(global.complex.version(), self.model.complex.version());
        prop_assert_eq!(
            global.complex.observations(),
            self.model.complex.observations()
        );
        Ok(())
    }

    fn check_post(
        &mut self,
        headers: &axum::http::HeaderMap,
        body: &[u8],
        a: Answer<'_>,
    ) -> Result<(), TestCaseError> {
        let announced = headers
            .get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse::<usize>().ok());
        let verdict = if body.len() > MAX_BODY_BYTES {
            Verdict::Status(413)
        } else if !is_json_content_type(headers.get(header::CONTENT_TYPE)) {
            Verdict::Status(415)
        } else {
            self.model.judge_batch(body)
        };
        // A `content-length` that lies about the body is not a documented
        // case: the answer may follow either.
        let lying = announced.is_some_and(|n| n != body.len());
        if lying && a.status == 413 && announced.is_some_and(|n| n > MAX_BODY_BYTES) {
            return Ok(());
        }
        match verdict {
            Verdict::Status(want) => {
                prop_assert_eq!(a.status, want, "{}", (a.what)());
                if want == 409 && !a.head {
                    let code = a.body.and_then(|b| b.get("code")).and_then(Value::as_str);
                    prop_assert!(
                        matches!(code, Some("ahead_of_server" | "seq_conflict")),
                        "409 without a code: {}",
                        (a.what)()
                    );
                }
            }
            Verdict::Accept { since, rows, fresh } => {
                prop_assert_eq!(a.status, 200, "{}", (a.what)());
                let added = self.model.apply(&rows, &fresh);
                if self.accepted.len() == KEEP_ACCEPTED {
                    self.accepted.remove(0);
                }
                self.accepted.push(body.to_vec());
                let ack = a.body.ok_or_else(|| TestCaseError::fail((a.what)()))?;
                let accepted = fresh.iter().filter(|&&f| f).count() as u64;
                prop_assert_eq!(&ack["accepted"], &Value::from(accepted), "{}", (a.what)());
                prop_assert_eq!(
                    &ack["duplicates"],
                    &Value::from(rows.len() as u64 - accepted),
                    "{}",
                    (a.what)()
                );
                let want_added = serde_json::json!({"0": added[0], "1": added[1], "2": added[2]});
                prop_assert_eq!(&ack["added"], &want_added, "{}", (a.what)());
                prop_assert_eq!(
                    &ack["version"],
                    &Value::from(self.model.complex.version()),
                    "{}",
                    (a.what)()
                );
                self.check_update(&ack["update"], ack.get("more"), since, &a)?;
            }
        }
        Ok(())
    }

    /// A delta in an answer: starts at `since`, holds the model's log from
    /// there, and says `more` exactly when it stops short.
    fn check_update(
        &self,
        update: &Value,
        more: Option<&Value>,
        since: u64,
        a: &Answer<'_>,
    ) -> Result<(), TestCaseError> {
        let version = self.model.complex.version();
        let from = update["from"].as_u64();
        let to = update["to"].as_u64().unwrap_or(u64::MAX);
        prop_assert_eq!(from, Some(since), "{}", (a.what)());
        prop_assert!(since <= to && to <= version, "{}", (a.what)());
        let want: Vec<Value> = self.model.complex.simplices()[since as usize..to as usize]
            .iter()
            .map(|s| Value::from(s.ids()))
            .collect();
        prop_assert_eq!(&update["simplices"], &Value::from(want), "{}", (a.what)());
        let more = more.and_then(Value::as_bool).unwrap_or(false);
        prop_assert_eq!(more, to < version, "`more` wrong: {}", (a.what)());
        Ok(())
    }

    fn check_get(
        &self,
        path: &str,
        query: Option<&str>,
        headers: &axum::http::HeaderMap,
        a: Answer<'_>,
    ) -> Result<(), TestCaseError> {
        let version = self.model.complex.version();
        let allowed: &[u16] = match path {
            "/complex" => &[200, 400, 409, 422],
            "/complex/curve" => &[200, 400, 422],
            // 503: more than MAX_STREAMS open at once (documented)
            "/complex/stream" => &[200, 400, 409, 503],
            "/observations" => &[200, 400],
            _ => &[200],
        };
        prop_assert!(allowed.contains(&a.status), "{}", (a.what)());
        if a.status != 200 || a.head {
            return Ok(());
        }
        let q = simple_query(query);
        match path {
            "/complex" => {
                let b = a.body.ok_or_else(|| TestCaseError::fail((a.what)()))?;
                prop_assert_eq!(&b["version"], &Value::from(version));
                prop_assert_eq!(
                    &b["observations"],
                    &Value::from(self.model.complex.observations())
                );
                match b.get("update") {
                    Some(update) => {
                        let since = update["from"].as_u64().unwrap_or(u64::MAX);
                        if let Some(q) = &q {
                            let want = q.get("since").copied().flatten();
                            prop_assert_eq!(Some(since), want, "{}", (a.what)());
                        }
                        self.check_update(update, b.get("more"), since, &a)?;
                    }
                    None => {
                        for dim in 0..3 {
                            let want: Vec<Value> = self
                                .model
                                .complex
                                .simplices_of_dim(dim)
                                .iter()
                                .map(|s| Value::from(s.ids()))
                                .collect();
                            let key = dim.to_string();
                            prop_assert_eq!(
                                &b["simplices"][&key],
                                &Value::from(want),
                                "dim {}",
                                dim
                            );
                        }
                    }
                }
            }
            "/complex/curve" => {
                let n = self.model.complex.observations();
                if let Some(b) = a.body {
                    prop_assert_eq!(&b["observations"], &Value::from(n));
                    let want: Vec<Value> = self
                        .model
                        .complex
                        .curve()
                        .iter()
                        .map(|c| Value::from(c.to_vec()))
                        .collect();
                    prop_assert_eq!(&b["counts"], &Value::from(want));
                } else {
                    let text = String::from_utf8_lossy(a.raw);
                    prop_assert!(text.starts_with("observation,"), "{}", (a.what)());
                    prop_assert_eq!(text.lines().count() as u64, n + 1);
                }
            }
            "/complex/homology" => {
                let b = a.body.ok_or_else(|| TestCaseError::fail((a.what)()))?;
                let betti = self.model.complex.betti().unwrap();
                prop_assert_eq!(&b["version"], &Value::from(version));
                prop_assert_eq!(&b["b0"], &Value::from(betti.b0));
                prop_assert_eq!(&b["b1"], &Value::from(betti.b1));
                prop_assert_eq!(&b["b2"], &Value::from(betti.b2));
            }
            "/observations" => {
                let b = a.body.ok_or_else(|| TestCaseError::fail((a.what)()))?;
                self.check_observation_page(b, q.as_ref(), &a)?;
            }
            "/healthz" => {
                let b = a.body.ok_or_else(|| TestCaseError::fail((a.what)()))?;
                prop_assert_eq!(&b["status"], "ok");
                prop_assert_eq!(&b["version"], &Value::from(version));
            }
            "/complex/stream" => {
                let text = String::from_utf8_lossy(a.raw);
                prop_assert!(text.starts_with("event: delta\n"), "{}", (a.what)());
                let data = text
                    .lines()
                    .find_map(|l| l.strip_prefix("data: "))
                    .ok_or_else(|| TestCaseError::fail((a.what)()))?;
                let event: Value = serde_json::from_str(data)
                    .map_err(|e| TestCaseError::fail(format!("{e}: {}", (a.what)())))?;
                // Last-Event-ID wins over ?since=
                let resume = headers
                    .get("last-event-id")
                    .and_then(|v| v.to_str().ok())
                    .and_then(|v| v.trim().parse::<u64>().ok());
                let from = event["update"]["from"].as_u64().unwrap_or(u64::MAX);
                if let Some(since) = resume.or(q.and_then(|q| q.get("since").copied().flatten())) {
                    prop_assert_eq!(from, since, "{}", (a.what)());
                }
                let to = event["update"]["to"].as_u64().unwrap_or(u64::MAX);
                prop_assert!(from <= to && to <= version, "{}", (a.what)());
                let want: Vec<Value> = self.model.complex.simplices()[from as usize..to as usize]
                    .iter()
                    .map(|s| Value::from(s.ids()))
                    .collect();
                prop_assert_eq!(&event["update"]["simplices"], &Value::from(want));
            }
            _ => {}
        }
        Ok(())
    }
}

impl Harness {
    /// A 200 of `GET /observations`: every observation is one the model
    /// stored, and from the start a page holds as many as its limit allows.
    fn check_observation_page(
        &self,
        b: &Value,
        q: Option<&HashMap<&str, Option<u64>>>,
        a: &Answer<'_>,
    ) -> Result<(), TestCaseError> {
        let page: ObservationPage = serde_json::from_value(b.clone())
            .map_err(|e| TestCaseError::fail(format!("{e}: {}", (a.what)())))?;
        for o in &page.observations {
            prop_assert_eq!(
                self.model.stored.get(&(o.agent, o.seq)),
                Some(&o.landmarks),
                "{}",
                (a.what)()
            );
        }
        let Some(q) = q else { return Ok(()) };
        if q.get("after").copied().flatten().unwrap_or(0) == 0 {
            let limit = q
                .get("limit")
                .copied()
                .flatten()
                .unwrap_or(DEFAULT_OBSERVATION_PAGE as u64);
            let n = self.model.stored.len() as u64;
            prop_assert_eq!(
                page.observations.len() as u64,
                n.min(limit),
                "{}",
                (a.what)()
            );
            prop_assert_eq!(page.more, n > limit, "{}", (a.what)());
        }
        Ok(())
    }
}

/// What one answer carried.
struct Answer<'a> {
    status: u16,
    body: Option<&'a Value>,
    raw: &'a [u8],
    head: bool,
    what: &'a dyn Fn() -> String,
}

/// `since` from a query string of plain `key=digits` pairs, or `None` when
/// the query is anything else (then only the status set is checked).
fn simple_query(query: Option<&str>) -> Option<HashMap<&str, Option<u64>>> {
    let mut out = HashMap::new();
    for pair in query.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
        let (k, v) = pair.split_once('=')?;
        if !v.bytes().all(|b| b.is_ascii_digit()) || v.is_empty() {
            return None;
        }
        if out.insert(k, v.parse().ok()).is_some() {
            return None;
        }
    }
    if !out.contains_key("since") {
        out.insert("since", None);
    }
    Some(out)
}

fn check_plan(
    headers: &axum::http::HeaderMap,
    body: &[u8],
    a: Answer<'_>,
) -> Result<(), TestCaseError> {
    let allowed: &[u16] = if body.len() > MAX_BODY_BYTES {
        &[413]
    } else if !is_json_content_type(headers.get(header::CONTENT_TYPE)) {
        &[415, 413]
    } else {
        &[200, 400, 413, 422]
    };
    prop_assert!(allowed.contains(&a.status), "{}", (a.what)());
    if a.status == 200 {
        let b = a.body.ok_or_else(|| TestCaseError::fail((a.what)()))?;
        let route = b["route"].as_array().cloned().unwrap_or_default();
        match b["goal"].as_u64() {
            Some(goal) => prop_assert_eq!(route.last().and_then(Value::as_u64), Some(goal)),
            None => prop_assert!(route.is_empty(), "a route without a goal: {}", (a.what)()),
        }
        prop_assert!(b["cell_size"].is_u64());
    }
    Ok(())
}

/// The first event of a live stream (or what came within 5 s).
async fn first_event(mut body: Body) -> Vec<u8> {
    let mut out = Vec::new();
    let read = async {
        while let Some(Ok(frame)) = body.frame().await {
            if let Some(data) = frame.data_ref() {
                out.extend_from_slice(data);
                if out.windows(2).any(|w| w == b"\n\n") {
                    break;
                }
            }
        }
    };
    let _ = tokio::time::timeout(Duration::from_secs(5), read).await;
    out
}

fn open(dir: &tempfile::TempDir) -> Server {
    Server::open(&Config {
        db_path: dir.path().join("lcx.db"),
        ..Config::default()
    })
    .unwrap()
}

/// After the run: the served complex, its whole log, and the one rebuilt
/// from the database equal the model; `/healthz` answers on both.
fn check_final(h: &mut Harness) -> Result<(), String> {
    let get = |server: &Server, uri: &str| {
        let router = app(server.state());
        h.rt.block_on(async move {
            let resp = router
                .oneshot(Request::get(uri).body(Body::empty()).unwrap())
                .await
                .unwrap();
            let status = resp.status().as_u16();
            let bytes = resp.into_body().collect().await.unwrap().to_bytes();
            (
                status,
                serde_json::from_slice::<Value>(&bytes).unwrap_or(Value::Null),
            )
        })
    };
    let model = &h.model.complex;
    let server = h.server.take().unwrap();
    let (status, health) = get(&server, "/healthz");
    if status != 200 || health["version"] != model.version() {
        return Err(format!("/healthz after the run: {status} {health}"));
    }
    let (_, whole) = get(&server, "/complex");
    for dim in 0..3 {
        let want: Vec<Value> = model
            .simplices_of_dim(dim)
            .iter()
            .map(|s| Value::from(s.ids()))
            .collect();
        if whole["simplices"][dim.to_string()] != Value::from(want) {
            return Err(format!(
                "GET /complex dimension {dim} differs from the model"
            ));
        }
    }
    // the whole change log, page by page, in the model's order
    let mut log = Vec::new();
    loop {
        let (_, page) = get(&server, &format!("/complex?since={}", log.len()));
        let simplices = page["update"]["simplices"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        log.extend(simplices);
        if !page["more"].as_bool().unwrap_or(false) {
            break;
        }
    }
    let want: Vec<Value> = model
        .simplices()
        .iter()
        .map(|s| Value::from(s.ids()))
        .collect();
    if log != want {
        return Err("the served change log differs from the model's".into());
    }
    h.rt.block_on(async { tokio::time::timeout(Duration::from_secs(30), server.close()).await })
        .map_err(|_| "the server did not close within 30 s".to_string())?
        .map_err(|e| format!("close: {e}"))?;
    let reopened = open(&h.dir);
    {
        let state = reopened.state();
        let global = state.global();
        if global.complex != *model || global.complex.simplices() != model.simplices() {
            return Err("the complex rebuilt from the database differs from the model".into());
        }
        if global.complex.observations() != model.observations() {
            return Err("observations rebuilt from the database differ".into());
        }
    }
    let (status, _) = get(&reopened, "/healthz");
    if status != 200 {
        return Err(format!("/healthz after the reopen: {status}"));
    }
    h.rt.block_on(reopened.close()).map_err(|e| e.to_string())
}

#[test]
fn the_http_api_survives_fuzzed_requests_and_stores_only_what_it_acknowledged() {
    let started = std::time::Instant::now();
    let seed = seed();
    println!("fuzz_http: {} inputs, LCX_FUZZ_SEED={seed}", cases());
    let mut bytes = [0u8; 32];
    bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let mut runner = TestRunner::new_with_rng(
        RunnerConfig {
            cases: cases(),
            failure_persistence: None,
            ..RunnerConfig::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &bytes),
    );
    let harness = RefCell::new(Harness::new());
    let result = runner.run(&prop::collection::vec(req_spec(), 1..7), |reqs| {
        let mut h = harness.borrow_mut();
        h.inputs += 1;
        for r in &reqs {
            h.send(r)?;
        }
        Ok(())
    });
    let mut h = harness.into_inner();
    println!(
        "fuzz_http: tried {} inputs, {} requests ({} specs not buildable as a request); {} observations stored, version {}; {:.1} s",
        h.inputs,
        h.requests,
        h.unbuildable,
        h.model.complex.observations(),
        h.model.complex.version(),
        started.elapsed().as_secs_f64()
    );
    let mut by_route: BTreeMap<&str, Vec<String>> = BTreeMap::new();
    for ((route, status), n) in &h.statuses {
        by_route
            .entry(route)
            .or_default()
            .push(format!("{status}: {n}"));
    }
    for (route, counts) in by_route {
        println!("fuzz_http:   {route:<18} {}", counts.join(", "));
    }
    if let Err(e) = result {
        panic!("fuzz_http (replay with LCX_FUZZ_SEED={seed}): {e}");
    }
    check_final(&mut h).unwrap();
}
