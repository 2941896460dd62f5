//! Taps ([`shm_ports::Tap`]): an extra, lossy reader of an output, for an output over iceoryx2,
//! one whose only input is in-process, and one without connections. The sender never fails or
//! allocates because of a tap, and what a tap misses is counted from the sequence numbers.

use rt_executor::port::{InputPolicy, PortProvider, RawPublisher};
use shm_ports::{Connection, Route, RoutedPorts, Tap, TapError, TapSample};

use super::{Ns, count_allocs, in_u64, out_u64, recv_all, send_u64};

fn value(s: &TapSample) -> u64 {
    u64::from_ne_bytes(s.bytes.as_slice().try_into().expect("8 bytes"))
}

/// Every sample queued at the tap now.
fn drain(tap: &mut Tap) -> Vec<TapSample> {
    let mut v = Vec::new();
    while let Some(s) = tap.try_next().unwrap() {
        v.push(s);
    }
    v
}

#[test]
fn taps_read_every_kind_of_output_lossily_and_the_sender_never_notices() {
    let ns = Ns::new("taps");
    let fifo = InputPolicy::Fifo { size: 4 };
    let conns = vec![
        Connection::data(("a", "local"), ("b", "in"))
            .over(Route::Local)
            .with_queue(fifo),
        Connection::data(("a", "shm"), ("x", "in")).with_queue(fifo),
    ];
    let make = |here: &[&str]| {
        RoutedPorts::builder()
            .shm(shm_ports::ShmPorts::builder().namespace(&ns.0))
            .connections(conns.clone())
            .local_components(here.iter().copied())
            .create()
            .unwrap()
    };
    let (p1, p2) = (make(&["a", "b"]), make(&["x"]));
    assert_eq!(
        p1.local().table().connections().len(),
        1,
        "a.local is in-process"
    );
    let mut local = p1.open_publisher("a", &out_u64("local")).unwrap();
    let mut b_in = p1.open_subscriber("b", &in_u64("in", fifo), None).unwrap();
    let mut shm = p1.open_publisher("a", &out_u64("shm")).unwrap();
    let mut x_in = p2.open_subscriber("x", &in_u64("in", fifo), None).unwrap();
    let mut alone = p1.open_publisher("a", &out_u64("alone")).unwrap();

    // Untapped sends count in the sequence numbers the tap sees later.
    for v in 0..3 {
        send_u64(local.as_mut(), v);
    }
    assert_eq!(recv_all(b_in.as_mut()), vec![0, 1, 2]);

    let mut taps = Vec::new();
    for port in ["local", "shm", "alone"] {
        let t = Tap::open(&ns.0, "a", port).unwrap();
        assert_eq!(t.type_name(), "u64");
        taps.push(t);
    }
    let pubs: [&mut Box<dyn RawPublisher>; 3] = [&mut local, &mut shm, &mut alone];
    for ((p, t), base) in pubs.into_iter().zip(taps.iter_mut()).zip([3u64, 0, 0]) {
        // The tap's queue is the output's longest input queue (1 without inputs on
        // iceoryx2): read after each send, it misses nothing.
        let mut got = Vec::new();
        for v in base..base + 3 {
            send_u64(p.as_mut(), v);
            got.extend(drain(t));
        }
        let seqs: Vec<u64> = got.iter().map(|s| s.seq).collect();
        let values: Vec<u64> = got.iter().map(value).collect();
        assert_eq!(seqs, (base..base + 3).collect::<Vec<_>>(), "{}", t.port());
        assert_eq!(values, (base..base + 3).collect::<Vec<_>>(), "{}", t.port());
        assert!(got.windows(2).all(|w| w[0].stamp_ns <= w[1].stamp_ns));
        assert_eq!(t.missed(), 0);
    }
    // The connected inputs are not disturbed.
    assert_eq!(recv_all(b_in.as_mut()), vec![3, 4, 5]);
    assert_eq!(recv_all(x_in.as_mut()), vec![0, 1, 2]);

    // A tap that does not keep up: every send succeeds, the tap keeps the newest and counts
    // the rest as missed.
    let [t_local, t_shm, _] = &mut taps[..] else {
        unreachable!()
    };
    for (p, t, from) in [(&mut local, t_local, 6u64), (&mut shm, t_shm, 3)] {
        for v in from..from + 50 {
            send_u64(p.as_mut(), v);
            // Keep the inputs drained: only the tap falls behind.
            let _ = recv_all(b_in.as_mut());
            let _ = recv_all(x_in.as_mut());
        }
        let got = drain(t);
        assert!(
            !got.is_empty() && got.len() < 50,
            "{}: {}",
            t.port(),
            got.len()
        );
        assert_eq!(got.last().map(value), Some(from + 49), "the newest is kept");
        assert_eq!(
            t.missed() + got.len() as u64,
            50,
            "{}: every sample is read or counted",
            t.port()
        );
    }
    assert_eq!(local.counters().snapshot().send_failures, 0);
    assert_eq!(shm.counters().snapshot().send_failures, 0);

    // One tap per output at a time; inputs and unknown ports have no output to tap.
    assert!(matches!(
        Tap::open(&ns.0, "a", "local"),
        Err(TapError::Busy { .. })
    ));
    assert!(matches!(
        Tap::open(&ns.0, "b", "in"),
        Err(TapError::NotFound { .. })
    ));
    drop(taps);
    assert!(
        Tap::open(&ns.0, "a", "local").is_ok(),
        "a closed tap frees its slot"
    );
}

#[test]
fn a_send_allocates_nothing_tapped_or_not() {
    let ns = Ns::new("taps-alloc");
    let fifo = InputPolicy::Fifo { size: 4 };
    let conns = vec![
        Connection::data(("a", "local"), ("b", "in"))
            .over(Route::Local)
            .with_queue(fifo),
        Connection::data(("a", "shm"), ("b", "in2")).with_queue(fifo),
    ];
    let p = RoutedPorts::builder()
        .shm(shm_ports::ShmPorts::builder().namespace(&ns.0))
        .connections(conns)
        .local_components(["a", "b"])
        .create()
        .unwrap();
    let mut local = p.open_publisher("a", &out_u64("local")).unwrap();
    let mut b_in = p.open_subscriber("b", &in_u64("in", fifo), None).unwrap();
    let mut shm = p.open_publisher("a", &out_u64("shm")).unwrap();
    let mut b_in2 = p.open_subscriber("b", &in_u64("in2", fifo), None).unwrap();
    let mut cycle = |tap: Option<&mut Tap>, i: u64| -> u64 {
        let n = count_allocs(|| {
            send_u64(local.as_mut(), i);
            send_u64(shm.as_mut(), i);
        });
        // Reading happens elsewhere in real use (the tap's own process); not counted.
        let _ = recv_all(b_in.as_mut());
        let _ = recv_all(b_in2.as_mut());
        if let Some(t) = tap {
            drain(t);
        }
        n
    };
    for i in 0..500 {
        cycle(None, i);
    }
    let untapped: u64 = (500..5500).map(|i| cycle(None, i)).sum();
    assert_eq!(untapped, 0, "untapped sends allocated {untapped} times");
    let mut t1 = Tap::open(&ns.0, "a", "local").unwrap();
    let mut t2 = Tap::open(&ns.0, "a", "shm").unwrap();
    // The first sends after a tap arrives connect to it (iceoryx2 maps its queue).
    for i in 5500..6000 {
        cycle(Some(&mut t1), i);
        drain(&mut t2);
    }
    let mut tapped = 0;
    for i in 6000..11_000 {
        tapped += cycle(Some(&mut t1), i);
        drain(&mut t2);
    }
    assert_eq!(tapped, 0, "tapped sends allocated {tapped} times");
    // Read after every send, the taps saw every one of them.
    for t in [&t1, &t2] {
        assert_eq!((t.received(), t.missed()), (5500, 0), "{t:?}");
    }
}
