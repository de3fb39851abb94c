//! The table `lcx up` prints at the end of a run.

use std::path::Path;

use lcx_proto::run_report::{RadioReport, RunReport};

/// Prints the run's figures as a markdown table; `policy` is its short name.
pub fn print_summary(r: &RunReport, policy: &str, target: u64, out: &Path) {
    println!();
    println!("| figure                         | value |");
    println!("|--------------------------------|-------|");
    println!("| policy                         | {policy} |");
    println!(
        "| agents, seed                   | {}, {} |",
        r.agents, r.seed
    );
    println!("| observations received          | {} |", r.observations);
    println!(
        "| 0/1/2-simplices at {target:<5}       | {} / {} / {} |",
        r.counts_at_target[0], r.counts_at_target[1], r.counts_at_target[2]
    );
    println!(
        "| 0/1/2-simplices at the end     | {} / {} / {} |",
        r.counts_final[0], r.counts_final[1], r.counts_final[2]
    );
    println!("| sim ticks                      | {} |", r.ticks);
    println!("| wall time                      | {:.1} s |", r.wall_s);
    println!(
        "| server requests (retries)      | {} ({}) |",
        r.requests, r.retries
    );
    println!(
        "| bytes up / down                | {} / {} |",
        r.bytes_up, r.bytes_down
    );
    if let Some(f) = &r.faults {
        let c = &f.counters;
        println!(
            "| faults: requests, dropped (req / resp), resets, dups | {}, {} / {}, {}, {} |",
            c.requests, c.dropped_requests, c.dropped_responses, c.resets, c.duplicates
        );
    }
    if r.server_restarts > 0 {
        println!("| server restarts                | {} |", r.server_restarts);
    }
    if let Some(radio) = &r.radio {
        print_radio(radio);
    }
    if let Some(t) = &r.topology {
        let from =
            |o: Option<u64>| o.map_or_else(|| "not by the end".to_owned(), |n| n.to_string());
        println!(
            "| obstacles (at the wall), holes | {} ({}), {} |",
            t.world.obstacles, t.world.wall_touching, t.world.holes
        );
        println!(
            "| b0 / b1 at {target:<5}             | {} / {} |",
            t.betti_at_target[0], t.betti_at_target[1]
        );
        println!(
            "| one piece from observation     | {} |",
            from(t.connected_from)
        );
        println!(
            "| b1 = holes from observation    | {} |",
            from(t.holes_match_from)
        );
    }
    let found: u64 = r.counts_final.iter().sum();
    if found > 0 {
        println!(
            "| requests per simplex found     | {:.3} |",
            r.requests as f64 / found as f64
        );
    }
    for w in &r.warnings {
        println!("| warning                        | {w} |");
    }
    println!("| results                        | {} |", out.display());
}

/// The radio rows: what the team knew beside what reached the base (the
/// rows above).
fn print_radio(radio: &RadioReport) {
    let range = radio
        .settings
        .range_m
        .map_or_else(|| "unlimited".to_owned(), |r| format!("{r} m"));
    println!(
        "| radio: range, loss, budget     | {range}, {}, {} B/tick |",
        radio.settings.loss, radio.settings.bytes_per_tick
    );
    let u = radio.union_counts;
    println!(
        "| team union: obs, 0/1/2-simplices | {}, {} / {} / {} |",
        radio.union_observations, u[0], u[1], u[2]
    );
    let c0: Vec<String> = radio
        .replica_counts
        .iter()
        .map(|c| c[0].to_string())
        .collect();
    println!("| each replica's 0-simplices     | {} |", c0.join(", "));
    println!(
        "| contacts, base contacts, relayed | {}, {}, {} |",
        radio.contacts, radio.base_contacts, radio.relayed
    );
    println!(
        "| radio bytes per observation    | {:.0} |",
        radio.bytes_per_observation
    );
}
