//! Tests of the `opros` command line, running the built binary.

mod check;
mod cris;
mod engine;
mod latency;
mod new;
#[cfg(feature = "remote")]
mod remote;
mod routes;
mod run;
