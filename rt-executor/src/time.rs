//! Absolute time on `CLOCK_MONOTONIC`, shared by every process of a host.
//!
//! [`MonoTime`] is a plain nanosecond count, so it can be written into a shared-memory sample by
//! one process and compared by another (std's `Instant` is opaque and cannot).

use std::ops::{Add, AddAssign, Sub};
use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Nanoseconds since an arbitrary epoch of `CLOCK_MONOTONIC` (boot, on Linux).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
#[repr(transparent)]
pub struct MonoTime(u64);

impl MonoTime {
    /// The epoch itself.
    pub const ZERO: MonoTime = MonoTime(0);

    /// Reads the clock now.
    #[inline]
    pub fn now() -> MonoTime {
        MonoTime(crate::os::monotonic_ns())
    }

    /// A time from a nanosecond count.
    #[inline]
    pub const fn from_nanos(ns: u64) -> MonoTime {
        MonoTime(ns)
    }

    /// The nanosecond count.
    #[inline]
    pub const fn as_nanos(self) -> u64 {
        self.0
    }

    /// `self - earlier`, or zero if `earlier` is later.
    #[inline]
    pub fn saturating_since(self, earlier: MonoTime) -> Duration {
        Duration::from_nanos(self.0.saturating_sub(earlier.0))
    }

    /// Signed nanoseconds `self - other`.
    #[inline]
    pub fn signed_nanos_since(self, other: MonoTime) -> i64 {
        self.0 as i64 - other.0 as i64
    }

    /// Time elapsed since `self`.
    #[inline]
    pub fn elapsed(self) -> Duration {
        MonoTime::now().saturating_since(self)
    }
}

impl Add<Duration> for MonoTime {
    type Output = MonoTime;
    #[inline]
    fn add(self, d: Duration) -> MonoTime {
        MonoTime(self.0 + d.as_nanos() as u64)
    }
}

impl AddAssign<Duration> for MonoTime {
    #[inline]
    fn add_assign(&mut self, d: Duration) {
        self.0 += d.as_nanos() as u64;
    }
}

impl Sub<MonoTime> for MonoTime {
    type Output = Duration;
    /// Saturating difference.
    #[inline]
    fn sub(self, other: MonoTime) -> Duration {
        self.saturating_since(other)
    }
}

/// Duration as whole nanoseconds, saturating at `u64::MAX`.
#[inline]
pub fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic() {
        let t = MonoTime::from_nanos(1_000);
        assert_eq!((t + Duration::from_nanos(500)).as_nanos(), 1_500);
        assert_eq!(t - MonoTime::from_nanos(400), Duration::from_nanos(600));
        assert_eq!(MonoTime::from_nanos(400) - t, Duration::ZERO);
        assert_eq!(MonoTime::from_nanos(400).signed_nanos_since(t), -600);
    }

    #[test]
    fn now_advances() {
        let a = MonoTime::now();
        let b = MonoTime::now();
        assert!(b >= a);
    }
}
