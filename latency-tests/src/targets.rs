//! The targets Table 1 is checked against (`--check`), each checked cell by cell.

use crate::cells::{CellKey, Fill, Kind, Payload, Placement, Topology};
use crate::results::{Cell, CopyRow, Status, TargetCheck};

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

/// Checks the targets against the figures.
pub fn targets(cells: &[Cell], copy: &CopyRow) -> Vec<TargetCheck> {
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
