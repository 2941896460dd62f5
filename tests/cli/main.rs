//! Tests of the `opros` command line, running the built binary.

mod check;
mod cleanup;
mod cris;
mod engine;
mod latency;
mod new;
mod ops;
mod output;
mod parity;
#[cfg(feature = "remote")]
mod remote;
mod routes;
mod run;
mod users;
