//! The OPRoS component model and its realtime execution engine.
#![warn(missing_docs)]

pub mod spec;
