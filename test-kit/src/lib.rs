//! The OPRoS platform's test kit: what tests, benchmarks and demos need to stand in for other
//! hosts, cables and robot peers on one machine. No product crate depends on it; it is never
//! published.

pub mod alloc;
pub mod pty;
pub mod python;
