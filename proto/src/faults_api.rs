//! What the fault proxy (`lcx-faults`) and its clients exchange:
//! [`FaultConfig`], which faults and how often, in the spec string form
//! `drop-req=0.3,drop-resp=0.3,delay=20ms,jitter=5ms,reset=0.05,dup=0.1`
//! (its command line and `PUT /faults`), and [`FaultsStatus`], what
//! `GET /faults` answers.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

/// The keys of the spec string, in the order [`FaultConfig`]'s `Display`
/// writes them.
pub const KEYS: [&str; 6] = ["drop-req", "drop-resp", "delay", "jitter", "reset", "dup"];

/// The longest `delay` or `jitter` accepted (one hour): enough for any
/// timeout a soak test provokes, short of parking requests forever.
pub const MAX_DELAY: Duration = Duration::from_secs(3600);

/// What the proxy does to each request; every probability is in `[0, 1]`
/// and is drawn independently for each request.
///
/// Parsed from and written as the spec string form (`FromStr`/`Display`):
/// comma-separated `key=value` items, keys in [`KEYS`], each at most once,
/// a missing key meaning "never" (or no delay); `none` or the empty string
/// is no faults at all. `Display` writes only the keys that are not zero,
/// in the order of [`KEYS`], and `none` when none is, so it parses back to
/// an equal value.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FaultConfig {
    /// `drop-req`: not forwarded; the client's connection is closed without
    /// an answer (the server never sees the request).
    pub drop_req: f64,
    /// `drop-resp`: forwarded, and the server's answer thrown away; the
    /// client's connection is closed without an answer.
    pub drop_resp: f64,
    /// `delay`: waited before forwarding each request.
    pub delay: Duration,
    /// `jitter`: up to this much more, uniformly, on top of `delay`.
    pub jitter: Duration,
    /// `reset`: not forwarded; the client's connection is aborted with a TCP
    /// RST (SO_LINGER 0, then close).
    pub reset: f64,
    /// `dup`: forwarded twice, one after the other; the client gets the
    /// second answer.
    pub duplicate: f64,
}

/// Why a spec string or a [`FaultConfig`] is not a valid fault setting.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum FaultConfigError {
    #[error("empty item in fault list `{list}` (items are separated by single commas)")]
    EmptyItem { list: String },
    #[error("fault `{item}` has no value (write key=value)")]
    MissingValue { item: String },
    #[error("unknown fault `{key}` (known: {})", KEYS.join(", "))]
    UnknownKey { key: String },
    #[error("fault `{key}` is given twice")]
    DuplicateKey { key: String },
    #[error("fault `{key}`: `{value}` is not a probability between 0 and 1")]
    Probability { key: String, value: String },
    #[error(
        "fault `{key}`: `{value}` is not a duration (a number and a unit: ns, us, ms, s; at most 1 hour)"
    )]
    Duration { key: String, value: String },
}

/// What `GET /faults` and `PUT /faults` answer.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FaultsStatus {
    /// The setting in force, in the spec string form (`none` for none).
    pub config: String,
    /// The seed the proxy's random source started from.
    pub seed: u64,
    pub counters: Counters,
}

/// What the proxy did so far, as the proxy counts them.
///
/// Every client request that reached the proxy is in `requests`, and ends
/// in exactly one of `too_large`, `resets`, `dropped_requests` or
/// `forwarded`; each forwarded one ends in one of `upstream_errors`,
/// `dropped_responses` or `answered`. The upstream received
/// `forwarded + duplicates` requests (less those it could not be reached
/// for).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Counters {
    /// Client requests read by the proxy (headers and body).
    pub requests: u64,
    /// Answered 413 by the proxy itself (body over the limit); not forwarded.
    pub too_large: u64,
    /// Connections aborted with a reset instead of forwarding.
    pub resets: u64,
    /// Requests not forwarded; their connection closed without an answer.
    pub dropped_requests: u64,
    /// Requests sent on to the upstream (once each; see `duplicates`).
    pub forwarded: u64,
    /// Forwarded requests that were sent a second time.
    pub duplicates: u64,
    /// Forwarded requests that waited a delay (`delay` or `jitter` not zero).
    pub delayed: u64,
    /// Answers thrown away; their connection closed without an answer.
    pub dropped_responses: u64,
    /// Forwarded requests the upstream gave no answer to (answered 502).
    pub upstream_errors: u64,
    /// Upstream answers returned to the client.
    pub answered: u64,
}

impl FaultConfig {
    /// No faults: every request forwarded at once, every answer returned.
    pub const NONE: FaultConfig = FaultConfig {
        drop_req: 0.0,
        drop_resp: 0.0,
        delay: Duration::ZERO,
        jitter: Duration::ZERO,
        reset: 0.0,
        duplicate: 0.0,
    };

    /// Whether this injects no fault at all.
    pub fn is_none(&self) -> bool {
        *self == Self::NONE
    }

    /// Checks what parsing guarantees, for a value built field by field:
    /// probabilities in `[0, 1]`, durations at most [`MAX_DELAY`].
    pub fn validate(&self) -> Result<(), FaultConfigError> {
        for (key, p) in [
            ("drop-req", self.drop_req),
            ("drop-resp", self.drop_resp),
            ("reset", self.reset),
            ("dup", self.duplicate),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(FaultConfigError::Probability {
                    key: key.to_owned(),
                    value: p.to_string(),
                });
            }
        }
        for (key, d) in [("delay", self.delay), ("jitter", self.jitter)] {
            if d > MAX_DELAY {
                return Err(FaultConfigError::Duration {
                    key: key.to_owned(),
                    value: format_duration(d),
                });
            }
        }
        Ok(())
    }
}

impl FromStr for FaultConfig {
    type Err = FaultConfigError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let list = s.trim();
        let mut config = FaultConfig::NONE;
        if list.is_empty() || list == "none" {
            return Ok(config);
        }
        let mut seen = [false; KEYS.len()];
        for item in list.split(',') {
            let item = item.trim();
            if item.is_empty() {
                return Err(FaultConfigError::EmptyItem {
                    list: list.to_owned(),
                });
            }
            let Some((key, value)) = item.split_once('=') else {
                return Err(FaultConfigError::MissingValue {
                    item: item.to_owned(),
                });
            };
            let (key, value) = (key.trim(), value.trim());
            let Some(index) = KEYS.iter().position(|k| *k == key) else {
                return Err(FaultConfigError::UnknownKey {
                    key: key.to_owned(),
                });
            };
            if std::mem::replace(&mut seen[index], true) {
                return Err(FaultConfigError::DuplicateKey {
                    key: key.to_owned(),
                });
            }
            match key {
                "drop-req" => config.drop_req = probability(key, value)?,
                "drop-resp" => config.drop_resp = probability(key, value)?,
                "delay" => config.delay = duration(key, value)?,
                "jitter" => config.jitter = duration(key, value)?,
                "reset" => config.reset = probability(key, value)?,
                _ => config.duplicate = probability(key, value)?,
            }
        }
        Ok(config)
    }
}

impl fmt::Display for FaultConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let p = |p: f64| (p != 0.0).then(|| p.to_string());
        let d = |d: Duration| (!d.is_zero()).then(|| format_duration(d));
        let values = [
            p(self.drop_req),
            p(self.drop_resp),
            d(self.delay),
            d(self.jitter),
            p(self.reset),
            p(self.duplicate),
        ];
        let items: Vec<String> = KEYS
            .iter()
            .zip(values)
            .filter_map(|(key, value)| Some(format!("{key}={}", value?)))
            .collect();
        if items.is_empty() {
            f.write_str("none")
        } else {
            f.write_str(&items.join(","))
        }
    }
}

fn probability(key: &str, value: &str) -> Result<f64, FaultConfigError> {
    match value.parse::<f64>() {
        Ok(p) if (0.0..=1.0).contains(&p) => Ok(p),
        _ => Err(FaultConfigError::Probability {
            key: key.to_owned(),
            value: value.to_owned(),
        }),
    }
}

/// `20ms`, `1.5s`, `250us`, `100ns`, or a bare `0`.
fn duration(key: &str, value: &str) -> Result<Duration, FaultConfigError> {
    let bad = || FaultConfigError::Duration {
        key: key.to_owned(),
        value: value.to_owned(),
    };
    if value == "0" {
        return Ok(Duration::ZERO);
    }
    let split = value
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .ok_or_else(bad)?;
    let (number, unit) = value.split_at(split);
    let nanos_per_unit: f64 = match unit.trim() {
        "ns" => 1.0,
        "us" | "µs" => 1e3,
        "ms" => 1e6,
        "s" => 1e9,
        _ => return Err(bad()),
    };
    let number: f64 = number.parse().map_err(|_| bad())?;
    let nanos = (number * nanos_per_unit).round();
    if !nanos.is_finite() || nanos > MAX_DELAY.as_nanos() as f64 {
        return Err(bad());
    }
    Ok(Duration::from_nanos(nanos as u64))
}

/// The largest unit that writes `d` exactly: `1s`, `1500ms`, `20us`, `7ns`.
pub(crate) fn format_duration(d: Duration) -> String {
    let nanos = d.as_nanos();
    for (unit, per) in [("s", 1_000_000_000), ("ms", 1_000_000), ("us", 1_000)] {
        if nanos.is_multiple_of(per) {
            return format!("{}{unit}", nanos / per);
        }
    }
    format!("{nanos}ns")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spec_form_parses_and_writes_back_the_same() {
        let s = "drop-req=0.3,drop-resp=0.3,delay=20ms,reset=0.05,dup=0.1";
        let c: FaultConfig = s.parse().unwrap();
        assert_eq!(c.drop_req, 0.3);
        assert_eq!(c.drop_resp, 0.3);
        assert_eq!(c.delay, Duration::from_millis(20));
        assert_eq!(c.jitter, Duration::ZERO);
        assert_eq!(c.reset, 0.05);
        assert_eq!(c.duplicate, 0.1);
        assert_eq!(c.to_string(), s);
        assert_eq!(c.to_string().parse::<FaultConfig>().unwrap(), c);
    }

    #[test]
    fn none_and_empty_are_no_faults_and_none_is_written() {
        for s in ["none", "", "  ", " none "] {
            let c: FaultConfig = s.parse().unwrap();
            assert!(c.is_none(), "{s:?}");
        }
        assert_eq!(FaultConfig::NONE.to_string(), "none");
        assert_eq!(FaultConfig::default(), FaultConfig::NONE);
    }

    #[test]
    fn items_in_any_order_with_spaces_are_written_in_key_order() {
        let c: FaultConfig = " dup=1 , delay = 1.5s,jitter=250us, drop-req=0 "
            .parse()
            .unwrap();
        assert_eq!(c.delay, Duration::from_millis(1500));
        assert_eq!(c.jitter, Duration::from_micros(250));
        assert_eq!(c.to_string(), "delay=1500ms,jitter=250us,dup=1");
    }

    #[test]
    fn durations_take_each_unit_and_write_the_largest_exact_one() {
        for (s, d, back) in [
            ("1s", Duration::from_secs(1), "1s"),
            ("20ms", Duration::from_millis(20), "20ms"),
            ("0.5ms", Duration::from_micros(500), "500us"),
            ("7ns", Duration::from_nanos(7), "7ns"),
            ("3600s", MAX_DELAY, "3600s"),
            ("0", Duration::ZERO, "0s"),
        ] {
            assert_eq!(duration("delay", s).unwrap(), d, "{s}");
            assert_eq!(format_duration(d), back);
        }
    }

    #[test]
    fn bad_lists_say_which_item_is_wrong() {
        let err = |s: &str| s.parse::<FaultConfig>().unwrap_err();
        assert_eq!(
            err("drop=0.3"),
            FaultConfigError::UnknownKey { key: "drop".into() }
        );
        assert!(err("drop=0.3").to_string().contains("known: drop-req"));
        assert_eq!(
            err("drop-req=1.5"),
            FaultConfigError::Probability {
                key: "drop-req".into(),
                value: "1.5".into()
            }
        );
        for p in ["-0.1", "NaN", "inf", "lots", ""] {
            assert!(matches!(
                err(&format!("reset={p}")),
                FaultConfigError::Probability { .. }
            ));
        }
        for d in [
            "20",
            "20 minutes",
            "ms",
            "-1s",
            "1h",
            "3601s",
            "1e3ms",
            "1.2.3s",
        ] {
            assert!(
                matches!(
                    err(&format!("delay={d}")),
                    FaultConfigError::Duration { .. }
                ),
                "{d}"
            );
        }
        assert_eq!(
            err("dup"),
            FaultConfigError::MissingValue { item: "dup".into() }
        );
        assert_eq!(
            err("dup=0.1,dup=0.2"),
            FaultConfigError::DuplicateKey { key: "dup".into() }
        );
        assert!(matches!(
            err("dup=0.1,,reset=0.1"),
            FaultConfigError::EmptyItem { .. }
        ));
        assert!(matches!(
            err("none,dup=1"),
            FaultConfigError::MissingValue { .. }
        ));
    }

    #[test]
    fn validate_refuses_what_parsing_would() {
        let mut c = FaultConfig {
            drop_resp: 1.01,
            ..FaultConfig::NONE
        };
        assert!(c.validate().is_err());
        c.drop_resp = f64::NAN;
        assert!(c.validate().is_err());
        c.drop_resp = 1.0;
        c.jitter = MAX_DELAY + Duration::from_nanos(1);
        assert!(c.validate().is_err());
        c.jitter = MAX_DELAY;
        assert!(c.validate().is_ok());
    }
}
