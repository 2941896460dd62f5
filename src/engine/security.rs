//! How a run's links between hosts are protected (see `SECURITY.md`): TLS with `--certs`, or
//! plain TCP, refused for hosts off loopback unless `--insecure`; and who may use the
//! supervisor's control socket.

use std::io::{BufRead, BufReader};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use super::report::SecurityReport;

/// Why the links between hosts cannot be protected as asked.
#[derive(Debug, thiserror::Error)]
pub enum SecurityError {
    /// Hosts not on loopback and no TLS.
    #[error(
        "the application's hosts {} are not on loopback and no TLS is configured: give --certs \
         DIR (certificates from `opros certs`, see SECURITY.md), or --insecure to run over plain \
         TCP without authentication",
        .0.join(", ")
    )]
    Insecure(Vec<String>),
    /// A certificate file of `--certs` is missing.
    #[error("--certs: {} is missing (`opros certs --out DIR HOST...` writes it)", .0.display())]
    Certificates(PathBuf),
}

/// Whether a host is this machine's loopback (no network between the nodes).
pub fn on_loopback(host: Option<&str>) -> bool {
    matches!(host, None | Some("" | "localhost" | "127.0.0.1" | "::1"))
}

/// How this run's links between hosts are protected: TLS with `--certs` (its files must
/// exist), else plain TCP, which is refused for hosts not on loopback unless `--insecure`.
pub fn decide(
    certs: Option<&Path>,
    insecure: bool,
    plan: &profiles::Plan,
    local_hosts: &[String],
) -> Result<SecurityReport, SecurityError> {
    let host_of = |component: &str| {
        plan.component(component)
            .and_then(|c| plan.node(&c.node))
            .and_then(|n| n.spec.host.clone())
    };
    let mut exposed: Vec<String> = plan
        .connections
        .iter()
        .filter(|c| c.route == profiles::Route::Zenoh)
        .flat_map(|c| [host_of(&c.source.component), host_of(&c.target.component)])
        .flatten()
        .filter(|h| !on_loopback(Some(h)))
        .collect();
    exposed.sort();
    exposed.dedup();
    if let Some(dir) = certs {
        let mut needed = vec![dir.join("ca.pem")];
        for h in local_hosts {
            needed.push(dir.join(format!("{h}.pem")));
            needed.push(dir.join(format!("{h}.key")));
        }
        if let Some(missing) = needed.into_iter().find(|p| !p.is_file()) {
            return Err(SecurityError::Certificates(missing));
        }
        return Ok(SecurityReport {
            tls: true,
            ..SecurityReport::default()
        });
    }
    if exposed.is_empty() {
        return Ok(SecurityReport::default());
    }
    if !insecure {
        return Err(SecurityError::Insecure(exposed));
    }
    eprintln!(
        "opros: --insecure: the links to {} are plain TCP, unauthenticated and without access \
         control",
        exposed.join(", ")
    );
    Ok(SecurityReport {
        insecure: true,
        ..SecurityReport::default()
    })
}

/// Admits a connection to the control socket (`rundir::access`): the peer must be this user
/// and its first line `auth <this run's token>`. Returns the line after it (the engine's
/// `hello`); `None` when refused (said on stderr and counted in `refused`) or closed.
pub fn admit(
    reader: &mut BufReader<UnixStream>,
    token: &rundir::access::Token,
    refused: &AtomicUsize,
) -> Option<String> {
    let refuse = |why: &dyn std::fmt::Display| {
        refused.fetch_add(1, Ordering::AcqRel);
        eprintln!("opros: control socket: {why}");
    };
    if let Err(e) = rundir::access::check_peer_user(reader.get_ref()) {
        refuse(&e);
        return None;
    }
    let mut line = String::new();
    reader.read_line(&mut line).ok()?;
    if let Err(e) = token.check(super::protocol::parse_auth(&line).unwrap_or("")) {
        refuse(&e);
        return None;
    }
    line.clear();
    reader.read_line(&mut line).ok()?;
    Some(line)
}
