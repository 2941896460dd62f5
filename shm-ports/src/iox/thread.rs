//! The port service thread: one per `ShmPorts` (per process). It sleeps in an iceoryx2 WaitSet on
//! the listeners of every input that must be woken (event inputs, inputs of passive components,
//! provided service ports) and calls their [`Wake`] when a notification arrives. Never polls.
//!
//! A `Wake` may run the component's `on_event`/`on_request` right here, on this thread (when
//! the component is free), or hand the work to the thread that is inside one of the component's
//! callbacks, which runs it right after that callback (see `rt_executor::slot`, rules 2 and 3).
//! So provided service ports are served on this thread unless their component is busy.
//!
//! The thread also removes the resources of dead peers (iceoryx2 dead-node cleanup) on a timer.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{CallbackProgression, SignalHandlingMode, WaitSetBuilder};
use rt_executor::port::Wake;
use rt_executor::realtime::RtObtained;

use super::wire::{EVENT_COMMAND, Svc};
use crate::common::thread::ServiceThreadConfig;

/// A listener on its way to the port service thread.
pub(crate) struct SendListener(pub(crate) Listener<Svc>);

// SAFETY: a `Listener` owns its `PoolRc` state alone (no other object shares those counts); it
// is handed over whole and then used by the port service thread only.
unsafe impl Send for SendListener {}

/// The notifier of the control event, used under a mutex.
pub(crate) struct SendNotifier(pub(crate) Notifier<Svc>);

// SAFETY: a `Notifier` owns its `PoolRc` state alone; it is only used under the mutex of
// `ThreadLink::ctl`, so one thread at a time touches it, with the mutex ordering the accesses.
unsafe impl Send for SendNotifier {}

/// What the port service thread has done.
#[derive(Debug, Default)]
pub struct ServiceThreadStats {
    /// WaitSet wake-ups with at least one notification.
    pub wakeups: AtomicU64,
    /// `Wake` calls made.
    pub wakes: AtomicU64,
    /// Dead-node cleanups run.
    pub cleanups: AtomicU64,
    /// Dead nodes whose resources were removed.
    pub dead_nodes_removed: AtomicU64,
    /// Whether the thread runs.
    pub running: AtomicBool,
    /// A stop was asked: the thread ends at its next wake-up at the latest (at most 200 ms later).
    pub stop_requested: AtomicBool,
    /// What the thread obtained of its scheduling request.
    pub obtained: Mutex<Option<RtObtained>>,
}

/// The longest the port service thread waits before it looks at
/// [`ServiceThreadStats::stop_requested`]. A stop is announced by the control event too; the
/// flag is the way that does not depend on iceoryx2's event reaching the thread (an engine was
/// once seen waiting forever for its port service thread after its runtime directory had been
/// deleted under it; with the flag, a stop takes at most this long whatever happened to the
/// event).
pub(crate) const STOP_POLL: Duration = Duration::from_millis(200);

pub(crate) enum Command {
    Attach {
        token: u64,
        listener: Box<SendListener>,
        wake: Wake,
    },
    Detach {
        token: u64,
    },
    Stop,
}

/// The way to the port service thread.
pub(crate) struct ThreadLink {
    tx: Mutex<Sender<Command>>,
    ctl: Mutex<SendNotifier>,
    next_token: AtomicU64,
    pub(crate) stats: Arc<ServiceThreadStats>,
}

impl ThreadLink {
    pub(crate) fn new(tx: Sender<Command>, ctl: Notifier<Svc>) -> Self {
        ThreadLink {
            tx: Mutex::new(tx),
            ctl: Mutex::new(SendNotifier(ctl)),
            next_token: AtomicU64::new(1),
            stats: Arc::new(ServiceThreadStats::default()),
        }
    }

    pub(crate) fn send(&self, c: Command) -> bool {
        let sent = match self.tx.lock() {
            Ok(tx) => tx.send(c).is_ok(),
            Err(p) => p.into_inner().send(c).is_ok(),
        };
        if sent {
            let ctl = match self.ctl.lock() {
                Ok(g) => g,
                Err(p) => p.into_inner(),
            };
            let _ = ctl.0.notify_with_custom_event_id(EVENT_COMMAND);
        }
        sent
    }

    /// Hands `listener` to the thread; `wake` is called whenever it is notified, until the
    /// returned registration is dropped.
    pub(crate) fn register(
        self: &Arc<Self>,
        listener: Listener<Svc>,
        wake: Wake,
    ) -> Option<WakeRegistration> {
        let token = self.next_token.fetch_add(1, Ordering::Relaxed);
        self.send(Command::Attach {
            token,
            listener: Box::new(SendListener(listener)),
            wake,
        })
        .then(|| WakeRegistration {
            token,
            link: self.clone(),
        })
    }
}

/// Keeps a listener attached to the port service thread; detaches it when dropped.
pub(crate) struct WakeRegistration {
    token: u64,
    link: Arc<ThreadLink>,
}

impl Drop for WakeRegistration {
    fn drop(&mut self) {
        self.link.send(Command::Detach { token: self.token });
    }
}

struct Entry {
    token: u64,
    listener: Box<SendListener>,
    wake: Wake,
}

/// The thread's body. `ctl` is the control event's listener (created by the caller).
pub(crate) fn run(
    node: Arc<Mutex<Node<Svc>>>,
    ctl: SendListener,
    rx: Receiver<Command>,
    config: ServiceThreadConfig,
    stats: Arc<ServiceThreadStats>,
) {
    config.apply(&stats.obtained);
    let ctl = ctl.0;
    let mut entries: Vec<Entry> = Vec::new();
    'outer: loop {
        // Apply every queued command.
        loop {
            match rx.try_recv() {
                Ok(Command::Attach {
                    token,
                    listener,
                    wake,
                }) => {
                    // Whatever arrived before the listener existed was not notified: look once.
                    wake.wake();
                    entries.push(Entry {
                        token,
                        listener,
                        wake,
                    });
                }
                Ok(Command::Detach { token }) => entries.retain(|e| e.token != token),
                Ok(Command::Stop) | Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                    break 'outer;
                }
                Err(std::sync::mpsc::TryRecvError::Empty) => break,
            }
        }
        let waitset = match WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
        {
            Ok(w) => w,
            Err(e) => {
                tracing::error!("port service thread: cannot create a WaitSet: {e:?}");
                std::thread::sleep(Duration::from_millis(100));
                continue;
            }
        };
        let Ok(ctl_guard) = waitset.attach_notification(&ctl) else {
            tracing::error!("port service thread: cannot attach its control listener");
            break;
        };
        let tick = if config.cleanup_interval.is_zero() {
            None
        } else {
            waitset.attach_interval(config.cleanup_interval).ok()
        };
        let mut guards = Vec::with_capacity(entries.len());
        for e in &entries {
            match waitset.attach_notification(&e.listener.0) {
                Ok(g) => guards.push(g),
                Err(err) => {
                    tracing::error!("port service thread: cannot attach a listener: {err:?}");
                }
            }
        }
        loop {
            let mut rebuild = false;
            let mut woke = false;
            let r = waitset.wait_and_process_once_with_timeout(
                |id| {
                    woke = true;
                    if id.has_event_from(&ctl_guard) {
                        let _ = ctl.try_wait(|_| {});
                        rebuild = true;
                        return CallbackProgression::Stop;
                    }
                    if let Some(t) = &tick
                        && id.has_event_from(t)
                    {
                        stats.cleanups.fetch_add(1, Ordering::Relaxed);
                        let removed = match node.lock() {
                            Ok(n) => n.try_cleanup_dead_nodes().cleanups,
                            Err(p) => p.into_inner().try_cleanup_dead_nodes().cleanups,
                        };
                        stats
                            .dead_nodes_removed
                            .fetch_add(removed, Ordering::Relaxed);
                        return CallbackProgression::Continue;
                    }
                    for (k, g) in guards.iter().enumerate() {
                        if id.has_event_from(g) {
                            let e = &entries[k];
                            // Drain first: a sample arriving after the drain brings its own
                            // notification, so none is lost.
                            let _ = e.listener.0.try_wait(|_| {});
                            stats.wakes.fetch_add(1, Ordering::Relaxed);
                            e.wake.wake();
                        }
                    }
                    CallbackProgression::Continue
                },
                STOP_POLL,
            );
            if woke {
                stats.wakeups.fetch_add(1, Ordering::Relaxed);
            }
            if stats.stop_requested.load(Ordering::Acquire) {
                break 'outer;
            }
            if rebuild {
                break;
            }
            if let Err(e) = r {
                tracing::error!("port service thread: WaitSet failed: {e:?}");
                std::thread::sleep(Duration::from_millis(10));
                break;
            }
        }
    }
    stats.running.store(false, Ordering::Release);
}
