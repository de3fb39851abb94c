//! The LCX launcher: `lcx up` starts `lcx-server`, `lcx-sim` and N
//! `lcx-agent` processes on this machine, shows progress, stops at a target
//! observation count, and writes the curve (CSV + PNG) and a summary.

pub mod children;
pub mod plot;
pub mod up;
