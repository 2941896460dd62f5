//! Counters of everything a driver dropped, rejected or worked around.

use std::fmt;

/// Link and command counters of one driver, cumulative since it was opened (they survive
/// `reconnect`). Nothing a driver drops goes uncounted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Bytes read from the link.
    pub bytes_received: u64,
    /// Bytes written to the link.
    pub bytes_sent: u64,
    /// Valid frames parsed.
    pub frames_ok: u64,
    /// Complete, well-formed frames dropped for a wrong checksum.
    pub bad_checksum: u64,
    /// Frames dropped because they were cut short.
    pub truncated: u64,
    /// Frames dropped for a wrong packet structure.
    pub malformed: u64,
    /// Bytes skipped outside any frame while looking for a frame header.
    pub garbage_bytes: u64,
    /// All received bytes that did not end up in a valid frame (garbage plus dropped frames).
    pub bytes_discarded: u64,
    /// Bytes lost because the receive buffer was full.
    pub rx_overflow: u64,
    /// Times the stream went stale (no valid frame within the timeout).
    pub stale: u64,
    /// Times the link was lost (hang-up or I/O error).
    pub link_lost: u64,
    /// Commands that could not be written because the transmit queue was full; a newer command
    /// replaces them.
    pub tx_dropped: u64,
    /// Velocity commands rejected (not finite, or the driver was faulted).
    pub commands_rejected: u64,
    /// Velocity commands scaled down to the wheel speed limit.
    pub commands_limited: u64,
    /// Commands that fell out of a full command delay line (simulation).
    pub commands_dropped: u64,
    /// Times the deadman stopped the base because no command arrived in time.
    pub deadman_stops: u64,
    /// Safety stops (wheel drop, cliff, mode lost).
    pub safety_stops: u64,
    /// Successful reconnects.
    pub reconnects: u64,
}

impl LinkStats {
    /// Frames dropped for any reason.
    pub fn frames_dropped(&self) -> u64 {
        self.bad_checksum + self.truncated + self.malformed
    }
}

impl fmt::Display for LinkStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "rx {} B, tx {} B, frames ok {}, bad checksum {}, truncated {}, malformed {}, \
             garbage {} B, discarded {} B, rx overflow {} B, stale {}, link lost {}, \
             tx dropped {}, commands rejected {}, limited {}, delay-line dropped {}, \
             deadman stops {}, safety stops {}, reconnects {}",
            self.bytes_received,
            self.bytes_sent,
            self.frames_ok,
            self.bad_checksum,
            self.truncated,
            self.malformed,
            self.garbage_bytes,
            self.bytes_discarded,
            self.rx_overflow,
            self.stale,
            self.link_lost,
            self.tx_dropped,
            self.commands_rejected,
            self.commands_limited,
            self.commands_dropped,
            self.deadman_stops,
            self.safety_stops,
            self.reconnects
        )
    }
}
