//! What every topic shares: the counting allocator, the serialising lock, a container that does
//! not lock memory, periodic modes, waiting for a state, and a component that records a trace.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rt_executor::{
    Callback, Component, ComponentResult, Container, ContainerConfig, Context, ExecutionMode,
    PeriodicSpec,
};

// ------------------------------------------------------------------------------------------
// Counting allocator (per thread)
// ------------------------------------------------------------------------------------------

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: delegates to the system allocator; the counter is a const-initialised thread-local
// Cell, which never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

pub(crate) fn thread_allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

// ------------------------------------------------------------------------------------------
// Helpers
// ------------------------------------------------------------------------------------------

/// Tests that run executors take this lock: on a 2-core machine, realtime threads of parallel
/// tests (some spin on purpose) would starve each other and turn every test into a timing test.
static SERIAL: Mutex<()> = Mutex::new(());

pub(crate) fn serial() -> std::sync::MutexGuard<'static, ()> {
    match SERIAL.lock() {
        Ok(g) => g,
        Err(p) => p.into_inner(),
    }
}

/// A container that does not lock memory (tests run in parallel in one process).
pub(crate) fn container() -> Container {
    Container::new(ContainerConfig {
        lock_memory: false,
        prefault_stack: 64 * 1024,
        ..ContainerConfig::default()
    })
}

pub(crate) fn periodic(period_us: u64, priority: u8) -> ExecutionMode {
    // SCHED_OTHER keeps the test suite polite on a shared 2-core machine; the scheduling policy
    // does not change the cycle's logic. Executors with FIFO are exercised by the examples and
    // benchmarks.
    let mut p = PeriodicSpec::new(Duration::from_micros(period_us), priority);
    p.policy = rt_executor::SchedPolicy::Other;
    p.priority = 0;
    // These tests are about the cycle, not deadlines: a late cycle on a busy machine is counted,
    // never acted upon.
    p.on_overrun = rt_executor::MigrationPolicy::Ignore;
    let _ = priority;
    ExecutionMode::Periodic(p)
}

pub(crate) fn wait_until(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let start = std::time::Instant::now();
    while start.elapsed() < timeout {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    f()
}

pub(crate) type Trace = Arc<Mutex<Vec<(String, Callback, u64)>>>;

pub(crate) struct Tracer {
    pub(crate) name: &'static str,
    pub(crate) trace: Trace,
}

impl Tracer {
    fn log(&self, cb: Callback, ctx: &Context) {
        self.trace
            .lock()
            .unwrap()
            .push((self.name.to_string(), cb, ctx.cycle().index));
    }
}

impl Component for Tracer {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Initialize, ctx);
        Ok(())
    }
    fn on_start(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Start, ctx);
        Ok(())
    }
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Execute, ctx);
        Ok(())
    }
    fn on_update(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Update, ctx);
        Ok(())
    }
    fn on_stop(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Stop, ctx);
        Ok(())
    }
    fn on_destroy(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Destroy, ctx);
        Ok(())
    }
}

/// A periodic member that does a little work in both phases and nothing else.
pub(crate) struct Quiet(pub(crate) u64);
impl Component for Quiet {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        self.0 ^= ctx.cycle().release.as_nanos();
        Ok(())
    }
    fn on_update(&mut self, _: &mut Context) -> ComponentResult {
        self.0 = self.0.rotate_left(1);
        Ok(())
    }
}
