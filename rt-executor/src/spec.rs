//! How a component wants to be executed: the values an application profile lowers into.
//!
//! These are plain data, shared by the profile loader (`profiles`), the engine and the
//! executors. Nothing here touches the operating system.

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Scheduling policy of an executor thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum SchedPolicy {
    /// `SCHED_OTHER`: the ordinary time-sharing policy; the priority is ignored.
    Other,
    /// `SCHED_FIFO`: fixed priority, runs until it blocks or a higher priority preempts it.
    #[default]
    Fifo,
    /// `SCHED_RR`: fixed priority with round-robin time slices among equal priorities.
    RoundRobin,
}

impl SchedPolicy {
    /// The name Linux and OPRoS profiles use (`SCHED_FIFO`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            SchedPolicy::Other => "SCHED_OTHER",
            SchedPolicy::Fifo => "SCHED_FIFO",
            SchedPolicy::RoundRobin => "SCHED_RR",
        }
    }

    /// Parses `SCHED_FIFO`, `FIFO`, `fifo`, `SCHED_RR`, `RR`, `SCHED_OTHER`, `OTHER`, `normal`.
    pub fn parse(s: &str) -> Option<SchedPolicy> {
        let t = s.trim();
        let t = t
            .strip_prefix("SCHED_")
            .or_else(|| t.strip_prefix("sched_"))
            .unwrap_or(t);
        match t.to_ascii_lowercase().as_str() {
            "fifo" => Some(SchedPolicy::Fifo),
            "rr" | "round_robin" | "roundrobin" => Some(SchedPolicy::RoundRobin),
            "other" | "normal" => Some(SchedPolicy::Other),
            _ => None,
        }
    }

    /// Valid priority range of this policy on Linux (1..=99 for FIFO/RR, 0 for OTHER).
    pub fn priority_range(self) -> std::ops::RangeInclusive<u8> {
        match self {
            SchedPolicy::Other => 0..=0,
            SchedPolicy::Fifo | SchedPolicy::RoundRobin => 1..=99,
        }
    }
}

impl std::fmt::Display for SchedPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Which CPU core an executor thread runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum CoreSelection {
    /// Let the engine spread executors over the available cores (the default).
    #[default]
    Auto,
    /// Pin to this core (0-based, as in `/proc/cpuinfo`).
    Pinned(usize),
    /// Do not pin: the kernel may run the thread on any core.
    Unpinned,
}

/// What happens when a component of a periodic executor overruns its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum MigrationPolicy {
    /// The other members of the executor move to a fresh executor and keep their period;
    /// the offender stays where it is and may finish (the default).
    #[default]
    Migrate,
    /// The offender is moved to the Error state once it returns; the others stay.
    Stop,
    /// Count the miss and do nothing else.
    Ignore,
}

impl MigrationPolicy {
    /// Parses `migrate`, `stop`, `ignore` (case-insensitive).
    pub fn parse(s: &str) -> Option<MigrationPolicy> {
        match s.trim().to_ascii_lowercase().as_str() {
            "migrate" => Some(MigrationPolicy::Migrate),
            "stop" => Some(MigrationPolicy::Stop),
            "ignore" => Some(MigrationPolicy::Ignore),
            _ => None,
        }
    }
}

/// Periodic execution parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PeriodicSpec {
    /// Release period.
    pub period: Duration,
    /// Scheduling priority (1..=99 for FIFO/RR).
    pub priority: u8,
    /// Scheduling policy.
    pub policy: SchedPolicy,
    /// Share an executor with every other component of equal period, priority and policy
    /// (`periodic-shared`, the default) or get one of its own (`periodic-exclusive`).
    pub exclusive: bool,
    /// Core pinning of the executor this component lands on.
    pub core: CoreSelection,
    /// Relative deadline after each release (defaults to the period).
    pub deadline: Option<Duration>,
    /// Execution budget of one cycle of this component (`on_execute` + `on_update`); exceeding it
    /// is counted (a budget overrun), exceeding the deadline triggers the migration policy.
    pub budget: Option<Duration>,
    /// Reaction to a deadline overrun.
    pub on_overrun: MigrationPolicy,
    /// Spin-before-release: the executor sleeps until `release − spin` and spins on the clock
    /// to the release, trading CPU time for the timer's wakeup latency. The executor takes the
    /// longest of its members' spins, bounded by [`PeriodicSpec::max_spin`].
    pub spin: Option<Duration>,
}

impl PeriodicSpec {
    /// A shared periodic spec with `SCHED_FIFO` at `priority`, automatic core, deadline = period.
    pub fn new(period: Duration, priority: u8) -> Self {
        PeriodicSpec {
            period,
            priority,
            policy: SchedPolicy::Fifo,
            exclusive: false,
            core: CoreSelection::Auto,
            deadline: None,
            budget: None,
            on_overrun: MigrationPolicy::Migrate,
            spin: None,
        }
    }

    /// The longest spin an executor of `period` performs: half the period. Spinning is
    /// realtime CPU time; with at most half of every period spent spinning, one executor's spin
    /// cannot bring its core near the kernel's realtime throttling limit (95 % by default), and
    /// the schedulability check counts the spin as part of the executor's demand.
    pub fn max_spin(period: Duration) -> Duration {
        period / 2
    }

    /// The effective relative deadline.
    pub fn deadline(&self) -> Duration {
        self.deadline.unwrap_or(self.period)
    }
}

/// How a component is executed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ExecutionMode {
    /// Released every period by an executor (`periodic`, `periodic-shared`, `periodic-exclusive`).
    Periodic(PeriodicSpec),
    /// A dedicated thread calls `on_execute` in a loop until the component is stopped
    /// (`aperiodic`, `non-periodic`).
    NonPeriodic {
        /// Scheduling priority of the thread.
        priority: u8,
        /// Scheduling policy of the thread.
        policy: SchedPolicy,
        /// Core pinning.
        core: CoreSelection,
    },
    /// No thread: runs only when a port or a call triggers it (`passive`).
    Passive,
}

impl ExecutionMode {
    /// A periodic, shared, `SCHED_FIFO` mode.
    pub fn periodic(period: Duration, priority: u8) -> Self {
        ExecutionMode::Periodic(PeriodicSpec::new(period, priority))
    }

    /// A non-periodic mode with `SCHED_OTHER`.
    pub fn non_periodic() -> Self {
        ExecutionMode::NonPeriodic {
            priority: 0,
            policy: SchedPolicy::Other,
            core: CoreSelection::Unpinned,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_names_parse() {
        assert_eq!(SchedPolicy::parse("SCHED_FIFO"), Some(SchedPolicy::Fifo));
        assert_eq!(SchedPolicy::parse("rr"), Some(SchedPolicy::RoundRobin));
        assert_eq!(
            SchedPolicy::parse(" SCHED_OTHER "),
            Some(SchedPolicy::Other)
        );
        assert_eq!(SchedPolicy::parse("SCHED_DEADLINE"), None);
        assert_eq!(
            MigrationPolicy::parse("Migrate"),
            Some(MigrationPolicy::Migrate)
        );
        assert_eq!(MigrationPolicy::parse("later"), None);
    }

    #[test]
    fn deadline_defaults_to_period() {
        let mut s = PeriodicSpec::new(Duration::from_millis(10), 50);
        assert_eq!(s.deadline(), Duration::from_millis(10));
        s.deadline = Some(Duration::from_millis(4));
        assert_eq!(s.deadline(), Duration::from_millis(4));
    }
}
