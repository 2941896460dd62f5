#![doc = include_str!("../README.md")]
#![deny(missing_docs)]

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
mod standby;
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
