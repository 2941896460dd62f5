//! CPU steal time and load of the host while the benchmark runs, from `/proc/stat` and
//! `/proc/loadavg`: on a virtual machine, time the hypervisor gave to another guest is time a
//! measured thread did not run, so cells measured while steal was high are marked.

/// Cumulative CPU times of all cores (clock ticks), from the `cpu` line of `/proc/stat`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CpuTimes {
    /// Stolen ticks.
    pub steal: u64,
    /// All ticks (user, nice, system, idle, iowait, irq, softirq, steal).
    pub total: u64,
}

/// Parses the `cpu` line of a `/proc/stat` text.
pub fn parse_stat(text: &str) -> Option<CpuTimes> {
    let line = text.lines().find(|l| l.starts_with("cpu "))?;
    let v: Vec<u64> = line
        .split_whitespace()
        .skip(1)
        .take(8)
        .map(|x| x.parse().ok())
        .collect::<Option<_>>()?;
    if v.len() < 8 {
        return None;
    }
    Some(CpuTimes {
        steal: v[7],
        total: v.iter().sum(),
    })
}

/// The host's CPU times now, if `/proc/stat` is readable.
pub fn cpu_times() -> Option<CpuTimes> {
    parse_stat(&std::fs::read_to_string("/proc/stat").ok()?)
}

/// Steal between two samples, in percent of all CPU time.
pub fn steal_pct(a: Option<CpuTimes>, b: Option<CpuTimes>) -> Option<f64> {
    let (a, b) = (a?, b?);
    let total = b.total.checked_sub(a.total)?;
    (total > 0).then(|| b.steal.saturating_sub(a.steal) as f64 * 100.0 / total as f64)
}

/// The 1-minute load average.
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Steal above this share (percent) marks a cell.
pub const HIGH_STEAL_PCT: f64 = 2.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steal_comes_from_the_cpu_line() {
        let a = parse_stat("cpu  100 0 50 800 10 0 0 40 0 0\ncpu0 1 2 3 4 5 6 7 8\n").unwrap();
        assert_eq!(a.steal, 40);
        assert_eq!(a.total, 1000);
        let b = parse_stat("cpu  150 0 60 880 10 0 0 50 0 0\n").unwrap();
        // 10 stolen of 150 ticks.
        let p = steal_pct(Some(a), Some(b)).unwrap();
        assert!((p - 1000.0 / 150.0).abs() < 1e-9, "{p}");
        assert!(parse_stat("cpu0 1 2\n").is_none());
        assert_eq!(steal_pct(Some(b), Some(b)), None);
    }
}
