//! Standby executor threads: parked, with prefaulted stacks, waiting for a migration to hand them
//! members (see [`Standby`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::executor::{EXECUTOR_STACK_SIZE, ExecutorHandle, PeriodicJob, apply_from_spawner};
use crate::stats::{self, ExecutorHistograms, Reader, Recorder};

/// A parked thread with a prefaulted stack, waiting to become an executor: a migration hands it
/// its members instead of spawning a thread (whose stack, under `mlockall`, is faulted in by the
/// spawning thread: milliseconds), so that moved members run again within microseconds.
pub(crate) struct Standby {
    job: Arc<Mutex<Option<PeriodicJob>>>,
    thread: JoinHandle<()>,
    /// Histograms for the executor it will become.
    pub(crate) hist: Option<(Recorder<ExecutorHistograms>, Reader<ExecutorHistograms>)>,
}

impl Standby {
    /// Spawns a standby thread that prefaults `prefault_stack` bytes of its stack and parks.
    pub(crate) fn spawn(prefault_stack: usize, stop: Arc<AtomicBool>) -> std::io::Result<Standby> {
        let job: Arc<Mutex<Option<PeriodicJob>>> = Arc::default();
        let j = job.clone();
        let thread = std::thread::Builder::new()
            .name("standby".into())
            .stack_size(EXECUTOR_STACK_SIZE)
            .spawn(move || {
                crate::os::prefault_stack(prefault_stack);
                loop {
                    let taken = match j.lock() {
                        Ok(mut g) => g.take(),
                        Err(p) => p.into_inner().take(),
                    };
                    if let Some(job) = taken {
                        job.run();
                        return;
                    }
                    if stop.load(Ordering::Acquire) {
                        return;
                    }
                    std::thread::park_timeout(Duration::from_millis(100));
                }
            })?;
        Ok(Standby {
            job,
            thread,
            hist: Some(stats::channel()),
        })
    }

    /// Hands the standby a job; it starts at once. Its policy, priority and core are applied
    /// from here before it is woken: woken as an ordinary thread, it could wait behind the very
    /// offender it replaces on the core it last ran on.
    pub(crate) fn start(self, job: PeriodicJob) -> ExecutorHandle {
        let shared = job.shared.clone();
        // Through the handle, not the tid: a standby taken before it first ran has no tid yet.
        apply_from_spawner(&self.thread, &shared.config);
        match self.job.lock() {
            Ok(mut g) => *g = Some(job),
            Err(p) => *p.into_inner() = Some(job),
        }
        self.thread.thread().unpark();
        ExecutorHandle {
            shared,
            thread: Some(self.thread),
        }
    }

    /// Ends an unused standby.
    pub(crate) fn dismiss(self) {
        self.thread.thread().unpark();
        let _ = self.thread.join();
    }
}
