//! The OPRoS component model and its realtime execution engine.
//!
//! * [`Component`]: the callbacks of a component (`on_initialize` … `on_destroy`), and the
//!   [`Context`] through which it reaches its properties, ports, clock and statistics.
//! * [`lifecycle`]: the state machine of the paper (Created → Ready → Active ⇄ Inactive, Error,
//!   Destroyed).
//! * [`Container`]: owns components, forms executors (periodic-shared, periodic-exclusive,
//!   non-periodic threads; passive components have none) and drives the lifecycle.
//! * [`executor`]: the two-phase cycle on `SCHED_FIFO` threads pinned to cores, with absolute
//!   releases, and HDR statistics of wakeup latency and execution times.
//! * [`port`]: the seam a transport (`shm-ports`) implements; this crate knows no transport.
//! * [`os`]: every raw operating-system call.
#![warn(missing_docs)]

pub mod component;
pub mod container;
pub mod context;
pub mod executor;
pub mod handoff;
pub mod lifecycle;
pub mod monitor;
pub mod os;
pub mod port;
pub mod properties;
pub mod realtime;
pub mod registry;
pub mod report;
pub mod slot;
pub mod spec;
pub mod stats;
pub mod time;

pub use component::{Component, ComponentError, ComponentResult, Fault};
pub use container::{ComponentSpec, Container, ContainerConfig, ContainerError, ExecutorPlan};
pub use context::{Context, CycleInfo, PortOptions};
pub use lifecycle::{Callback, LifecycleError, Request, State};
pub use port::{Event, PortData, PortPayload, ServiceMethod, ServiceRequest};
pub use properties::Properties;
pub use spec::{CoreSelection, ExecutionMode, MigrationPolicy, PeriodicSpec, SchedPolicy};
pub use time::MonoTime;
