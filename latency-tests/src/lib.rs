//! The components of the paper's Table 1, [`probes::ProbeSender`] and [`probes::ProbeReceiver`],
//! that the `latency-tests` binary deploys through the engine; a library so that its tests can
//! run them in a container of their own. The binary (`src/main.rs`) is the benchmark, and also
//! the host binary of its engines: it registers the probes beside the platform's components and
//! runs `opros::cli::main` with that registry when re-executed as `engine` (see `README.md`).

#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod probes;
