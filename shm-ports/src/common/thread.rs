//! The scheduling of a port service thread (each backend has one: `opros-ports` for iceoryx2,
//! `opros-zenoh` for Zenoh), and how the thread applies it to itself.

use std::sync::Mutex;
use std::time::Duration;

use rt_executor::SchedPolicy;
use rt_executor::realtime::{RtObtained, ThreadRtRequest, apply_to_current_thread};

/// Scheduling and housekeeping of the port service thread.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceThreadConfig {
    /// Scheduling policy (`SCHED_FIFO` for realtime event handling).
    pub policy: SchedPolicy,
    /// Priority (1..=99 for FIFO/RR; ignored for OTHER).
    pub priority: u8,
    /// Core to pin the thread to.
    pub core: Option<usize>,
    /// How often dead peers are looked for and their resources removed (zero: never by this
    /// thread; ports still clean up when they are created and when a call times out). The
    /// iceoryx2 thread only: Zenoh notices a closed link by itself.
    pub cleanup_interval: Duration,
    /// Stack bytes to prefault.
    pub prefault_stack: usize,
}

impl Default for ServiceThreadConfig {
    fn default() -> Self {
        ServiceThreadConfig {
            policy: SchedPolicy::Other,
            priority: 0,
            core: None,
            cleanup_interval: Duration::from_millis(500),
            prefault_stack: 256 * 1024,
        }
    }
}

impl ServiceThreadConfig {
    /// Applies the scheduling to the calling thread and records what it obtained.
    pub(crate) fn apply(&self, obtained: &Mutex<Option<RtObtained>>) {
        let got = apply_to_current_thread(&ThreadRtRequest {
            policy: self.policy,
            priority: self.priority,
            core: self.core,
            prefault_stack: self.prefault_stack,
        });
        if let Ok(mut g) = obtained.lock() {
            *g = Some(got);
        }
    }
}
