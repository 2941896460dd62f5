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

/// Latency figures of one series. Every attempted sample counts: a lost one (a message never
/// received, a call never answered) is a sample at +∞, so a percentile whose rank falls among the
/// lost samples is `f64::INFINITY` (censored), and so is the maximum of a series with a loss.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Attempted samples (received ones plus `lost`).
    pub samples: u64,
    /// Of those, lost (+∞).
    pub lost: u64,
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
}

/// A histogram of nanoseconds (1 ns .. 1000 s, 3 significant digits).
pub fn histogram() -> Histogram<u64> {
    Histogram::<u64>::new_with_bounds(1, 1_000_000_000_000, 3).expect("valid histogram bounds")
}

/// The summary of a histogram of received samples (ns) and `lost` samples at +∞.
pub fn summarize(h: &Histogram<u64>, lost: u64) -> Summary {
    let n = h.len();
    let total = n + lost;
    if total == 0 {
        return Summary::default();
    }
    let ms = |ns: u64| ns as f64 / 1e6;
    // The value of rank ceil(q × total) (1-based) among all samples, lost ones last.
    let at = |q: f64| {
        let rank = ((q * total as f64).ceil() as u64).clamp(1, total);
        if rank > n {
            f64::INFINITY
        } else {
            ms(h.value_at_quantile(rank as f64 / n as f64))
        }
    };
    Summary {
        samples: total,
        lost,
        min_ms: if n > 0 { ms(h.min()) } else { f64::INFINITY },
        p50_ms: at(0.5),
        p99_ms: at(0.99),
        p999_ms: at(0.999),
        max_ms: if lost > 0 || n == 0 {
            f64::INFINITY
        } else {
            ms(h.max())
        },
    }
}

/// Received samples (ns) and the lost ones of one series.
#[derive(Debug, Clone)]
pub struct Series {
    /// The received samples (ns).
    pub hist: Histogram<u64>,
    /// Samples lost (+∞).
    pub lost: u64,
}

impl Default for Series {
    fn default() -> Self {
        Series {
            hist: histogram(),
            lost: 0,
        }
    }
}

impl Series {
    fn record(&mut self, ns: Option<u64>) {
        match ns {
            Some(v) => {
                let _ = self.hist.record(v.max(1));
            }
            None => self.lost += 1,
        }
    }

    /// Adds another series (the same cell of another repeat).
    pub fn add(&mut self, other: &Series) {
        let _ = self.hist.add(&other.hist);
        self.lost += other.lost;
    }

    /// The summary, lost samples at +∞.
    pub fn summary(&self) -> Summary {
        summarize(&self.hist, self.lost)
    }
}

/// What the rounds of one run gave.
#[derive(Debug, Clone, Default)]
pub struct RoundStats {
    /// Per message: each sender's send → each receiver holds that message (ns).
    pub message: Series,
    /// Per round: the earliest send of the round → the last receiver holds the last message.
    pub round: Series,
    /// Services, per call: the call → its caller holds the response.
    pub call_trip: Series,
    /// Services, per round: the earliest call → the last caller holds its response.
    pub round_trip: Series,
    /// Rounds every sender sent (before warm-up is discarded).
    pub rounds_sent: u64,
    /// Of those, rounds sent before every receiver was up.
    pub before_ready: u64,
    /// Rounds discarded as warm-up.
    pub warmup: u64,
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
    for &r in complete.iter().skip(warmup) {
        let Some(first) = first_send(&r) else {
            continue;
        };
        // Every pair: a message, lost (+∞) if its receiver never held it.
        let mut last = Some(first);
        for rv in &recv {
            for (i, m) in sends.iter().enumerate() {
                let sent = m.get(&r).copied().unwrap_or(first);
                let key = latency_tests::probes::key(i as u32, u64::from(r));
                let got = rv.get(&key).copied();
                out.message.record(got.map(|t| t.saturating_sub(sent)));
                last = match (last, got) {
                    (Some(l), Some(t)) => Some(l.max(t)),
                    _ => None,
                };
            }
        }
        out.round.record(last.map(|l| l.saturating_sub(first)));
        if services {
            let mut last_done = Some(first);
            for (m, d) in sends.iter().zip(&dones) {
                let sent = m.get(&r).copied().unwrap_or(first);
                let done = d.get(&r).copied();
                out.call_trip.record(done.map(|t| t.saturating_sub(sent)));
                last_done = match (last_done, done) {
                    (Some(l), Some(t)) => Some(l.max(t)),
                    _ => None,
                };
            }
            out.round_trip
                .record(last_done.map(|l| l.saturating_sub(first)));
        }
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
        assert_eq!(st.round.lost, 1); // round 2 never reached r2
        assert_eq!(st.round.hist.len(), 1);
        assert_eq!(st.round.hist.max(), 70);
        // Per message: r1 and r2 for rounds 2 and 3, r2's round 2 lost.
        assert_eq!((st.message.hist.len(), st.message.lost), (3, 1));
        // Lost rounds are +∞: one of two, so the median is the received one and the max is ∞.
        let s = st.round.summary();
        assert_eq!(s.samples, 2);
        assert_eq!(s.lost, 1);
        assert!(s.p50_ms.is_finite());
        assert!(s.p99_ms.is_infinite() && s.max_ms.is_infinite());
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
        assert_eq!(st.round.lost, 0);
        assert_eq!(st.round.hist.len(), 2);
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
        assert_eq!(st.round.lost, 0);
        assert_eq!(st.round.hist.max(), 60);
        // Per message: 130 - 100 and 160 - 120.
        assert_eq!(st.message.hist.len(), 2);
        assert_eq!(st.message.hist.max(), 40);
        assert_eq!(st.message.hist.min(), 30);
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
        assert_eq!(st.round.hist.max(), 40);
        assert_eq!(st.round_trip.hist.max(), 90);
        assert_eq!(st.round_trip.lost, 0);
        assert_eq!(st.call_trip.hist.max(), 80);
        assert_eq!(st.call_trip.hist.min(), 50);
    }

    #[test]
    fn censored_percentiles_count_lost_samples_as_infinite() {
        let mut h = histogram();
        for v in 1..=98u64 {
            h.record(v * 1_000).unwrap();
        }
        // 98 received, 2 lost: p50 received, p99 = rank 99 of 100 is lost.
        let s = summarize(&h, 2);
        assert_eq!(s.samples, 100);
        assert!((s.p50_ms - 0.050).abs() < 0.001, "{}", s.p50_ms);
        assert!(s.p99_ms.is_infinite());
        assert!(s.max_ms.is_infinite());
        // Nothing lost: the ordinary percentiles.
        let s = summarize(&h, 0);
        assert!(s.p99_ms.is_finite() && s.max_ms.is_finite());
        // More than half lost: the median itself is +∞.
        assert!(summarize(&h, 99).p50_ms.is_infinite());
        assert!(summarize(&histogram(), 3).p50_ms.is_infinite());
    }
}
