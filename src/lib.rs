//! The OPRoS engine and command-line tool, as a library: a host binary (the platform's own
//! `opros`, or a user's, with more components registered) calls [`cli::main`] with its
//! component registry.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod certs;
pub mod check;
pub mod cli;
pub mod cris_cmd;
pub mod engine;
pub mod new;
pub mod ops;
pub mod schedulability;
pub mod validate;
pub mod wakeup;

pub use rt_executor::registry::Registry;

/// A registry with the platform's own components.
pub fn default_registry() -> Registry {
    let mut r = Registry::new();
    components::register(&mut r);
    r
}
