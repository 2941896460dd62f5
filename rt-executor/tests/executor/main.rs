//! Integration tests of the component model, the lifecycle and the executors.
//!
//! One binary (house style), one module per topic. Tests that measure allocation use a counting
//! global allocator whose counts are per thread, so parallel tests do not disturb each other.

mod common;
mod cpu_latency;
mod cycle;
mod deadlines;
mod events;
mod lifecycle;
mod modes;
