//! The team replica against a radio played by the test: what it says, when,
//! within which budget, and that two robots that meet end up equal.

use super::*;
use lcx_proto::sim_api::RadioFrame;

const LINK: RadioLink = RadioLink {
    bytes_per_tick: 1024,
    burst_ticks: 10,
};

fn inbox(heard: &[u32], frames: Vec<RadioFrame>, budget: u32) -> RadioInbox {
    RadioInbox {
        heard: heard.to_vec(),
        base: false,
        frames,
        budget,
        refused: 0,
        overflowed: 0,
    }
}

fn frames(from: u32, tick: u64, messages: Vec<TeamMessage>) -> Vec<RadioFrame> {
    messages
        .into_iter()
        .map(|message| RadioFrame {
            from,
            tick,
            message,
        })
        .collect()
}

#[test]
fn alone_it_says_nothing_and_detects_its_own_landmarks() {
    let mut t = Team::new(3, None, LINK);
    t.record_own(1, &[5, 9], Some(10));
    assert!(t.is_detected(5) && t.is_detected(9) && !t.is_detected(6));
    assert!(t.outgoing(11).is_empty(), "nobody hears it");
    let mut bits = vec![0u32; 1];
    t.add_detected_bits(&mut bits);
    assert_eq!(bits, vec![(1 << 5) | (1 << 9)]);
    assert_eq!(t.counts(), [2, 1, 0]);
}

#[test]
fn a_new_peer_gets_a_digest_and_then_what_its_digest_lacks() {
    let mut a = Team::new(0, None, LINK);
    for seq in 1..=3 {
        a.record_own(seq, &[seq as u32, 100], Some(seq));
    }
    a.take_inbox(inbox(&[1], Vec::new(), 10_240));
    let first = a.outgoing(5);
    assert!(
        matches!(first.as_slice(), [TeamMessage::Digest { .. }]),
        "{first:?}"
    );
    // the peer's digest says it holds nothing of robot 0
    let digest = TeamMessage::Digest {
        have: VersionVector::default(),
    };
    a.take_inbox(inbox(&[1], frames(1, 5, vec![digest]), 10_240));
    let second = a.outgoing(6);
    let [TeamMessage::Observations { items }] = second.as_slice() else {
        panic!("{second:?}");
    };
    assert_eq!(
        items.iter().map(|o| o.seq).collect::<Vec<_>>(),
        vec![1, 2, 3]
    );
    assert!(
        a.outgoing(7).is_empty(),
        "sent ones count as held by the peer"
    );
    assert_eq!(a.summary().contacts, 1);
}

#[test]
fn messages_fit_the_budget() {
    let mut a = Team::new(0, None, LINK);
    for seq in 1..=200 {
        a.record_own(seq, &[1, 2, 3, (seq % 50) as u32 + 10], Some(seq));
    }
    let digest = TeamMessage::Digest {
        have: VersionVector::default(),
    };
    a.take_inbox(inbox(&[1], frames(1, 0, vec![digest]), 700));
    let out = a.outgoing(1);
    let bytes: usize = out.iter().map(json_len).sum();
    assert!(bytes <= 700, "{bytes} bytes for a budget of 700");
    assert!(
        out.iter()
            .any(|m| matches!(m, TeamMessage::Observations { .. }))
    );
    a.take_inbox(inbox(&[1], Vec::new(), 20));
    assert!(a.outgoing(2).is_empty(), "20 bytes hold no message");
}

/// Two robots with their own observations meet; with frames passed on
/// as a lossless radio would, both replicas end equal to the union.
#[test]
fn two_robots_that_meet_converge() {
    let mut robots = [Team::new(0, None, LINK), Team::new(1, None, LINK)];
    for seq in 1..=150 {
        robots[0].record_own(seq, &[seq as u32 % 40, 200], Some(seq));
        robots[1].record_own(seq, &[seq as u32 % 60 + 40, 201], Some(seq));
    }
    let mut mail: [Vec<RadioFrame>; 2] = [Vec::new(), Vec::new()];
    for tick in 0..200 {
        for id in 0..2 {
            let peer = 1 - id;
            let arrived = std::mem::take(&mut mail[id]);
            robots[id].take_inbox(inbox(&[peer as u32], arrived, 1024));
            let sent = robots[id].outgoing(tick);
            mail[peer].extend(frames(id as u32, tick, sent));
        }
    }
    let [a, b] = &robots;
    assert_eq!(a.set, b.set);
    assert_eq!(a.set.len(), 300);
    assert_eq!(a.counts(), b.counts());
    assert_eq!(a.summary().from_peers, 150);
    assert!(a.summary().bytes_sent > 0 && a.summary().conflicts == 0);
}
