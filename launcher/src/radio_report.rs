//! A radio run's [`RadioReport`]: the robots' team replicas (their
//! `agent-N.team.json` files), their union, and what reached the base.

use std::path::Path;

use lcx_proto::agent_api::{RunSummary, TeamFile, TeamSummary};
use lcx_proto::radio::RadioSettings;
use lcx_proto::run_report::RadioReport;
use lcx_proto::server_api::StoredObservation;
use lcx_proto::team::ObservationSet;

/// The report of a radio run with `agents` robots whose files are in
/// `out`, whose base holds `base` observations. A missing or unreadable
/// team file is a failure line, and that robot counts as knowing nothing.
pub fn radio_report(
    settings: RadioSettings,
    out: &Path,
    agents: u32,
    summaries: &[RunSummary],
    base: &[StoredObservation],
    failures: &mut Vec<String>,
) -> RadioReport {
    let mut union = ObservationSet::new();
    let mut replica_observations = Vec::new();
    let mut replica_counts = Vec::new();
    for i in 0..agents {
        let path = out.join(format!("agent-{i}.team.json"));
        let file = match read_team_file(&path) {
            Ok(f) => f,
            Err(e) => {
                failures.push(format!("cannot read {}: {e}", path.display()));
                replica_observations.push(0);
                replica_counts.push([0; 3]);
                continue;
            }
        };
        replica_observations.push(file.observations.len() as u64);
        replica_counts.push(file.counts);
        for obs in file.observations {
            if let Err(e) = union.insert(obs) {
                failures.push(format!("{}: {e}", path.display()));
            }
        }
    }
    let base_not_in_union = base
        .iter()
        .filter(|o| !union.contains(o.agent, o.seq))
        .count() as u64;
    let teams: Vec<&TeamSummary> = summaries.iter().filter_map(|s| s.team.as_ref()).collect();
    let sum = |f: fn(&TeamSummary) -> u64| teams.iter().map(|t| f(t)).sum::<u64>();
    let bytes_sent = sum(|t| t.bytes_sent);
    RadioReport {
        settings,
        union_observations: union.len() as u64,
        union_counts: union.complex().counts(),
        replica_observations,
        replica_counts,
        base_not_in_union,
        messages_sent: sum(|t| t.messages_sent),
        bytes_sent,
        frames_received: sum(|t| t.frames_received),
        contacts: sum(|t| t.contacts),
        base_contacts: sum(|t| t.base_contacts),
        relayed: sum(|t| t.relayed),
        bytes_per_observation: bytes_sent as f64 / (union.len().max(1)) as f64,
    }
}

fn read_team_file(path: &Path) -> Result<TeamFile, String> {
    let text = std::fs::read(path).map_err(|e| e.to_string())?;
    serde_json::from_slice(&text).map_err(|e| e.to_string())
}
