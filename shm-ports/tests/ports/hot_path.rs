//! The realtime path allocates nothing (iceoryx2 ports); the Zenoh ports allocate nothing on the
//! reader's thread.

use rt_executor::port::{InputPolicy, PortDirection, PortKind, PortPayload, PortProvider};
use shm_ports::Connection;

use super::conformance::{Backend, Iceoryx};
use super::{Ns, count_allocs, decl, in_u64, out_u64, send_u64};

#[test]
fn hot_path_allocates_nothing_u64_and_4mb() {
    let ns = Ns::new("alloc");
    let conns = [
        Connection::data(("a", "small"), ("b", "small")),
        Connection::data(("a", "big"), ("b", "big")).with_queue(InputPolicy::Fifo { size: 1 }),
    ];
    let p = Iceoryx::provider(&ns.0, &conns);
    let mut small = p.open_publisher("a", &out_u64("small")).unwrap();
    let mut small_in = p
        .open_subscriber("b", &in_u64("small", InputPolicy::Fifo { size: 4 }), None)
        .unwrap();
    const BIG: usize = 4 << 20;
    let mut big_decl = decl(
        "big",
        PortKind::Data,
        PortDirection::Output,
        <[u8] as PortPayload>::payload_type(),
        InputPolicy::default(),
    );
    big_decl.max_len = BIG;
    let mut big = p.open_publisher("a", &big_decl).unwrap();
    big_decl.direction = PortDirection::Input;
    let mut big_in = p.open_subscriber("b", &big_decl, None).unwrap();

    let mut small_cycle = |i: u64| {
        send_u64(small.as_mut(), i);
        let s = small_in.receive().unwrap().unwrap();
        // SAFETY: 8 readable bytes.
        assert_eq!(unsafe { s.ptr.cast::<u64>().as_ptr().read() }, i);
        small_in.release(s);
    };
    for i in 0..1000 {
        small_cycle(i);
    }
    let n = count_allocs(|| {
        for i in 1000..11_000 {
            small_cycle(i);
        }
    });
    assert_eq!(
        n, 0,
        "u64 loan/send/receive/release allocated {n} times in 10,000 cycles"
    );

    let mut big_cycle = |i: u64| {
        let loan = big.loan(BIG).unwrap();
        assert_eq!(loan.ptr.as_ptr() as usize % 64, 0);
        // SAFETY: the loan holds BIG writable bytes.
        unsafe {
            loan.ptr.cast::<u64>().as_ptr().write(i);
            loan.ptr
                .as_ptr()
                .add(BIG - 8)
                .cast::<u64>()
                .write_unaligned(i);
        }
        big.send(loan, BIG).unwrap();
        let s = big_in.receive().unwrap().unwrap();
        assert_eq!(s.bytes, BIG);
        // SAFETY: BIG readable bytes.
        unsafe {
            assert_eq!(s.ptr.cast::<u64>().as_ptr().read(), i);
            assert_eq!(
                s.ptr.as_ptr().add(BIG - 8).cast::<u64>().read_unaligned(),
                i
            );
        }
        big_in.release(s);
    };
    for i in 0..1000 {
        big_cycle(i);
    }
    let n = count_allocs(|| {
        for i in 1000..11_000 {
            big_cycle(i);
        }
    });
    assert_eq!(
        n, 0,
        "4 MB loan/send/receive/release allocated {n} times in 10,000 cycles"
    );
    let n = count_allocs(|| {
        for _ in 0..10_000 {
            assert!(small_in.receive().unwrap().is_none());
        }
    });
    assert_eq!(n, 0, "polling an empty input allocated");
}

/// What the Zenoh ports allocate: a receive and a release allocate nothing on the reader's
/// thread (they copy into the input's buffer); a send allocates, and Zenoh allocates on its own
/// threads for every message. The figures are printed (see the README).
#[cfg(feature = "remote")]
#[test]
fn zenoh_receive_allocates_nothing_on_the_readers_thread_and_sends_are_counted() {
    use super::conformance::Zenoh;
    use super::count_allocs_everywhere;
    use rt_executor::port::{RawPublisher, RawSubscriber};
    use std::time::Instant;
    use test_kit::port_peer::REPLY_WAIT;
    let ns = Ns::new("zalloc");
    let conns = [
        Connection::data(("a", "small"), ("b", "small")),
        Connection::data(("a", "big"), ("b", "big")).with_queue(InputPolicy::Fifo { size: 2 }),
    ];
    // Outputs that wait rather than drop when the link is congested: on a busy machine a
    // dropped message would never arrive, and this test counts allocations, not losses.
    let block = zenoh::qos::CongestionControl::Block;
    let pa = Zenoh::with_congestion(&ns.0, &conns, block);
    let pb = Zenoh::with_congestion(&ns.0, &conns, block);
    let mut small = pa.open_publisher("a", &out_u64("small")).unwrap();
    let mut small_in = pb
        .open_subscriber("b", &in_u64("small", InputPolicy::Fifo { size: 4 }), None)
        .unwrap();
    const MILLION: usize = 1_000_000;
    let mut big_decl = decl(
        "big",
        PortKind::Data,
        PortDirection::Output,
        <[i32] as PortPayload>::payload_type(),
        InputPolicy::default(),
    );
    big_decl.max_len = MILLION;
    let mut big = pa.open_publisher("a", &big_decl).unwrap();
    big_decl.direction = PortDirection::Input;
    let mut big_in = pb.open_subscriber("b", &big_decl, None).unwrap();
    Zenoh::wait_ports(&pa, "a", "small", 1);
    Zenoh::wait_ports(&pa, "a", "big", 1);

    // One round: send (counted on this thread), wait until it arrived (not counted: polling
    // an empty input), receive and release (counted on this thread).
    struct Counts {
        send: u64,
        receive: u64,
    }
    let mut counts = Counts {
        send: 0,
        receive: 0,
    };
    let round = |out: &mut dyn RawPublisher,
                 input: &mut dyn RawSubscriber,
                 len: usize,
                 v: u64,
                 c: &mut Counts| {
        c.send += count_allocs(|| {
            let loan = out.loan(len).unwrap();
            // SAFETY: the loan holds at least 8 bytes (a u64 or 1M i32), aligned, ours.
            unsafe { loan.ptr.cast::<u64>().as_ptr().write(v) };
            out.send(loan, len).unwrap();
        });
        let until = Instant::now() + REPLY_WAIT;
        loop {
            let mut got = None;
            c.receive += count_allocs(|| {
                if let Some(s) = input.receive().unwrap() {
                    // SAFETY: at least 8 readable bytes, aligned.
                    got = Some((unsafe { s.ptr.cast::<u64>().as_ptr().read() }, s.bytes));
                    input.release(s);
                }
            });
            if let Some((x, bytes)) = got {
                assert_eq!(x, v);
                assert_eq!(bytes, if len == 1 { 8 } else { len * 4 });
                break;
            }
            assert!(
                Instant::now() < until,
                "sample {v} never arrived (output {:?}, input {:?})",
                out.counters().snapshot(),
                input.counters().snapshot()
            );
            std::thread::yield_now();
        }
    };
    for v in 0..200 {
        round(small.as_mut(), small_in.as_mut(), 1, v, &mut counts);
    }
    for v in 0..5 {
        round(big.as_mut(), big_in.as_mut(), MILLION, v, &mut counts);
    }
    // Measured, after the warm-up (the input's buffer has grown to a million i32).
    const N: u64 = 1000;
    const NB: u64 = 20;
    let mut c = Counts {
        send: 0,
        receive: 0,
    };
    let all_small = count_allocs_everywhere(|| {
        for v in 1000..1000 + N {
            round(small.as_mut(), small_in.as_mut(), 1, v, &mut c);
        }
    });
    let (small_send, small_recv) = (c.send, c.receive);
    let mut c = Counts {
        send: 0,
        receive: 0,
    };
    let all_big = count_allocs_everywhere(|| {
        for v in 1000..1000 + NB {
            round(big.as_mut(), big_in.as_mut(), MILLION, v, &mut c);
        }
    });
    let (big_send, big_recv) = (c.send, c.receive);
    println!(
        "zenoh allocations per message: u64 send {:.1} (sender's thread), receive {:.1} \
         (reader's thread), {:.1} in the whole process (sender, reader and Zenoh's threads); \
         1M i32 send {:.1}, receive {:.1}, {:.1} in the whole process",
        small_send as f64 / N as f64,
        small_recv as f64 / N as f64,
        all_small as f64 / N as f64,
        big_send as f64 / NB as f64,
        big_recv as f64 / NB as f64,
        all_big as f64 / NB as f64,
    );
    assert_eq!(small_recv, 0, "u64 receive/release allocated");
    assert_eq!(big_recv, 0, "1M i32 receive/release allocated");
    assert!(
        small_send > 0,
        "a Zenoh send allocates (the README says so)"
    );
    assert_eq!(small_in.counters().snapshot().dropped, 0);
    assert_eq!(big_in.counters().snapshot().dropped, 0);
}
