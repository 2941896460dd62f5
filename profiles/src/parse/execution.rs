//! `execution_semantics`: the OPRoS values as written, and the [`ExecutionMode`] they lower into
//! (the defaults are in the crate docs).

use std::time::Duration;

use rt_executor::spec::{CoreSelection, ExecutionMode, MigrationPolicy, PeriodicSpec, SchedPolicy};

use super::fields::{Fields, Value, fmt_duration, leaf_text, parse_ms};
use super::limits::{MAX_CORE, MAX_PERIOD, MIN_PERIOD};
use crate::diag::{Diags, Location};
use crate::model::{ExecutionSemantics, ExecutionType};
use crate::xml::{Element, shorten};

/// Default priority of a real-time component whose profile names none.
pub const DEFAULT_PRIORITY: u8 = 50;

/// The semantics of a component whose profile has none (an error already reported).
pub(super) fn placeholder_execution(loc: &Location) -> ExecutionSemantics {
    ExecutionSemantics {
        loc: loc.clone(),
        kind: ExecutionType::Passive,
        period_ms: None,
        priority: None,
        policy: None,
        instance_creation: None,
        lifecycle_type: None,
        core: None,
        core_loc: None,
        deadline: None,
        budget: None,
        overrun_policy: None,
        spin: None,
        mode: ExecutionMode::Passive,
    }
}

/// Reads `execution_semantics` (fields in the order OPRoS writes them, so that diagnostics come
/// in the order of the file).
pub(super) fn read_execution(es: &Element, diags: &mut Diags) -> ExecutionSemantics {
    let mut f = Fields::new(es);
    let mut exec = placeholder_execution(&es.loc);
    let kind = read_type(&mut f, diags);
    exec.kind = kind;
    let period = read_period(&mut f, es, kind, &mut exec, diags);
    let (policy, priority) = read_scheduling(&mut f, kind, &mut exec, diags);
    read_creation(&mut f, &mut exec, diags);
    if let Some((core, loc)) = read_core(&mut f, kind, diags) {
        exec.core = Some(core);
        exec.core_loc = Some(loc);
    }
    read_deadline_and_budget(&mut f, kind, period, &mut exec, diags);
    exec.overrun_policy = read_overrun_policy(&mut f, kind, diags);
    exec.spin = read_spin(&mut f, kind, period, diags);
    f.finish(diags);

    exec.mode = match kind {
        ExecutionType::Periodic
        | ExecutionType::PeriodicShared
        | ExecutionType::PeriodicExclusive => ExecutionMode::Periodic(PeriodicSpec {
            period: period.unwrap_or(Duration::from_millis(1)),
            priority,
            policy,
            exclusive: kind == ExecutionType::PeriodicExclusive,
            core: exec.core.unwrap_or(CoreSelection::Auto),
            deadline: exec.deadline,
            budget: exec.budget,
            on_overrun: exec.overrun_policy.unwrap_or(MigrationPolicy::Migrate),
            spin: exec.spin,
        }),
        ExecutionType::Aperiodic => ExecutionMode::NonPeriodic {
            priority,
            policy,
            core: exec.core.unwrap_or(CoreSelection::Unpinned),
        },
        ExecutionType::Passive => ExecutionMode::Passive,
    };
    exec
}

/// `type`; an unknown or missing one reads as passive (the error is reported).
fn read_type(f: &mut Fields<'_>, diags: &mut Diags) -> ExecutionType {
    f.required("type", diags)
        .and_then(|v| {
            v.parse(diags, ExecutionType::parse, |t| {
                format!(
                    "unknown execution type '{t}'; expected periodic, periodic-shared, periodic-exclusive, aperiodic (non-periodic) or passive"
                )
            })
        })
        .unwrap_or(ExecutionType::Passive)
}

/// `period`: the period of a periodic component (`None` when missing or invalid, reported).
fn read_period(
    f: &mut Fields<'_>,
    es: &Element,
    kind: ExecutionType,
    exec: &mut ExecutionSemantics,
    diags: &mut Diags,
) -> Option<Duration> {
    let Some(v) = f.value("period", diags) else {
        if kind.is_periodic() {
            diags.error(
                &es.loc,
                "execution_semantics",
                "a periodic component needs a <period> (in ms)",
            );
        }
        return None;
    };
    match parse_ms(&v.text) {
        Ok(d) if d.is_zero() => {
            diags.error(
                &v.loc,
                &v.element,
                format!(
                    "period must be greater than 0 ms (it is '{}')",
                    shorten(&v.text)
                ),
            );
            None
        }
        Ok(d) => {
            exec.period_ms = Some(d.as_secs_f64() * 1000.0);
            if kind.is_periodic() {
                return period_in_range(d, &v, diags);
            }
            diags.warn(
                &v.loc,
                &v.element,
                "a period only applies to periodic components; ignored",
            );
            None
        }
        Err(e) => {
            if v.text.trim().starts_with('-') {
                diags.error(
                    &v.loc,
                    &v.element,
                    format!("period must be greater than 0 ms: {e}"),
                );
            } else {
                diags.error(&v.loc, &v.element, format!("period {e}"));
            }
            None
        }
    }
}

/// A period within [`MIN_PERIOD`]..=[`MAX_PERIOD`]; outside, an error giving the reason.
fn period_in_range(d: Duration, v: &Value, diags: &mut Diags) -> Option<Duration> {
    if d < MIN_PERIOD {
        diags.error(
            &v.loc,
            &v.element,
            format!(
                "period {} is shorter than {}, the shortest period: a thread's wakeup alone takes microseconds, so the executor could not keep it",
                fmt_duration(d),
                fmt_duration(MIN_PERIOD)
            ),
        );
        return None;
    }
    if d > MAX_PERIOD {
        diags.error(
            &v.loc,
            &v.element,
            format!(
                "period {} is longer than {}, the longest period: a component that runs less often is an aperiodic component waiting for an event",
                fmt_duration(d),
                fmt_duration(MAX_PERIOD)
            ),
        );
        return None;
    }
    Some(d)
}

/// `policy` and `priority`: the effective policy and priority (see the crate docs).
fn read_scheduling(
    f: &mut Fields<'_>,
    kind: ExecutionType,
    exec: &mut ExecutionSemantics,
    diags: &mut Diags,
) -> (SchedPolicy, u8) {
    let policy = f.value("policy", diags).and_then(|v| {
        let p = v.parse(diags, SchedPolicy::parse, |t| {
            format!("unknown scheduling policy '{t}'; expected SCHED_FIFO, SCHED_RR or SCHED_OTHER")
        })?;
        Some((p, v))
    });
    exec.policy = policy.as_ref().map(|(p, _)| *p);

    let priority_v = f.value("priority", diags);
    let priority_raw = priority_v.as_ref().and_then(|v| {
        v.parse(
            diags,
            |t| t.parse::<i64>().ok(),
            |t| format!("priority '{t}' is not an integer"),
        )
    });
    exec.priority = priority_raw;

    // The policy: as written; otherwise SCHED_FIFO for periodic components and for threads that
    // name a priority, SCHED_OTHER for threads that do not.
    let effective = match (&policy, kind) {
        (Some((p, _)), _) => *p,
        (None, ExecutionType::Aperiodic) if priority_raw.is_none() => SchedPolicy::Other,
        (None, _) => SchedPolicy::Fifo,
    };
    let default = match effective {
        SchedPolicy::Other => 0,
        _ => DEFAULT_PRIORITY,
    };
    if kind == ExecutionType::Passive {
        for (v, what) in priority_v
            .iter()
            .map(|v| (v, "priority"))
            .chain(policy.iter().map(|(_, v)| (v, "policy")))
        {
            diags.warn(
                &v.loc,
                &v.element,
                format!("a passive component has no thread; its {what} is ignored"),
            );
        }
        return (effective, default);
    }
    let priority = match (priority_raw, &priority_v) {
        (Some(p), Some(v)) => checked_priority(p, v, effective, diags).unwrap_or(default),
        _ => default,
    };
    (effective, priority)
}

/// A written priority `p` under `policy`: `Some` when it applies and is in range.
fn checked_priority(p: i64, v: &Value, policy: SchedPolicy, diags: &mut Diags) -> Option<u8> {
    let range = policy.priority_range();
    if policy == SchedPolicy::Other {
        if p != 0 {
            diags.warn(
                &v.loc,
                &v.element,
                format!("priority {p} is ignored under SCHED_OTHER; give <policy>SCHED_FIFO</policy> for a real-time priority"),
            );
        }
        return None;
    }
    if p < i64::from(*range.start()) || p > i64::from(*range.end()) {
        diags.error(
            &v.loc,
            &v.element,
            format!(
                "priority {p} is out of range for {policy} ({}..={}); the profile priority is the Linux real-time priority",
                range.start(),
                range.end()
            ),
        );
        return None;
    }
    if p == i64::from(*range.end()) {
        diags.warn(
            &v.loc,
            &v.element,
            format!(
                "priority {p} leaves no higher priority for the deadline monitor; use at most {}",
                range.end() - 1
            ),
        );
    }
    Some(u8::try_from(p).unwrap_or(DEFAULT_PRIORITY))
}

/// `instance_creation` / `creation_type` / `lifecycle_type`: kept for information.
fn read_creation(f: &mut Fields<'_>, exec: &mut ExecutionSemantics, diags: &mut Diags) {
    let creation = f.child("instance_creation", diags).map(|c| {
        diags.warn(
            &c.loc,
            "instance_creation",
            "is read as <creation_type>, the element the OPRoS engine reads (it ignored <instance_creation>)",
        );
        (leaf_text(c, diags), c.loc.clone())
    });
    let creation = creation.or_else(|| {
        f.child("creation_type", diags)
            .map(|c| (leaf_text(c, diags), c.loc.clone()))
    });
    if let Some((c, loc)) = &creation
        && !c.eq_ignore_ascii_case("singleton")
        && !c.is_empty()
    {
        diags.warn(
            loc,
            "creation_type",
            format!(
                "creation type '{}': every subcomponent is one instance here (singleton)",
                shorten(c)
            ),
        );
    }
    exec.instance_creation = creation.map(|(c, _)| c);
    exec.lifecycle_type = f.value("lifecycle_type", diags).map(|v| v.text);
}

/// Our `core`: a core number, `auto` or `none`.
fn read_core(
    f: &mut Fields<'_>,
    kind: ExecutionType,
    diags: &mut Diags,
) -> Option<(CoreSelection, Location)> {
    let v = f.value("core", diags)?;
    let core = v.parse(
        diags,
        |t| match t.to_ascii_lowercase().as_str() {
            "auto" => Some(CoreSelection::Auto),
            "none" | "unpinned" | "any" => Some(CoreSelection::Unpinned),
            n => n
                .parse::<usize>()
                .ok()
                .filter(|c| *c <= MAX_CORE)
                .map(CoreSelection::Pinned),
        },
        |t| {
            if t.parse::<u64>().is_ok() {
                format!(
                    "core {t} does not exist on any Linux host (cores are numbered 0..={MAX_CORE})"
                )
            } else {
                format!("core '{t}' is not a core number, 'auto' or 'none'")
            }
        },
    )?;
    if kind == ExecutionType::Passive {
        diags.warn(
            &v.loc,
            &v.element,
            "a passive component has no thread; <core> is ignored",
        );
    }
    Some((core, v.loc))
}

/// A duration field of a periodic component (`deadline`, `budget`), greater than 0.
fn ms_field(
    name: &str,
    kind: ExecutionType,
    f: &mut Fields<'_>,
    diags: &mut Diags,
) -> Option<(Duration, Value)> {
    let v = f.value(name, diags)?;
    match parse_ms(&v.text) {
        Ok(d) if d.is_zero() => {
            diags.error(
                &v.loc,
                &v.element,
                format!("{name} must be greater than 0 ms"),
            );
            None
        }
        Ok(d) if name == "deadline" && d < MIN_PERIOD => {
            diags.error(
                &v.loc,
                &v.element,
                format!(
                    "deadline {} is shorter than {}, the shortest deadline: the deadline monitor wakes on a timer that cannot be kept more finely",
                    fmt_duration(d),
                    fmt_duration(MIN_PERIOD)
                ),
            );
            None
        }
        Ok(_) if !kind.is_periodic() => {
            diags.warn(
                &v.loc,
                &v.element,
                format!("a {name} only applies to periodic components; ignored"),
            );
            None
        }
        Ok(d) => Some((d, v)),
        Err(e) => {
            diags.error(&v.loc, &v.element, format!("{name} {e}"));
            None
        }
    }
}

/// Our `deadline` and `budget`, checked against the period and each other.
fn read_deadline_and_budget(
    f: &mut Fields<'_>,
    kind: ExecutionType,
    period: Option<Duration>,
    exec: &mut ExecutionSemantics,
    diags: &mut Diags,
) {
    let deadline = ms_field("deadline", kind, f, diags);
    let budget = ms_field("budget", kind, f, diags);
    if let (Some((d, v)), Some(p)) = (&deadline, period)
        && *d > p
    {
        diags.error(
            &v.loc,
            &v.element,
            format!(
                "deadline {} exceeds the period {}; a release must finish before the next one",
                fmt_duration(*d),
                fmt_duration(p)
            ),
        );
    }
    if let (Some((b, v)), Some(p)) = (&budget, period) {
        let limit = deadline.as_ref().map(|(d, _)| *d).unwrap_or(p);
        if *b > limit {
            diags.warn(
                &v.loc,
                &v.element,
                format!(
                    "budget {} exceeds the deadline {}; every cycle would count as a budget overrun",
                    fmt_duration(*b),
                    fmt_duration(limit)
                ),
            );
        }
    }
    exec.deadline = deadline.as_ref().map(|(d, _)| *d);
    exec.budget = budget.as_ref().map(|(d, _)| *d);
}

/// Our `spin_us` (periodic components only): whole microseconds, more than 0, at most half the
/// period (the bound the executor applies; see `rt_executor::PeriodicSpec::max_spin`).
fn read_spin(
    f: &mut Fields<'_>,
    kind: ExecutionType,
    period: Option<Duration>,
    diags: &mut Diags,
) -> Option<Duration> {
    let v = f.value("spin_us", diags)?;
    let us = v.parse(
        diags,
        |t| t.parse::<u64>().ok(),
        |t| format!("spin_us '{t}' is not a whole number of microseconds"),
    )?;
    if us == 0 {
        diags.error(
            &v.loc,
            &v.element,
            "spin_us must be greater than 0 (leave it out to sleep to every release)".to_string(),
        );
        return None;
    }
    if !kind.is_periodic() {
        diags.warn(
            &v.loc,
            &v.element,
            "spin_us only applies to periodic components; ignored".to_string(),
        );
        return None;
    }
    let spin = Duration::from_micros(us);
    if let Some(p) = period
        && spin > rt_executor::PeriodicSpec::max_spin(p)
    {
        diags.error(
            &v.loc,
            &v.element,
            format!(
                "spin_us {us} exceeds half the period {}: spinning is realtime CPU time, and more \
                 would bring the core near the kernel's realtime throttling limit",
                fmt_duration(p)
            ),
        );
        return None;
    }
    Some(spin)
}

/// Our `overrun_policy` (periodic components only).
fn read_overrun_policy(
    f: &mut Fields<'_>,
    kind: ExecutionType,
    diags: &mut Diags,
) -> Option<MigrationPolicy> {
    let v = f.value("overrun_policy", diags)?;
    let p = v.parse(diags, MigrationPolicy::parse, |t| {
        format!("overrun_policy '{t}' is not migrate, stop or ignore")
    })?;
    if !kind.is_periodic() {
        diags.warn(
            &v.loc,
            &v.element,
            "an overrun policy only applies to periodic components; ignored",
        );
        return None;
    }
    Some(p)
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use rt_executor::spec::{CoreSelection, ExecutionMode, MigrationPolicy, SchedPolicy};

    use super::super::component_for_test as component;

    #[test]
    fn periodic_semantics_lower_to_fifo() {
        let (c, d) = component(
            "<execution_semantics><type>periodic-exclusive</type><period>2.5</period><priority>60</priority>\
             <core>1</core><deadline>2</deadline><budget>1</budget><overrun_policy>stop</overrun_policy></execution_semantics>",
        );
        assert!(d.is_empty(), "{d:?}");
        let ExecutionMode::Periodic(s) = c.execution.mode else {
            panic!()
        };
        assert_eq!(s.period, Duration::from_micros(2500));
        assert_eq!(s.priority, 60);
        assert_eq!(s.policy, SchedPolicy::Fifo);
        assert!(s.exclusive);
        assert_eq!(s.core, CoreSelection::Pinned(1));
        assert_eq!(s.deadline, Some(Duration::from_millis(2)));
        assert_eq!(s.budget, Some(Duration::from_millis(1)));
        assert_eq!(s.on_overrun, MigrationPolicy::Stop);
        assert_eq!(c.implementation, "C");
    }

    #[test]
    fn aperiodic_without_priority_is_sched_other() {
        let (c, d) =
            component("<execution_semantics><type>non-periodic</type></execution_semantics>");
        assert!(d.is_empty(), "{d:?}");
        assert_eq!(
            c.execution.mode,
            ExecutionMode::NonPeriodic {
                priority: 0,
                policy: SchedPolicy::Other,
                core: CoreSelection::Unpinned
            }
        );
        let (c, _) = component(
            "<execution_semantics><type>aperiodic</type><priority>20</priority><core>none</core></execution_semantics>",
        );
        assert_eq!(
            c.execution.mode,
            ExecutionMode::NonPeriodic {
                priority: 20,
                policy: SchedPolicy::Fifo,
                core: CoreSelection::Unpinned
            }
        );
    }

    #[test]
    fn execution_errors_are_located() {
        let (_, d) = component(
            "<execution_semantics><type>periodic</type>\n<period>0</period><priority>100</priority></execution_semantics>",
        );
        let errs: Vec<_> = d.iter().filter(|x| x.is_error()).collect();
        assert_eq!(errs.len(), 2, "{d:?}");
        assert_eq!(
            (
                errs[0].element.as_str(),
                errs[0].location.line,
                errs[0].location.column
            ),
            ("period", 5, 1)
        );
        assert!(errs[1].message.contains("out of range"));
        let (_, d) = component(
            "<execution_semantics><type>periodic</type><period>10</period><deadline>11</deadline></execution_semantics>",
        );
        assert!(
            d.iter()
                .any(|x| x.is_error() && x.message.contains("exceeds the period")),
            "{d:?}"
        );
        let (_, d) = component("<execution_semantics><type>sometimes</type></execution_semantics>");
        assert!(
            d.iter()
                .any(|x| x.is_error() && x.message.contains("unknown execution type"))
        );
        let (_, d) = component("<execution_semantics><type>periodic</type></execution_semantics>");
        assert!(
            d.iter()
                .any(|x| x.is_error() && x.message.contains("needs a <period>"))
        );
        let (_, d) = component(
            "<execution_semantics><type>periodic</type><period>5</period><priority>99</priority></execution_semantics>",
        );
        assert!(
            d.iter()
                .any(|x| !x.is_error() && x.message.contains("deadline monitor"))
        );
        let (_, d) = component(
            "<execution_semantics><type>periodic</type><period>5</period><policy>SCHED_OTHER</policy><priority>3</priority></execution_semantics>",
        );
        assert!(d.iter().all(|x| !x.is_error()));
        assert!(
            d.iter()
                .any(|x| x.message.contains("ignored under SCHED_OTHER"))
        );
    }
}
