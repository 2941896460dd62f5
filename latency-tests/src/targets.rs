//! The targets Table 1 is checked against (`--check`), each checked cell by cell.

use crate::cells::{CellKey, Fill, Kind, Payload, Placement, Topology};
use crate::results::{Cell, CopyRow, RawRow, Status, TargetCheck};

fn find<'a>(cells: &'a [Cell], key: &CellKey) -> Option<&'a Cell> {
    cells
        .iter()
        .find(|c| c.key() == *key && c.status == Status::Measured)
}

fn local(
    placement: Placement,
    kind: Kind,
    topology: Topology,
    payload: Payload,
    variant: Option<&str>,
) -> CellKey {
    CellKey {
        kind,
        topology,
        placement,
        payload,
        variant: variant.map(str::to_string),
    }
}

/// Checks the targets against the figures: the cells, the copy row and the raw iceoryx2 rows.
pub fn targets(cells: &[Cell], copy: &CopyRow, raw: &[RawRow]) -> Vec<TargetCheck> {
    let mut t = Vec::new();
    // 1. Every cell at least 10x faster than the paper (medians): the cells compared with the
    // paper, the same-engine ones (the paper's local figures: one int data ≤ 1.5–5.3 µs by
    // topology, events ≤ 1–3.6 µs, a service request ≤ 0.2 µs) and the remote ones.
    for c in cells
        .iter()
        .filter(|c| c.status == Status::Measured && c.paper_ms.is_some())
    {
        let target = match c.placement {
            Placement::SameEngine => {
                "same-engine: every cell ≥ 10× faster than the paper's local figure (paper ÷ p50)"
            }
            _ => "remote: every cell ≥ 10× faster than the paper (paper ÷ p50)",
        };
        t.push(TargetCheck {
            target: target.into(),
            subject: c.key().label(),
            value: c.ratio,
            limit: 10.0,
            unit: "×".into(),
            met: c.ratio.is_some_and(|r| r >= 10.0),
        });
    }
    // 2. Same host one int: p50 <= 2 µs spinning, <= 15 µs woken.
    for topology in Topology::ALL {
        for (kind, variant, limit, what) in [
            (Kind::Data, Some("spin"), 2.0, "spinning"),
            (Kind::Data, Some("woken"), 15.0, "woken"),
            (Kind::Event, None, 15.0, "woken"),
            (Kind::Service, Some("request"), 15.0, "woken"),
        ] {
            let key = local(Placement::SameHost, kind, topology, Payload::Int, variant);
            if let Some(c) = find(cells, &key) {
                let us = c.p50_ms.map(|v| v * 1e3);
                t.push(TargetCheck {
                    target: format!("same-host one int: p50 ≤ {limit} µs with a {what} receiver"),
                    subject: c.key().label(),
                    value: us,
                    limit,
                    unit: "µs".into(),
                    met: us.is_some_and(|v| v <= limit),
                });
            }
        }
    }
    // 3. A million ints zero-copy <= 2x the one-int figure (same kind, topology, receiver,
    // placement).
    for (placement, kind, topology) in [Placement::SameEngine, Placement::SameHost]
        .into_iter()
        .flat_map(|p| [Kind::Data, Kind::Event].map(|k| (p, k)))
        .flat_map(|(p, k)| Topology::ALL.map(|t| (p, k, t)))
    {
        let int_variant = if kind == Kind::Data {
            Some("spin")
        } else {
            None
        };
        let a = find(
            cells,
            &local(
                placement,
                kind,
                topology,
                Payload::Million,
                Some("zero-copy"),
            ),
        );
        let b = find(
            cells,
            &local(placement, kind, topology, Payload::Int, int_variant),
        );
        if let (Some(a), Some(b)) = (a, b) {
            let r = match (a.p50_ms, b.p50_ms) {
                (Some(x), Some(y)) if y > 0.0 => Some(x / y),
                _ => None,
            };
            t.push(TargetCheck {
                target: "a million ints zero-copy ≤ 2× the one-int figure (p50 ÷ p50)".into(),
                subject: format!("{} vs {}", a.key().label(), b.key().label()),
                value: r,
                limit: 2.0,
                unit: "×".into(),
                met: r.is_some_and(|v| v <= 2.0),
            });
        }
    }
    // 4. Copy-in <= 1.3x the copy row (a round of N senders makes N copies); local cells (a
    // remote copy-in also crosses the network).
    for c in cells.iter().filter(|c| {
        c.status == Status::Measured
            && !c.placement.is_remote()
            && c.fill == Some(Fill::CopyIn)
            && c.variant.as_deref() != Some("round-trip")
    }) {
        let copies = c.topology.senders() as f64;
        let r = c.p50_ms.map(|v| v / (copy.p50_ms * copies));
        t.push(TargetCheck {
            target: "copy-in ≤ 1.3× the copy benchmark row (p50 ÷ (senders × copy p50))".into(),
            subject: c.key().label(),
            value: r,
            limit: 1.3,
            unit: "×".into(),
            met: r.is_some_and(|v| v <= 1.3),
        });
    }
    // 5. Port-layer overhead <= 1.3x raw iceoryx2 (the cells that have a raw baseline; a TLS
    // cell's baseline is its plain TCP twin, reported and not a target).
    for c in cells.iter().filter(|c| {
        c.status == Status::Measured && c.baseline.is_some() && c.placement != Placement::RemoteTls
    }) {
        t.push(TargetCheck {
            target: "port-layer overhead ≤ 1.3× raw iceoryx2 (platform p50 ÷ raw p50, same repeat)"
                .into(),
            subject: format!(
                "{} vs raw {}",
                c.key().label(),
                c.baseline.as_deref().unwrap_or("")
            ),
            value: c.vs_baseline,
            limit: 1.3,
            unit: "×".into(),
            met: c.vs_baseline.is_some_and(|v| v <= 1.3),
        });
    }
    floor(cells, raw, &mut t);
    // A lossy cell misses every target it is part of.
    for check in &mut t {
        let lossy = cells.iter().filter(|c| c.lossy).any(|c| {
            check.subject.split(" vs ").next() == Some(c.key().label().as_str())
                || check.subject.split(" vs ").nth(1) == Some(c.key().label().as_str())
        });
        if lossy {
            check.met = false;
            check.subject.push_str(" (lossy)");
        }
    }
    t
}

/// A ratio of two medians, if both are finite and the divisor positive.
fn over(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) if y > 0.0 && x.is_finite() && y.is_finite() => Some(x / y),
        _ => None,
    }
}

/// The targets of the same-host latency floor: spinning without RT throttling stalls (platform
/// and raw alike), woken deliveries and calls near raw iceoryx2, fan-out near 1:1, no call
/// timing out.
fn floor(cells: &[Cell], raw: &[RawRow], t: &mut Vec<TargetCheck>) {
    const SPIN_P99_US: f64 = 100.0;
    // 6. Spinning: p99 <= 100 µs, platform (same host) and raw alike.
    for c in cells.iter().filter(|c| {
        c.status == Status::Measured
            && c.placement == Placement::SameHost
            && c.payload == Payload::Int
            && c.variant.as_deref() == Some("spin")
    }) {
        let us = c.p99_ms.map(|v| v * 1e3);
        t.push(TargetCheck {
            target: format!("same-host spinning one int: p99 ≤ {SPIN_P99_US} µs"),
            subject: c.key().label(),
            value: us,
            limit: SPIN_P99_US,
            unit: "µs".into(),
            met: us.is_some_and(|v| v <= SPIN_P99_US),
        });
    }
    for r in raw.iter().filter(|r| {
        r.status == Status::Measured
            && r.case.starts_with("data: publish-subscribe ")
            && r.case.ends_with(" int spin")
    }) {
        let us = r.p99_ms.map(|v| v * 1e3);
        let lossy = r.lost as f64 > 0.01 * r.samples as f64;
        t.push(TargetCheck {
            target: format!("raw iceoryx2 spinning one int: p99 ≤ {SPIN_P99_US} µs"),
            subject: format!("raw {}{}", r.case, if lossy { " (lossy)" } else { "" }),
            value: us,
            limit: SPIN_P99_US,
            unit: "µs".into(),
            met: !lossy && us.is_some_and(|v| v <= SPIN_P99_US),
        });
    }
    // 7. Woken deliveries and calls <= 1.2x their raw baseline (with notifier).
    for c in cells.iter().filter(|c| {
        c.status == Status::Measured
            && c.placement == Placement::SameHost
            && c.receiver == Some(crate::cells::Receiver::Woken)
            && c.baseline.is_some()
    }) {
        t.push(TargetCheck {
            target: "same-host woken: platform p50 ≤ 1.2× its raw iceoryx2 baseline (with \
                     notifier)"
                .into(),
            subject: format!(
                "{} vs raw {}",
                c.key().label(),
                c.baseline.as_deref().unwrap_or("")
            ),
            value: c.vs_baseline,
            limit: 1.2,
            unit: "×".into(),
            met: c.vs_baseline.is_some_and(|v| v <= 1.2),
        });
    }
    // 8. N:M woken <= 5x the 1:1 woken figure (per message).
    for (kind, variant) in [(Kind::Data, Some("woken")), (Kind::Event, None)] {
        let key = |topology| local(Placement::SameHost, kind, topology, Payload::Int, variant);
        let (Some(a), Some(b)) = (
            find(cells, &key(Topology::ManyToMany)),
            find(cells, &key(Topology::OneToOne)),
        ) else {
            continue;
        };
        let r = over(a.p50_ms, b.p50_ms);
        t.push(TargetCheck {
            target: "same-host N:M woken ≤ 5× the 1:1 woken figure (p50 ÷ p50)".into(),
            subject: format!("{} vs {}", a.key().label(), b.key().label()),
            value: r,
            limit: 5.0,
            unit: "×".into(),
            met: r.is_some_and(|v| v <= 5.0),
        });
    }
    // 9. No call timed out: a round trip never answered is a lost sample of the round-trip leg.
    for c in cells.iter().filter(|c| {
        c.status == Status::Measured
            && c.kind == Kind::Service
            && c.variant.as_deref() == Some("round-trip")
    }) {
        t.push(TargetCheck {
            target: "every service cell: 0 calls unanswered (timed out)".into(),
            subject: c.key().label(),
            value: Some(c.lost as f64),
            limit: 0.0,
            unit: "calls".into(),
            met: c.lost == 0,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::build_cells;

    fn measured(cells: &mut [Cell], label: &str, p50_ms: f64, p99_ms: f64) {
        let c = cells
            .iter_mut()
            .find(|c| c.key().label() == label)
            .unwrap_or_else(|| panic!("no cell {label}"));
        c.status = Status::Measured;
        c.p50_ms = Some(p50_ms);
        c.p99_ms = Some(p99_ms);
        c.samples = 1000;
    }

    fn copy_row() -> CopyRow {
        CopyRow {
            paper_ms: crate::cells::PAPER_COPY_MS,
            p50_ms: 0.2,
            p50_spread_ms: None,
            p99_ms: 0.3,
            max_ms: 0.4,
            samples: 10,
            ratio: None,
            repeat_p50_ms: vec![0.2],
        }
    }

    fn check<'a>(t: &'a [TargetCheck], target: &str, subject: &str) -> &'a TargetCheck {
        t.iter()
            .find(|x| x.target.starts_with(target) && x.subject.starts_with(subject))
            .unwrap_or_else(|| panic!("no target {target} on {subject}: {t:#?}"))
    }

    #[test]
    fn the_floor_targets_are_checked_on_their_cells() {
        let mut cells = build_cells(&[], &[], &[], &|_| false, None);
        measured(&mut cells, "data 1:1 same-host int spin", 0.0015, 40.0);
        measured(&mut cells, "data 1:1 same-host int woken", 0.020, 0.05);
        measured(&mut cells, "data N:M same-host int woken", 0.120, 0.5);
        measured(&mut cells, "event 1:1 same-host int", 0.020, 0.05);
        measured(&mut cells, "event N:M same-host int", 0.090, 0.5);
        measured(
            &mut cells,
            "service 1:1 same-host int round-trip",
            0.030,
            0.1,
        );
        measured(
            &mut cells,
            "service N:1 same-engine int round-trip",
            0.004,
            0.1,
        );
        measured(&mut cells, "data 1:1 same-engine int woken", 0.0015, 0.003);
        for c in cells.iter_mut() {
            match c.key().label().as_str() {
                "data 1:1 same-host int woken" => c.vs_baseline = Some(1.1),
                "event 1:1 same-host int" => c.vs_baseline = Some(1.3),
                "service N:1 same-engine int round-trip" => c.lost = 3,
                _ => {}
            }
        }
        let raw = vec![RawRow {
            case: "data: publish-subscribe 1:1 int spin".into(),
            status: Status::Measured,
            p50_ms: Some(0.001),
            p50_spread_ms: None,
            p99_ms: Some(0.05),
            max_ms: Some(0.1),
            samples: 1000,
            lost: 0,
            round_p50_ms: None,
            round_p99_ms: None,
            compared_with: vec![],
            method: String::new(),
            note: None,
        }];
        let t = targets(&cells, &copy_row(), &raw);
        // A spinner stalled by RT throttling misses; the raw one that did not, holds.
        let spin = check(
            &t,
            "same-host spinning one int: p99",
            "data 1:1 same-host int spin",
        );
        assert!(!spin.met && spin.value == Some(40_000.0));
        assert!(
            check(
                &t,
                "raw iceoryx2 spinning",
                "raw data: publish-subscribe 1:1"
            )
            .met
        );
        // Woken within 1.2x of raw holds, 1.3x misses.
        assert!(check(&t, "same-host woken", "data 1:1 same-host int woken").met);
        assert!(!check(&t, "same-host woken", "event 1:1 same-host int").met);
        // N:M woken: data 6x misses, events 4.5x holds.
        let data = check(&t, "same-host N:M woken", "data N:M");
        assert!(!data.met && data.value.is_some_and(|v| (v - 6.0).abs() < 1e-9));
        assert!(check(&t, "same-host N:M woken", "event N:M").met);
        // Calls: an unanswered one misses, in every placement.
        assert!(check(&t, "every service cell: 0 calls", "service 1:1 same-host").met);
        assert!(!check(&t, "every service cell: 0 calls", "service N:1 same-engine").met);
        // The paper comparison is the same-engine cell's: 23 µs ÷ 1.5 µs ≥ 10x is checked,
        // and no same-host cell is compared with the paper.
        assert!(
            t.iter()
                .filter(|x| x.target.contains("than the paper"))
                .all(|x| !x.subject.contains("same-host"))
        );
    }
}
