//! Statistics: pre-sized HDR histograms recorded without allocation, and counters.
//!
//! The thread that runs a cycle records into *live* histograms it owns. Every
//! [`STATS_PUBLISH_INTERVAL`] (and when the executor stops) it copies them into the input side of
//! a triple buffer and publishes; a reader on another thread takes the latest published copy.
//! Neither side ever waits for the other, and no step allocates: the copy is a `memcpy` between
//! histograms of identical configuration.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

use crate::time::MonoTime;

/// Lowest value tracked (1 ns).
pub const HIST_LOW_NS: u64 = 1;
/// Highest value tracked (10 s); larger values are clamped to it.
pub const HIST_HIGH_NS: u64 = 10_000_000_000;
/// Significant decimal digits kept (0.1 % precision).
pub const HIST_SIGFIG: u8 = 3;
/// How often the recording thread publishes a copy of its histograms.
pub const STATS_PUBLISH_INTERVAL: Duration = Duration::from_millis(200);

/// A fresh histogram of nanoseconds with the platform's bounds.
pub fn new_histogram() -> Histogram<u64> {
    match Histogram::new_with_bounds(HIST_LOW_NS, HIST_HIGH_NS, HIST_SIGFIG) {
        Ok(h) => h,
        // The bounds are constants that hdrhistogram accepts (low ≥ 1, high ≥ 2·low, sigfig ≤ 5).
        Err(e) => unreachable!("constant histogram bounds rejected: {e:?}"),
    }
}

/// Percentiles of a histogram of nanoseconds, in microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Samples.
    pub count: u64,
    /// Smallest value.
    pub min_us: f64,
    /// Mean.
    pub avg_us: f64,
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest value.
    pub max_us: f64,
}

impl LatencySummary {
    /// Summarises a histogram of nanoseconds.
    pub fn of(h: &Histogram<u64>) -> LatencySummary {
        if h.is_empty() {
            return LatencySummary::default();
        }
        let us = |ns: u64| ns as f64 / 1_000.0;
        LatencySummary {
            count: h.len(),
            min_us: us(h.min()),
            avg_us: h.mean() / 1_000.0,
            p50_us: us(h.value_at_quantile(0.50)),
            p90_us: us(h.value_at_quantile(0.90)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
        }
    }
}

impl std::fmt::Display for LatencySummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "min {:.1} avg {:.1} p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1} µs (n={})",
            self.min_us,
            self.avg_us,
            self.p50_us,
            self.p99_us,
            self.p999_us,
            self.max_us,
            self.count
        )
    }
}

/// A set of histograms that can be copied into another of the same configuration without
/// allocating.
pub trait HistogramSet: Clone + Send + 'static {
    /// Overwrites `self` with `other`.
    fn copy_from(&mut self, other: &Self);
}

fn copy_hist(dst: &mut Histogram<u64>, src: &Histogram<u64>) {
    dst.reset();
    // Same bounds on both sides: `add` into an empty histogram is a memcpy and cannot fail.
    let _ = dst.add(src);
}

/// Histograms of one executor.
#[derive(Clone)]
pub struct ExecutorHistograms {
    /// Wakeup latency: actual start of a cycle − its release (ns).
    pub wakeup: Histogram<u64>,
    /// Cycle time: end of the last `on_update` − start of the cycle (ns).
    pub cycle: Histogram<u64>,
}

impl Default for ExecutorHistograms {
    fn default() -> Self {
        ExecutorHistograms {
            wakeup: new_histogram(),
            cycle: new_histogram(),
        }
    }
}

impl HistogramSet for ExecutorHistograms {
    fn copy_from(&mut self, other: &Self) {
        copy_hist(&mut self.wakeup, &other.wakeup);
        copy_hist(&mut self.cycle, &other.cycle);
    }
}

/// Histograms of one component.
#[derive(Clone)]
pub struct ComponentHistograms {
    /// Time spent in `on_execute` (ns).
    pub execute: Histogram<u64>,
    /// Time spent in `on_update` (ns).
    pub update: Histogram<u64>,
}

impl Default for ComponentHistograms {
    fn default() -> Self {
        ComponentHistograms {
            execute: new_histogram(),
            update: new_histogram(),
        }
    }
}

impl HistogramSet for ComponentHistograms {
    fn copy_from(&mut self, other: &Self) {
        copy_hist(&mut self.execute, &other.execute);
        copy_hist(&mut self.update, &other.update);
    }
}

/// The recording side: owned by whichever thread runs the cycle.
pub struct Recorder<H: HistogramSet> {
    live: H,
    input: triple_buffer::Input<H>,
    last_publish: MonoTime,
}

/// The reading side: any thread, never blocks the recorder.
pub struct Reader<H: HistogramSet> {
    output: Mutex<triple_buffer::Output<H>>,
}

/// A recorder and its reader, both pre-sized.
pub fn channel<H: HistogramSet + Default>() -> (Recorder<H>, Reader<H>) {
    let initial = H::default();
    let (input, output) = triple_buffer::triple_buffer(&initial);
    (
        Recorder {
            live: initial,
            input,
            last_publish: MonoTime::ZERO,
        },
        Reader {
            output: Mutex::new(output),
        },
    )
}

impl<H: HistogramSet> Recorder<H> {
    /// The live histograms, to record into.
    #[inline]
    pub fn live(&mut self) -> &mut H {
        &mut self.live
    }

    /// Publishes a copy if [`STATS_PUBLISH_INTERVAL`] has passed since the last one (or `force`).
    #[inline]
    pub fn maybe_publish(&mut self, now: MonoTime, force: bool) {
        if force || now.saturating_since(self.last_publish) >= STATS_PUBLISH_INTERVAL {
            self.input.input_buffer_mut().copy_from(&self.live);
            self.input.publish();
            self.last_publish = now;
        }
    }
}

impl<H: HistogramSet> Reader<H> {
    /// Runs `f` on the latest published copy. Only readers contend for the lock, never the
    /// recording thread.
    pub fn read<R>(&self, f: impl FnOnce(&H) -> R) -> R {
        let mut out = match self.output.lock() {
            Ok(g) => g,
            Err(poisoned) => poisoned.into_inner(),
        };
        f(out.read())
    }
}

/// Adds one to a counter (each counter has a single writer at a time; relaxed is enough).
#[inline]
pub fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

/// A counter a component defines for itself (`Context::counter`), reported by name beside the
/// platform's counters. Incrementing it is one relaxed atomic add: no allocation, no lock.
#[derive(Debug, Clone, Default)]
pub struct Counter(std::sync::Arc<AtomicU64>);

impl Counter {
    /// Adds one.
    #[inline]
    pub fn incr(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }

    /// Adds `n`.
    #[inline]
    pub fn add(&self, n: u64) {
        self.0.fetch_add(n, Ordering::Relaxed);
    }

    /// Sets the value (for gauges).
    #[inline]
    pub fn set(&self, v: u64) {
        self.0.store(v, Ordering::Relaxed);
    }

    /// The value.
    pub fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// A component's own counters by name, shared between its context and reports.
pub type CounterRegistry = std::sync::Arc<Mutex<Vec<(String, Counter)>>>;

/// Per-component counters, readable at any time.
#[derive(Debug, Default)]
pub struct ComponentCounters {
    /// `on_execute` calls.
    pub executions: AtomicU64,
    /// `on_update` calls.
    pub updates: AtomicU64,
    /// Deadline misses: cycles in which the component finished after its deadline, whatever the
    /// cause (its own overrun, a host stall, an earlier member).
    pub deadline_misses: AtomicU64,
    /// Cycles in which `on_execute` + `on_update` took longer than the budget.
    pub over_budget: AtomicU64,
    /// Callbacks that returned an error.
    pub errors: AtomicU64,
    /// Callbacks that panicked.
    pub panics: AtomicU64,
    /// Events handed to `on_event`.
    pub events: AtomicU64,
    /// Events discarded because the component was not Active (or had just failed).
    pub events_dropped: AtomicU64,
    /// Service requests handed to `on_request`.
    pub requests: AtomicU64,
    /// Requests rejected (not Active, failed, or left without a response).
    pub requests_rejected: AtomicU64,
    /// Cycles skipped because the component was busy elsewhere (an event handler or a lifecycle
    /// request) until its deadline.
    pub contention_skips: AtomicU64,
    /// Passive triggers (on_execute runs caused by a port or a call).
    pub triggers: AtomicU64,
    /// Overruns: deadline misses the monitor attributed to this component's own CPU time, one per
    /// entry of the report's `overruns[]` (see [`crate::report`]).
    pub overruns: AtomicU64,
}

/// A copy of [`ComponentCounters`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ComponentCountersSnapshot {
    /// See [`ComponentCounters::executions`].
    pub executions: u64,
    /// See [`ComponentCounters::updates`].
    pub updates: u64,
    /// See [`ComponentCounters::deadline_misses`].
    pub deadline_misses: u64,
    /// See [`ComponentCounters::over_budget`].
    pub over_budget: u64,
    /// See [`ComponentCounters::errors`].
    pub errors: u64,
    /// See [`ComponentCounters::panics`].
    pub panics: u64,
    /// See [`ComponentCounters::events`].
    pub events: u64,
    /// See [`ComponentCounters::events_dropped`].
    pub events_dropped: u64,
    /// See [`ComponentCounters::requests`].
    pub requests: u64,
    /// See [`ComponentCounters::requests_rejected`].
    pub requests_rejected: u64,
    /// See [`ComponentCounters::contention_skips`].
    pub contention_skips: u64,
    /// See [`ComponentCounters::triggers`].
    pub triggers: u64,
    /// See [`ComponentCounters::overruns`].
    pub overruns: u64,
}

impl ComponentCounters {
    /// Reads every counter.
    pub fn snapshot(&self) -> ComponentCountersSnapshot {
        let r = |c: &AtomicU64| c.load(Ordering::Relaxed);
        ComponentCountersSnapshot {
            executions: r(&self.executions),
            updates: r(&self.updates),
            deadline_misses: r(&self.deadline_misses),
            over_budget: r(&self.over_budget),
            errors: r(&self.errors),
            panics: r(&self.panics),
            events: r(&self.events),
            events_dropped: r(&self.events_dropped),
            requests: r(&self.requests),
            requests_rejected: r(&self.requests_rejected),
            contention_skips: r(&self.contention_skips),
            triggers: r(&self.triggers),
            overruns: r(&self.overruns),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn published_copy_matches_live() {
        let (mut rec, reader) = channel::<ExecutorHistograms>();
        for v in 1..=1000u64 {
            rec.live().wakeup.saturating_record(v * 1000);
        }
        rec.maybe_publish(MonoTime::from_nanos(1), true);
        let s = reader.read(|h| LatencySummary::of(&h.wakeup));
        assert_eq!(s.count, 1000);
        assert!((s.p50_us - 500.0).abs() < 1.0);
        assert!((s.max_us - 1000.0).abs() < 1.0);
    }

    #[test]
    fn values_beyond_range_are_clamped_not_lost() {
        let mut h = new_histogram();
        h.saturating_record(u64::MAX);
        assert_eq!(h.len(), 1);
    }
}
