//! The probes' log: `(tag, key, time)` records in a log sized before the run, written to a file
//! when the component stops.

use std::io::Write as _;

use rt_executor::MonoTime;

/// What a log record marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tag {
    /// A sender sent the message (timestamp taken before loan/copy/send).
    Send,
    /// A receiver holds the message.
    Receive,
    /// A service caller holds the response.
    Done,
}

impl Tag {
    /// The letter of the log line.
    pub fn letter(self) -> char {
        match self {
            Tag::Send => 'S',
            Tag::Receive => 'R',
            Tag::Done => 'D',
        }
    }

    /// The tag of a log line's letter.
    pub fn from_letter(c: char) -> Option<Tag> {
        match c {
            'S' => Some(Tag::Send),
            'R' => Some(Tag::Receive),
            'D' => Some(Tag::Done),
            _ => None,
        }
    }
}

/// One log record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record {
    /// What happened.
    pub tag: Tag,
    /// The message key.
    pub key: i32,
    /// When (`CLOCK_MONOTONIC` ns).
    pub t_ns: u64,
}

/// Counts kept beside the log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogCounters {
    /// Records dropped because the log was full.
    pub overflow: u64,
    /// Sends (or calls) the port refused.
    pub send_failures: u64,
    /// Receive errors (malformed payloads, transport failures).
    pub receive_errors: u64,
    /// Messages whose two ends did not carry the same key.
    pub mismatches: u64,
    /// Calls that failed (no provider, rejected).
    pub call_failures: u64,
    /// Calls not answered within `call_timeout_us`.
    pub timeouts: u64,
}

/// A pre-sized log of `(tag, key, time)` records.
#[derive(Debug)]
pub struct ProbeLog {
    records: Vec<Record>,
    /// Its counters.
    pub counters: LogCounters,
}

impl Default for ProbeLog {
    fn default() -> Self {
        ProbeLog::with_capacity(0)
    }
}

impl ProbeLog {
    /// A log that holds `capacity` records without allocating.
    pub fn with_capacity(capacity: usize) -> Self {
        ProbeLog {
            records: Vec::with_capacity(capacity),
            counters: LogCounters::default(),
        }
    }

    /// Appends a record, or counts an overflow when full. Never allocates.
    #[inline]
    pub fn record(&mut self, tag: Tag, key: i32, t: MonoTime) {
        if self.records.len() < self.records.capacity() {
            self.records.push(Record {
                tag,
                key,
                t_ns: t.as_nanos(),
            });
        } else {
            self.counters.overflow += 1;
        }
    }

    /// The records, in order.
    pub fn records(&self) -> &[Record] {
        &self.records
    }

    /// Writes the log: `#` header lines (`meta`, then the counters), then one `<tag> <key>
    /// <t_ns>` line per record.
    pub fn write_to(&self, path: &std::path::Path, meta: &str) -> std::io::Result<()> {
        let f = std::fs::File::create(path)?;
        let mut w = std::io::BufWriter::new(f);
        let c = &self.counters;
        writeln!(w, "# opros-probe-log 1")?;
        writeln!(w, "# {meta}")?;
        writeln!(
            w,
            "# counters records={} overflow={} send_failures={} receive_errors={} mismatches={} \
             call_failures={} timeouts={}",
            self.records.len(),
            c.overflow,
            c.send_failures,
            c.receive_errors,
            c.mismatches,
            c.call_failures,
            c.timeouts
        )?;
        for r in &self.records {
            writeln!(w, "{} {} {}", r.tag.letter(), r.key, r.t_ns)?;
        }
        w.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_log_counts_overflow_and_does_not_grow() {
        let mut log = ProbeLog::with_capacity(2);
        let cap = log.records.capacity();
        for i in 0..(cap as i32 + 3) {
            log.record(Tag::Send, i, MonoTime::from_nanos(i as u64));
        }
        assert_eq!(log.records().len(), cap);
        assert_eq!(log.records.capacity(), cap);
        assert_eq!(log.counters.overflow, 3);
    }

    #[test]
    fn logs_are_written_with_header_and_records() {
        let dir = std::env::temp_dir().join(format!("opros-probe-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("x.log");
        let mut log = ProbeLog::with_capacity(4);
        log.record(Tag::Send, 7, MonoTime::from_nanos(100));
        log.record(Tag::Done, 7, MonoTime::from_nanos(250));
        log.counters.timeouts = 1;
        log.write_to(&path, "component=s role=sender").unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "# opros-probe-log 1");
        assert_eq!(lines[1], "# component=s role=sender");
        assert!(lines[2].contains("records=2") && lines[2].contains("timeouts=1"));
        assert_eq!(&lines[3..], &["S 7 100", "D 7 250"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn tags_have_letters() {
        for t in [Tag::Send, Tag::Receive, Tag::Done] {
            assert_eq!(Tag::from_letter(t.letter()), Some(t));
        }
        assert_eq!(Tag::from_letter('x'), None);
    }
}
