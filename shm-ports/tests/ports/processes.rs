//! Between processes: every port kind and topology with `port-peer` processes.

use std::time::Instant;

use test_kit::port_peer::{PortPeer, REPLY_WAIT, field, values};

use super::{Ns, args, seq, spawn, try_spawn};

#[test]
fn data_1_to_1_fifo_loses_nothing_when_the_reader_keeps_up() {
    let ns = Ns::new("d11");
    let c = "d:a.out=b.in@fifo64";
    let mut sub = spawn(&ns, &args(&["--conn", c, "--in", "b.in:u64:fifo64"]));
    let mut pubr = spawn(&ns, &args(&["--conn", c, "--out", "a.out:u64"]));
    let mut got = Vec::new();
    for _ in 0..20 {
        pubr.cmd("send a.out 50");
        let r = sub.cmd("recv b.in 50 30000");
        assert_eq!(field(&r, "bad"), 0);
        got.extend(values(&r));
    }
    assert_eq!(got, seq(0, 1000));
    let r = sub.cmd("counters b.in");
    assert_eq!((field(&r, "received"), field(&r, "dropped")), (1000, 0));
    pubr.quit();
    sub.quit();
}

#[test]
fn data_fifo_lifo_last_between_processes() {
    let ns = Ns::new("pol");
    let conns = [
        "--conn",
        "d:a.out=f.in@fifo4",
        "--conn",
        "d:a.out=l.in@lifo3",
        "--conn",
        "d:a.out=s.in@last",
    ];
    let mut readers = spawn(
        &ns,
        &args(
            &[
                &conns[..],
                &[
                    "--in",
                    "f.in:u64:fifo4",
                    "--in",
                    "l.in:u64:lifo3",
                    "--in",
                    "s.in:u64:last",
                ],
            ]
            .concat(),
        ),
    );
    let mut w = spawn(&ns, &args(&[&conns[..], &["--out", "a.out:u64"]].concat()));
    w.cmd("send a.out 10");
    // FIFO(4): the 4 newest in order, 6 lost and counted.
    let r = readers.cmd("recv f.in 4 30000");
    assert_eq!((values(&r), field(&r, "dropped")), (vec![6, 7, 8, 9], 6));
    // LIFO(3): newest first.
    let r = readers.cmd("recv l.in 3 30000");
    assert_eq!((values(&r), field(&r, "dropped")), (vec![9, 8, 7], 7));
    // LAST: the latest value only; the rest overwritten (not lost).
    let r = readers.cmd("recv s.in 1 30000");
    assert_eq!(values(&r), vec![9]);
    assert_eq!((field(&r, "overwritten"), field(&r, "dropped")), (9, 0));
    assert_eq!(values(&readers.cmd("drain s.in")), Vec::<u64>::new());
    w.cmd("send a.out 1");
    assert_eq!(values(&readers.cmd("recv s.in 1 30000")), vec![10]);
    w.quit();
    readers.quit();
}

#[test]
fn data_1_to_m() {
    let ns = Ns::new("d1m");
    let c = [
        "--conn",
        "d:a.out=b.in",
        "--conn",
        "d:a.out=c.in",
        "--conn",
        "d:a.out=d.in",
    ];
    let mut readers: Vec<PortPeer> = ["b", "c", "d"]
        .iter()
        .map(|x| {
            spawn(
                &ns,
                &args(&[&c[..], &["--in", &format!("{x}.in:u64:fifo128")]].concat()),
            )
        })
        .collect();
    let mut w = spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    w.cmd("send a.out 100");
    for (r, x) in readers.iter_mut().zip(["b", "c", "d"]) {
        let reply = r.cmd(&format!("recv {x}.in 100 30000"));
        assert_eq!(values(&reply), seq(0, 100), "{x}");
        assert_eq!(field(&reply, "dropped"), 0);
    }
}

#[test]
fn data_n_to_1_merges_and_counts_losses_per_publisher() {
    let ns = Ns::new("dn1");
    let c = [
        "--conn",
        "d:a.out=z.in",
        "--conn",
        "d:b.out=z.in",
        "--conn",
        "d:c.out=z.in",
    ];
    let mut reader = spawn(&ns, &args(&[&c[..], &["--in", "z.in:u64:fifo4"]].concat()));
    let mut writers: Vec<PortPeer> = ["a", "b", "c"]
        .iter()
        .map(|x| {
            spawn(
                &ns,
                &args(&[&c[..], &["--out", &format!("{x}.out:u64")]].concat()),
            )
        })
        .collect();
    // Keeping up: 3 × 4 samples, nothing lost.
    for (i, (w, x)) in writers.iter_mut().zip(["a", "b", "c"]).enumerate() {
        w.cmd(&format!("send {x}.out 4 1 {}", i * 1000));
    }
    let r = reader.cmd("recv z.in 12 30000");
    let mut v = values(&r);
    v.sort();
    assert_eq!(v, [seq(0, 4), seq(1000, 1004), seq(2000, 2004)].concat());
    assert_eq!(field(&r, "dropped"), 0);
    // Not keeping up: 10 more from each; each queue keeps its 4 newest, 6 × 3 lost.
    for (i, (w, x)) in writers.iter_mut().zip(["a", "b", "c"]).enumerate() {
        w.cmd(&format!("send {x}.out 10 1 {}", i * 1000));
    }
    let r = reader.cmd("recv z.in 12 30000");
    let mut v = values(&r);
    v.sort();
    assert_eq!(v, [seq(10, 14), seq(1010, 1014), seq(2010, 2014)].concat());
    assert_eq!(field(&r, "dropped"), 18);
}

#[test]
fn data_n_to_m() {
    let ns = Ns::new("dnm");
    let c = [
        "--conn",
        "d:a.out=y.in",
        "--conn",
        "d:b.out=y.in",
        "--conn",
        "d:a.out=z.in",
        "--conn",
        "d:b.out=z.in",
    ];
    let mut ry = spawn(&ns, &args(&[&c[..], &["--in", "y.in:u64:fifo64"]].concat()));
    let mut rz = spawn(&ns, &args(&[&c[..], &["--in", "z.in:u64:fifo64"]].concat()));
    let mut wa = spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    let mut wb = spawn(&ns, &args(&[&c[..], &["--out", "b.out:u64"]].concat()));
    wa.cmd("send a.out 20 1 0");
    wb.cmd("send b.out 20 1 100");
    for (r, x) in [(&mut ry, "y"), (&mut rz, "z")] {
        let reply = r.cmd(&format!("recv {x}.in 40 30000"));
        let v = values(&reply);
        // Each publisher's samples arrive in its order.
        let from_a: Vec<u64> = v.iter().copied().filter(|&x| x < 100).collect();
        let from_b: Vec<u64> = v.iter().copied().filter(|&x| x >= 100).collect();
        assert_eq!(from_a, seq(0, 20), "{x}");
        assert_eq!(from_b, seq(100, 120), "{x}");
    }
}

#[test]
fn events_1_to_1_1_to_m_and_n_to_1_are_pushed_by_the_port_service_thread() {
    let ns = Ns::new("ev");
    let c = [
        "--conn",
        "e:a.ev=x.ev",
        "--conn",
        "e:a.ev=y.ev",
        "--conn",
        "e:b.ev=y.ev",
    ];
    let mut x = spawn(
        &ns,
        &args(&[&c[..], &["--ein", "x.ev:u64:fifo16"]].concat()),
    );
    let mut y = spawn(
        &ns,
        &args(&[&c[..], &["--ein", "y.ev:u64:fifo16"]].concat()),
    );
    let mut a = spawn(&ns, &args(&[&c[..], &["--eout", "a.ev:u64"]].concat()));
    let mut b = spawn(&ns, &args(&[&c[..], &["--eout", "b.ev:u64"]].concat()));
    a.cmd("send a.ev 5 1 0");
    b.cmd("send b.ev 3 1 100");
    // `recv` on a woken input sleeps until the port service thread calls its Wake.
    let r = x.cmd("recv x.ev 5 30000");
    assert_eq!(values(&r), seq(0, 5));
    assert!(field(&r, "wakes") >= 1, "{r}");
    let r = y.cmd("recv y.ev 8 30000");
    let mut v = values(&r);
    v.sort();
    assert_eq!(v, [seq(0, 5), seq(100, 103)].concat());
    assert!(field(&r, "wakes") >= 1, "{r}");
}

#[test]
fn woken_data_input_of_a_passive_reader() {
    let ns = Ns::new("win");
    let c = ["--conn", "d:a.out=p.in"];
    let mut p = spawn(&ns, &args(&[&c[..], &["--win", "p.in:u64:fifo8"]].concat()));
    let mut a = spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    a.cmd("send a.out 3");
    let r = p.cmd("recv p.in 3 30000");
    assert_eq!(values(&r), seq(0, 3));
    assert!(field(&r, "wakes") >= 1);
}

#[test]
fn slices_zero_copy_up_to_4mb_and_too_large_is_refused() {
    let ns = Ns::new("slice");
    let c = ["--conn", "d:a.img=b.img@fifo2", "--conn", "d:a.v=b.v@fifo8"];
    let mut r = spawn(
        &ns,
        &args(
            &[
                &c[..],
                &["--in", "b.img:[u8]:fifo2", "--in", "b.v:[u64]:fifo8"],
            ]
            .concat(),
        ),
    );
    let mut w = spawn(
        &ns,
        &args(
            &[
                &c[..],
                &["--out", "a.img:[u8]:4194304", "--out", "a.v:[u64]:1000"],
            ]
            .concat(),
        ),
    );
    for i in 0..3 {
        w.cmd(&format!("send a.img 1 4194304 {}", i * 7));
        let reply = r.cmd("recv b.img 1 30000");
        assert_eq!((values(&reply), field(&reply, "bad")), (vec![i * 7 + i], 0));
    }
    w.cmd("send a.v 4 1000 500");
    let reply = r.cmd("recv b.v 4 30000");
    assert_eq!((values(&reply), field(&reply, "bad")), (seq(500, 504), 0));
    let reply = w.cmd("send a.v 1 1001");
    assert_eq!(
        field(&reply, "failures"),
        1,
        "a slice longer than max_len is refused"
    );
    assert_eq!(field(&w.cmd("counters a.v"), "send_failures"), 1);
}

#[test]
fn type_mismatch_between_processes_names_both_ports_and_types() {
    let ns = Ns::new("mismatch");
    let c = [
        "--conn",
        "d:cam.img=view.img",
        "--conn",
        "s:view.calc=cam.calc",
    ];
    let _w = spawn(
        &ns,
        &args(
            &[
                &c[..],
                &["--out", "cam.img:u64", "--provide", "cam.calc:Calc"],
            ]
            .concat(),
        ),
    );
    let err = try_spawn(
        &ns,
        &args(&[&c[..], &["--in", "view.img:u32:fifo4"]].concat()),
    )
    .expect_err("a u32 input on a u64 output must not connect");
    assert!(
        err.contains("cannot connect cam.img (u64) to view.img (u32)"),
        "{err}"
    );
    let err = try_spawn(
        &ns,
        &args(&[&c[..], &["--require", "view.calc:Navigation"]].concat()),
    )
    .expect_err("service types differ");
    for part in ["view.calc", "Navigation", "cam.calc", "Calc"] {
        assert!(err.contains(part), "'{err}' lacks {part}");
    }
}

#[test]
fn services_1_to_1_and_n_to_1_blocking_calls_failures_and_timeouts() {
    let ns = Ns::new("svc");
    let c = ["--conn", "s:u.calc=srv.calc", "--conn", "s:v.calc=srv.calc"];
    let _srv = spawn(&ns, &args(&[&c[..], &["--provide", "srv.calc"]].concat()));
    let mut u = spawn(&ns, &args(&[&c[..], &["--require", "u.calc"]].concat()));
    let mut v = spawn(&ns, &args(&[&c[..], &["--require", "v.calc"]].concat()));
    for i in 0..50 {
        assert_eq!(
            field(&u.cmd(&format!("call u.calc add {i} 1 30000")), "value"),
            i + 1
        );
        assert_eq!(
            field(&v.cmd(&format!("call v.calc add {i} 100 30000")), "value"),
            i + 100
        );
    }
    assert_eq!(u.cmd("call u.calc fail 1 0 30000"), "err Failed");
    // The provider sleeps 3 s; the caller gives up after 200 ms.
    assert_eq!(u.cmd("call u.calc slow 3000 0 200"), "err Timeout");
    assert_eq!(field(&v.cmd("call v.calc add 1 1 30000"), "value"), 2);
}

#[test]
fn required_port_must_be_connected() {
    let ns = Ns::new("unconnected");
    let err =
        try_spawn(&ns, &args(&["--require", "u.calc"])).expect_err("no provider in the table");
    assert!(
        err.contains("component 'u' port 'calc'") && err.contains("exactly one"),
        "{err}"
    );
}

#[test]
fn killed_publisher_restarts_and_data_flows_again() {
    let ns = Ns::new("killpub");
    let c = ["--conn", "d:a.out=b.in@fifo64"];
    let mut sub = spawn(&ns, &args(&[&c[..], &["--in", "b.in:u64:fifo64"]].concat()));
    let mut w = spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    w.cmd("send a.out 5");
    assert_eq!(values(&sub.cmd("recv b.in 5 30000")), seq(0, 5));
    w.cmd("send a.out 3"); // still queued when the publisher dies: discarded at its cleanup
    w.kill();
    let mut w = spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    w.cmd("send a.out 5 1 100");
    let r = sub.cmd("until b.in 104 30000");
    let v = values(&r);
    // Samples the dead publisher left queued are readable until its resources are removed
    // (here: when the restarted process cleans up), then gone: a prefix of 5, 6, 7 may remain.
    let split = v
        .iter()
        .position(|&x| x >= 100)
        .expect("the new publisher's samples");
    assert!(seq(5, 8).starts_with(&v[..split]), "{v:?}");
    assert_eq!(v[split..], seq(100, 105));
    // A new incarnation restarts its sequence: nothing is counted as lost.
    assert_eq!(field(&r, "dropped"), 0);
}

#[test]
fn killed_subscriber_never_blocks_the_publisher_and_restarts() {
    let ns = Ns::new("killsub");
    let c = [
        "--conn",
        "d:a.out=b.in@fifo2",
        "--conn",
        "d:a.out=k.in@fifo2",
    ];
    let mut keep = spawn(&ns, &args(&[&c[..], &["--in", "k.in:u64:fifo2"]].concat()));
    let mut sub = spawn(&ns, &args(&[&c[..], &["--in", "b.in:u64:fifo2"]].concat()));
    let mut w = spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    w.cmd("send a.out 2");
    assert_eq!(values(&sub.cmd("recv b.in 2 30000")), seq(0, 2));
    w.cmd("send a.out 2"); // the subscriber dies with a full queue
    sub.kill();
    // The publisher goes on (its send returns for every sample), the other reader too.
    let r = w.cmd("send a.out 1000");
    assert_eq!(field(&r, "failures"), 0);
    let r = keep.cmd("drain k.in");
    assert_eq!(values(&r), seq(1002, 1004));
    let mut sub = spawn(&ns, &args(&[&c[..], &["--in", "b.in:u64:fifo2"]].concat()));
    w.cmd("send a.out 2");
    assert_eq!(values(&sub.cmd("recv b.in 2 30000")), seq(1004, 1006));
}

#[test]
fn killed_provider_gives_an_error_within_the_timeout_and_restarts() {
    let ns = Ns::new("killsrv");
    let c = ["--conn", "s:u.calc=srv.calc"];
    let mut srv = spawn(&ns, &args(&[&c[..], &["--provide", "srv.calc"]].concat()));
    let mut u = spawn(&ns, &args(&[&c[..], &["--require", "u.calc"]].concat()));
    assert_eq!(field(&u.cmd("call u.calc add 1 2 30000"), "value"), 3);
    srv.kill();
    let r = u.cmd("call u.calc add 1 2 500");
    assert!(
        r == "err NoProvider" || r == "err Timeout" || r.starts_with("err send"),
        "{r}"
    );
    let _srv = spawn(&ns, &args(&[&c[..], &["--provide", "srv.calc"]].concat()));
    let until = Instant::now() + REPLY_WAIT;
    loop {
        let r = u.cmd("call u.calc add 20 22 2000");
        if r.starts_with("ok") {
            assert_eq!(field(&r, "value"), 42);
            break;
        }
        assert!(
            Instant::now() < until,
            "the restarted provider never answered: {r}"
        );
    }
}
