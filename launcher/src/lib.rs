//! The LCX launcher: `lcx up` starts `lcx-server`, `lcx-sim` and N
//! `lcx-agent` processes on this machine, shows progress, stops at a target
//! observation count, and writes the curve (CSV + PNG) and a summary;
//! `lcx bench` runs sweeps of such runs and aggregates them; `lcx soak`
//! runs one under faults and kills and checks that nothing was lost.
//!
//! Every run goes through one core: [`settings::RunSettings`] says what to
//! run, [`run::Run`] starts, restarts and stops the processes, and
//! [`report`] writes what a run leaves. [`up`], [`soak`] and [`mod@bench`] are
//! three ways to drive it; [`cli`] turns the command line into their
//! settings. The launcher talks to the other binaries only through their
//! command lines ([`command_lines`]) and HTTP, with `lcx-proto`'s types.

pub mod bench;
pub mod cli;
pub mod command_lines;
pub mod fault_proxy;
pub mod http;
pub mod plot;
pub mod radio_report;
pub mod ranges;
pub mod report;
pub mod run;
pub mod settings;
pub mod soak;
pub mod stats;
pub mod table;
pub mod topology;
pub mod up;
pub mod watch;
