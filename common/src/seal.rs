//! Tags that let one robot carry another's observation to the server
//! (`POST /v1/relay`, radio mode): the robot that made an observation tags
//! it with an HMAC-SHA256 under its own token; the server, which holds every
//! token, stores a relayed observation only if its tag is its maker's. A
//! robot that relays cannot forge or alter what it carries.
//!
//! The tag is the first 8 bytes of the MAC, as 16 lowercase hex digits: a
//! forger must guess 2^64 values online, against a server that refuses
//! each wrong one.

use hmac::{Hmac, Mac};
use sha2::Sha256;

/// Hex digits of a tag.
pub const TAG_LEN: usize = 16;

/// The tag of observation `(origin, seq)` with `landmarks` (sorted, each
/// once) made at `tick`, under `token` (the origin's).
pub fn observation_tag(
    token: &str,
    origin: u64,
    seq: u64,
    landmarks: &[u32],
    tick: Option<u64>,
) -> String {
    let mut mac =
        Hmac::<Sha256>::new_from_slice(token.as_bytes()).expect("HMAC takes a key of any length");
    mac.update(b"lcx-observation/1");
    for v in [origin, seq, tick.map_or(u64::MAX, |t| t)] {
        mac.update(&v.to_le_bytes());
    }
    mac.update(&(landmarks.len() as u64).to_le_bytes());
    for l in landmarks {
        mac.update(&l.to_le_bytes());
    }
    let bytes = mac.finalize().into_bytes();
    bytes[..TAG_LEN / 2]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Whether `tag` is the tag of that observation under `token` (compared in
/// constant time).
pub fn tag_matches(
    tag: &str,
    token: &str,
    origin: u64,
    seq: u64,
    landmarks: &[u32],
    tick: Option<u64>,
) -> bool {
    let expected = observation_tag(token, origin, seq, landmarks, tick);
    tag.len() == expected.len()
        && tag
            .bytes()
            .zip(expected.bytes())
            .fold(0u8, |acc, (a, b)| acc | (a ^ b))
            == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tag_names_its_maker_and_every_field() {
        let t = observation_tag("token-of-robot-3", 3, 7, &[1, 5, 9], Some(120));
        assert_eq!(t.len(), TAG_LEN);
        assert!(
            t.bytes()
                .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
        );
        assert!(tag_matches(
            &t,
            "token-of-robot-3",
            3,
            7,
            &[1, 5, 9],
            Some(120)
        ));
        for (token, origin, seq, landmarks, tick) in [
            ("token-of-robot-4", 3, 7, &[1u32, 5, 9][..], Some(120)),
            ("token-of-robot-3", 4, 7, &[1, 5, 9], Some(120)),
            ("token-of-robot-3", 3, 8, &[1, 5, 9], Some(120)),
            ("token-of-robot-3", 3, 7, &[1, 5], Some(120)),
            ("token-of-robot-3", 3, 7, &[1, 5, 9], None),
        ] {
            assert!(
                !tag_matches(&t, token, origin, seq, landmarks, tick),
                "{token} {origin} {seq} {landmarks:?} {tick:?}"
            );
        }
        assert!(!tag_matches(
            "",
            "token-of-robot-3",
            3,
            7,
            &[1, 5, 9],
            Some(120)
        ));
    }
}
