//! The paper's benchmark row: copying one million ints into another vector.
//!
//! On a thread scheduled like the senders (`SCHED_FIFO` 80, core 0), one copy per period (the
//! period of the 1:1 copy-in cells, so that the caches are in the same state as when a sender
//! copies its `Vec` into a loan), `dst.copy_from_slice(&src)` into a vector allocated and
//! touched beforehand (a copy, not an allocation).

use std::time::Duration;

use latency_tests::probes::MILLION;
use rt_executor::MonoTime;
use rt_executor::realtime::{ThreadRtRequest, apply_to_current_thread};
use rt_executor::spec::SchedPolicy;

use crate::analysis::{self, Series};
use crate::profile::{SENDER_CORE, SENDER_PRIORITY};

/// Measures `samples` copies, one per `period`, after `warmup` discarded ones. Returns the
/// copies and what the thread obtained.
pub fn run(warmup: usize, samples: usize, period: Duration) -> (Series, String) {
    let handle = std::thread::Builder::new()
        .name("copy-bench".into())
        .spawn(move || {
            let o = apply_to_current_thread(&ThreadRtRequest {
                policy: SchedPolicy::Fifo,
                priority: SENDER_PRIORITY,
                core: Some(SENDER_CORE),
                prefault_stack: 256 * 1024,
            });
            let src: Vec<i32> = (0..MILLION as i32).collect();
            let mut dst = vec![1i32; MILLION];
            dst.fill(0);
            let mut h = analysis::histogram();
            let p = period.as_nanos() as u64;
            let first = MonoTime::now().as_nanos() / p + 1;
            for i in 0..warmup + samples {
                rt_executor::os::sleep_until_ns((first + i as u64) * p);
                let t0 = MonoTime::now();
                dst.copy_from_slice(&src);
                std::hint::black_box(&mut dst);
                let t1 = MonoTime::now();
                if i >= warmup {
                    let _ = h.record(t1.saturating_since(t0).as_nanos().max(1) as u64);
                }
            }
            let obtained = format!(
                "{} {} core {}",
                o.policy,
                o.priority,
                o.core.map_or("none".to_string(), |c| c.to_string())
            );
            (Series { hist: h, lost: 0 }, obtained)
        });
    match handle.map(|h| h.join()) {
        Ok(Ok(r)) => r,
        _ => (Series::default(), "copy benchmark thread failed".into()),
    }
}
