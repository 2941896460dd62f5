//! Integration tests of the ports (one test binary, one module per topic).
//!
//! * `conformance`: a suite generic over [`conformance::Backend`] (how to make a `PortProvider`
//!   for a namespace and a connection table), run against `ShmPorts` and `ZenohPorts` in one
//!   process with one provider per "process role".
//! * `processes`: every port kind × topology between real processes (the `port-peer` example,
//!   driven through `test_kit::port_peer`), FIFO/LIFO/LAST semantics with exact loss counts, type
//!   mismatches, SIGKILL and restart of a publisher, a subscriber and a provider.
//! * `components`: two containers in two processes.
//! * `hot_path`: a counting allocator proves loan/send/receive/release allocate nothing.
//! * `in_process`: segment sizes, the port service thread's stop.
//! * `routed`: `RoutedPorts` sends each connection to its backend (and, without the `remote`
//!   feature, refuses one that needs Zenoh).
//! * `remote`: Zenoh between two network namespaces (root).
//! * `tls`: TLS with mutual authentication and access control, tried as an attacker would.
//!
//! Every test uses its own namespace and removes it at the end; waits are generous and nothing
//! asserts a duration.

mod components;
mod conformance;
mod hot_path;
mod in_process;
mod local;
mod processes;
#[cfg(feature = "remote")]
mod remote;
mod routed;
mod taps;
#[cfg(feature = "remote")]
mod tls;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicU64, Ordering};

use rt_executor::port::{
    InputPolicy, PayloadType, PortDecl, PortDirection, PortKind, PortPayload, RawPublisher,
    RawSubscriber, ServiceDecl,
};
use shm_ports::remove_namespace;
use test_kit::port_peer::{PortPeer, calc};

// ------------------------------------------------------------------------------------------
// Counting allocator (per thread, only while armed)
// ------------------------------------------------------------------------------------------

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

/// Counting on every thread (for the Zenoh measurements): armed, and the count.
static EVERY_THREAD: (std::sync::atomic::AtomicBool, AtomicU64) =
    (std::sync::atomic::AtomicBool::new(false), AtomicU64::new(0));

// SAFETY: forwards to the system allocator; the counters are const-initialised thread locals
// without destructors (touching them never allocates) and plain atomics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.with(|c| c.set(c.get() + 1));
        }
        if EVERY_THREAD.0.load(Ordering::Relaxed) {
            EVERY_THREAD.1.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.with(|c| c.set(c.get() + 1));
        }
        if EVERY_THREAD.0.load(Ordering::Relaxed) {
            EVERY_THREAD.1.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations made by the current thread while running `f`.
fn count_allocs(f: impl FnOnce()) -> u64 {
    ALLOCS.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
    f();
    ARMED.with(|a| a.set(false));
    ALLOCS.with(|c| c.get())
}

/// Allocations made by every thread of the process while running `f` (other tests running at
/// the same time add theirs: the figure is an upper bound).
#[cfg(feature = "remote")]
fn count_allocs_everywhere(f: impl FnOnce()) -> u64 {
    let before = EVERY_THREAD.1.load(Ordering::Relaxed);
    EVERY_THREAD.0.store(true, Ordering::Relaxed);
    f();
    EVERY_THREAD.0.store(false, Ordering::Relaxed);
    EVERY_THREAD.1.load(Ordering::Relaxed) - before
}

// ------------------------------------------------------------------------------------------
// Helpers
// ------------------------------------------------------------------------------------------

/// A namespace unique to this test run and test, removed when dropped.
struct Ns(String);

impl Ns {
    fn new(tag: &str) -> Ns {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let tag: String = tag
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .take(16)
            .collect();
        Ns(format!("t{}-{n}-{tag}", std::process::id()))
    }
}

impl Drop for Ns {
    fn drop(&mut self) {
        let _ = remove_namespace(&self.0);
    }
}

/// The `port-peer` program (an example of this package, built with its tests), checked to be
/// built with this test's features.
fn program() -> PathBuf {
    static CHECKED: std::sync::OnceLock<Result<PathBuf, String>> = std::sync::OnceLock::new();
    let checked = CHECKED.get_or_init(|| {
        let path = test_kit::port_peer::example("port-peer")?;
        let out = Command::new(&path)
            .arg("--built-with")
            .output()
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let got = String::from_utf8_lossy(&out.stdout).trim().to_string();
        let want = format!(
            "features={}",
            if cfg!(feature = "remote") {
                "remote"
            } else {
                ""
            }
        );
        if got == want {
            Ok(path)
        } else {
            Err(format!(
                "{} was built with other features ({got}, this test: {want}): run \
                 `cargo test -p opros-shm-ports` with the same features (it rebuilds the \
                 examples), not a single test target",
                path.display()
            ))
        }
    });
    checked.clone().unwrap_or_else(|e| panic!("{e}"))
}

/// Spawns `cmd` (the peer, or a command that runs it, such as `ip netns exec`) in namespace
/// `ns`; what it printed instead of `ready` otherwise.
fn try_spawn_with(mut cmd: Command, ns: &Ns, args: &[String]) -> Result<PortPeer, String> {
    cmd.arg("--ns").arg(&ns.0).args(args);
    PortPeer::spawn(cmd)
}

/// A port peer in namespace `ns`, or what it printed instead of `ready`.
fn try_spawn(ns: &Ns, args: &[String]) -> Result<PortPeer, String> {
    try_spawn_with(Command::new(program()), ns, args)
}

/// A port peer in namespace `ns`.
fn spawn(ns: &Ns, args: &[String]) -> PortPeer {
    match try_spawn(ns, args) {
        Ok(p) => p,
        Err(e) => panic!("peer {args:?} failed to start: {e}"),
    }
}

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn seq(a: u64, b: u64) -> Vec<u64> {
    (a..b).collect()
}

/// The `Calc` service port `name`.
fn calc(name: &str, dir: PortDirection) -> ServiceDecl {
    calc::decl(name, "Calc", dir)
}

fn decl(
    name: &str,
    kind: PortKind,
    dir: PortDirection,
    payload: PayloadType,
    policy: InputPolicy,
) -> PortDecl {
    PortDecl {
        name: name.into(),
        kind,
        direction: dir,
        payload,
        policy,
        max_len: 1,
    }
}

fn out_u64(name: &str) -> PortDecl {
    decl(
        name,
        PortKind::Data,
        PortDirection::Output,
        <u64 as PortPayload>::payload_type(),
        InputPolicy::default(),
    )
}

fn in_u64(name: &str, policy: InputPolicy) -> PortDecl {
    decl(
        name,
        PortKind::Data,
        PortDirection::Input,
        <u64 as PortPayload>::payload_type(),
        policy,
    )
}

fn send_u64(p: &mut dyn RawPublisher, v: u64) {
    let loan = p.loan(1).expect("loan");
    // SAFETY: the loan holds at least 8 bytes, 64-byte aligned, ours alone.
    unsafe { loan.ptr.cast::<u64>().as_ptr().write(v) };
    p.send(loan, 1).expect("send");
}

fn recv_all(s: &mut dyn RawSubscriber) -> Vec<u64> {
    let mut v = Vec::new();
    while let Some(x) = s.receive().expect("receive") {
        assert_eq!(x.bytes, 8);
        assert_eq!(
            x.ptr.as_ptr() as usize % 64,
            0,
            "payloads are 64-byte aligned"
        );
        // SAFETY: 8 readable bytes, aligned.
        v.push(unsafe { x.ptr.cast::<u64>().as_ptr().read() });
        s.release(x);
    }
    v
}
