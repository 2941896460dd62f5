//! The files of a run, in one place: its run directory (the plan, the control socket, the
//! engines' reports, and `owner`, who made it), its iceoryx2 directory and its `/dev/shm`
//! segments ([`shm_ports::root_dir`], [`shm_ports::shm_prefix`]); and what is left of runs
//! whose supervisor died. The run and iceoryx2 directories are in the user's private runtime
//! directory (`<runtime dir>/runs/<namespace>`, `<runtime dir>/iox2`; the
//! layout, modes and checks are described once, in the `opros-rundir` crate); files are
//! written 0600 and never through a symbolic link ([`::rundir::write_private`]).
//!
//! A supervisor writes `owner` (its pid and its start time in clock ticks since boot, field 22
//! of `/proc/<pid>/stat`) when it makes the run directory. A run is *stale* when that process
//! no longer exists — the same pid with another start time is another process. A namespace
//! whose run directory is gone (or has no `owner`) is judged by the pid in its name
//! (`run<pid>x<hex>`), and is stale only when no process has that pid. A stale run whose
//! engines still run (an engine stops when its supervisor's socket closes) is left alone.
//! [`clean_stale`] removes the rest; `opros run` calls it before it starts and `opros clean`
//! does nothing else.

use std::path::{Path, PathBuf};

/// The file of the run directory that names the supervisor.
const OWNER: &str = "owner";

/// A namespace unique to this run: `run<pid>x<hex>`.
pub fn new_namespace() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("run{}x{:x}", std::process::id(), nanos)
}

/// The run directory of `namespace` (not created): `<runtime dir>/runs/<namespace>`.
pub fn run_dir(namespace: &str) -> std::io::Result<PathBuf> {
    Ok(::rundir::runtime_dir()?
        .join(::rundir::RUNS)
        .join(namespace))
}

/// Makes the run directory of `namespace` (0700, checked) and writes `owner` (this process).
pub fn create(namespace: &str) -> std::io::Result<PathBuf> {
    let dir = ::rundir::run_dir(namespace)?;
    let pid = std::process::id();
    let start = start_time(pid).unwrap_or(0);
    ::rundir::write_private(&dir.join(OWNER), format!("{pid} {start}\n").as_bytes())?;
    Ok(dir)
}

/// The start time of process `pid` (clock ticks after boot), if it exists.
fn start_time(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold anything: count from the last.
    let after = &stat[stat.rfind(')')? + 1..];
    // Fields from 3 on; the start time is field 22.
    after.split_whitespace().nth(19)?.parse().ok()
}

/// The supervisor's pid in a namespace made by [`new_namespace`].
fn pid_of(namespace: &str) -> Option<u32> {
    let rest = namespace.strip_prefix("run")?;
    let (pid, hex) = rest.split_once('x')?;
    if pid.is_empty() || hex.is_empty() || !hex.chars().all(|c| c.is_ascii_hexdigit()) {
        return None;
    }
    pid.parse().ok()
}

/// Whether the supervisor of `namespace` is alive (as far as can be told: see the module).
fn supervisor_alive(namespace: &str, pid: u32) -> bool {
    let owner = run_dir(namespace)
        .and_then(|d| std::fs::read_to_string(d.join(OWNER)))
        .ok();
    let recorded = owner.as_deref().and_then(|o| {
        let mut f = o.split_whitespace();
        Some((
            f.next()?.parse::<u32>().ok()?,
            f.next()?.parse::<u64>().ok()?,
        ))
    });
    match recorded {
        Some((pid, start)) => start_time(pid) == Some(start),
        None => Path::new(&format!("/proc/{pid}")).exists(),
    }
}

/// The processes whose command line has `--namespace <namespace>` (the run's engines).
fn engines_of(namespace: &str) -> Vec<u32> {
    let Ok(proc) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let needle = format!("\0--namespace\0{namespace}\0");
    proc.flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|c| {
                    let mut c = c;
                    c.insert(0, 0);
                    c.windows(needle.len()).any(|w| w == needle.as_bytes())
                })
                .unwrap_or(false)
        })
        .collect()
}

/// What is left of a run whose supervisor died.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StaleRun {
    /// The run's namespace.
    pub namespace: String,
    /// The dead supervisor's pid.
    pub supervisor: u32,
    /// Engines of the run still alive (the run is then left alone).
    pub engines: Vec<u32>,
}

/// Every namespace of this user with files on this host: run directories and iceoryx2
/// directories in the runtime directory, and `/dev/shm` segments owned by this user, of
/// namespaces made by [`new_namespace`].
fn namespaces() -> Vec<String> {
    use std::os::unix::fs::MetadataExt;
    let mut found: Vec<String> = Vec::new();
    let mut add = |ns: &str| {
        if pid_of(ns).is_some() && !found.iter().any(|f| f == ns) {
            found.push(ns.to_string());
        }
    };
    for ns in ::rundir::list_area(::rundir::RUNS) {
        add(&ns);
    }
    // iceoryx2's files of every namespace, named `opros_<namespace>_…`.
    if let Ok(iox) = shm_ports::root_dir() {
        for d in [iox.clone(), iox.join("nodes"), iox.join("services")] {
            for e in std::fs::read_dir(d).into_iter().flatten().flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if let Some(rest) = name.strip_prefix("opros_") {
                    add(rest.split('_').next().unwrap_or(""));
                }
            }
        }
    }
    if let Ok(entries) = std::fs::read_dir(Path::new("/dev/shm")) {
        let me = ::rundir::euid();
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(rest) = name.strip_prefix("opros_") else {
                continue;
            };
            // Another user's segments are theirs to clean.
            if e.metadata().map(|m| m.uid() == me).unwrap_or(false) {
                add(rest.split('_').next().unwrap_or(""));
            }
        }
    }
    found.sort();
    found
}

/// The namespaces of this user's runs whose supervisor is alive (made by [`new_namespace`]
/// and with a run directory), sorted.
pub fn live_runs() -> Vec<String> {
    ::rundir::list_area(::rundir::RUNS)
        .into_iter()
        .filter(|ns| pid_of(ns).is_some_and(|pid| supervisor_alive(ns, pid)))
        .collect()
}

/// The file of the run directory that holds the control token (0600), for this user's
/// operations commands (`opros ls`, `top`, `ctl`, ...).
pub const TOKEN_FILE: &str = "token";

/// The directory of the run directory where the supervisor keeps each engine's output
/// (`<node>.log`, appended across restarts).
pub const LOGS: &str = "logs";

/// The runs on this host whose supervisor died.
pub fn find_stale() -> Vec<StaleRun> {
    namespaces()
        .into_iter()
        .filter_map(|namespace| {
            let pid = pid_of(&namespace)?;
            if supervisor_alive(&namespace, pid) {
                return None;
            }
            Some(StaleRun {
                engines: engines_of(&namespace),
                namespace,
                supervisor: pid,
            })
        })
        .collect()
}

/// What [`clean_stale`] did with one stale run.
#[derive(Debug)]
pub enum Cleaned {
    /// Removed: its run directory, its iceoryx2 directory and this many `/dev/shm` segments.
    Removed(StaleRun, usize),
    /// Left alone: its engines still run.
    EnginesAlive(StaleRun),
    /// A file could not be removed.
    Failed(StaleRun, std::io::Error),
}

impl std::fmt::Display for Cleaned {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Cleaned::Removed(r, segments) => write!(
                f,
                "removed the files of namespace {} (its supervisor, pid {}, died): the run directory, \
                 the iceoryx2 directory and {segments} shared-memory segment(s)",
                r.namespace, r.supervisor
            ),
            Cleaned::EnginesAlive(r) => write!(
                f,
                "namespace {} (its supervisor, pid {}, died) still has engines running (pid {}); \
                 left alone",
                r.namespace,
                r.supervisor,
                r.engines
                    .iter()
                    .map(u32::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Cleaned::Failed(r, e) => {
                write!(
                    f,
                    "cannot remove the files of namespace {}: {e}",
                    r.namespace
                )
            }
        }
    }
}

/// Removes the files of every run whose supervisor died and whose engines are gone.
pub fn clean_stale() -> Vec<Cleaned> {
    find_stale()
        .into_iter()
        .map(|run| {
            if !run.engines.is_empty() {
                return Cleaned::EnginesAlive(run);
            }
            match remove(&run.namespace) {
                Ok(n) => Cleaned::Removed(run, n),
                Err(e) => Cleaned::Failed(run, e),
            }
        })
        .collect()
}

/// Removes every file of `namespace`: its shared memory, its iceoryx2 directory and its run
/// directory. Returns the number of `/dev/shm` segments removed.
pub fn remove(namespace: &str) -> std::io::Result<usize> {
    let n = shm_ports::remove_namespace(namespace)?;
    let dir = run_dir(namespace)?;
    if dir.exists() {
        std::fs::remove_dir_all(dir)?;
    }
    Ok(n)
}

/// `opros clean`: removes what runs whose supervisor died left behind, printing each; `false`
/// if something could not be removed or a stale run still has engines.
pub fn clean_command() -> bool {
    let cleaned = clean_stale();
    if cleaned.is_empty() {
        println!("opros: nothing to clean");
    }
    let mut ok = true;
    for c in &cleaned {
        match c {
            Cleaned::Removed(..) => println!("opros: {c}"),
            _ => {
                ok = false;
                eprintln!("opros: {c}");
            }
        }
    }
    ok
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn namespaces_name_their_supervisor() {
        let ns = new_namespace();
        assert_eq!(pid_of(&ns), Some(std::process::id()));
        assert_eq!(pid_of("run12x3f"), Some(12));
        for other in [
            "run12", "runx3f", "run12x", "run12xzz", "bench-3", "run-1x3",
        ] {
            assert_eq!(pid_of(other), None, "{other}");
        }
    }

    #[test]
    fn this_process_has_a_start_time_and_is_alive_by_its_owner_file() {
        let me = std::process::id();
        assert!(start_time(me).is_some());
        let ns = new_namespace();
        let dir = create(&ns).expect("run directory");
        assert!(supervisor_alive(&ns, me));
        assert!(!find_stale().iter().any(|r| r.namespace == ns));
        // The same pid with another start time is another process.
        let start = start_time(me).unwrap_or(0);
        std::fs::write(dir.join(OWNER), format!("{me} {}\n", start + 1)).expect("owner");
        assert!(!supervisor_alive(&ns, me));
        assert!(find_stale().iter().any(|r| r.namespace == ns));
        remove(&ns).expect("remove");
        assert!(!dir.exists());
    }
}
