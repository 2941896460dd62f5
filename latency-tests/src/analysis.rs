//! Reads the components' logs and computes the elapsed time of every round.
//!
//! A *round* is one release of the senders' executor: each of the N senders sends one message
//! (keyed by its index and the round). The elapsed time of a round is measured from the
//! earliest send timestamp of the round to the latest moment a receiver holds one of its
//! messages:
//!
//! * 1:1 — send → the receiver holds it;
//! * 1:M — send → the last of the M receivers holds it;
//! * N:1 — first of the N sends → the receiver holds the last of the N messages;
//! * N:M — first of the N sends → the last of the M receivers holds the last of the N messages;
//! * service round trip — first call → the last caller holds its response.
//!
//! Rounds that not every sender sent (the executor's first and last cycles, while components
//! start and stop) and rounds sent before every receiver held its first message (the engines
//! start their nodes independently: senders may run before the receivers are up) are not rounds
//! of the measurement; of the others the first `warmup` are discarded, and a round in which
//! some receiver never got some message is counted as lost.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{Context as _, bail};
use hdrhistogram::Histogram;
use latency_tests::probes::{Record, Tag, split_key};
use serde::{Deserialize, Serialize};

/// One parsed log file.
#[derive(Debug, Clone, Default)]
pub struct Log {
    /// The `key=value` pairs of the header lines.
    pub meta: HashMap<String, String>,
    /// The records.
    pub records: Vec<Record>,
}

impl Log {
    /// A counter of the header (`overflow`, `send_failures`, ...), 0 if absent.
    pub fn counter(&self, name: &str) -> u64 {
        self.meta
            .get(name)
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    }
}

/// Reads a log written by a probe ([`latency_tests::probes::ProbeLog`]).
pub fn read_log(path: &Path) -> anyhow::Result<Log> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the latency log {}", path.display()))?;
    parse_log(&text).with_context(|| format!("in {}", path.display()))
}

/// Parses the text of a log.
pub fn parse_log(text: &str) -> anyhow::Result<Log> {
    let mut log = Log::default();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(h) = line.strip_prefix('#') {
            for kv in h.split_whitespace() {
                if let Some((k, v)) = kv.split_once('=') {
                    log.meta.insert(k.to_string(), v.to_string());
                }
            }
            continue;
        }
        let mut it = line.split_whitespace();
        let (Some(tag), Some(key), Some(t), None) = (it.next(), it.next(), it.next(), it.next())
        else {
            bail!(
                "line {}: expected '<tag> <key> <t_ns>', found '{line}'",
                i + 1
            );
        };
        let tag = tag
            .chars()
            .next()
            .and_then(Tag::from_letter)
            .filter(|_| tag.len() == 1)
            .with_context(|| format!("line {}: unknown tag '{tag}'", i + 1))?;
        let key: i32 = key
            .parse()
            .with_context(|| format!("line {}: bad key '{key}'", i + 1))?;
        let t_ns: u64 = t
            .parse()
            .with_context(|| format!("line {}: bad time '{t}'", i + 1))?;
        log.records.push(Record { tag, key, t_ns });
    }
    Ok(log)
}

/// Latency figures of one series.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Samples.
    pub samples: u64,
    /// Minimum (ms).
    pub min_ms: f64,
    /// Median (ms).
    pub p50_ms: f64,
    /// 99th percentile (ms).
    pub p99_ms: f64,
    /// 99.9th percentile (ms).
    pub p999_ms: f64,
    /// Maximum (ms).
    pub max_ms: f64,
    /// Mean (ms).
    pub mean_ms: f64,
}

/// A histogram of nanoseconds (1 ns .. 1000 s, 3 significant digits).
pub fn histogram() -> Histogram<u64> {
    Histogram::<u64>::new_with_bounds(1, 1_000_000_000_000, 3).expect("valid histogram bounds")
}

/// The summary of a histogram of nanoseconds.
pub fn summarize(h: &Histogram<u64>) -> Summary {
    if h.is_empty() {
        return Summary::default();
    }
    let ms = |ns: u64| ns as f64 / 1e6;
    Summary {
        samples: h.len(),
        min_ms: ms(h.min()),
        p50_ms: ms(h.value_at_quantile(0.5)),
        p99_ms: ms(h.value_at_quantile(0.99)),
        p999_ms: ms(h.value_at_quantile(0.999)),
        max_ms: ms(h.max()),
        mean_ms: h.mean() / 1e6,
    }
}

/// What the rounds of one run gave.
#[derive(Debug, Clone, Default)]
pub struct RoundStats {
    /// Elapsed time until the receivers held the messages (ns).
    pub one_way: Option<Histogram<u64>>,
    /// Elapsed time until the callers held the responses (services; ns).
    pub round_trip: Option<Histogram<u64>>,
    /// Rounds every sender sent (before warm-up is discarded).
    pub rounds_sent: u64,
    /// Of those, rounds sent before every receiver was up.
    pub before_ready: u64,
    /// Rounds discarded as warm-up.
    pub warmup: u64,
    /// Rounds in which a receiver did not get a message.
    pub lost: u64,
    /// Rounds in which a caller got no response (services).
    pub lost_responses: u64,
}

/// Computes the rounds of a run: `senders` logs (S and, for services, D records) and
/// `receivers` logs (R records). The first `warmup` complete rounds are discarded.
pub fn rounds(senders: &[Log], receivers: &[Log], warmup: usize, services: bool) -> RoundStats {
    let mut out = RoundStats::default();
    if senders.is_empty() {
        return out;
    }
    // Round (mod 2^23) -> per sender send time; and per sender response time.
    let round_of = |key: i32| split_key(key).1;
    let mut sends: Vec<HashMap<u32, u64>> = Vec::with_capacity(senders.len());
    let mut dones: Vec<HashMap<u32, u64>> = Vec::with_capacity(senders.len());
    for s in senders {
        let mut m = HashMap::new();
        let mut d = HashMap::new();
        for r in &s.records {
            match r.tag {
                Tag::Send => {
                    m.insert(round_of(r.key), r.t_ns);
                }
                Tag::Done => {
                    d.insert(round_of(r.key), r.t_ns);
                }
                Tag::Receive => {}
            }
        }
        sends.push(m);
        dones.push(d);
    }
    // Receptions: receiver -> key -> time.
    let recv: Vec<HashMap<i32, u64>> = receivers
        .iter()
        .map(|l| {
            l.records
                .iter()
                .filter(|r| r.tag == Tag::Receive)
                .map(|r| (r.key, r.t_ns))
                .collect()
        })
        .collect();
    // The rounds every sender sent, in the order of the first sender.
    let mut order: Vec<(u64, u32)> = sends[0].iter().map(|(&r, &t)| (t, r)).collect();
    order.sort_unstable();
    let complete: Vec<u32> = order
        .into_iter()
        .map(|(_, r)| r)
        .filter(|r| sends.iter().all(|m| m.contains_key(r)))
        .collect();
    out.rounds_sent = complete.len() as u64;
    // A receiver is up from the first round of which it holds a message.
    let first_send = |r: &u32| sends.iter().filter_map(|m| m.get(r)).copied().min();
    let ready = recv
        .iter()
        .map(|rv| {
            rv.keys()
                .filter_map(|&k| first_send(&round_of(k)))
                .min()
                .unwrap_or(0)
        })
        .max()
        .unwrap_or(0);
    let complete: Vec<u32> = complete
        .into_iter()
        .filter(|r| first_send(r).is_some_and(|t| t >= ready))
        .collect();
    out.before_ready = out.rounds_sent - complete.len() as u64;
    out.warmup = complete.len().min(warmup) as u64;
    let mut one_way = histogram();
    let mut round_trip = histogram();
    for &r in complete.iter().skip(warmup) {
        let first = sends.iter().filter_map(|m| m.get(&r)).copied().min();
        let Some(first) = first else { continue };
        let mut last = Some(first);
        'receivers: for rv in &recv {
            for (i, _) in senders.iter().enumerate() {
                let key = latency_tests::probes::key(i as u32, u64::from(r));
                match rv.get(&key) {
                    Some(&t) => last = last.map(|l| l.max(t)),
                    None => {
                        last = None;
                        break 'receivers;
                    }
                }
            }
        }
        match last {
            Some(l) => {
                let _ = one_way.record(l.saturating_sub(first).max(1));
            }
            None => out.lost += 1,
        }
        if services {
            let done: Option<u64> = dones
                .iter()
                .map(|d| d.get(&r).copied())
                .try_fold(first, |acc, t| t.map(|t| acc.max(t)));
            match done {
                Some(d) => {
                    let _ = round_trip.record(d.saturating_sub(first).max(1));
                }
                None => out.lost_responses += 1,
            }
        }
    }
    out.one_way = Some(one_way);
    if services {
        out.round_trip = Some(round_trip);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use latency_tests::probes::key;

    fn log(records: &[(Tag, i32, u64)]) -> Log {
        Log {
            meta: HashMap::new(),
            records: records
                .iter()
                .map(|&(tag, key, t_ns)| Record { tag, key, t_ns })
                .collect(),
        }
    }

    #[test]
    fn parses_what_the_components_write() {
        let text = "# opros-probe-log 1\n# component=S0 role=sender kind=data payload=int\n\
                    # counters records=2 overflow=0 send_failures=3\nS 5 100\nD 5 300\n";
        let l = parse_log(text).unwrap();
        assert_eq!(l.meta["role"], "sender");
        assert_eq!(l.counter("send_failures"), 3);
        assert_eq!(l.records.len(), 2);
        assert_eq!(l.records[1].tag, Tag::Done);
        assert!(parse_log("S 1\n").is_err());
        assert!(parse_log("X 1 2\n").is_err());
    }

    #[test]
    fn one_to_many_waits_for_the_last_receiver() {
        let s = log(&[
            (Tag::Send, key(0, 1), 1_000),
            (Tag::Send, key(0, 2), 2_000),
            (Tag::Send, key(0, 3), 3_000),
        ]);
        let r1 = log(&[
            (Tag::Receive, key(0, 1), 1_010),
            (Tag::Receive, key(0, 2), 2_010),
            (Tag::Receive, key(0, 3), 3_010),
        ]);
        let r2 = log(&[
            (Tag::Receive, key(0, 1), 1_050),
            (Tag::Receive, key(0, 3), 3_070),
        ]);
        let st = rounds(&[s], &[r1, r2], 1, false);
        assert_eq!(st.rounds_sent, 3);
        assert_eq!(st.before_ready, 0);
        assert_eq!(st.warmup, 1);
        assert_eq!(st.lost, 1); // round 2 never reached r2
        let h = st.one_way.unwrap();
        assert_eq!(h.len(), 1);
        assert_eq!(h.max(), 70);
    }

    #[test]
    fn rounds_before_every_receiver_is_up_are_not_measured() {
        let s = log(&[
            (Tag::Send, key(0, 1), 1_000),
            (Tag::Send, key(0, 2), 2_000),
            (Tag::Send, key(0, 3), 3_000),
        ]);
        let r1 = log(&[
            (Tag::Receive, key(0, 1), 1_010),
            (Tag::Receive, key(0, 2), 2_010),
            (Tag::Receive, key(0, 3), 3_010),
        ]);
        // r2 came up after round 1 was sent.
        let r2 = log(&[
            (Tag::Receive, key(0, 2), 2_050),
            (Tag::Receive, key(0, 3), 3_020),
        ]);
        let st = rounds(&[s], &[r1, r2], 0, false);
        assert_eq!(st.before_ready, 1);
        assert_eq!(st.lost, 0);
        assert_eq!(st.one_way.unwrap().len(), 2);
    }

    #[test]
    fn many_to_one_spans_first_send_to_last_reception() {
        let s0 = log(&[(Tag::Send, key(0, 7), 100), (Tag::Send, key(0, 8), 1_100)]);
        // Sender 1 missed round 8: that round is not a round of the measurement.
        let s1 = log(&[(Tag::Send, key(1, 7), 120)]);
        let r = log(&[
            (Tag::Receive, key(0, 7), 130),
            (Tag::Receive, key(1, 7), 160),
        ]);
        let st = rounds(&[s0, s1], &[r], 0, false);
        assert_eq!(st.rounds_sent, 1);
        assert_eq!(st.lost, 0);
        assert_eq!(st.one_way.unwrap().max(), 60);
    }

    #[test]
    fn service_round_trips_end_at_the_last_response() {
        let s0 = log(&[(Tag::Send, key(0, 1), 100), (Tag::Done, key(0, 1), 150)]);
        let s1 = log(&[(Tag::Send, key(1, 1), 110), (Tag::Done, key(1, 1), 190)]);
        let r = log(&[
            (Tag::Receive, key(0, 1), 120),
            (Tag::Receive, key(1, 1), 140),
        ]);
        let st = rounds(&[s0, s1], &[r], 0, true);
        assert_eq!(st.one_way.unwrap().max(), 40);
        assert_eq!(st.round_trip.unwrap().max(), 90);
        assert_eq!(st.lost_responses, 0);
    }
}
