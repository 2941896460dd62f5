//! The slcan codec and bus against python-can's slcan interface at the far end of a cable.

use std::time::{Duration, Instant};

use cris::Link;
use cris::can::{CanBus, CanFrame, CanId, SlcanBus};
use test_kit::pty::PtyCable;
use test_kit::python::{self, PyPeer};

fn frame_text(f: &CanFrame) -> String {
    let data = if f.is_remote() || f.data().is_empty() {
        "-".to_owned()
    } else {
        f.data().iter().map(|b| format!("{b:02X}")).collect()
    };
    format!(
        "{:X} {} {} {} {data}",
        f.raw_id(),
        u8::from(f.id().is_extended()),
        u8::from(f.is_remote()),
        f.dlc()
    )
}

fn recv_frames(bus: &mut dyn CanBus, n: usize, limit: Duration) -> Vec<CanFrame> {
    let end = Instant::now() + limit;
    let mut got = Vec::new();
    while got.len() < n && Instant::now() < end {
        match bus.recv().unwrap() {
            Some(f) => got.push(f),
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    got
}

#[test]
fn python_can_slcan_interoperates_with_the_rust_codec() {
    let Some(py) = python::require("python-can slcan cross-check") else {
        return;
    };
    let cable = PtyCable::new().unwrap();
    let link = Link::Slcan {
        path: cable.a().to_owned(),
        baud: 115_200,
    };
    let mut bus = SlcanBus::open(&link, 1_000_000).unwrap();
    let b = cable.b().display().to_string();
    let mut peer = PyPeer::spawn(&py, "slcan_echo.py", &[&b]).unwrap();
    peer.expect("READY", Duration::from_secs(30));
    // What python-can sent.
    let expected = [
        CanFrame::standard(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap(),
        CanFrame::new(CanId::Extended(0x1ABC_DEF0), &[0, 1, 2, 3, 4, 5, 6, 7]).unwrap(),
        CanFrame::remote(CanId::Standard(0x7FF), 2).unwrap(),
        CanFrame::standard(0x000, &[]).unwrap(),
        CanFrame::remote(CanId::Extended(0x1FFF_FFFF), 0).unwrap(),
    ];
    let got = recv_frames(&mut bus, expected.len(), Duration::from_secs(10));
    assert_eq!(got, expected);
    // What the Rust codec sends, python-can decodes; its echoes (id + 1) come back.
    let mine = [
        CanFrame::standard(0x0, &[0x11]).unwrap(),
        CanFrame::standard(0x7FE, &[0xFF; 8]).unwrap(),
        CanFrame::new(CanId::Extended(0x0000_0100), &[]).unwrap(),
        CanFrame::remote(CanId::Standard(0x701), 1).unwrap(),
        CanFrame::remote(CanId::Extended(0x1234_5678), 8).unwrap(),
    ];
    for f in &mine {
        assert!(bus.send(f).unwrap());
    }
    for f in &mine {
        assert_eq!(peer.expect("RX ", Duration::from_secs(10)), frame_text(f));
    }
    let echoes = recv_frames(&mut bus, mine.len(), Duration::from_secs(10));
    let want: Vec<CanFrame> = mine
        .iter()
        .map(|f| {
            let id = match f.id() {
                CanId::Standard(v) => CanId::Standard(v + 1),
                CanId::Extended(v) => CanId::Extended(v + 1),
            };
            if f.is_remote() {
                CanFrame::remote(id, f.dlc()).unwrap()
            } else {
                CanFrame::new(id, f.data()).unwrap()
            }
        })
        .collect();
    assert_eq!(echoes, want);
    peer.send("quit");
    peer.expect("BYE", Duration::from_secs(10));
    let s = bus.stats();
    // python-can's own open sequence (C, S8, an empty line, O, O) and close (C) arrive as
    // other messages; nothing was malformed.
    assert!(s.other_messages >= 4, "{s}");
    assert_eq!(
        (s.malformed, s.truncated, s.garbage_bytes),
        (0, 0, 0),
        "{s}"
    );
    println!("python-can slcan cross-check: {s}");
}
