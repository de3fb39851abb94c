//! The LCX launcher: `lcx up` starts `lcx-server`, `lcx-sim` and N
//! `lcx-agent` processes on this machine, shows progress, stops at a target
//! observation count, and writes the curve (CSV + PNG) and a summary;
//! `lcx bench` runs sweeps of such runs and aggregates them; `lcx soak`
//! runs one under faults and kills and checks that nothing was lost.

pub mod bench;
pub mod bench_budget;
pub mod bench_topology;
pub mod command_lines;
pub mod fault_proxy;
pub mod plot;
pub mod soak;
pub mod stats;
pub mod topology;
pub mod up;
