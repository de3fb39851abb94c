//! Helpers for the cross-process tests: build and start the real binaries.
