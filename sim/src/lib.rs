//! LCX simulation.
