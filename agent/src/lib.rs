//! LCX agent.
