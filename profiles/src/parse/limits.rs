//! The ranges of a profile's numeric fields, each with the reason it has; the readers give the
//! reason in the error.

/// The shortest period (and deadline) a profile may give: 10 µs. A thread's wakeup on Linux
/// alone takes microseconds, so a shorter period could never be kept.
pub const MIN_PERIOD: std::time::Duration = std::time::Duration::from_micros(10);
/// The longest period a profile may give: 1 h. A component that runs less often is an
/// aperiodic component waiting for an event; a release hours away only delays every stop.
pub const MAX_PERIOD: std::time::Duration = std::time::Duration::from_secs(3600);
/// The longest restart backoff of a node: 1 h (a longer one keeps a crashed node down as if it
/// were given up on).
pub const MAX_BACKOFF: std::time::Duration = std::time::Duration::from_secs(3600);
/// The most restarts a node may be given: 1000 (an engine that crashed that often will crash
/// again; `restart="on-failure"` with a limit is meant for transient faults).
pub const MAX_RESTARTS: u32 = 1000;
/// The largest input queue: 1024 samples, as the shared-memory ports accept
/// (`shm_ports::MAX_QUEUE_SIZE`): every slot is preallocated shared memory, locked in RAM.
pub const MAX_QUEUE_SIZE: u32 = 1024;
/// Why [`MAX_QUEUE_SIZE`], in the error.
pub(crate) const QUEUE_WHY: &str = "every slot of a queue is preallocated shared memory locked in RAM; a realtime input keeps a bounded queue";
/// The largest core number a profile may name: Linux's `CPU_SETSIZE` (1024 cores). Whether the
/// core exists is checked on the host that runs the node (`opros check`, `opros run`).
pub const MAX_CORE: usize = 1023;
