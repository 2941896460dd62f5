//! The OPRoS platform's test kit: what tests, benchmarks and demos need to stand in for other
//! hosts, cables and robot peers on one machine. No product crate depends on it; it is never
//! published.
//!
//! * [`alloc`]: a counting allocator (allocation-free hot paths).
//! * [`netns`]: two "hosts" on one machine (network namespaces on a veth pair).
//! * [`port_peer`]: the process at the other end of a port connection, and its driver.
//! * [`pty`]: a pseudo-terminal pair standing in for a serial cable.
//! * [`python`]: the Python robot peers.

pub mod alloc;
pub mod netns;
pub mod port_peer;
pub mod pty;
pub mod python;
