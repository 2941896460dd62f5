//! Renders the results: the table on stdout, `table1.md`, `table1.json` and `table1.svg`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::cells::{
    PAPER_COPY_MS, REMOTE_METHOD, SAME_ENGINE_METHOD, SAME_HOST_METHOD, SERVICE_NA,
};
use crate::results::{Cell, Results, Status};

/// A millisecond figure with three significant digits.
pub fn ms(v: f64) -> String {
    if v.is_infinite() && v > 0.0 {
        return "∞".into();
    }
    if v <= 0.0 || !v.is_finite() {
        return "0".into();
    }
    let digits = (2 - v.log10().floor() as i32).clamp(0, 9) as usize;
    format!("{v:.digits$}")
}

fn opt_ms(v: Option<f64>) -> String {
    v.map_or("-".into(), ms)
}

/// ` round p50 .. p99 ..` of a raw fan row (empty for 1:1).
fn raw_round(w: &crate::results::RawRow) -> String {
    w.round_p50_ms.map_or(String::new(), |r| {
        format!(" round p50 {} p99 {}", ms(r), opt_ms(w.round_p99_ms))
    })
}

fn spread(v: Option<[f64; 2]>) -> String {
    v.map_or("-".into(), |[a, b]| format!("{}–{}", ms(a), ms(b)))
}

fn ratio_spread(v: Option<f64>, sp: Option<[f64; 2]>) -> String {
    match (v, sp) {
        (Some(_), Some([a, b])) if a != b => {
            format!("{} [{}–{}]", ratio(v), ratio(Some(a)), ratio(Some(b)))
        }
        _ => ratio(v),
    }
}

fn flags(c: &Cell) -> String {
    let mut f = Vec::new();
    if c.lossy {
        f.push("LOSSY".to_string());
    }
    if c.high_steal {
        f.push(format!("steal {:.1} %", c.steal_pct.unwrap_or(0.0)));
    }
    f.join(", ")
}

fn ratio(v: Option<f64>) -> String {
    match v {
        Some(r) if r.is_infinite() => "∞".into(),
        Some(r) if r >= 100.0 => format!("{r:.0}×"),
        Some(r) if r >= 10.0 => format!("{r:.1}×"),
        Some(r) => format!("{r:.2}×"),
        None => "-".into(),
    }
}

fn header_lines(r: &Results) -> Vec<String> {
    let h = &r.host;
    let mut v = vec![
        format!(
            "host: {} | {} cores | kernel {} | PREEMPT_RT: {} | preemption: {} | RT throttling: {} | mlockall: {} | CPU latency request: {}",
            h.cpu,
            h.cores,
            h.kernel,
            if h.preempt_rt { "yes" } else { "no" },
            h.preemption.as_deref().unwrap_or("unknown"),
            h.rt_throttling
                .map_or("off".into(), |s| format!("{:.0} %", s * 100.0)),
            if h.memory_locked { "yes" } else { "no" },
            h.cpu_latency_us
                .map_or("none".into(), |us| format!("{us} µs (idle cores poll)"))
        ),
        format!(
            "senders (periodic executor): obtained {}",
            join_or(&h.senders_obtained, "-")
        ),
        format!(
            "spinning receivers (aperiodic threads): obtained {}",
            join_or(&h.spinning_receivers_obtained, "-")
        ),
        format!("woken receivers: {}", h.woken_receivers),
        format!(
            "raw iceoryx2 processes: {}; copy benchmark thread: {}",
            join_or(&h.raw_obtained, "-"),
            h.copy_obtained
        ),
        format!(
            "mode: {} (warm-up {:.2} s + {:.2} s measured per run, {} repeat(s) interleaved); built from {}; wall time {:.0} s",
            r.mode,
            r.warmup_s,
            r.measure_s,
            r.repeats,
            if r.commit.is_empty() { "?" } else { &r.commit },
            r.wall_s
        ),
        format!(
            "load: 1-min load average before {} / after {} / range over the runs {}; CPU steal {} over the run, at most {} in one run (cells above {} % are marked)",
            h.load_before.map_or("?".into(), |l| format!("{l:.2}")),
            h.load_after.map_or("?".into(), |l| format!("{l:.2}")),
            h.load_range
                .map_or("?".into(), |[a, b]| format!("{a:.2}–{b:.2}")),
            h.steal_pct.map_or("?".into(), |p| format!("{p:.2} %")),
            h.steal_max_run_pct
                .map_or("?".into(), |p| format!("{p:.2} %")),
            crate::hostload::HIGH_STEAL_PCT
        ),
    ];
    for p in &h.processes {
        v.push(format!("process {p}"));
    }
    if !h.denied.is_empty() {
        v.push(format!("DENIED: {}", h.denied.join(" | ")));
    }
    v
}

fn join_or(v: &[String], empty: &str) -> String {
    if v.is_empty() {
        empty.to_string()
    } else {
        v.join(", ")
    }
}

fn status_text(c: &Cell) -> String {
    match c.status {
        Status::Measured => String::new(),
        Status::Failed => "FAILED".into(),
        s => s.as_str().into(),
    }
}

/// The table as printed on stdout.
pub fn text(r: &Results) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{}", r.title);
    for l in header_lines(r) {
        let _ = writeln!(s, "  {l}");
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "{:<8} {:<4} {:<11} {:<4} {:<11} {:>9} | {:>9} {:>17} {:>9} {:>9} {:>7} {:>5} | {:>9} | {:>9} {:>7} {:>7} flags",
        "kind",
        "topo",
        "place",
        "load",
        "variant",
        "paper ms",
        "p50 ms",
        "p50 spread",
        "p99 ms",
        "max ms",
        "samples",
        "lost",
        "round p50",
        "paper/p50",
        "vs raw",
        "hw-norm",
    );
    let _ = writeln!(s, "{}", "-".repeat(154));
    let mut last_group = None;
    for c in &r.cells {
        let group = (c.placement, c.payload);
        if last_group.is_some() && last_group != Some(group) {
            let _ = writeln!(s);
        }
        last_group = Some(group);
        let lead = format!(
            "{:<8} {:<4} {:<11} {:<4} {:<11} {:>9} |",
            c.kind.as_str(),
            c.topology.as_str(),
            c.placement.as_str(),
            c.payload.as_str(),
            c.variant.as_deref().unwrap_or("-"),
            paper(c),
        );
        match c.status {
            Status::Measured => {
                let _ = writeln!(
                    s,
                    "{lead} {:>9} {:>17} {:>9} {:>9} {:>7} {:>5} | {:>9} | {:>9} {:>7} {:>7} {}",
                    opt_ms(c.p50_ms),
                    spread(c.p50_spread_ms),
                    opt_ms(c.p99_ms),
                    opt_ms(c.max_ms),
                    c.samples,
                    c.lost,
                    opt_ms(c.round_p50_ms),
                    ratio(c.ratio),
                    ratio(c.vs_baseline),
                    ratio(c.hw_normalised),
                    flags(c)
                );
            }
            Status::NotApplicable => {
                let _ = writeln!(s, "{lead} NA: no such cell (see below)");
            }
            _ => {
                let _ = writeln!(
                    s,
                    "{lead} {}: {}",
                    status_text(c),
                    c.note.as_deref().unwrap_or("")
                );
            }
        }
    }
    let _ = writeln!(s);
    let cp = &r.copy_benchmark;
    let _ = writeln!(
        s,
        "{:<36} {:>9} | {:>9} {:>17} {:>9} {:>9} {:>7} {:>5} | {:>9} | {:>9}",
        "copy 1M ints into another Vec",
        ms(cp.paper_ms),
        ms(cp.p50_ms),
        spread(cp.p50_spread_ms),
        ms(cp.p99_ms),
        ms(cp.max_ms),
        cp.samples,
        "",
        "",
        ratio(cp.ratio)
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "raw iceoryx2 0.10 baselines (the port layer's service type, two processes, same topology, scheduling, period, queue, payload and wait strategy; run right after their platform run in every repeat), ms:"
    );
    for w in &r.raw_iceoryx2 {
        match w.status {
            Status::Measured => {
                let _ = writeln!(
                    s,
                    "  {:<56} p50 {:>9} [{}] p99 {:>9} max {:>9}{} ({} samples, {} lost) | baseline of {}{}",
                    w.case,
                    opt_ms(w.p50_ms),
                    spread(w.p50_spread_ms),
                    opt_ms(w.p99_ms),
                    opt_ms(w.max_ms),
                    raw_round(w),
                    w.samples,
                    w.lost,
                    join_or(&w.compared_with, "-"),
                    w.note.as_ref().map_or(String::new(), |n| format!(" ({n})"))
                );
            }
            _ => {
                let _ = writeln!(
                    s,
                    "  {:<16} FAILED: {}",
                    w.case,
                    w.note.as_deref().unwrap_or("")
                );
            }
        }
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "NA: service 1:M and N:M: {SERVICE_NA}.");
    let _ = writeln!(s, "same-engine: {SAME_ENGINE_METHOD}.");
    let _ = writeln!(s, "same-host: {SAME_HOST_METHOD}.");
    let _ = writeln!(s, "remote: {REMOTE_METHOD}.");
    let notes: Vec<&Cell> = r
        .cells
        .iter()
        .filter(|c| c.status == Status::Measured && c.note.is_some())
        .collect();
    for c in notes {
        let _ = writeln!(
            s,
            "note [{}]: {}",
            c.key().label(),
            c.note.as_deref().unwrap_or("")
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "targets:");
    for l in target_lines(r) {
        let _ = writeln!(s, "  {l}");
    }
    s
}

fn target_lines(r: &Results) -> Vec<String> {
    let mut out = Vec::new();
    let mut seen: Vec<&str> = Vec::new();
    for t in &r.targets {
        if !seen.contains(&t.target.as_str()) {
            seen.push(&t.target);
        }
    }
    for name in seen {
        let all: Vec<_> = r.targets.iter().filter(|t| t.target == name).collect();
        let met = all.iter().filter(|t| t.met).count();
        out.push(format!(
            "[{}] {name}: {met}/{} met",
            if met == all.len() { "met" } else { "MISSED" },
            all.len()
        ));
        for t in all {
            let v = t.value.map_or("-".into(), |v| match t.unit.as_str() {
                "µs" => format!("{v:.2} µs"),
                "×" => format!("{v:.2}×"),
                other => format!("{v} {other}"),
            });
            let unit = match t.unit.as_str() {
                "µs" => " µs".to_string(),
                "×" => "×".to_string(),
                other => format!(" {other}"),
            };
            out.push(format!(
                "    {} {}: {v} (limit {}{unit})",
                if t.met { "ok  " } else { "MISS" },
                t.subject,
                t.limit,
            ));
        }
    }
    out
}

/// `table1.md`.
pub fn markdown(r: &Results) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# {}\n", r.title);
    let _ = writeln!(
        s,
        "Generated by `cargo run --release -p latency-tests` (see `../README.md` for the method). \
         Figures in milliseconds; ratio = paper ÷ our p50. The paper: 2.53 GHz dual-core laptop, \
         Windows Vista, 2010; remote over loopback.\n"
    );
    for l in header_lines(r) {
        let _ = writeln!(s, "- {l}");
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "p50 = median over the repeats of each run's median (per message: in fan-in/fan-out cells every sender→receiver pair is a sample), with the repeats' min–max; p99/max over all samples of all repeats; lost samples count as +∞ (∞ where a percentile falls among them); round p50 = first send → last receive of a round (fan cells); vs raw = platform p50 ÷ raw iceoryx2 p50 of the same repeat (median over repeats; for a remote-tls cell, ÷ its plain remote twin's p50: what TLS costs); hw-norm = (paper ÷ p50) ÷ (paper copy row ÷ our copy row), per repeat, the median.\n"
    );
    let _ = writeln!(
        s,
        "| kind | topology | placement | payload | variant | receiver | paper ms | p50 ms | p50 spread | p99 ms | max ms | samples | lost | round p50 ms | paper ÷ p50 | vs raw | hw-norm | flags |"
    );
    let _ = writeln!(
        s,
        "|---|---|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"
    );
    for c in &r.cells {
        let row = match c.status {
            Status::Measured => format!(
                "{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {}",
                opt_ms(c.p50_ms),
                spread(c.p50_spread_ms),
                opt_ms(c.p99_ms),
                opt_ms(c.max_ms),
                c.samples,
                c.lost,
                opt_ms(c.round_p50_ms),
                ratio(c.ratio),
                ratio_spread(c.vs_baseline, c.vs_baseline_spread),
                ratio_spread(c.hw_normalised, c.hw_normalised_spread),
                flags(c)
            ),
            _ => format!("{} | | | | | | | | | | ", status_text(c)),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {row} |",
            c.kind.as_str(),
            c.topology.as_str(),
            c.placement.as_str(),
            c.payload.as_str(),
            c.variant.as_deref().unwrap_or(""),
            c.receiver.map_or("", |x| x.as_str()),
            paper(c),
        );
    }
    let cp = &r.copy_benchmark;
    let _ = writeln!(
        s,
        "| copy 1M ints into another Vec | | | | | | {} | {} | {} | {} | {} | {} | | | {} | | | |",
        ms(PAPER_COPY_MS),
        ms(cp.p50_ms),
        spread(cp.p50_spread_ms),
        ms(cp.p99_ms),
        ms(cp.max_ms),
        cp.samples,
        ratio(cp.ratio)
    );
    let _ = writeln!(s, "\nNA — service 1:M and N:M: {SERVICE_NA}.\n");
    let _ = writeln!(s, "same-engine — {SAME_ENGINE_METHOD}.\n");
    let _ = writeln!(s, "same-host — {SAME_HOST_METHOD}.\n");
    let _ = writeln!(s, "remote — {REMOTE_METHOD}.\n");
    let _ = writeln!(
        s,
        "## Raw iceoryx2 baselines (every local run, same topology, same run, interleaved)\n"
    );
    let _ = writeln!(
        s,
        "| case | p50 ms | p50 spread | p99 ms | max ms | samples | lost | round p50 ms | round p99 ms | baseline of | method | note |"
    );
    let _ = writeln!(
        s,
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---|"
    );
    for w in &r.raw_iceoryx2 {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            w.case,
            if w.status == Status::Measured {
                opt_ms(w.p50_ms)
            } else {
                "FAILED".into()
            },
            spread(w.p50_spread_ms),
            opt_ms(w.p99_ms),
            opt_ms(w.max_ms),
            w.samples,
            w.lost,
            opt_ms(w.round_p50_ms),
            opt_ms(w.round_p99_ms),
            join_or(&w.compared_with, "- (a reference)"),
            w.method,
            w.note.as_deref().unwrap_or("")
        );
    }
    let notes: Vec<&Cell> = r
        .cells
        .iter()
        .filter(|c| c.note.is_some() && c.status == Status::Measured)
        .collect();
    if !notes.is_empty() {
        let _ = writeln!(s, "\n## Notes\n");
        for c in notes {
            let _ = writeln!(
                s,
                "- {}: {}",
                c.key().label(),
                c.note.as_deref().unwrap_or("")
            );
        }
    }
    let _ = writeln!(s, "\n## Targets\n");
    let _ = writeln!(s, "```text");
    for l in target_lines(r) {
        let _ = writeln!(s, "{l}");
    }
    let _ = writeln!(s, "```");
    s
}

/// The paper column of a cell: its figure, `NA` where the paper has none, `-` for a same-host
/// cell (the paper's local figures are compared with the same-engine cells).
fn paper(c: &Cell) -> String {
    match c.paper_ms {
        Some(v) => ms(v),
        None if c.placement.has_paper() || c.status == Status::NotApplicable => "NA".into(),
        None => "-".into(),
    }
}

/// A point of the chart: label, the paper's figure (none for same-host), p50, p99, the spread
/// of the repeats' p50s.
type Point = (String, Option<f64>, f64, f64, [f64; 2]);

/// `table1.svg`: the paper's figure and ours (p50, with p99 as a bar) of every measured cell
/// (same-host cells have no paper figure: theirs is beside the same-engine twin), on a log
/// scale.
pub fn svg(r: &Results, path: &Path) -> anyhow::Result<()> {
    let cells: Vec<&Cell> = r
        .cells
        .iter()
        .filter(|c| {
            c.status == Status::Measured
                && (c.paper_ms.is_some() || !c.placement.has_paper())
                && c.p50_ms.is_some()
        })
        .collect();
    let mut points: Vec<Point> = cells
        .iter()
        .map(|c| {
            let p50 = c.p50_ms.unwrap_or(0.0);
            (
                c.key().label(),
                c.paper_ms,
                p50,
                c.p99_ms.unwrap_or(0.0),
                c.p50_spread_ms.unwrap_or([p50, p50]),
            )
        })
        .collect();
    let cp = &r.copy_benchmark;
    points.push((
        "copy 1M ints".into(),
        Some(cp.paper_ms),
        cp.p50_ms,
        cp.p99_ms,
        cp.p50_spread_ms.unwrap_or([cp.p50_ms, cp.p50_ms]),
    ));
    let values = points
        .iter()
        .flat_map(|p| [p.1.unwrap_or(0.0), p.2, p.3, p.4[0], p.4[1]])
        .filter(|v| *v > 0.0 && v.is_finite());
    let (lo, hi) = values.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    let (lo, hi) = if lo <= hi {
        (
            10f64.powf((lo * 0.8).log10().floor()),
            10f64.powf((hi * 1.25).log10().ceil()),
        )
    } else {
        (1e-4, 1e3)
    };
    let n = points.len();
    let width = (n as u32 * 24 + 200).max(1500);
    let root = SVGBackend::new(path, (width, 680)).into_drawing_area();
    // +∞ (censored) figures are drawn at the top of the chart.
    let clip = |v: f64| if v.is_finite() { v } else { hi };
    let draw = || -> Result<(), Box<dyn std::error::Error + '_>> {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "OPRoS Table 1: paper (2010) vs this machine — ms, log scale; ours: p50 (median of repeats) with the repeats' min–max as error bar, thin line to p99",
                ("sans-serif", 22),
            )
            .margin(12)
            .x_label_area_size(150)
            .y_label_area_size(80)
            .build_cartesian_2d(0u32..n as u32, (lo..hi).log_scale())?;
        chart
            .configure_mesh()
            .x_labels(n)
            // The mesh centres its labels on the ticks; they are drawn below, rotated and
            // starting at the tick.
            .x_label_formatter(&|_| String::new())
            .y_desc("elapsed time (ms)")
            .y_label_formatter(&|y| ms(*y))
            .draw()?;
        chart
            .draw_series(
                points
                    .iter()
                    .enumerate()
                    .filter_map(|(i, p)| p.1.map(|v| (i, v)))
                    .map(|(i, v)| Circle::new((i as u32, v), 6, RED.filled())),
            )?
            .label("paper")
            .legend(|(x, y)| Circle::new((x, y), 6, RED.filled()));
        chart
            .draw_series(points.iter().enumerate().map(|(i, p)| {
                PathElement::new(
                    vec![(i as u32, clip(p.2)), (i as u32, clip(p.3.max(p.2)))],
                    BLUE.mix(0.35).stroke_width(1),
                )
            }))?
            .label("ours p50 … p99")
            .legend(|(x, y)| {
                PathElement::new(vec![(x - 8, y), (x + 8, y)], BLUE.mix(0.35).stroke_width(1))
            });
        chart
            .draw_series(points.iter().enumerate().map(|(i, p)| {
                PathElement::new(
                    vec![(i as u32, clip(p.4[0])), (i as u32, clip(p.4[1]))],
                    BLACK.stroke_width(2),
                )
            }))?
            .label("ours: min–max of the repeats' p50")
            .legend(|(x, y)| PathElement::new(vec![(x, y - 6), (x, y + 6)], BLACK.stroke_width(2)));
        // The error bars' caps.
        for end in [0, 1] {
            chart.draw_series(points.iter().enumerate().map(|(i, p)| {
                EmptyElement::at((i as u32, clip(p.4[end])))
                    + PathElement::new(vec![(-5, 0), (5, 0)], BLACK.stroke_width(2))
            }))?;
        }
        chart.draw_series(
            points
                .iter()
                .enumerate()
                .map(|(i, p)| Cross::new((i as u32, clip(p.2)), 6, BLUE.stroke_width(2))),
        )?;
        let style = TextStyle::from(
            ("sans-serif", 12)
                .into_font()
                .transform(FontTransform::Rotate90),
        )
        .pos(Pos::new(HPos::Left, VPos::Center));
        for (i, p) in points.iter().enumerate() {
            let (x, y) = chart.backend_coord(&(i as u32, lo));
            root.draw(&Text::new(p.0.clone(), (x, y + 8), style.clone()))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", path.display()))
}

/// Writes `table1.md`, `table1.json` and `table1.svg` into `dir`.
pub fn write_all(r: &Results, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::write(dir.join("table1.md"), markdown(r))?;
    std::fs::write(dir.join("table1.json"), serde_json::to_vec_pretty(r)?)?;
    svg(r, &dir.join("table1.svg"))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn milliseconds_keep_three_significant_digits() {
        assert_eq!(ms(0.0012345), "0.00123");
        assert_eq!(ms(13.387), "13.4");
        assert_eq!(ms(343.714), "344");
        assert_eq!(ms(0.023), "0.0230");
        assert_eq!(ms(0.0), "0");
    }
}
