//! Zenoh between network namespaces: two network stacks joined by a veth pair
//! (`test_kit::netns`), a `port-peer` in each.

use test_kit::netns::NetPair;
use test_kit::port_peer::{PortPeer, field, values};

use super::{Ns, program, seq, try_spawn_with};

/// The two hosts (`10.77.0.1/24` and `10.77.0.2/24`), or `None` after printing why the test is
/// skipped (a failure under `CI=true`).
fn net_or_skip(test: &str) -> Option<NetPair> {
    NetPair::for_test(test, "opz", "10.77.0.1", "10.77.0.2")
}

/// `ip netns exec <a or b> port-peer ...`.
fn peer(net: &NetPair, in_a: bool, ns: &Ns, args: &[String]) -> PortPeer {
    let mut cmd = net.exec(in_a);
    cmd.arg(program());
    match try_spawn_with(cmd, ns, args) {
        Ok(p) => p,
        Err(e) => panic!("peer {args:?} failed to start: {e}"),
    }
}

const LISTEN: &str = "tcp/10.77.0.1:7447";

/// Options of a peer in namespace A (listens) or B (connects).
fn zargs(ns: &Ns, in_a: bool, rest: &[&str]) -> Vec<String> {
    let mut v = vec!["--zenoh".to_string(), ns.0.clone()];
    if in_a {
        v.extend(["--listen".to_string(), LISTEN.to_string()]);
    } else {
        v.extend([
            "--connect".to_string(),
            LISTEN.to_string(),
            "--wait-peers".to_string(),
            "1".to_string(),
        ]);
    }
    v.extend(rest.iter().map(|s| s.to_string()));
    v
}

/// A port peer in namespace A (`in_a`: listens) or B (connects), with the connections `conns`
/// and the ports `ports`.
fn zpeer(net: &NetPair, ns: &Ns, in_a: bool, conns: &[&str], ports: &[&str]) -> PortPeer {
    peer(net, in_a, ns, &zargs(ns, in_a, &[conns, ports].concat()))
}

/// Sends `rounds` × `per_round` values from `out` and reads each round at every input:
/// returns what each input received.
fn rounds(
    sender: &mut PortPeer,
    port: &str,
    inputs: &mut [(&mut PortPeer, &str)],
    rounds: u64,
    per_round: u64,
) -> Vec<Vec<u64>> {
    let mut got = vec![Vec::new(); inputs.len()];
    for _ in 0..rounds {
        let r = sender.cmd(&format!("send {port} {per_round}"));
        assert_eq!(field(&r, "failures"), 0, "{r}");
        for (k, (p, name)) in inputs.iter_mut().enumerate() {
            let r = p.cmd(&format!("recv {name} {per_round} 30000"));
            assert_eq!(field(&r, "bad"), 0, "{r}");
            if field(&r, "n") != per_round {
                let c = p.cmd(&format!("counters {name}"));
                panic!(
                    "{name}: {r}; {c}; sender: {}",
                    sender.cmd(&format!("counters {port}"))
                );
            }
            got[k].extend(values(&r));
        }
    }
    got
}

#[test]
fn zenoh_netns_data_1_to_1_loses_nothing_at_steady_state() {
    let Some(net) = net_or_skip("zenoh_netns_data_1_to_1") else {
        return;
    };
    let ns = Ns::new("z11");
    let conn = ["--conn", "d:cam.img=view.img@fifo64"];
    let mut a = zpeer(&net, &ns, true, &conn, &["--out", "cam.img:u64"]);
    let mut b = zpeer(&net, &ns, false, &conn, &["--in", "view.img:u64:fifo64"]);
    let r = a.cmd("peers cam.img 1 60000");
    assert!(r.contains("reached=true"), "{r}");
    let got = rounds(&mut a, "cam.img", &mut [(&mut b, "view.img")], 20, 50);
    assert_eq!(got[0], seq(0, 1000), "every sample, in order");
    let c = b.cmd("counters view.img");
    assert_eq!(
        (field(&c, "received"), field(&c, "dropped")),
        (1000, 0),
        "{c}"
    );
    assert_eq!(field(&a.cmd("counters cam.img"), "sent"), 1000);
    a.quit();
    b.quit();
}

#[test]
fn zenoh_netns_data_1_to_m_every_input_gets_every_sample() {
    let Some(net) = net_or_skip("zenoh_netns_data_1_to_m") else {
        return;
    };
    let ns = Ns::new("z1m");
    let conns = [
        "--conn",
        "d:cam.img=v1.img@fifo64",
        "--conn",
        "d:cam.img=v2.img@fifo64",
        "--conn",
        "d:cam.img=v3.img@fifo64",
    ];
    let mut a = zpeer(&net, &ns, true, &conns, &["--out", "cam.img:u64"]);
    // Two inputs in one process of B, one in another process of B.
    let mut b1 = zpeer(
        &net,
        &ns,
        false,
        &conns,
        &["--in", "v1.img:u64:fifo64", "--in", "v2.img:u64:fifo64"],
    );
    let mut b2 = zpeer(&net, &ns, false, &conns, &["--in", "v3.img:u64:fifo64"]);
    let r = a.cmd("peers cam.img 3 60000");
    assert!(r.contains("reached=true"), "{r}");
    // b1 reads v1 then v2 each round: its own two inputs share its process.
    let mut got = Vec::new();
    for _ in 0..10 {
        let r = a.cmd("send cam.img 40");
        assert_eq!(field(&r, "failures"), 0, "{r}");
        for (which, name) in [(1, "v1.img"), (1, "v2.img"), (2, "v3.img")] {
            let p = if which == 1 { &mut b1 } else { &mut b2 };
            let r = p.cmd(&format!("recv {name} 40 30000"));
            assert_eq!(field(&r, "bad"), 0, "{r}");
            if field(&r, "n") != 40 {
                let c = p.cmd(&format!("counters {name}"));
                panic!("{name}: {r}; {c}; sender: {}", a.cmd("counters cam.img"));
            }
            got.push((name, values(&r)));
        }
    }
    for name in ["v1.img", "v2.img", "v3.img"] {
        let all: Vec<u64> = got
            .iter()
            .filter(|(n, _)| *n == name)
            .flat_map(|(_, v)| v.iter().copied())
            .collect();
        assert_eq!(all, seq(0, 400), "{name} got every sample in order");
    }
    for (which, name) in [(1, "v1.img"), (1, "v2.img"), (2, "v3.img")] {
        let p = if which == 1 { &mut b1 } else { &mut b2 };
        let c = p.cmd(&format!("counters {name}"));
        assert_eq!(field(&c, "dropped"), 0, "{name}: {c}");
    }
}

#[test]
fn zenoh_netns_a_million_i32_arrive_intact() {
    let Some(net) = net_or_skip("zenoh_netns_a_million_i32") else {
        return;
    };
    let ns = Ns::new("z1m32");
    let conn = ["--conn", "d:cam.big=view.big@fifo4"];
    let mut a = zpeer(&net, &ns, true, &conn, &["--out", "cam.big:[i32]:1000000"]);
    let mut b = zpeer(&net, &ns, false, &conn, &["--in", "view.big:[i32]:fifo4"]);
    let r = a.cmd("peers cam.big 1 60000");
    assert!(r.contains("reached=true"), "{r}");
    for k in 0..5u64 {
        // One at a time: each of the million elements holds the sample's number.
        let r = a.cmd(&format!("send cam.big 1 1000000 {k}"));
        assert_eq!(field(&r, "failures"), 0, "{r}");
        let r = b.cmd("recv view.big 1 60000");
        assert_eq!(field(&r, "bad"), 0, "every element intact: {r}");
        assert_eq!(values(&r), vec![k + k]);
    }
    let c = b.cmd("counters view.big");
    assert_eq!((field(&c, "received"), field(&c, "dropped")), (5, 0), "{c}");
    // More than the output's maximum is refused at the sender.
    let r = a.cmd("send cam.big 1 1000001");
    assert_eq!(field(&r, "failures"), 1, "{r}");
}

#[test]
fn zenoh_netns_event_wakes_the_input() {
    let Some(net) = net_or_skip("zenoh_netns_event") else {
        return;
    };
    let ns = Ns::new("zev");
    let conn = ["--conn", "e:bump.hit=plan.hit@fifo16"];
    let mut a = zpeer(&net, &ns, true, &conn, &["--eout", "bump.hit:u64"]);
    let mut b = zpeer(&net, &ns, false, &conn, &["--ein", "plan.hit:u64:fifo16"]);
    assert!(a.cmd("peers bump.hit 1 60000").contains("reached=true"));
    a.cmd("send bump.hit 5");
    // A woken input reads only after the port service thread woke it.
    let r = b.cmd("recv plan.hit 5 60000");
    assert_eq!(values(&r), seq(0, 5), "{r}");
    assert!(field(&r, "wakes") >= 1, "{r}");
    assert_eq!(field(&r, "dropped"), 0, "{r}");
}

#[test]
fn zenoh_netns_service_calls_and_a_dead_provider_errs_within_the_timeout() {
    let Some(net) = net_or_skip("zenoh_netns_service") else {
        return;
    };
    let ns = Ns::new("zsvc");
    let conn = ["--conn", "s:u.calc=srv.calc"];
    let mut a = zpeer(&net, &ns, true, &conn, &["--provide", "srv.calc"]);
    let mut b = zpeer(&net, &ns, false, &conn, &["--require", "u.calc"]);
    assert!(b.cmd("peers u.calc 1 60000").contains("reached=true"));
    for i in 0..20u64 {
        let r = b.cmd(&format!("call u.calc add {i} 40 30000"));
        assert_eq!(r, format!("ok value={}", i + 40));
    }
    // A rejected call fails at the caller.
    assert_eq!(b.cmd("call u.calc fail 0 0 30000"), "err Failed");
    // The provider is killed: the next call ends with an error, not a hang (the call's
    // timeout bounds the wait; the link closes with the process, so Zenoh ends the query).
    a.kill();
    let r = b.cmd("call u.calc add 1 1 20000");
    assert!(r == "err NoProvider" || r == "err Timeout", "{r}");
    println!("a call to the killed provider: {r}");
    // And when the provider never runs at all.
    let r = b.cmd("call u.calc add 1 1 20000");
    assert!(r == "err NoProvider" || r == "err Timeout", "{r}");
}

#[test]
fn zenoh_netns_type_mismatch_names_both_ports_and_types() {
    let Some(net) = net_or_skip("zenoh_netns_type_mismatch") else {
        return;
    };
    let ns = Ns::new("ztype");
    let conn = ["--conn", "d:cam.img=view.img"];
    let mut a = zpeer(&net, &ns, true, &conn, &["--out", "cam.img:u64"]);
    let mut cmd = net.exec(false);
    cmd.arg(program());
    let err = match try_spawn_with(
        cmd,
        &ns,
        &zargs(
            &ns,
            false,
            &[
                &conn[..],
                &["--wait-port", "cam.img", "--in", "view.img:u32:fifo4"],
            ]
            .concat(),
        ),
    ) {
        Err(e) => e,
        Ok(_) => panic!("a u64 output connected to a u32 input on another host"),
    };
    for part in ["cam.img", "u64", "view.img", "u32", "types differ"] {
        assert!(err.contains(part), "'{err}' lacks {part}");
    }
    // The output's process keeps running.
    assert!(a.cmd("counters cam.img").starts_with("ok"));
}
