//! Monotonic timestamps passed into drivers.
//!
//! Drivers never read the clock themselves: the caller (a component's `on_execute`, the bring-up
//! CLI, a test) passes the current [`Timestamp`] into every step. Tests therefore run on a
//! synthetic time line and are deterministic; production code passes [`Timestamp::now`].

use std::fmt;
use std::ops::{Add, AddAssign};
use std::time::Duration;

/// A point on a monotonic time line, in nanoseconds since an arbitrary epoch.
///
/// [`Timestamp::now`] reads `CLOCK_MONOTONIC`; tests build timestamps with
/// [`Timestamp::from_nanos`] or [`Timestamp::from_millis`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Timestamp(u64);

impl Timestamp {
    /// The epoch of the time line.
    pub const ZERO: Timestamp = Timestamp(0);

    /// A timestamp `nanos` nanoseconds after the epoch.
    pub const fn from_nanos(nanos: u64) -> Self {
        Timestamp(nanos)
    }

    /// A timestamp `millis` milliseconds after the epoch.
    pub const fn from_millis(millis: u64) -> Self {
        Timestamp(millis.saturating_mul(1_000_000))
    }

    /// The current value of `CLOCK_MONOTONIC`.
    pub fn now() -> Self {
        match nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC) {
            Ok(ts) => {
                let secs = u64::try_from(ts.tv_sec()).unwrap_or(0);
                let nanos = u64::try_from(ts.tv_nsec()).unwrap_or(0);
                Timestamp(secs.saturating_mul(1_000_000_000).saturating_add(nanos))
            }
            // CLOCK_MONOTONIC cannot fail on Linux; the epoch is a harmless fallback.
            Err(_) => Timestamp(0),
        }
    }

    /// Nanoseconds since the epoch.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }

    /// Time elapsed from `earlier` to `self`, or zero if `earlier` is later.
    pub fn saturating_since(self, earlier: Timestamp) -> Duration {
        Duration::from_nanos(self.0.saturating_sub(earlier.0))
    }

    /// Seconds elapsed from `earlier` to `self` as a float (zero if `earlier` is later).
    pub fn secs_since(self, earlier: Timestamp) -> f64 {
        self.0.saturating_sub(earlier.0) as f64 * 1e-9
    }
}

impl Add<Duration> for Timestamp {
    type Output = Timestamp;

    fn add(self, rhs: Duration) -> Timestamp {
        let d = u64::try_from(rhs.as_nanos()).unwrap_or(u64::MAX);
        Timestamp(self.0.saturating_add(d))
    }
}

impl AddAssign<Duration> for Timestamp {
    fn add_assign(&mut self, rhs: Duration) {
        *self = *self + rhs;
    }
}

impl fmt::Display for Timestamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}.{:09}s",
            self.0 / 1_000_000_000,
            self.0 % 1_000_000_000
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_saturates_instead_of_panicking() {
        let t = Timestamp::from_millis(10);
        assert_eq!(t + Duration::from_millis(5), Timestamp::from_millis(15));
        assert_eq!(
            Timestamp::ZERO.saturating_since(t),
            Duration::ZERO,
            "earlier minus later is zero"
        );
        assert_eq!(
            Timestamp::from_nanos(u64::MAX) + Duration::from_secs(1),
            Timestamp::from_nanos(u64::MAX)
        );
        assert!((Timestamp::from_millis(1500).secs_since(Timestamp::ZERO) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn now_is_monotonic() {
        let a = Timestamp::now();
        let b = Timestamp::now();
        assert!(b >= a);
        assert!(a > Timestamp::ZERO);
    }
}
