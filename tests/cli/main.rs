//! Tests of the `opros` command line, running the built binary.

mod check;
mod cris;
mod engine;
mod latency;
mod new;
mod remote;
mod run;
