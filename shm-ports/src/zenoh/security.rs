//! Links between hosts that let nothing in: TLS with mutual authentication, and Zenoh access
//! control derived from the connection table, so that a host may publish only the outputs and
//! serve only the services its nodes own, and subscribe or call only what its nodes are
//! connected to.
//!
//! - **TLS** ([`TlsFiles`]): every link is `tls/…` (plain TCP is refused by the session's
//!   `transport/link/protocols`), TLS 1.3, both sides present a certificate signed by the
//!   application's CA, and the connecting side checks that the listener's certificate names the
//!   address it dialled (an `IP:` or `DNS:` subject alternative name).
//! - **Identity**: the subject common name (CN) of a host's certificate is its `host` as the
//!   application profile writes it (`opros certs` makes them so).
//! - **Access control** ([`HostGrant`]): Zenoh's ACL with `default_permission: deny`. For each
//!   other host, one subject (its CN) with one policy: on *ingress* what that host's nodes may
//!   do, on *egress* what this host's nodes may do, each as the list of key expressions of
//!   `rights`. A peer whose certificate is valid but whose CN is no host of the application
//!   matches no subject: every message of it is dropped.
//! - **Counting** ([`AclDenials`]): Zenoh reports a denial only as a `trace` event of its ACL
//!   interceptor; [`AclDenialLayer`] is a `tracing` layer that counts the ingress denials (and
//!   the peers that matched no subject) in process-wide counters, read by
//!   [`acl_denials`]. The engine installs it; without it the counters stay at zero.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use super::wire::{Keys, Role};
use crate::table::{ConnectionTable, Endpoint};
use rt_executor::port::PortKind;

/// The PEM files of this host for TLS with mutual authentication.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// The application's CA certificate (verifies every peer).
    pub ca: PathBuf,
    /// This host's certificate (signed by the CA; CN = its host name in the profile).
    pub cert: PathBuf,
    /// This host's private key (PKCS#8, SEC1 or PKCS#1 PEM).
    pub key: PathBuf,
}

/// One host of the application, for the access control: its identity (certificate CN) and
/// the components its nodes run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostGrant {
    /// The CN of its certificate (its `host` in the profile).
    pub identity: String,
    /// Its nodes (their liveliness tokens).
    pub nodes: Vec<String>,
    /// The components of its nodes.
    pub components: Vec<String>,
}

/// The ACL messages of Zenoh a right is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Msg {
    Put,
    DeclareSubscriber,
    Query,
    DeclareQueryable,
    Reply,
    LivelinessToken,
    DeclareLivelinessSubscriber,
    LivelinessQuery,
}

impl Msg {
    fn name(self) -> &'static str {
        match self {
            Msg::Put => "put",
            Msg::DeclareSubscriber => "declare_subscriber",
            Msg::Query => "query",
            Msg::DeclareQueryable => "declare_queryable",
            Msg::Reply => "reply",
            Msg::LivelinessToken => "liveliness_token",
            Msg::DeclareLivelinessSubscriber => "declare_liveliness_subscriber",
            Msg::LivelinessQuery => "liveliness_query",
        }
    }
}

/// What the nodes of `host` may do: (message, key expression) pairs, from every connection of
/// the table that has one end on the host.
pub(crate) fn rights(keys: &Keys, table: &ConnectionTable, host: &HostGrant) -> Vec<(Msg, String)> {
    let mine = |e: &Endpoint| host.components.contains(&e.component);
    let mut r = BTreeSet::new();
    let watch = |r: &mut BTreeSet<(Msg, String)>, pattern: String| {
        r.insert((Msg::DeclareLivelinessSubscriber, pattern.clone()));
        r.insert((Msg::LivelinessQuery, pattern.clone()));
        r.insert((Msg::Reply, pattern));
    };
    for c in table.connections() {
        match c.kind {
            PortKind::Data | PortKind::Event => {
                let (out, inp) = (&c.from, &c.to);
                if mine(out) {
                    r.insert((Msg::Put, keys.data(out)));
                    r.insert((Msg::LivelinessToken, keys.token_pattern(Role::Output, out)));
                    watch(&mut r, keys.token_pattern(Role::Input, inp));
                }
                if mine(inp) {
                    r.insert((Msg::DeclareSubscriber, keys.data(out)));
                    r.insert((Msg::LivelinessToken, keys.token_pattern(Role::Input, inp)));
                    watch(&mut r, keys.token_pattern(Role::Output, out));
                }
            }
            PortKind::Service => {
                let (req, prov) = (&c.from, &c.to);
                if mine(prov) {
                    r.insert((Msg::DeclareQueryable, keys.service(prov)));
                    r.insert((Msg::Reply, keys.service(prov)));
                    r.insert((
                        Msg::LivelinessToken,
                        keys.token_pattern(Role::Provided, prov),
                    ));
                    watch(&mut r, keys.token_pattern(Role::Required, req));
                }
                if mine(req) {
                    r.insert((Msg::Query, keys.service(prov)));
                    r.insert((
                        Msg::LivelinessToken,
                        keys.token_pattern(Role::Required, req),
                    ));
                    watch(&mut r, keys.token_pattern(Role::Provided, prov));
                }
            }
        }
    }
    for n in &host.nodes {
        r.insert((Msg::LivelinessToken, keys.node(n)));
        r.insert((Msg::Reply, keys.node(n)));
    }
    watch(&mut r, keys.nodes());
    r.into_iter().collect()
}

fn json_str(s: &str) -> String {
    let mut o = String::with_capacity(s.len() + 2);
    o.push('"');
    for c in s.chars() {
        match c {
            '"' => o.push_str("\\\""),
            '\\' => o.push_str("\\\\"),
            c if (c as u32) < 0x20 => o.push_str(&format!("\\u{:04x}", c as u32)),
            c => o.push(c),
        }
    }
    o.push('"');
    o
}

/// The `access_control` section (JSON5) for this host (`me`) among `hosts`.
pub(crate) fn acl_json(
    keys: &Keys,
    table: &ConnectionTable,
    me: &str,
    hosts: &[HostGrant],
) -> String {
    let own = hosts
        .iter()
        .find(|h| h.identity == me)
        .cloned()
        .unwrap_or_else(|| HostGrant {
            identity: me.to_string(),
            nodes: Vec::new(),
            components: Vec::new(),
        });
    let egress = rights(keys, table, &own);
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    // One allow rule per message kind: (its id as JSON, its JSON5 text).
    let rule = |id: String, flow: &str, list: &[(Msg, String)]| -> Vec<(String, String)> {
        let mut by_msg: std::collections::BTreeMap<Msg, Vec<&str>> = Default::default();
        for (m, k) in list {
            by_msg.entry(*m).or_default().push(k);
        }
        by_msg
            .into_iter()
            .map(|(m, ks)| {
                let id = json_str(&format!("{id}-{}", m.name()));
                let text = format!(
                    "{{id:{id},permission:\"allow\",flows:[\"{flow}\"],messages:[\"{}\"],key_exprs:[{}]}}",
                    m.name(),
                    ks.iter().map(|k| json_str(k)).collect::<Vec<_>>().join(",")
                );
                (id, text)
            })
            .collect()
    };
    let egress_rules = rule("egress".into(), "egress", &egress);
    let egress_ids: Vec<String> = egress_rules.iter().map(|r| r.0.clone()).collect();
    rules.extend(egress_rules.into_iter().map(|r| r.1));
    for (i, h) in hosts.iter().enumerate().filter(|(_, h)| h.identity != me) {
        let ingress_rules = rule(format!("in{i}"), "ingress", &rights(keys, table, h));
        let mut ids: Vec<String> = ingress_rules.iter().map(|r| r.0.clone()).collect();
        ids.extend(egress_ids.iter().cloned());
        rules.extend(ingress_rules.into_iter().map(|r| r.1));
        subjects.push(format!(
            "{{id:\"host{i}\",cert_common_names:[{}],link_protocols:[\"tls\"]}}",
            json_str(&h.identity)
        ));
        if !ids.is_empty() {
            policies.push(format!(
                "{{id:\"policy{i}\",rules:[{}],subjects:[\"host{i}\"]}}",
                ids.join(",")
            ));
        }
    }
    format!(
        "{{enabled:true,default_permission:\"deny\",rules:[{}],subjects:[{}],policies:[{}]}}",
        rules.join(","),
        subjects.join(","),
        policies.join(",")
    )
}

/// The `transport/link/tls` section (JSON5) for `files`.
pub(crate) fn tls_json(files: &TlsFiles) -> String {
    let p = |p: &PathBuf| json_str(&p.to_string_lossy());
    format!(
        "{{root_ca_certificate:{ca},listen_private_key:{key},listen_certificate:{cert},\
         enable_mtls:true,connect_private_key:{key},connect_certificate:{cert},\
         verify_name_on_connect:true}}",
        ca = p(&files.ca),
        key = p(&files.key),
        cert = p(&files.cert)
    )
}

/// What the access control of this process refused (see [`AclDenialLayer`]).
#[derive(Debug, Default)]
pub struct AclDenials {
    /// Messages from a known host that its grants do not allow (ingress), dropped.
    pub denied: AtomicU64,
    /// Links from peers whose certificate matched no host of the application (every message
    /// of theirs is dropped).
    pub unmatched_peers: AtomicU64,
}

static DENIALS: AclDenials = AclDenials {
    denied: AtomicU64::new(0),
    unmatched_peers: AtomicU64::new(0),
};

/// The process-wide counts of [`AclDenialLayer`]: (denied ingress messages, unmatched peers).
pub fn acl_denials() -> (u64, u64) {
    (
        DENIALS.denied.load(Ordering::Relaxed),
        DENIALS.unmatched_peers.load(Ordering::Relaxed),
    )
}

/// The `tracing` target of Zenoh's ACL interceptor.
pub const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";

/// A `tracing` layer that counts the denials of Zenoh's access control (its `trace` events
/// "… is unauthorized to … (ingress) on …", and the `info` event of a peer that "did not match
/// any configured ACL subject"). Install it with a filter that lets [`ACL_TARGET`] through at
/// `trace` (e.g. `tracing_subscriber::filter::Targets::new().with_target(ACL_TARGET,
/// Level::TRACE)`), beside the usual log layer. Zenoh's routing threads pay for it (one event
/// per ACL decision they would have made anyway); the ports' own paths never see it.
#[derive(Debug, Default, Clone, Copy)]
pub struct AclDenialLayer;

struct Message<'a>(&'a mut String);

impl tracing::field::Visit for Message<'_> {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        use std::fmt::Write;
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        }
    }
}

thread_local! {
    /// The key whose permissions the ACL is caching on this thread (see [`count`]).
    static CACHING: std::cell::RefCell<String> = const { std::cell::RefCell::new(String::new()) };
}

/// Counts one ACL event's message (split out for tests).
///
/// When a peer declares a key expression, the ACL evaluates every action on it once to fill
/// its cache ("ACL (ingress): caching permissions for `K` ..."), logging each evaluation as if
/// it were a message; those are not attempts and are not counted. The messages on a cached key
/// log "Using cached result: ... is unauthorized ..." and are counted.
fn count(message: &str) {
    if let Some(rest) = message.strip_prefix("ACL (ingress): caching permissions for `") {
        let key = rest.split('`').next().unwrap_or("");
        CACHING.with(|c| *c.borrow_mut() = key.to_string());
        return;
    }
    if message.contains(" is unauthorized to ") && message.contains("(ingress)") {
        let cached = message.starts_with("Using cached result:");
        let key = message.rsplit(" on ").next().unwrap_or("");
        let filling = !cached && CACHING.with(|c| *c.borrow() == key);
        if !filling {
            DENIALS.denied.fetch_add(1, Ordering::Relaxed);
        }
    } else if message.contains("did not match any configured ACL subject") {
        DENIALS.unmatched_peers.fetch_add(1, Ordering::Relaxed);
    }
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for AclDenialLayer {
    fn on_event(
        &self,
        event: &tracing::Event<'_>,
        _ctx: tracing_subscriber::layer::Context<'_, S>,
    ) {
        if !event.metadata().target().starts_with(ACL_TARGET) {
            return;
        }
        let mut m = String::new();
        event.record(&mut Message(&mut m));
        count(&m);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table::{Connection, TableInput};

    fn hello_table() -> ConnectionTable {
        let mut t = TableInput::default();
        t.connections([
            Connection::data(("Maker", "DataOut"), ("Printer", "DataIn")),
            Connection::service(("Maker", "Print"), ("Printer", "Print")),
        ]);
        t.check().unwrap()
    }

    #[test]
    fn a_host_may_publish_its_outputs_and_call_what_it_is_connected_to_only() {
        let keys = Keys::new("app");
        let maker = HostGrant {
            identity: "a".into(),
            nodes: vec!["m".into()],
            components: vec!["Maker".into()],
        };
        let r = rights(&keys, &hello_table(), &maker);
        let has = |m: Msg, k: &str| r.iter().any(|(x, y)| *x == m && y == k);
        assert!(has(Msg::Put, "opros/app/p/Maker/DataOut"));
        assert!(has(Msg::Query, "opros/app/s/Printer/Print"));
        assert!(has(Msg::LivelinessToken, "opros/app/n/m"));
        assert!(!r.iter().any(|(m, _)| *m == Msg::DeclareSubscriber));
        assert!(!r.iter().any(|(m, _)| *m == Msg::DeclareQueryable));
        assert!(
            !r.iter()
                .any(|(m, k)| *m == Msg::Put && k.contains("Printer"))
        );
        let printer = HostGrant {
            identity: "b".into(),
            nodes: vec!["p".into()],
            components: vec!["Printer".into()],
        };
        let acl = acl_json(&keys, &hello_table(), "b", &[maker, printer]);
        // Parses as a Zenoh configuration.
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &acl).unwrap();
        assert!(acl.contains("cert_common_names:[\"a\"]"), "{acl}");
        assert!(!acl.contains("cert_common_names:[\"b\"]"), "{acl}");
    }

    #[test]
    fn ingress_denials_and_unmatched_peers_are_counted() {
        let (d0, u0) = acl_denials();
        count("4a1 on Interface(lo)+CertCommonName(a) is unauthorized to Put (ingress) on x/y");
        count("Using cached result: 4a1 is unauthorized to Put (ingress) on x/y");
        count("4a1 on CertCommonName(a) is unauthorized to Declare Subscriber (egress) on x/y");
        count("4a1 on CertCommonName(a) is authorized to Put (ingress) on x/z");
        count("4a1 did not match any configured ACL subject. Default permission `Deny` ...");
        let (d1, u1) = acl_denials();
        assert!(d1 - d0 >= 2 && u1 > u0);
        // Filling the cache of a declared key is not an attempt; a message on it is.
        count("ACL (ingress): caching permissions for `x/k` ...");
        count("4a1 on CertCommonName(a) is unauthorized to Put (ingress) on x/k");
        count("4a1 on CertCommonName(a) is unauthorized to Query (ingress) on x/k");
        assert_eq!(acl_denials().0, d1);
        count("Using cached result: 4a1 is unauthorized to Put (ingress) on x/k");
        assert!(acl_denials().0 > d1);
    }
}
