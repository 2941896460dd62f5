//! Realtime setup of the process and of each executor thread, and what was actually obtained.
//!
//! Nothing here is fatal: where the system denies a request (an ordinary user without `rtprio`,
//! a small `memlock` limit), the run goes on, one clear warning per kind of denial names what was
//! denied and how to grant it, and [`RtObtained`] / [`HostReport`] state what the run really got.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::os::{self, OsError, RlimitResource};
use crate::spec::SchedPolicy;

/// What a thread asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ThreadRtRequest {
    /// Policy.
    pub policy: SchedPolicy,
    /// Priority (1..=99 for FIFO/RR).
    pub priority: u8,
    /// Core to pin to (`None`: not pinned).
    pub core: Option<usize>,
    /// Stack bytes to prefault before the first cycle.
    pub prefault_stack: usize,
}

/// What a thread obtained.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtObtained {
    /// Policy in effect, as the kernel reports it.
    pub policy: SchedPolicy,
    /// Priority in effect.
    pub priority: u8,
    /// Core it is pinned to (`None`: not pinned, or pinning was denied).
    pub core: Option<usize>,
    /// Stack bytes prefaulted.
    pub stack_prefaulted: usize,
    /// Kernel thread id.
    pub tid: i32,
    /// Each request that was denied, with the reason.
    pub denied: Vec<String>,
}

/// Process-wide facts that figures depend on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostReport {
    /// `uname -r` and `uname -v`.
    pub kernel: String,
    /// Whether the kernel is PREEMPT_RT.
    pub preempt_rt: bool,
    /// The kernel's preemption model (`none`, `voluntary`, `full`, `lazy`, `rt`), if known.
    #[serde(default)]
    pub preemption: Option<String>,
    /// CPU model.
    pub cpu: String,
    /// Online cores.
    pub online_cores: usize,
    /// Cores this process may use.
    pub allowed_cores: Vec<usize>,
    /// RT throttling share (0.95 = realtime threads may use 95 % of each period), `None` if off.
    pub rt_throttling: Option<f64>,
    /// Whether `mlockall` succeeded.
    pub memory_locked: bool,
    /// The PM QoS CPU latency request (µs) this process holds, if any ([`hold_cpu_latency`]).
    #[serde(default)]
    pub cpu_latency_us: Option<u32>,
    /// Warnings about what was denied.
    pub warnings: Vec<String>,
}

static WARNED_SCHED: AtomicBool = AtomicBool::new(false);
static WARNED_AFFINITY: AtomicBool = AtomicBool::new(false);
static WARNED_MLOCK: AtomicBool = AtomicBool::new(false);
static WARNED_PREEMPTION: AtomicBool = AtomicBool::new(false);

fn warn_once(flag: &AtomicBool, msg: &str) {
    if !flag.swap(true, Ordering::Relaxed) {
        tracing::warn!("{msg}");
    }
}

fn sched_denied_message(policy: SchedPolicy, priority: u8, e: &OsError) -> String {
    let (soft, _) = os::rlimit(RlimitResource::RtPrio);
    let limit = soft.map_or("unlimited".to_string(), |v| v.to_string());
    format!(
        "{policy} priority {priority} denied ({e}); RLIMIT_RTPRIO is {limit}. The thread runs as \
         SCHED_OTHER. Grant it with `@realtime - rtprio 99` in /etc/security/limits.conf (and add \
         the user to group realtime), `ulimit -r 99`, or `setcap cap_sys_nice+ep <binary>`."
    )
}

/// Applies `req` to the calling thread, returning what was obtained. Never fails: denials are
/// warned about once and listed in [`RtObtained::denied`].
pub fn apply_to_current_thread(req: &ThreadRtRequest) -> RtObtained {
    let mut denied = Vec::new();
    if let Err(e) = os::set_current_thread_scheduler(req.policy, req.priority) {
        let msg = sched_denied_message(req.policy, req.priority, &e);
        warn_once(&WARNED_SCHED, &msg);
        denied.push(msg);
    }
    let mut core = None;
    if let Some(c) = req.core {
        match os::pin_current_thread(c) {
            Ok(()) => core = Some(c),
            Err(e) => {
                let msg = format!(
                    "pinning to core {c} denied ({e}); allowed cores are {}. Check the \
                     process' cpuset (taskset, systemd CPUAffinity) or choose another core.",
                    core_list(&os::allowed_cores())
                );
                warn_once(&WARNED_AFFINITY, &msg);
                denied.push(msg);
            }
        }
    }
    let stack_prefaulted = if req.prefault_stack > 0 {
        os::prefault_stack(req.prefault_stack)
    } else {
        0
    };
    let (policy, priority) = os::current_thread_scheduler();
    RtObtained {
        policy,
        priority,
        core,
        stack_prefaulted,
        tid: os::current_tid(),
        denied,
    }
}

/// Process-wide setup: locks memory if asked, and reads the host facts.
pub fn setup_process(lock_memory: bool) -> HostReport {
    let mut warnings = Vec::new();
    let preemption = os::kernel_preemption();
    if let Some(p @ ("none" | "voluntary")) = preemption.as_deref() {
        let msg = format!(
            "the kernel's preemption model is '{p}': a task running kernel code is not \
             preempted, so a realtime thread woken on its core waits until it leaves the \
             kernel (up to milliseconds). Boot with preempt=full (a PREEMPT_DYNAMIC kernel) \
             or use a PREEMPT_RT kernel for realtime loops."
        );
        warn_once(&WARNED_PREEMPTION, &msg);
    }
    let mut memory_locked = false;
    if lock_memory {
        match os::lock_all_memory() {
            Ok(()) => memory_locked = true,
            Err(e) => {
                let (soft, _) = os::rlimit(RlimitResource::MemLock);
                let limit = soft.map_or("unlimited".to_string(), |v| format!("{} KiB", v / 1024));
                let msg = format!(
                    "mlockall denied ({e}); RLIMIT_MEMLOCK is {limit}. Pages may be swapped or \
                     faulted in during cycles. Grant it with `@realtime - memlock unlimited` in \
                     /etc/security/limits.conf or `setcap cap_ipc_lock+ep <binary>`."
                );
                warn_once(&WARNED_MLOCK, &msg);
                warnings.push(msg);
            }
        }
    }
    HostReport {
        kernel: os::kernel_version(),
        preempt_rt: os::kernel_is_preempt_rt(),
        preemption,
        cpu: os::cpu_model(),
        online_cores: os::online_cores(),
        allowed_cores: os::allowed_cores(),
        rt_throttling: os::rt_throttling(),
        memory_locked,
        cpu_latency_us: None,
        warnings,
    }
}

/// A PM QoS CPU latency request held by this process (see [`hold_cpu_latency`]); withdrawn when
/// dropped.
#[derive(Debug)]
pub struct CpuLatencyHold {
    _file: std::fs::File,
    us: u32,
}

impl CpuLatencyHold {
    /// The requested worst-case exit latency of an idle core, in µs.
    pub fn us(&self) -> u32 {
        self.us
    }
}

static WARNED_CPU_LATENCY: AtomicBool = AtomicBool::new(false);

/// Asks the kernel to keep every core out of idle states that take longer than `max` to leave,
/// for as long as the returned hold lives: what cyclictest does (`/dev/cpu_dma_latency`, 0 µs by
/// default). A realtime thread woken on an idle core otherwise first waits for the core to wake
/// up (measured here, on a VM whose idle cores halt: a woken iceoryx2 receiver's p50 fell from
/// 44 µs to 10–28 µs, over five runs, with the request at 0). The price is power: idle cores
/// poll. On denial (the device is root-only) one warning names how to grant it, and the error
/// is returned.
pub fn hold_cpu_latency(max: Duration) -> Result<CpuLatencyHold, String> {
    let us = max.as_micros().min(u32::MAX as u128) as u32;
    match os::open_cpu_latency_request(us) {
        Ok(f) => Ok(CpuLatencyHold { _file: f, us }),
        Err(e) => {
            let msg = format!(
                "the CPU latency request ({us} µs on /dev/cpu_dma_latency) was denied ({e}): idle \
                 cores may halt, and a thread woken on one waits for it to wake up. Run as root, \
                 or give the user write access to /dev/cpu_dma_latency (a udev rule); \
                 OPROS_CPU_LATENCY_US=off stops asking."
            );
            warn_once(&WARNED_CPU_LATENCY, &msg);
            Err(msg)
        }
    }
}

/// Core numbers as Linux writes them (`0-3,6`): ranges of consecutive cores, in order.
pub fn core_list(cores: &[usize]) -> String {
    let mut sorted = cores.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let start = sorted[i];
        while i + 1 < sorted.len() && sorted[i + 1] == sorted[i] + 1 {
            i += 1;
        }
        parts.push(if sorted[i] == start {
            start.to_string()
        } else {
            format!("{start}-{}", sorted[i])
        });
        i += 1;
    }
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(",")
    }
}

impl HostReport {
    /// One line for the head of a report.
    pub fn summary(&self) -> String {
        format!(
            "{} | {} cores ({} allowed) | kernel {} | PREEMPT_RT: {} | preemption: {} | mlockall: {} | RT throttling: {} | CPU latency request: {}",
            self.cpu,
            self.online_cores,
            core_list(&self.allowed_cores),
            self.kernel,
            if self.preempt_rt { "yes" } else { "no" },
            self.preemption.as_deref().unwrap_or("unknown"),
            if self.memory_locked { "yes" } else { "no" },
            self.rt_throttling
                .map_or("off".to_string(), |s| format!("{:.0} %", s * 100.0)),
            self.cpu_latency_us
                .map_or("none".to_string(), |us| format!("{us} µs")),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn core_lists_read_as_linux_writes_them() {
        assert_eq!(core_list(&[0, 1]), "0-1");
        assert_eq!(core_list(&[3, 0, 1, 2, 6]), "0-3,6");
        assert_eq!(core_list(&[5]), "5");
        assert_eq!(core_list(&[]), "none");
    }

    #[test]
    fn the_preemption_model_is_one_the_kernel_knows() {
        let p = os::kernel_preemption();
        assert!(
            matches!(
                p.as_deref(),
                None | Some("none" | "voluntary" | "full" | "lazy" | "rt")
            ),
            "{p:?}"
        );
        assert_eq!(setup_process(false).preemption, p);
        if os::kernel_is_preempt_rt() {
            assert_eq!(p.as_deref(), Some("rt"));
        }
    }

    #[test]
    fn obtained_reflects_the_kernel() {
        let r = std::thread::spawn(|| {
            apply_to_current_thread(&ThreadRtRequest {
                policy: SchedPolicy::Other,
                priority: 0,
                core: None,
                prefault_stack: 64 * 1024,
            })
        })
        .join()
        .unwrap();
        assert_eq!(r.policy, SchedPolicy::Other);
        assert!(r.denied.is_empty());
        assert!(r.stack_prefaulted >= 64 * 1024);
    }

    #[test]
    fn an_invalid_request_is_reported_not_fatal() {
        let r = std::thread::spawn(|| {
            apply_to_current_thread(&ThreadRtRequest {
                policy: SchedPolicy::Fifo,
                priority: 0, // invalid for SCHED_FIFO: EINVAL
                core: Some(100_000),
                prefault_stack: 0,
            })
        })
        .join()
        .unwrap();
        assert_eq!(r.denied.len(), 2);
        assert_eq!(r.core, None);
    }
}
