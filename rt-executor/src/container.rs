//! The container: owns the components of one engine process, forms their executors, and drives
//! their lifecycle.
//!
//! Executor formation: periodic components of equal (period, priority, policy, pinned core)
//! share one executor (`periodic-shared`, the default), in the order they were added; a
//! `periodic-exclusive` component gets an executor of its own; every non-periodic component gets
//! a dedicated thread; passive components get none. Executors with `CoreSelection::Auto` are
//! spread round-robin over the allowed cores, starting from the highest-numbered core (core 0
//! usually serves most interrupts).
//!
//! Order: [`Container::initialize`] initialises every component in the order added;
//! [`Container::start`] spawns the executors and then starts every Ready component in that order;
//! [`Container::stop`] stops every Active component in reverse order and then joins the
//! executors; [`Container::destroy`] destroys in reverse order. Lifecycle callbacks run on the
//! thread that makes the request, with the component's executor held off (see [`crate::slot`]).

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use crate::component::Component;
use crate::context::Context;
use crate::executor::{self, ExecutorConfig, Member};
use crate::lifecycle::{LifecycleError, Request, State};
use crate::monitor::{self, MonitorHandle, Registry, lock};
use crate::port::{PortDecls, PortProvider};
use crate::properties::Properties;
use crate::realtime::{self, HostReport};
use crate::report::{
    ComponentReport, ContainerReport, ExecutorReport, MigrationReport, PortReport,
};
use crate::slot::{OwnerId, Slot};
use crate::spec::{CoreSelection, ExecutionMode, SchedPolicy};
use crate::stats::LatencySummary;
use crate::time::{MonoTime, nanos};

/// Container settings.
#[derive(Debug, Clone)]
pub struct ContainerConfig {
    /// Call `mlockall(MCL_CURRENT | MCL_FUTURE)` when starting.
    pub lock_memory: bool,
    /// Stack bytes each executor thread prefaults.
    pub prefault_stack: usize,
    /// How long a lifecycle request waits for a busy component.
    pub request_timeout: Duration,
    /// Delay between the end of the executors' realtime setup and their first release.
    pub start_delay: Duration,
    /// The cores executors may use (automatic spread and migrations); `None`: every core the
    /// process may run on.
    pub cores: Option<Vec<usize>>,
    /// Where the automatic spread starts (0: the highest-numbered core). Engines of one
    /// application use different offsets, so that their executors spread over the host.
    pub auto_core_offset: usize,
    /// While a `SCHED_FIFO` / `SCHED_RR` executor runs, hold a PM QoS CPU latency request of
    /// this much ([`realtime::hold_cpu_latency`]: idle cores that take longer to wake are not
    /// used). Default: 0 µs, as cyclictest does, unless the environment variable
    /// `OPROS_CPU_LATENCY_US` says another number of µs or `off` (then `None`: no request).
    pub cpu_latency: Option<Duration>,
}

/// The core the `n`-th executor with `CoreSelection::Auto` of a container gets (counting from
/// the container's `auto_core_offset`), among `cores` (the cores the process may use): the
/// last core first, then backwards, round robin — so that engines of one host, given
/// consecutive offsets, spread over the cores. `None` when no core is allowed.
pub fn auto_core(cores: &[usize], n: usize) -> Option<usize> {
    (!cores.is_empty()).then(|| cores[cores.len() - 1 - (n % cores.len())])
}

/// The default of [`ContainerConfig::cpu_latency`]: `OPROS_CPU_LATENCY_US` (µs, or `off`),
/// else 0 µs.
pub fn default_cpu_latency() -> Option<Duration> {
    match std::env::var("OPROS_CPU_LATENCY_US") {
        Ok(v) if v.trim().eq_ignore_ascii_case("off") => None,
        Ok(v) => match v.trim().parse::<u64>() {
            Ok(us) => Some(Duration::from_micros(us)),
            Err(_) => {
                tracing::warn!(
                    "OPROS_CPU_LATENCY_US={v:?} is neither a number of µs nor `off`; using 0 µs"
                );
                Some(Duration::ZERO)
            }
        },
        Err(_) => Some(Duration::ZERO),
    }
}

impl Default for ContainerConfig {
    fn default() -> Self {
        ContainerConfig {
            lock_memory: true,
            prefault_stack: 512 * 1024,
            request_timeout: Duration::from_secs(5),
            start_delay: Duration::from_millis(2),
            cores: None,
            auto_core_offset: 0,
            cpu_latency: default_cpu_latency(),
        }
    }
}

/// How one component is deployed in the container.
#[derive(Debug, Clone)]
pub struct ComponentSpec {
    /// Instance name, unique in the container.
    pub name: String,
    /// Execution mode.
    pub mode: ExecutionMode,
    /// Properties.
    pub properties: Properties,
    /// Declared ports (from the profile). Empty: ports are declared by the code that opens them.
    pub ports: PortDecls,
    /// Whether opening an undeclared port is an error (true for components from profiles).
    pub strict_ports: bool,
}

impl ComponentSpec {
    /// A spec with no properties and ports declared in code.
    pub fn new(name: &str, mode: ExecutionMode) -> Self {
        ComponentSpec {
            name: name.to_string(),
            mode,
            properties: Properties::default(),
            ports: PortDecls::default(),
            strict_ports: false,
        }
    }

    /// With properties.
    pub fn with_properties(mut self, p: Properties) -> Self {
        self.properties = p;
        self
    }

    /// With declared ports (strict: only these may be opened).
    pub fn with_ports(mut self, ports: PortDecls) -> Self {
        self.ports = ports;
        self.strict_ports = true;
        self
    }
}

/// A component could not be added, or the container could not start.
#[derive(Debug, thiserror::Error)]
pub enum ContainerError {
    /// Two components of the same name.
    #[error("a component named '{0}' already exists")]
    DuplicateName(String),
    /// The execution spec is invalid.
    #[error("component '{component}': {reason}")]
    InvalidSpec {
        /// Component.
        component: String,
        /// What is wrong.
        reason: String,
    },
    /// Components can only be added before start.
    #[error("cannot add component '{0}': the container is running")]
    Running(String),
    /// An executor thread could not be spawned.
    #[error("cannot spawn executor '{name}': {source}")]
    Spawn {
        /// Executor name.
        name: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Lifecycle requests failed (each error names its component).
    #[error("{}", .0.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("; "))]
    Lifecycle(Vec<LifecycleError>),
}

/// The executors that will form, as [`Container::plan`] reports them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExecutorPlan {
    /// Executor configuration.
    pub config: ExecutorConfig,
    /// Members, in execution order.
    pub members: Vec<String>,
    /// Periodic (true) or a non-periodic dedicated thread.
    pub periodic: bool,
}

/// Owns components and their executors.
pub struct Container {
    config: ContainerConfig,
    provider: Option<Arc<dyn PortProvider>>,
    slots: Vec<Arc<Slot>>,
    by_name: HashMap<String, usize>,
    registry: Arc<Registry>,
    monitor: Option<MonitorHandle>,
    started: bool,
    host: Option<HostReport>,
    cpu_latency_hold: Option<realtime::CpuLatencyHold>,
    stop_failures: Vec<String>,
}

impl Default for Container {
    fn default() -> Self {
        Container::new(ContainerConfig::default())
    }
}

impl Container {
    /// An empty container.
    pub fn new(config: ContainerConfig) -> Self {
        let registry = Registry::new();
        if let Some(c) = &config.cores {
            *lock(&registry.cores) = c.clone();
        }
        Container {
            config,
            provider: None,
            slots: Vec::new(),
            by_name: HashMap::new(),
            registry: Arc::new(registry),
            monitor: None,
            started: false,
            host: None,
            cpu_latency_hold: None,
            stop_failures: Vec::new(),
        }
    }

    /// Sets the transport that opens the components' ports.
    pub fn set_port_provider(&mut self, provider: Arc<dyn PortProvider>) {
        self.provider = Some(provider);
    }

    /// Adds a component (state Created).
    pub fn add(
        &mut self,
        spec: ComponentSpec,
        component: Box<dyn Component>,
    ) -> Result<(), ContainerError> {
        if self.started {
            return Err(ContainerError::Running(spec.name));
        }
        if self.by_name.contains_key(&spec.name) {
            return Err(ContainerError::DuplicateName(spec.name));
        }
        validate_mode(&spec.name, &spec.mode)?;
        let mut ctx = Context::new(&spec.name);
        ctx.properties = spec.properties;
        ctx.decls = spec.ports;
        ctx.strict_decls = spec.strict_ports;
        ctx.provider = self.provider.clone();
        let index = self.slots.len();
        let slot = Slot::new(index, component, ctx, spec.mode);
        self.by_name.insert(spec.name, index);
        self.slots.push(slot);
        Ok(())
    }

    /// Names of the components, in the order added.
    pub fn component_names(&self) -> Vec<String> {
        self.slots.iter().map(|s| s.name.to_string()).collect()
    }

    /// The state of a component.
    pub fn state(&self, name: &str) -> Option<State> {
        self.slot(name).map(|s| s.state())
    }

    fn slot(&self, name: &str) -> Option<&Arc<Slot>> {
        self.by_name.get(name).map(|&i| &self.slots[i])
    }

    /// The executors that will form (or have formed), without starting anything.
    pub fn plan(&self) -> Vec<ExecutorPlan> {
        let cores = lock(&self.registry.cores).clone();
        let mut auto_cursor = self.config.auto_core_offset;
        let mut auto_core = |sel: CoreSelection| -> Option<usize> {
            match sel {
                CoreSelection::Pinned(c) => Some(c),
                CoreSelection::Unpinned => None,
                CoreSelection::Auto => {
                    let c = auto_core(&cores, auto_cursor);
                    auto_cursor += 1;
                    c
                }
            }
        };
        let mut plans: Vec<ExecutorPlan> = Vec::new();
        let mut shared: HashMap<(u64, u8, SchedPolicy, CoreSelection), usize> = HashMap::new();
        for slot in &self.slots {
            match slot.mode {
                ExecutionMode::Periodic(p) => {
                    let key = (nanos(p.period), p.priority, p.policy, p.core);
                    let spin = p
                        .spin
                        .unwrap_or_default()
                        .min(crate::spec::PeriodicSpec::max_spin(p.period));
                    if !p.exclusive
                        && let Some(&i) = shared.get(&key)
                    {
                        plans[i].members.push(slot.name.to_string());
                        plans[i].config.spin = plans[i].config.spin.max(spin);
                        continue;
                    }
                    let name = if p.exclusive {
                        format!("excl-{}", slot.name)
                    } else {
                        format!("periodic-{}-p{}", fmt_period(p.period), p.priority)
                    };
                    let name = unique_name(&plans, name);
                    plans.push(ExecutorPlan {
                        config: ExecutorConfig {
                            name,
                            period: p.period,
                            policy: p.policy,
                            priority: p.priority,
                            core: auto_core(p.core),
                            prefault_stack: self.config.prefault_stack,
                            spin,
                        },
                        members: vec![slot.name.to_string()],
                        periodic: true,
                    });
                    if !p.exclusive {
                        shared.insert(key, plans.len() - 1);
                    }
                }
                ExecutionMode::NonPeriodic {
                    priority,
                    policy,
                    core,
                } => plans.push(ExecutorPlan {
                    config: ExecutorConfig {
                        name: unique_name(&plans, format!("thread-{}", slot.name)),
                        period: Duration::ZERO,
                        policy,
                        priority,
                        core: auto_core(core),
                        prefault_stack: self.config.prefault_stack,
                        spin: Duration::ZERO,
                    },
                    members: vec![slot.name.to_string()],
                    periodic: false,
                }),
                ExecutionMode::Passive => {}
            }
        }
        plans
    }

    fn apply_all(&self, req: Request, from: &[State], reverse: bool) -> Result<(), ContainerError> {
        let mut errors = Vec::new();
        let order: Vec<&Arc<Slot>> = if reverse {
            self.slots.iter().rev().collect()
        } else {
            self.slots.iter().collect()
        };
        for slot in order {
            if !from.contains(&slot.state()) {
                continue;
            }
            if let Err(e) = slot.request(req, self.config.request_timeout) {
                errors.push(e);
            }
        }
        if errors.is_empty() {
            Ok(())
        } else {
            Err(ContainerError::Lifecycle(errors))
        }
    }

    /// Initialises every Created component, in the order added. A failing component goes to
    /// Error; the others are initialised all the same, and every failure is returned.
    pub fn initialize(&mut self) -> Result<(), ContainerError> {
        self.apply_all(Request::Initialize, &[State::Created], false)
    }

    /// Sets up the process (mlockall), spawns the executors, then starts every Ready component in
    /// the order added.
    pub fn start(&mut self) -> Result<(), ContainerError> {
        if !self.started {
            self.spawn_executors()?;
            self.started = true;
        }
        let r = self.apply_all(Request::Start, &[State::Ready, State::Inactive], false);
        self.unpark_all();
        r
    }

    fn spawn_executors(&mut self) -> Result<(), ContainerError> {
        let mut host = realtime::setup_process(self.config.lock_memory);
        let plans = self.plan();
        let realtime = plans.iter().any(|p| p.config.policy != SchedPolicy::Other);
        if let (true, Some(max), None) = (realtime, self.config.cpu_latency, &self.cpu_latency_hold)
        {
            match realtime::hold_cpu_latency(max) {
                Ok(h) => self.cpu_latency_hold = Some(h),
                Err(e) => host.warnings.push(e),
            }
        }
        host.cpu_latency_us = self.cpu_latency_hold.as_ref().map(|h| h.us());
        self.host = Some(host);
        let mut monitor_priority: Option<(SchedPolicy, u8)> = None;
        let mut periodic = Vec::new();
        for plan in plans {
            let id = self.registry.next_id();
            if plan.periodic {
                let p = (plan.config.policy, plan.config.priority);
                monitor_priority = Some(match monitor_priority {
                    None => p,
                    Some(m)
                        if p.0 != SchedPolicy::Other
                            && (m.0 == SchedPolicy::Other || p.1 > m.1) =>
                    {
                        p
                    }
                    Some(m) => m,
                });
            }
            let slots: Vec<Arc<Slot>> = plan
                .members
                .iter()
                .filter_map(|n| self.slot(n).cloned())
                .collect();
            for s in &slots {
                s.assign_owner(id);
            }
            let name = plan.config.name.clone();
            let handle = if plan.periodic {
                let members = slots
                    .into_iter()
                    .map(|s| {
                        let (deadline, budget) = match s.mode {
                            ExecutionMode::Periodic(p) => (p.deadline(), p.budget),
                            _ => (plan.config.period, None),
                        };
                        Member::new(s, deadline, budget)
                    })
                    .collect();
                executor::spawn_periodic(executor::PeriodicJob::new(
                    id,
                    plan.config,
                    members,
                    None,
                    0,
                ))
            } else {
                match slots.into_iter().next() {
                    Some(s) => executor::spawn_non_periodic(id, plan.config, s),
                    None => continue,
                }
            };
            match handle {
                Ok(h) => {
                    if !h.shared.config.period.is_zero() {
                        periodic.push(h.shared.clone());
                    }
                    self.registry.add_executor(h)
                }
                Err(source) => return Err(ContainerError::Spawn { name, source }),
            }
        }
        // Release the periodic executors together once every thread has done its realtime setup
        // (prefaulting, pinning), so that no first cycle is late because a neighbour was still
        // setting up. The time origin of each is aligned to a multiple of its period, so that
        // executors of harmonic periods release together.
        let setup_deadline = MonoTime::now() + Duration::from_secs(5);
        while periodic.iter().any(|e| !e.running.load(Ordering::Acquire))
            && MonoTime::now() < setup_deadline
        {
            crate::os::sleep_for(Duration::from_micros(200));
        }
        let origin = MonoTime::now() + self.config.start_delay;
        for e in &periodic {
            let period_ns = nanos(e.config.period).max(1);
            e.set_t0(MonoTime::from_nanos(
                origin.as_nanos().div_ceil(period_ns) * period_ns,
            ));
        }
        self.unpark_all();
        if !periodic.is_empty() {
            self.registry
                .start_standbys(periodic.len(), self.config.prefault_stack);
        }
        if let Some((policy, priority)) = monitor_priority {
            // One level above the highest periodic executor (SCHED_FIFO), so it always runs.
            let (policy, priority) = match policy {
                SchedPolicy::Other => (SchedPolicy::Other, 0),
                _ => (SchedPolicy::Fifo, priority.saturating_add(1).min(99)),
            };
            let m = monitor::spawn(
                self.registry.clone(),
                self.slots.clone(),
                policy,
                priority,
                self.config.prefault_stack,
            )
            .map_err(|source| ContainerError::Spawn {
                name: "deadline-monitor".into(),
                source,
            })?;
            self.monitor = Some(m);
        }
        Ok(())
    }

    fn unpark_all(&self) {
        for e in lock(&self.registry.executors).iter() {
            e.unpark();
        }
    }

    /// Takes every periodic component, in the order added, into one [`SteppedExecutor`](crate::executor::SteppedExecutor) that runs
    /// their cycles on the caller's thread (see there). The container must not have been started;
    /// components are started by [`Container::start`]-free requests (`request(name, Start)`) or
    /// by calling [`Container::initialize`] and then `request`.
    pub fn stepped(&mut self) -> Result<crate::executor::SteppedExecutor, ContainerError> {
        if self.started {
            return Err(ContainerError::Running("stepped executor".into()));
        }
        self.started = true;
        let id = self.registry.next_id();
        let mut period = Duration::ZERO;
        let members: Vec<Member> = self
            .slots
            .iter()
            .filter_map(|s| match s.mode {
                ExecutionMode::Periodic(p) => {
                    s.assign_owner(id);
                    if period.is_zero() || p.period < period {
                        period = p.period;
                    }
                    Some(Member::new(s.clone(), p.deadline(), p.budget))
                }
                _ => None,
            })
            .collect();
        Ok(crate::executor::SteppedExecutor::new(
            id,
            ExecutorConfig {
                name: "stepped".into(),
                period,
                policy: SchedPolicy::Other,
                priority: 0,
                core: None,
                prefault_stack: 0,
                spin: Duration::ZERO,
            },
            members,
        ))
    }

    /// Starts every Ready or Inactive component without spawning executors (for a
    /// [`SteppedExecutor`](crate::executor::SteppedExecutor)).
    pub fn start_components(&self) -> Result<(), ContainerError> {
        self.apply_all(Request::Start, &[State::Ready, State::Inactive], false)
    }

    /// Stops every Active component in reverse order, then stops and joins every executor.
    pub fn stop(&mut self) -> Result<(), ContainerError> {
        let r = self.apply_all(Request::Stop, &[State::Active], true);
        self.join_threads();
        r
    }

    fn join_threads(&mut self) {
        if let Some(m) = &mut self.monitor {
            m.stop();
        }
        self.monitor = None;
        self.registry.shutdown_standbys();
        let timeout = self.config.request_timeout;
        let mut failures = Vec::new();
        for e in lock(&self.registry.executors).iter_mut() {
            if let Err(msg) = e.stop_and_join(timeout) {
                failures.push(msg);
            }
        }
        self.stop_failures.extend(failures);
    }

    /// Executors that did not stop (a component stuck in a callback), as messages.
    pub fn stop_failures(&self) -> &[String] {
        &self.stop_failures
    }

    /// Destroys every component not yet Destroyed (stopping Active ones first), in reverse order.
    pub fn destroy(&mut self) -> Result<(), ContainerError> {
        let stopped = self.stop();
        let destroyed = self.apply_all(
            Request::Destroy,
            &[State::Created, State::Ready, State::Inactive, State::Error],
            true,
        );
        match (stopped, destroyed) {
            (Err(ContainerError::Lifecycle(mut a)), Err(ContainerError::Lifecycle(b))) => {
                a.extend(b);
                Err(ContainerError::Lifecycle(a))
            }
            (Err(e), _) | (_, Err(e)) => Err(e),
            _ => Ok(()),
        }
    }

    /// Applies one lifecycle request to one component.
    pub fn request(&self, name: &str, req: Request) -> Result<State, LifecycleError> {
        let slot = self
            .slot(name)
            .ok_or_else(|| LifecycleError::NoSuchComponent(name.to_string()))?;
        let r = slot.request(req, self.config.request_timeout);
        if req == Request::Start {
            self.unpark_all();
        }
        r
    }

    /// Triggers a component: processes its pending events and requests and, for a passive
    /// component, runs `on_execute` and `on_update` once (on the calling thread, or right after
    /// the callback the component is in).
    pub fn trigger(&self, name: &str) -> Result<(), LifecycleError> {
        let slot = self
            .slot(name)
            .ok_or_else(|| LifecycleError::NoSuchComponent(name.to_string()))?;
        slot.notify();
        Ok(())
    }

    /// Asks component `name` to change property `key` to `value`: the value must fit the
    /// property's type, then the component's [`Component::on_property_changed`]
    /// may refuse it; an accepted value is stored in its properties. Runs on the calling
    /// thread between the component's callbacks (its executor skips it while it waits, as for a
    /// lifecycle request).
    pub fn set_property(
        &self,
        name: &str,
        key: &str,
        value: &str,
    ) -> Result<(), crate::slot::PropertyChangeError> {
        self.slot(name)
            .ok_or_else(|| crate::slot::PropertyChangeError::NoSuchComponent(name.to_string()))?
            .set_property(key, value, self.config.request_timeout)
    }

    /// A copy of component `name`'s properties (waits until it is free between callbacks);
    /// `None`: no such component, or it stayed busy longer than the request timeout.
    pub fn properties(&self, name: &str) -> Option<crate::properties::Properties> {
        self.with_context(name, |ctx| ctx.properties().clone())
    }

    /// Runs `f` with exclusive access to a component's context (waits until it is free).
    pub fn with_context<R>(&self, name: &str, f: impl FnOnce(&mut Context) -> R) -> Option<R> {
        self.slot(name)?
            .with_context(self.config.request_timeout, f)
    }

    /// The report: host, executors (with what they obtained) and components. Reading it never
    /// blocks a cycle: histograms come from the last published copy.
    pub fn report(&self) -> ContainerReport {
        let host = self
            .host
            .clone()
            .unwrap_or_else(|| realtime::setup_process(false));
        let mut executor_of: HashMap<OwnerId, String> = HashMap::new();
        let events = lock(&self.registry.events).clone();
        let shared = self.registry.shared_executors();
        let executors = shared
            .iter()
            .map(|s| {
                executor_of.insert(s.id, s.config.name.clone());
                let (wakeup, cycle) = s
                    .hist
                    .read(|h| (LatencySummary::of(&h.wakeup), LatencySummary::of(&h.cycle)));
                let obtained = s.obtained.lock().ok().and_then(|g| g.clone());
                ExecutorReport {
                    name: s.config.name.clone(),
                    periodic: !s.config.period.is_zero(),
                    period_ms: s.config.period.as_secs_f64() * 1e3,
                    requested_policy: s.config.policy,
                    requested_priority: s.config.priority,
                    requested_core: s.config.core,
                    obtained,
                    cycles: s.cycles.load(Ordering::Relaxed),
                    late_cycles: s.late_cycles.load(Ordering::Relaxed),
                    skipped_releases: s.skipped_releases.load(Ordering::Relaxed),
                    spin_us: s.config.spin.as_secs_f64() * 1e6,
                    spin_total_us: s.spin_ns.load(Ordering::Relaxed) as f64 / 1e3,
                    spin_share: spin_share(s),
                    host_stalls: s.host_stalls.load(Ordering::Relaxed),
                    host_stall_total_us: s.host_stall_total_ns.load(Ordering::Relaxed) as f64 / 1e3,
                    host_stall_max_us: s.host_stall_max_ns.load(Ordering::Relaxed) as f64 / 1e3,
                    wakeup,
                    cycle,
                    members: lock(&s.members).clone(),
                    migrations: events
                        .iter()
                        .filter(|ev| ev.executor == s.config.name)
                        .filter_map(|ev| MigrationReport::from_event(ev, &shared))
                        .collect(),
                }
            })
            .collect();
        let components = self
            .slots
            .iter()
            .map(|slot| {
                let (execute, update) = slot.hist_reader.read(|h| {
                    (
                        LatencySummary::of(&h.execute),
                        LatencySummary::of(&h.update),
                    )
                });
                let ports = slot_ports(slot);
                ComponentReport {
                    name: slot.name.to_string(),
                    state: slot.state(),
                    mode: mode_name(&slot.mode).to_string(),
                    executor: executor_of.get(&slot.owner()).cloned(),
                    execute,
                    update,
                    counters: slot.counters.snapshot(),
                    ports,
                    metrics: slot.user_counters().into_iter().collect(),
                    last_fault: slot.last_fault().map(|f| f.to_string()),
                }
            })
            .collect();
        ContainerReport {
            host,
            executors,
            components,
            overruns: events,
            stop_failures: self.stop_failures.clone(),
        }
    }

    /// A copy of every executor's last published histograms, by executor name (a cold path: it
    /// allocates the copies). Use it to merge or re-bucket figures; [`Container::report`] gives
    /// the summaries.
    pub fn executor_histograms(&self) -> Vec<(String, crate::stats::ExecutorHistograms)> {
        self.registry
            .shared_executors()
            .iter()
            .map(|s| (s.config.name.clone(), s.hist.read(|x| x.clone())))
            .collect()
    }

    /// Moves every member of the running periodic executor `executor` to a fresh executor of the
    /// same period, priority and policy on `core` (`None`: the same pinning choice as a
    /// migration), on the same release timeline and without losing or repeating a cycle (see
    /// [`crate::handoff`]). The old executor's thread ends once it has nothing left. Returns the
    /// new executor's name.
    pub fn rehome(&self, executor: &str, core: Option<usize>) -> Result<String, ContainerError> {
        let err = |reason: String| ContainerError::InvalidSpec {
            component: executor.to_string(),
            reason,
        };
        let e = self
            .registry
            .shared_executors()
            .into_iter()
            .find(|e| e.config.name == executor && e.alive.load(Ordering::Acquire))
            .ok_or_else(|| err("no running executor of that name".into()))?;
        if e.config.period.is_zero() {
            return Err(err("only periodic executors can be rehomed".into()));
        }
        let members: Vec<Arc<Slot>> = self
            .slots
            .iter()
            .filter(|s| s.owner() == e.id)
            .cloned()
            .collect();
        if members.is_empty() {
            return Err(err("the executor has no members".into()));
        }
        let core = core.or_else(|| monitor::choose_core(&self.registry, &e));
        monitor::move_to_successor(
            &self.registry,
            &e,
            members,
            core,
            self.config.prefault_stack,
        )
        .map(|s| s.name)
        .map_err(|source| ContainerError::Spawn {
            name: format!("successor of {executor}"),
            source,
        })
    }

    /// Every overrun the deadline monitor detected so far.
    pub fn overruns(&self) -> Vec<crate::monitor::OverrunEvent> {
        lock(&self.registry.events).clone()
    }

    /// Publishes every component's histograms now (waits for each to be free between callbacks),
    /// so that a report taken next is complete up to this instant.
    pub fn flush_stats(&self) {
        for s in &self.slots {
            s.publish_stats(self.config.request_timeout);
        }
    }
}

fn slot_ports(slot: &Slot) -> Vec<PortReport> {
    slot.port_counters()
        .into_iter()
        .map(|(name, c)| PortReport {
            name,
            counters: c.snapshot(),
        })
        .collect()
}

impl Drop for Container {
    fn drop(&mut self) {
        self.join_threads();
    }
}

fn validate_mode(name: &str, mode: &ExecutionMode) -> Result<(), ContainerError> {
    let invalid = |reason: String| ContainerError::InvalidSpec {
        component: name.to_string(),
        reason,
    };
    let check_prio = |policy: SchedPolicy, priority: u8| {
        let r = policy.priority_range();
        if policy != SchedPolicy::Other && !r.contains(&priority) {
            return Err(invalid(format!(
                "priority {priority} is outside {}..={} for {policy}",
                r.start(),
                r.end()
            )));
        }
        Ok(())
    };
    match *mode {
        ExecutionMode::Periodic(p) => {
            if p.period.is_zero() {
                return Err(invalid("period must be greater than zero".into()));
            }
            if let Some(d) = p.deadline
                && d.is_zero()
            {
                return Err(invalid("deadline must be greater than zero".into()));
            }
            check_prio(p.policy, p.priority)
        }
        ExecutionMode::NonPeriodic {
            priority, policy, ..
        } => check_prio(policy, priority),
        ExecutionMode::Passive => Ok(()),
    }
}

fn mode_name(mode: &ExecutionMode) -> &'static str {
    match mode {
        ExecutionMode::Periodic(p) if p.exclusive => "periodic-exclusive",
        ExecutionMode::Periodic(_) => "periodic",
        ExecutionMode::NonPeriodic { .. } => "non-periodic",
        ExecutionMode::Passive => "passive",
    }
}

fn fmt_period(p: Duration) -> String {
    let us = p.as_micros();
    if us.is_multiple_of(1000) {
        format!("{}ms", us / 1000)
    } else {
        format!("{us}us")
    }
}

fn unique_name(plans: &[ExecutorPlan], base: String) -> String {
    if !plans.iter().any(|p| p.config.name == base) {
        return base;
    }
    (2..)
        .map(|i| format!("{base}-{i}"))
        .find(|n| !plans.iter().any(|p| &p.config.name == n))
        .unwrap_or(base)
}

/// The share of an executor's periods (cycles run × period) that it spent spinning.
fn spin_share(s: &crate::executor::ExecutorShared) -> f64 {
    let spun = s.spin_ns.load(Ordering::Relaxed);
    let wall = s.cycles.load(Ordering::Relaxed) as f64 * s.config.period.as_nanos() as f64;
    if spun == 0 || wall <= 0.0 {
        return 0.0;
    }
    (spun as f64 / wall).min(1.0)
}
