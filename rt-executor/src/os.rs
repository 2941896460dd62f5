//! Every raw operating-system call of the executor lives here.
//!
//! Each function is a thin, safe wrapper over one POSIX/Linux call and reports failure as an
//! [`OsError`] carrying the errno, so that callers decide whether a denial is fatal or a warning.

use std::time::Duration;

use crate::spec::SchedPolicy;

/// An operating-system call failed with this errno.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OsError {
    /// Name of the call that failed.
    pub call: &'static str,
    /// The errno it returned.
    pub errno: i32,
}

impl OsError {
    fn last(call: &'static str) -> Self {
        OsError {
            call,
            errno: std::io::Error::last_os_error().raw_os_error().unwrap_or(0),
        }
    }

    /// Whether the call was refused for lack of privilege (EPERM or EACCES).
    pub fn is_permission(&self) -> bool {
        self.errno == libc::EPERM || self.errno == libc::EACCES
    }
}

impl std::fmt::Display for OsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} failed: {}",
            self.call,
            std::io::Error::from_raw_os_error(self.errno)
        )
    }
}

impl std::error::Error for OsError {}

/// Reads `CLOCK_MONOTONIC`, in nanoseconds (served by the vDSO: no system call). Typed as
/// [`MonoTime::now`](crate::time::MonoTime::now).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The CPU-time clock of one thread of this process (`pthread_getcpuclockid`): the time the
/// kernel has accounted to that thread, readable from any thread of the process while the thread
/// lives. Reading it is a system call (the vDSO serves only the wall clocks).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ThreadCpuClock(libc::clockid_t);

impl ThreadCpuClock {
    /// The calling thread's CPU-time clock.
    pub fn current() -> Result<ThreadCpuClock, OsError> {
        let mut id: libc::clockid_t = 0;
        // SAFETY: pthread_self() is the calling thread, alive during the call; `id` is writable.
        let rc = unsafe { libc::pthread_getcpuclockid(libc::pthread_self(), &mut id) };
        if rc == 0 {
            Ok(ThreadCpuClock(id))
        } else {
            Err(OsError {
                call: "pthread_getcpuclockid",
                errno: rc,
            })
        }
    }

    /// The CPU-time clock of thread `tid` (a kernel thread id, as `gettid` gives) of this
    /// process, built as the kernel encodes per-thread CPU clocks (`MAKE_THREAD_CPUCLOCK`:
    /// `(!tid << 3) | CPUCLOCK_PERTHREAD | CPUCLOCK_SCHED`), which is what
    /// `pthread_getcpuclockid` returns on Linux. Reading it fails once the thread has ended.
    pub fn of_tid(tid: i32) -> ThreadCpuClock {
        ThreadCpuClock((!tid << 3) | 6)
    }

    /// The raw clock id (to keep it in an atomic).
    pub fn raw(self) -> i32 {
        self.0
    }

    /// A clock from an id [`ThreadCpuClock::raw`] gave.
    pub fn from_raw(id: i32) -> ThreadCpuClock {
        ThreadCpuClock(id)
    }

    /// CPU time the thread has used, in nanoseconds; `None` once the thread has ended (the kernel
    /// refuses the clock with EINVAL).
    pub fn now_ns(self) -> Option<u64> {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; an invalid clock id yields EINVAL, not
        // memory unsafety.
        let rc = unsafe { libc::clock_gettime(self.0, &mut ts) };
        (rc == 0).then(|| ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64)
    }
}

/// Sleeps until the absolute `CLOCK_MONOTONIC` time `ns` nanoseconds (`clock_nanosleep` with
/// `TIMER_ABSTIME`; a [`MonoTime`](crate::time::MonoTime) gives them with `as_nanos`).
/// Interruptions by signals are resumed; returns at once if `ns` has passed.
pub fn sleep_until_ns(ns: u64) {
    let ts = libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; with TIMER_ABSTIME the remainder pointer may be null.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Sleeps until the absolute `CLOCK_MONOTONIC` time `ns`, or until `word` no longer holds `seen`
/// (another thread changed it and called [`wake_sleepers`]). Returns whether it was woken before
/// `ns`.
///
/// One `futex(FUTEX_WAIT_BITSET)` with an absolute monotonic timeout: the same hrtimer and the
/// same single system call as `clock_nanosleep(TIMER_ABSTIME)`, but a stop request can end it at
/// once instead of after a whole period. Written against the system call because no crate offers
/// an absolute-deadline futex wait without allocating or locking.
pub fn sleep_until_ns_or_woken(ns: u64, word: &std::sync::atomic::AtomicU32, seen: u32) -> bool {
    use std::sync::atomic::Ordering;
    let ts = libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        if word.load(Ordering::Acquire) != seen {
            return true;
        }
        // SAFETY: `word` is a live, aligned 32-bit atomic for the duration of the call; `ts` is a
        // valid timespec; FUTEX_WAIT_BITSET takes an absolute CLOCK_MONOTONIC timeout (without
        // FUTEX_CLOCK_REALTIME); the other pointers are unused by this operation.
        let rc = unsafe {
            libc::syscall(
                libc::SYS_futex,
                word.as_ptr(),
                libc::FUTEX_WAIT_BITSET | libc::FUTEX_PRIVATE_FLAG,
                seen,
                &ts as *const libc::timespec,
                std::ptr::null::<u32>(),
                libc::FUTEX_BITSET_MATCH_ANY,
            )
        };
        if rc == 0 {
            // Woken (or spuriously): the word tells which.
            if word.load(Ordering::Acquire) != seen {
                return true;
            }
            continue;
        }
        match std::io::Error::last_os_error().raw_os_error() {
            Some(libc::ETIMEDOUT) => return false,
            // The word changed before the kernel compared it.
            Some(libc::EAGAIN) => return true,
            // EINTR: resume; anything else (ENOSYS on an exotic kernel): fall back to a plain
            // sleep, which still ends at `ns`.
            Some(libc::EINTR) => {}
            _ => {
                sleep_until_ns(ns);
                return word.load(Ordering::Acquire) != seen;
            }
        }
    }
}

/// Wakes every thread in [`sleep_until_ns_or_woken`] on `word`; the caller changes `word` first.
pub fn wake_sleepers(word: &std::sync::atomic::AtomicU32) {
    // SAFETY: `word` is a live, aligned 32-bit atomic; FUTEX_WAKE reads no other argument.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE | libc::FUTEX_PRIVATE_FLAG,
            i32::MAX,
        );
    }
}

/// Sleeps for a relative duration on `CLOCK_MONOTONIC`.
pub fn sleep_for(d: Duration) {
    let d = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
    sleep_until_ns(monotonic_ns().saturating_add(d));
}

fn sched_param(policy: SchedPolicy, priority: u8) -> (libc::c_int, libc::sched_param) {
    let (pol, prio) = match policy {
        SchedPolicy::Other => (libc::SCHED_OTHER, 0),
        SchedPolicy::Fifo => (libc::SCHED_FIFO, i32::from(priority)),
        SchedPolicy::RoundRobin => (libc::SCHED_RR, i32::from(priority)),
    };
    (
        pol,
        libc::sched_param {
            sched_priority: prio,
        },
    )
}

/// Applies a scheduling policy and priority to the calling thread.
pub fn set_current_thread_scheduler(policy: SchedPolicy, priority: u8) -> Result<(), OsError> {
    let (pol, param) = sched_param(policy, priority);
    // SAFETY: pthread_self() is the calling thread; `param` is a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), pol, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(OsError {
            call: "pthread_setschedparam",
            errno: rc,
        })
    }
}

/// Applies a scheduling policy and priority to another thread of this process, by kernel tid.
pub fn set_thread_scheduler(tid: i32, policy: SchedPolicy, priority: u8) -> Result<(), OsError> {
    let (pol, param) = sched_param(policy, priority);
    // SAFETY: `param` is a valid sched_param; an unknown tid yields ESRCH, not memory unsafety.
    let rc = unsafe { libc::sched_setscheduler(tid, pol, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(OsError::last("sched_setscheduler"))
    }
}

/// Applies a scheduling policy and priority to a thread by its pthread handle. Unlike the tid,
/// the handle exists as soon as `pthread_create` returns, before the new thread has run: a
/// spawner uses it so that a thread never runs a single instruction under the wrong policy.
pub fn set_pthread_scheduler(
    thread: libc::pthread_t,
    policy: SchedPolicy,
    priority: u8,
) -> Result<(), OsError> {
    let (pol, param) = sched_param(policy, priority);
    // SAFETY: `thread` is the handle of a live thread of this process (its JoinHandle is held
    // by the caller, so it cannot have been joined); `param` is a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(thread, pol, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(OsError {
            call: "pthread_setschedparam",
            errno: rc,
        })
    }
}

/// The CPU set holding `core` alone (EINVAL, named after `call`, beyond `CPU_SETSIZE`).
fn one_core_set(core: usize, call: &'static str) -> Result<libc::cpu_set_t, OsError> {
    if core >= libc::CPU_SETSIZE as usize {
        return Err(OsError {
            call,
            errno: libc::EINVAL,
        });
    }
    // SAFETY: cpu_set_t is plain data; zeroed is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `core` < CPU_SETSIZE, checked above.
    unsafe { libc::CPU_SET(core, &mut set) };
    Ok(set)
}

/// Pins a thread to one CPU core by its pthread handle (see [`set_pthread_scheduler`]).
pub fn pin_pthread(thread: libc::pthread_t, core: usize) -> Result<(), OsError> {
    let set = one_core_set(core, "pthread_setaffinity_np")?;
    // SAFETY: `thread` is a live thread's handle (see above); `set` is a valid cpu_set_t.
    let rc = unsafe {
        libc::pthread_setaffinity_np(thread, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(OsError {
            call: "pthread_setaffinity_np",
            errno: rc,
        })
    }
}

/// Reads the calling thread's scheduling policy and priority as the kernel reports them.
pub fn current_thread_scheduler() -> (SchedPolicy, u8) {
    let mut pol: libc::c_int = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: both out-pointers are valid for writes.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut pol, &mut param) };
    if rc != 0 {
        return (SchedPolicy::Other, 0);
    }
    let policy = match pol {
        libc::SCHED_FIFO => SchedPolicy::Fifo,
        libc::SCHED_RR => SchedPolicy::RoundRobin,
        _ => SchedPolicy::Other,
    };
    (policy, param.sched_priority.clamp(0, 99) as u8)
}

/// Pins the calling thread to one CPU core.
pub fn pin_current_thread(core: usize) -> Result<(), OsError> {
    // tid 0 is the calling thread for sched_setaffinity.
    pin_thread(0, core)
}

/// Pins a thread of this process (by kernel tid; 0: the calling thread) to one CPU core.
pub fn pin_thread(tid: i32, core: usize) -> Result<(), OsError> {
    let set = one_core_set(core, "sched_setaffinity")?;
    // SAFETY: `set` is a valid cpu_set_t of the given size; an unknown tid yields ESRCH.
    let rc = unsafe { libc::sched_setaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Ok(())
    } else {
        Err(OsError::last("sched_setaffinity"))
    }
}

/// Removes a pinning: lets the calling thread run on every core of the process' mask.
pub fn unpin_current_thread(cores: &[usize]) -> Result<(), OsError> {
    // SAFETY: cpu_set_t is plain data; zeroed is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cores.iter().filter(|&&c| c < libc::CPU_SETSIZE as usize) {
        // SAFETY: `c` < CPU_SETSIZE, filtered above.
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    // SAFETY: pid 0 is the calling thread; `set` is a valid cpu_set_t of the given size.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Ok(())
    } else {
        Err(OsError::last("sched_setaffinity"))
    }
}

/// The cores this process may run on (its affinity mask), in ascending order.
pub fn allowed_cores() -> Vec<usize> {
    // SAFETY: cpu_set_t is plain data; zeroed is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: pid 0 is the calling thread; `set` is valid for writes of its size.
    let rc =
        unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return (0..online_cores()).collect();
    }
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: `c` < CPU_SETSIZE by the range.
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

/// Number of online CPU cores.
pub fn online_cores() -> usize {
    // SAFETY: sysconf has no memory-safety preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if n < 1 { 1 } else { n as usize }
}

/// The core the calling thread runs on right now.
pub fn current_core() -> Option<usize> {
    // SAFETY: sched_getcpu has no preconditions.
    let c = unsafe { libc::sched_getcpu() };
    (c >= 0).then_some(c as usize)
}

/// The kernel thread id of the calling thread.
pub fn current_tid() -> i32 {
    // SAFETY: gettid has no preconditions.
    unsafe { libc::gettid() }
}

/// Locks all current and future pages of the process in RAM (`mlockall`).
pub fn lock_all_memory() -> Result<(), OsError> {
    // SAFETY: mlockall has no memory-safety preconditions.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Ok(())
    } else {
        Err(OsError::last("mlockall"))
    }
}

/// Opens a PM QoS CPU latency request (`/dev/cpu_dma_latency`) of `us` microseconds: while the
/// returned file stays open, the kernel keeps every core out of idle states whose exit latency
/// exceeds it (0: idle cores poll instead of halting). Closing the file withdraws the request.
pub fn open_cpu_latency_request(us: u32) -> std::io::Result<std::fs::File> {
    use std::io::Write as _;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")?;
    // The kernel takes a binary s32 (or a hex string).
    f.write_all(&(us.min(i32::MAX as u32) as i32).to_ne_bytes())?;
    Ok(f)
}

/// Touches `bytes` of the calling thread's stack so that its pages are mapped (and, after
/// `mlockall`, resident) before the first cycle. Returns the number of bytes touched.
#[inline(never)]
pub fn prefault_stack(bytes: usize) -> usize {
    const CHUNK: usize = 16 * 1024;
    #[inline(never)]
    fn touch(remaining: usize) -> usize {
        let mut buf = [0u8; CHUNK];
        // Write every page of the chunk so the kernel has to map it.
        let mut i = 0;
        while i < CHUNK {
            // SAFETY: `i` < CHUNK, so the pointer is inside `buf`.
            unsafe { std::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
            i += 4096;
        }
        std::hint::black_box(&buf);
        if remaining > CHUNK {
            CHUNK + touch(remaining - CHUNK)
        } else {
            CHUNK
        }
    }
    touch(bytes)
}

/// A resource limit: (soft, hard); `None` means unlimited.
pub fn rlimit(resource: RlimitResource) -> (Option<u64>, Option<u64>) {
    let res = match resource {
        RlimitResource::RtPrio => libc::RLIMIT_RTPRIO,
        RlimitResource::MemLock => libc::RLIMIT_MEMLOCK,
    };
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `lim` is valid for writes.
    let rc = unsafe { libc::getrlimit(res, &mut lim) };
    if rc != 0 {
        return (None, None);
    }
    let conv = |v: libc::rlim_t| (v != libc::RLIM_INFINITY).then_some(v);
    (conv(lim.rlim_cur), conv(lim.rlim_max))
}

/// The resource limits the realtime setup cares about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RlimitResource {
    /// `RLIMIT_RTPRIO`: the highest realtime priority an unprivileged process may request.
    RtPrio,
    /// `RLIMIT_MEMLOCK`: how much memory may be locked.
    MemLock,
}

/// Whether the running kernel is PREEMPT_RT (`/sys/kernel/realtime` is 1, or `uname -v` says so).
pub fn kernel_is_preempt_rt() -> bool {
    if let Ok(s) = std::fs::read_to_string("/sys/kernel/realtime")
        && s.trim() == "1"
    {
        return true;
    }
    kernel_version().contains("PREEMPT_RT")
}

/// The kernel's preemption model: `none`, `voluntary`, `full`, `lazy` or `rt`, from (in this
/// order) PREEMPT_RT, `/sys/kernel/debug/sched/preempt` (the chosen model of a PREEMPT_DYNAMIC
/// kernel), `preempt=` on the kernel command line, the kernel configuration (`/proc/config.gz`
/// or `/boot/config-<release>`); `None` if none of them tells.
pub fn kernel_preemption() -> Option<String> {
    if kernel_is_preempt_rt() {
        return Some("rt".into());
    }
    if let Ok(s) = std::fs::read_to_string("/sys/kernel/debug/sched/preempt")
        && let Some(m) = s
            .split_whitespace()
            .find(|w| w.starts_with('(') && w.ends_with(')'))
    {
        return Some(m.trim_matches(|c| c == '(' || c == ')').to_string());
    }
    if let Ok(cmdline) = std::fs::read_to_string("/proc/cmdline")
        && let Some(v) = cmdline
            .split_whitespace()
            .take_while(|w| *w != "--")
            .find_map(|w| w.strip_prefix("preempt="))
    {
        return Some(v.to_string());
    }
    let config = read_kernel_config()?;
    let set = |k: &str| config.lines().any(|l| l.trim() == format!("{k}=y"));
    [
        ("CONFIG_PREEMPT_RT", "rt"),
        ("CONFIG_PREEMPT_LAZY", "lazy"),
        ("CONFIG_PREEMPT", "full"),
        ("CONFIG_PREEMPT_VOLUNTARY", "voluntary"),
        ("CONFIG_PREEMPT_NONE", "none"),
    ]
    .into_iter()
    .find(|(k, _)| set(k))
    .map(|(_, v)| v.to_string())
}

fn read_kernel_config() -> Option<String> {
    use std::io::Read as _;
    if let Ok(f) = std::fs::File::open("/proc/config.gz") {
        let mut s = String::new();
        if flate2::read::GzDecoder::new(f)
            .read_to_string(&mut s)
            .is_ok()
        {
            return Some(s);
        }
    }
    let release = kernel_version().split(' ').next()?.to_string();
    std::fs::read_to_string(format!("/boot/config-{release}")).ok()
}

/// `uname -r` and `uname -v` joined by a space.
pub fn kernel_version() -> String {
    // SAFETY: utsname is plain data; zeroed is a valid value.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is valid for writes.
    if unsafe { libc::uname(&mut u) } != 0 {
        return String::from("unknown");
    }
    let field = |f: &[libc::c_char]| {
        let bytes: Vec<u8> = f
            .iter()
            .take_while(|&&c| c != 0)
            .map(|&c| c as u8)
            .collect();
        String::from_utf8_lossy(&bytes).into_owned()
    };
    format!("{} {}", field(&u.release), field(&u.version))
}

/// The CPU model name from `/proc/cpuinfo`.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| String::from("unknown"))
}

/// Whether RT throttling is active (`/proc/sys/kernel/sched_rt_runtime_us` not -1), and its share.
pub fn rt_throttling() -> Option<f64> {
    let rt = std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us").ok()?;
    let period = std::fs::read_to_string("/proc/sys/kernel/sched_rt_period_us").ok()?;
    let rt: i64 = rt.trim().parse().ok()?;
    let period: i64 = period.trim().parse().ok()?;
    if rt < 0 || period <= 0 {
        None
    } else {
        Some(rt as f64 / period as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_is_monotonic_and_sleep_until_reaches_target() {
        let a = monotonic_ns();
        let target = a + 2_000_000;
        sleep_until_ns(target);
        let b = monotonic_ns();
        assert!(b >= target);
    }

    #[test]
    fn allowed_cores_are_online() {
        let cores = allowed_cores();
        assert!(!cores.is_empty());
        assert!(cores.iter().all(|&c| c < libc::CPU_SETSIZE as usize));
    }

    #[test]
    fn pinning_moves_the_thread() {
        let cores = allowed_cores();
        let last = *cores.last().unwrap();
        std::thread::spawn(move || {
            pin_current_thread(last).unwrap();
            assert_eq!(current_core(), Some(last));
        })
        .join()
        .unwrap();
    }

    #[test]
    fn prefault_touches_at_least_what_was_asked() {
        assert!(prefault_stack(100 * 1024) >= 100 * 1024);
    }

    #[test]
    fn out_of_range_core_is_an_error_not_a_panic() {
        let e = pin_current_thread(100_000).unwrap_err();
        assert_eq!(e.errno, libc::EINVAL);
    }
}
