//! The heartbeat consumer (CiA 301 §7.2.8.3.2.2): one producer, one timeout.

use std::time::Duration;

use crate::canopen::nmt::NmtState;
use crate::time::Timestamp;

/// Watches the heartbeat of one node. It starts timing at the first heartbeat it sees (as the
/// standard's consumer does), so a node that never appears is caught elsewhere (the driver's
/// SDO timeout during bring-up); after that, no heartbeat within `timeout` is a lost node.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HeartbeatConsumer {
    timeout: Duration,
    last: Option<Timestamp>,
    state: Option<NmtState>,
    received: u64,
    expired: bool,
}

impl HeartbeatConsumer {
    /// A consumer with `timeout` (typically 1.5 to 3 times the producer's period).
    pub fn new(timeout: Duration) -> Self {
        HeartbeatConsumer {
            timeout,
            last: None,
            state: None,
            received: 0,
            expired: false,
        }
    }

    /// Records a heartbeat reporting `state` at `now`.
    pub fn on_heartbeat(&mut self, state: NmtState, now: Timestamp) {
        self.last = Some(now);
        self.state = Some(state);
        self.received += 1;
        self.expired = false;
    }

    /// Whether the heartbeat is overdue at `now` (only after the first one was seen).
    pub fn is_expired(&self, now: Timestamp) -> bool {
        self.last
            .is_some_and(|t| now.saturating_since(t) > self.timeout)
    }

    /// Checks at `now`: returns `true` once per loss (the first check that finds it overdue).
    pub fn check(&mut self, now: Timestamp) -> bool {
        if !self.expired && self.is_expired(now) {
            self.expired = true;
            return true;
        }
        false
    }

    /// Forgets the producer (after a reconnect): timing starts again at the next heartbeat.
    pub fn reset(&mut self) {
        self.last = None;
        self.state = None;
        self.expired = false;
    }

    /// The state of the last heartbeat.
    pub fn state(&self) -> Option<NmtState> {
        self.state
    }

    /// When the last heartbeat arrived.
    pub fn last_seen(&self) -> Option<Timestamp> {
        self.last
    }

    /// Heartbeats received.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// The timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_timing_at_the_first_heartbeat_and_reports_a_loss_once() {
        let ms = Timestamp::from_millis;
        let mut c = HeartbeatConsumer::new(Duration::from_millis(300));
        assert!(!c.check(ms(10_000)), "no heartbeat seen yet: no timing");
        c.on_heartbeat(NmtState::PreOperational, ms(10_000));
        assert!(!c.check(ms(10_300)));
        c.on_heartbeat(NmtState::Operational, ms(10_100));
        assert!(!c.check(ms(10_400)));
        assert!(c.check(ms(10_401)));
        assert!(!c.check(ms(10_500)), "reported once");
        assert!(c.is_expired(ms(10_500)));
        assert_eq!(c.state(), Some(NmtState::Operational));
        c.on_heartbeat(NmtState::Operational, ms(10_600));
        assert!(!c.is_expired(ms(10_700)));
        c.reset();
        assert!(!c.check(ms(20_000)));
        assert_eq!(c.received(), 3);
    }
}
