//! How a plan reads in `opros check`: nodes, executors and their members, connections.

use std::fmt;

use rt_executor::port::PortKind;
use rt_executor::spec::{CoreSelection, ExecutionMode, SchedPolicy};

use super::{ComponentInstance, ExecutorKind, Plan, fmt_queue};
use crate::diag::plural;
use crate::model::{ProfileKind, RestartPolicy};
use crate::parse::fmt_duration;

impl fmt::Display for Plan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = match self.kind {
            ProfileKind::Composite => "composite",
            _ => "application",
        };
        let executors: usize = self.nodes.iter().map(|n| n.executors.len()).sum();
        writeln!(f, "{kind} '{}' ({})", self.name, self.source.display())?;
        writeln!(
            f,
            "{} component{} on {} node{}, {} executor{}, {} connection{}",
            self.components.len(),
            plural(self.components.len()),
            self.nodes.len(),
            plural(self.nodes.len()),
            executors,
            plural(executors),
            self.connections.len(),
            plural(self.connections.len())
        )?;
        for node in &self.nodes {
            let host = node.spec.host.as_deref().unwrap_or("this host");
            let restart = match node.spec.restart {
                RestartPolicy::Never => "restart never".to_string(),
                RestartPolicy::OnFailure => format!(
                    "restart on-failure, at most {} times, backoff {}",
                    node.spec.max_restarts,
                    fmt_duration(node.spec.backoff)
                ),
            };
            writeln!(f)?;
            writeln!(f, "node {} ({host}; {restart})", node.id())?;
            for e in &node.executors {
                let what = match (e.kind, e.period) {
                    (ExecutorKind::Periodic, Some(p)) => format!("every {}", fmt_duration(p)),
                    (ExecutorKind::PeriodicExclusive, Some(p)) => {
                        format!("every {}, exclusive", fmt_duration(p))
                    }
                    _ => "own thread, non-periodic".to_string(),
                };
                writeln!(
                    f,
                    "  executor {}: {what}, {}, {}",
                    e.name,
                    fmt_sched(e.policy, e.priority),
                    fmt_core(e.core)
                )?;
                for m in &e.members {
                    if let Some(c) = self.component(m) {
                        writeln!(f, "    {}", member_line(c))?;
                    }
                }
            }
            if !node.passive.is_empty() {
                writeln!(f, "  passive (port service thread):")?;
                for m in &node.passive {
                    if let Some(c) = self.component(m) {
                        writeln!(f, "    {}", member_line(c))?;
                    }
                }
            }
        }
        writeln!(f)?;
        if self.connections.is_empty() {
            write!(f, "no connections")?;
            return Ok(());
        }
        write!(f, "connections")?;
        let width = self
            .connections
            .iter()
            .map(|c| c.source.to_string().len() + c.target.to_string().len() + 4)
            .max()
            .unwrap_or(0);
        for c in &self.connections {
            let arrow = format!("{} -> {}", c.source, c.target);
            let mut detail = vec![c.type_name.clone()];
            if let Some(q) = c.queue {
                detail.push(fmt_queue(q));
            }
            detail.push(c.route.to_string());
            detail.push(
                if c.same_node {
                    "same node"
                } else if c.same_host {
                    "across nodes"
                } else {
                    "across hosts"
                }
                .to_string(),
            );
            write!(
                f,
                "\n  {:<7} {arrow:<width$}  [{}]",
                kind_str(c.kind),
                detail.join(", ")
            )?;
        }
        Ok(())
    }
}

fn member_line(c: &ComponentInstance) -> String {
    let mut s = c.name.clone();
    let mut extra: Vec<String> = Vec::new();
    if c.implementation != c.name {
        extra.push(format!("implementation {}", c.implementation));
    }
    if let ExecutionMode::Periodic(p) = c.execution {
        if let Some(d) = p.deadline {
            extra.push(format!("deadline {}", fmt_duration(d)));
        }
        if let Some(b) = p.budget {
            extra.push(format!("budget {}", fmt_duration(b)));
        }
        if p.on_overrun != rt_executor::spec::MigrationPolicy::Migrate {
            extra.push(format!("on overrun {:?}", p.on_overrun).to_lowercase());
        }
    }
    if let Some(d) = &c.cris_device {
        extra.push(format!("device {d}"));
    }
    if !extra.is_empty() {
        s.push_str(&format!(" ({})", extra.join(", ")));
    }
    s
}

fn fmt_core(c: CoreSelection) -> String {
    match c {
        CoreSelection::Auto => "core auto".into(),
        CoreSelection::Pinned(n) => format!("core {n}"),
        CoreSelection::Unpinned => "unpinned".into(),
    }
}

fn fmt_sched(policy: SchedPolicy, priority: u8) -> String {
    match policy {
        SchedPolicy::Other => "SCHED_OTHER".into(),
        p => format!("{p} priority {priority}"),
    }
}

/// `data`, `event` or `service`, as in `port_connection@port_type`.
fn kind_str(k: PortKind) -> &'static str {
    match k {
        PortKind::Data => "data",
        PortKind::Event => "event",
        PortKind::Service => "service",
    }
}
