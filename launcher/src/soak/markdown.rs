//! `soak.md`: the soak's figures as a markdown table.

use super::SoakReport;

/// The table `lcx soak` prints and writes to `soak.md`.
pub fn markdown(r: &SoakReport) -> String {
    let c = r.proxy.as_ref().map(|p| &p.counters);
    let peaks: Vec<String> = r
        .peak_rss_kb
        .iter()
        .map(|(k, v)| format!("{k} {:.1} MB", *v as f64 / 1024.0))
        .collect();
    let mut s = String::new();
    s.push_str("| figure | value |\n|---|---|\n");
    s.push_str(&format!(
        "| agents (started in all) | {} ({}) |\n",
        r.agents, r.agents_started
    ));
    s.push_str(&format!("| faults | {} |\n", r.faults));
    s.push_str(&format!(
        "| server SIGKILLed and restarted / agents SIGKILLed and replaced | {} / {} |\n",
        r.server_kills, r.agent_kills
    ));
    if let Some(c) = c {
        s.push_str(&format!(
            "| proxy: requests, dropped requests, dropped answers, resets, duplicates, upstream errors | {}, {}, {}, {}, {}, {} |\n",
            c.requests, c.dropped_requests, c.dropped_responses, c.resets, c.duplicates, c.upstream_errors
        ));
    }
    s.push_str(&format!(
        "| stored / logged observations (target) | {} / {} ({}) |\n",
        r.stored, r.logged, r.target
    ));
    s.push_str(&format!(
        "| acknowledged, by the agents' records | {} |\n",
        r.acknowledged
    ));
    s.push_str(&format!(
        "| died in a killed agent's outbox (never acknowledged) | {} |\n",
        r.died_in_outbox
    ));
    s.push_str(&format!("| acknowledged and lost | {} |\n", r.lost));
    s.push_str(&format!(
        "| simplices | {} / {} / {} |\n",
        r.simplices[0], r.simplices[1], r.simplices[2]
    ));
    s.push_str(&format!(
        "| live agents' requests (retries) | {} ({}) |\n",
        r.agent_requests, r.agent_retries
    ));
    s.push_str(&format!("| peak RSS | {} |\n", peaks.join(", ")));
    s.push_str(&format!("| panics | {} |\n", r.panics));
    s.push_str(&format!("| wall time | {:.1} s |\n", r.wall_s));
    s.push_str(&format!(
        "| checks | {} |\n",
        if r.failures.is_empty() {
            "all passed".to_owned()
        } else {
            format!("{} failed", r.failures.len())
        }
    ));
    s
}
