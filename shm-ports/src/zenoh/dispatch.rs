//! The Zenoh port service thread (`opros-zenoh`): calls the [`Wake`] of inputs and provided
//! ports when Zenoh's callbacks report an arrival.
//!
//! Zenoh runs its subscriber and queryable callbacks on the threads of its own runtime, the ones
//! that read the network links. A `Wake` may run the component's `on_event`/`on_request` (or a
//! passive component's cycle) right where it is called, and such a callback may make a blocking
//! service call whose answer arrives on the very link whose reader is waiting for the callback
//! to return: called from Zenoh's callback, it would wait out its whole timeout. So the callback
//! only queues the sample (or the query), sets the port's flag and unparks this thread, which
//! calls the `Wake` (one `futex` wake-up; nothing allocates). The thread sleeps in `park` when
//! there is nothing to do and never polls.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, Weak};
use std::time::Duration;

use rt_executor::port::Wake;
use rt_executor::realtime::RtObtained;

use crate::common::thread::ServiceThreadConfig;

/// What the Zenoh port service thread has done.
#[derive(Debug, Default)]
pub struct ZenohThreadStats {
    /// Wake-ups with at least one port to wake.
    pub wakeups: AtomicU64,
    /// `Wake` calls made.
    pub wakes: AtomicU64,
    /// Whether the thread runs.
    pub running: AtomicBool,
    /// What the thread obtained of its scheduling request.
    pub obtained: Mutex<Option<RtObtained>>,
}

/// One port that must be woken.
pub(crate) struct WakeEntry {
    pending: AtomicBool,
    wake: Wake,
    dispatcher: Weak<Dispatcher>,
}

impl WakeEntry {
    /// Something arrived (called from Zenoh's callback): wake the port soon.
    #[inline]
    pub(crate) fn signal(&self) {
        if !self.pending.swap(true, Ordering::AcqRel)
            && let Some(d) = self.dispatcher.upgrade()
        {
            d.any.store(true, Ordering::Release);
            if let Some(t) = d.thread.get() {
                t.unpark();
            }
        }
    }
}

/// The registry of woken ports and the handle on the thread.
pub(crate) struct Dispatcher {
    entries: Mutex<Vec<Arc<WakeEntry>>>,
    any: AtomicBool,
    stop: AtomicBool,
    thread: OnceLock<std::thread::Thread>,
    pub(crate) stats: Arc<ZenohThreadStats>,
}

/// Keeps a port registered; unregisters it when dropped.
pub(crate) struct WakeRegistration {
    entry: Arc<WakeEntry>,
}

impl WakeRegistration {
    pub(crate) fn entry(&self) -> &Arc<WakeEntry> {
        &self.entry
    }
}

impl Drop for WakeRegistration {
    fn drop(&mut self) {
        if let Some(d) = self.entry.dispatcher.upgrade() {
            let mut g = d.entries.lock().unwrap_or_else(|p| p.into_inner());
            g.retain(|e| !Arc::ptr_eq(e, &self.entry));
        }
    }
}

impl Dispatcher {
    pub(crate) fn new() -> Arc<Dispatcher> {
        Arc::new(Dispatcher {
            entries: Mutex::new(Vec::new()),
            any: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            thread: OnceLock::new(),
            stats: Arc::new(ZenohThreadStats::default()),
        })
    }

    pub(crate) fn running(&self) -> bool {
        self.stats.running.load(Ordering::Acquire)
    }

    /// Registers `wake`; it is called once at once (whatever arrived before the port was
    /// registered is then looked at), and after every [`WakeEntry::signal`].
    pub(crate) fn register(self: &Arc<Self>, wake: Wake) -> WakeRegistration {
        let entry = Arc::new(WakeEntry {
            pending: AtomicBool::new(false),
            wake,
            dispatcher: Arc::downgrade(self),
        });
        self.entries
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(entry.clone());
        entry.signal();
        WakeRegistration { entry }
    }

    /// Spawns the thread.
    pub(crate) fn spawn(
        self: &Arc<Self>,
        config: ServiceThreadConfig,
    ) -> std::io::Result<std::thread::JoinHandle<()>> {
        self.stats.running.store(true, Ordering::Release);
        let me = self.clone();
        let r = std::thread::Builder::new()
            .name("opros-zenoh".into())
            .spawn(move || me.run(config));
        match r {
            Ok(h) => {
                let _ = self.thread.set(h.thread().clone());
                // Anything signalled before the handle was known.
                h.thread().unpark();
                Ok(h)
            }
            Err(e) => {
                self.stats.running.store(false, Ordering::Release);
                Err(e)
            }
        }
    }

    /// Asks the thread to end.
    pub(crate) fn stop(&self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.get() {
            t.unpark();
        }
    }

    fn run(&self, config: ServiceThreadConfig) {
        config.apply(&self.stats.obtained);
        loop {
            if self.stop.load(Ordering::Acquire) {
                break;
            }
            if !self.any.swap(false, Ordering::AcqRel) {
                // A spurious return of `park` is harmless: the flags are looked at again.
                std::thread::park_timeout(Duration::from_secs(1));
                continue;
            }
            self.stats.wakeups.fetch_add(1, Ordering::Relaxed);
            let mut i = 0;
            loop {
                // One entry at a time, without holding the lock while a `Wake` runs (it may run
                // component code that opens or closes ports).
                let entry = {
                    let g = self.entries.lock().unwrap_or_else(|p| p.into_inner());
                    match g.get(i) {
                        Some(e) => e.clone(),
                        None => break,
                    }
                };
                i += 1;
                // Clear first: an arrival after this brings its own signal, so none is lost.
                if entry.pending.swap(false, Ordering::AcqRel) {
                    self.stats.wakes.fetch_add(1, Ordering::Relaxed);
                    entry.wake.wake();
                }
            }
        }
        self.stats.running.store(false, Ordering::Release);
    }
}
