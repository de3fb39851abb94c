//! What an agent process reports to whoever started it: the one-line JSON
//! run summary it prints at exit and its metrics snapshot, and how it reaches
//! the sim. Written by `lcx-agent`, read by the launcher and the tests.
