//! Wire types of the sim server.
