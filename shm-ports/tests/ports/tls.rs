//! TLS with mutual authentication and access control between hosts, tried as an attacker
//! would: a target's ports with TLS and the ACL derived from the connection table; a legitimate
//! host's messages arrive; a peer without a certificate, with one of another CA, with a tampered
//! one or over plain TCP cannot connect; a host with a valid certificate cannot publish into an
//! input through an output it does not own, nor call a service it is not connected to, and the
//! target counts each attempt; a valid certificate of no host of the application gets nothing in.
//!
//! In one process, over loopback (the certificates name `127.0.0.1`); the two-host run over
//! network namespaces is `tests/cli/remote.rs` of `opros`.

use std::path::Path;
use std::time::{Duration, Instant};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose, SanType,
};
use rt_executor::port::{InputPolicy, PortDirection, RawServer, RawSubscriber, Wake};
use shm_ports::{Connection, HostGrant, Route, TlsFiles, ZenohPorts, acl_denials};
use test_kit::port_peer::WakeCounter;
use zenoh::Wait;

use super::{calc, in_u64};

const PATIENCE: Duration = Duration::from_secs(60);

fn install_counting_layer() {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::{Layer, filter::Targets};
    let layer = shm_ports::AclDenialLayer.with_filter(
        Targets::new().with_target(shm_ports::security::ACL_TARGET, tracing::Level::TRACE),
    );
    // Another test of this binary may have installed one first: then this one's is used.
    let _ = tracing::subscriber::set_global_default(tracing_subscriber::registry().with(layer));
}

struct Ca {
    params: CertificateParams,
    key: KeyPair,
    pem: String,
}

fn ca(name: &str) -> Ca {
    let key = KeyPair::generate().unwrap();
    let mut params = CertificateParams::default();
    params.distinguished_name.push(DnType::CommonName, name);
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let pem = params.self_signed(&key).unwrap().pem();
    Ca { params, key, pem }
}

/// A host certificate `cn` for 127.0.0.1 signed by `ca`: (cert PEM, cert DER, key PEM).
fn host(ca: &Ca, cn: &str) -> (String, Vec<u8>, String) {
    let key = KeyPair::generate().unwrap();
    let mut p = CertificateParams::default();
    p.distinguished_name.push(DnType::CommonName, cn);
    p.subject_alt_names = vec![SanType::IpAddress("127.0.0.1".parse().unwrap())];
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    p.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    let issuer = Issuer::from_params(&ca.params, &ca.key);
    let cert = p.signed_by(&key, &issuer).unwrap();
    (cert.pem(), cert.der().to_vec(), key.serialize_pem())
}

fn base64(data: &[u8]) -> String {
    const T: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= c.len() {
                s.push(T[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// `der` with one byte of its signature (the end of the certificate) flipped, as PEM.
fn tampered(der: &[u8]) -> String {
    let mut d = der.to_vec();
    let last = d.len() - 1;
    d[last] ^= 0x01;
    let b = base64(&d);
    let lines: Vec<&str> = b
        .as_bytes()
        .chunks(64)
        .map(|c| std::str::from_utf8(c).unwrap())
        .collect();
    format!(
        "-----BEGIN CERTIFICATE-----\n{}\n-----END CERTIFICATE-----\n",
        lines.join("\n")
    )
}

fn files(dir: &Path, name: &str, ca_pem: &str, cert: &str, key: &str) -> TlsFiles {
    let f = TlsFiles {
        ca: dir.join(format!("{name}-ca.pem")),
        cert: dir.join(format!("{name}.pem")),
        key: dir.join(format!("{name}.key")),
    };
    std::fs::write(&f.ca, ca_pem).unwrap();
    std::fs::write(&f.cert, cert).unwrap();
    std::fs::write(&f.key, key).unwrap();
    f
}

/// A raw Zenoh peer connecting to `port` over `proto`, with `tls` (CA, and optionally its own
/// certificate); fails if the link is not up within 3 s.
fn raw_peer(
    port: u16,
    proto: &str,
    ca: &Path,
    own: Option<&TlsFiles>,
) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| c.insert_json5(k, v).unwrap();
    set(&mut c, "mode", "\"peer\"");
    set(&mut c, "listen/endpoints", "[]");
    set(
        &mut c,
        "connect/endpoints",
        &format!("[\"{proto}/127.0.0.1:{port}\"]"),
    );
    set(&mut c, "connect/timeout_ms", "3000");
    set(&mut c, "connect/exit_on_failure", "true");
    set(&mut c, "scouting/multicast/enabled", "false");
    set(
        &mut c,
        "transport/link/tls/root_ca_certificate",
        &format!("{:?}", ca.display().to_string()),
    );
    if let Some(f) = own {
        set(&mut c, "transport/link/tls/enable_mtls", "true");
        set(
            &mut c,
            "transport/link/tls/connect_certificate",
            &format!("{:?}", f.cert.display().to_string()),
        );
        set(
            &mut c,
            "transport/link/tls/connect_private_key",
            &format!("{:?}", f.key.display().to_string()),
        );
    }
    zenoh::open(c).wait()
}

fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + PATIENCE;
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting until {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Requests that reached a server (taken and rejected, or refused as malformed).
fn calls(s: &mut dyn RawServer) -> u64 {
    while let Ok(Some(r)) = s.receive() {
        s.reject(r);
    }
    let c = s.counters().snapshot();
    c.received + c.malformed
}

fn arrived(s: &mut dyn RawSubscriber) -> u64 {
    while let Ok(Some(x)) = s.receive() {
        s.release(x);
    }
    let c = s.counters().snapshot();
    c.received + c.malformed
}

#[test]
fn only_certified_hosts_connect_and_each_may_only_do_what_its_connections_need() {
    install_counting_layer();
    let dir = tempfile::tempdir().unwrap();
    let ca1 = ca("test CA");
    let ca2 = ca("another CA");
    let (a_pem, _, a_key) = host(&ca1, "hostA");
    let (b_pem, b_der, b_key) = host(&ca1, "hostB");
    let (d_pem, _, d_key) = host(&ca1, "hostD");
    let (x_pem, _, x_key) = host(&ca2, "hostB");
    let a = files(dir.path(), "a", &ca1.pem, &a_pem, &a_key);
    let b = files(dir.path(), "b", &ca1.pem, &b_pem, &b_key);
    let d = files(dir.path(), "d", &ca1.pem, &d_pem, &d_key);
    let x = files(dir.path(), "x", &ca1.pem, &x_pem, &x_key);
    let t = files(dir.path(), "t", &ca1.pem, &tampered(&b_der), &b_key);

    // The application: Maker (host B) feeds Printer.In and calls Printer.Calc; Boss (host C)
    // feeds Printer.In2 and calls Printer.Admin. Printer runs on host A, the target.
    let app = format!("tlstest{}", std::process::id());
    let conns = vec![
        Connection::data(("Maker", "Out"), ("Printer", "In")).over(Route::Zenoh),
        Connection::data(("Boss", "Out"), ("Printer", "In2")).over(Route::Zenoh),
        Connection::service(("Maker", "Calc"), ("Printer", "Calc")).over(Route::Zenoh),
        Connection::service(("Boss", "Admin"), ("Printer", "Admin")).over(Route::Zenoh),
    ];
    let grant = |id: &str, c: &str| HostGrant {
        identity: id.into(),
        nodes: vec![format!("{c}-node")],
        components: vec![c.into()],
    };
    let hosts = vec![
        grant("hostA", "Printer"),
        grant("hostB", "Maker"),
        grant("hostC", "Boss"),
    ];
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port");
    let target = ZenohPorts::builder()
        .application(&app)
        .node_name("Printer-node")
        .connections(conns.clone())
        .listen([format!("tls/127.0.0.1:{port}")])
        .tls(a.clone())
        .access("hostA", hosts.clone())
        .create()
        .expect("the target's ports");
    use rt_executor::port::PortProvider;
    let mut input = target
        .open_subscriber("Printer", &in_u64("In", InputPolicy::default()), None)
        .unwrap();
    let mut input2 = target
        .open_subscriber("Printer", &in_u64("In2", InputPolicy::default()), None)
        .unwrap();
    let calc_wakes = WakeCounter::new();
    let admin_wakes = WakeCounter::new();
    let mut calc_port = target
        .open_server(
            "Printer",
            &calc("Calc", PortDirection::Provided),
            Wake(calc_wakes.clone()),
        )
        .unwrap();
    let mut admin_port = target
        .open_server(
            "Printer",
            &calc("Admin", PortDirection::Provided),
            Wake(admin_wakes.clone()),
        )
        .unwrap();

    // Without a valid certificate, nothing connects.
    for (what, r) in [
        ("plain TCP", raw_peer(port, "tcp", &a.ca, None)),
        ("no certificate", raw_peer(port, "tls", &a.ca, None)),
        ("another CA", raw_peer(port, "tls", &a.ca, Some(&x))),
        (
            "a tampered certificate",
            raw_peer(port, "tls", &a.ca, Some(&t)),
        ),
    ] {
        assert!(r.is_err(), "{what}: the link came up");
    }

    // Host B, with its own valid certificate: what its nodes own gets in.
    let bee = raw_peer(port, "tls", &b.ca, Some(&b)).expect("host B connects");
    let keys = format!("opros/{app}");
    let put_ok = format!("{keys}/p/Maker/Out");
    let put_bad = format!("{keys}/p/Boss/Out");
    wait_until("host B's puts arrive", || {
        bee.put(&put_ok, vec![0u8; 8]).wait().unwrap();
        arrived(input.as_mut()) > 0
    });
    wait_until("host B's calls arrive", || {
        let _ = bee
            .get(format!("{keys}/s/Printer/Calc"))
            .timeout(Duration::from_millis(200))
            .wait();
        calls(calc_port.as_mut()) > 0
    });

    // What it does not own is refused at the target, and counted.
    let (d0, u0) = acl_denials();
    const PUTS: u64 = 5;
    for _ in 0..PUTS {
        bee.put(&put_bad, vec![0u8; 8]).wait().unwrap();
    }
    let _ = bee
        .get(format!("{keys}/s/Printer/Admin"))
        .timeout(Duration::from_millis(200))
        .wait();
    wait_until("the target counted the attempts", || {
        acl_denials().0 - d0 > PUTS
    });
    // The legitimate traffic after the attack still arrives: the attack's messages, sent
    // before, had their chance to arrive too.
    let before = arrived(input.as_mut());
    wait_until("host B's later puts arrive", || {
        bee.put(&put_ok, vec![0u8; 8]).wait().unwrap();
        arrived(input.as_mut()) > before
    });
    assert_eq!(arrived(input2.as_mut()), 0, "a put into In2 got in");
    assert_eq!(calls(admin_port.as_mut()), 0, "a call of Admin got in");
    assert_eq!(acl_denials().0 - d0, PUTS + 1, "each attempt counted once");

    // A valid certificate of no host of the application: linked, but nothing gets in.
    let dee = raw_peer(port, "tls", &d.ca, Some(&d)).expect("host D's TLS link");
    wait_until("the target saw a peer of no host", || acl_denials().1 > u0);
    for _ in 0..PUTS {
        dee.put(&put_ok, vec![0u8; 8]).wait().unwrap();
    }
    // Two rounds of host B's puts after D's: every one that arrives is B's.
    let before = arrived(input.as_mut());
    let mut sent = 0;
    for round in 1..=2 {
        wait_until("host B's puts still arrive", || {
            bee.put(&put_ok, vec![0u8; 8]).wait().unwrap();
            sent += 1;
            arrived(input.as_mut()) >= before + round
        });
    }
    assert!(
        arrived(input.as_mut()) - before <= sent,
        "a put of host D got in"
    );
    let _ = (bee.close().wait(), dee.close().wait());
    drop(target);
}
