//! The SDO client against python-canopen's SDO server at the far end of a cable.

use std::time::Duration;

use cris::can::{CanBus, CanFrame, SlcanBus};
use cris::canopen::sdo::{SdoAbortCode, SdoClient, SdoError, SdoProgress};
use cris::canopen::{CanOpenFrame, NodeId, classify};
use cris::{Link, Timestamp};
use test_kit::pty::PtyCable;
use test_kit::python::{self, PyPeer};

use crate::{jnum, jstr};

/// Asks the peer for its state: `STATE {json}`.
fn state(peer: &mut PyPeer) -> serde_json::Value {
    peer.send("state");
    serde_json::from_str(&peer.expect("STATE ", Duration::from_secs(10))).unwrap()
}

/// Asks the peer to quit and checks that it exited cleanly.
fn quit(mut peer: PyPeer) {
    peer.send("quit");
    peer.expect("STATE ", Duration::from_secs(10));
    let status = peer.wait().unwrap();
    assert!(
        status.success(),
        "the peer exited with {status}:\n{}",
        peer.stderr()
    );
}

fn sdo_transfer(
    bus: &mut dyn CanBus,
    c: &mut SdoClient,
    first: CanFrame,
) -> Result<Vec<u8>, SdoError> {
    assert!(bus.send(&first).unwrap());
    loop {
        bus.flush().unwrap();
        match bus.recv().unwrap() {
            Some(f) if classify(&f) == CanOpenFrame::SdoResponse(c.node()) => {
                match c.on_response(&f, Timestamp::now()) {
                    SdoProgress::Send(n) => assert!(bus.send(&n).unwrap()),
                    SdoProgress::Done => return Ok(c.data().to_vec()),
                    SdoProgress::Failed { error, abort } => {
                        if let Some(a) = abort {
                            bus.send(&a).unwrap();
                        }
                        return Err(error);
                    }
                    SdoProgress::Ignored => {}
                }
            }
            Some(_) => {}
            None => {
                if let Some(SdoProgress::Failed { error, .. }) = c.poll(Timestamp::now()) {
                    return Err(error);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}

#[test]
fn python_canopen_sdo_server_answers_expedited_and_segmented_transfers() {
    let Some(py) = python::require("python-canopen SDO cross-check") else {
        return;
    };
    let cable = PtyCable::new().unwrap();
    let link = Link::Slcan {
        path: cable.a().to_owned(),
        baud: 115_200,
    };
    let mut bus = SlcanBus::open(&link, 1_000_000).unwrap();
    let b = cable.b().display().to_string();
    let mut peer = PyPeer::spawn(&py, "cia402_peer.py", &[&b]).unwrap();
    peer.expect("READY", Duration::from_secs(30));
    let node = NodeId::new(2).unwrap();
    let mut c = SdoClient::new(node, Duration::from_secs(2));
    // Expedited upload: the device type.
    let f = c.upload(0x1000, 0, Timestamp::now()).unwrap();
    assert_eq!(
        sdo_transfer(&mut bus, &mut c, f).unwrap(),
        0x0002_0192u32.to_le_bytes()
    );
    // Segmented upload: the device name (27 bytes, four segments).
    let f = c.upload(0x1008, 0, Timestamp::now()).unwrap();
    assert_eq!(
        sdo_transfer(&mut bus, &mut c, f).unwrap(),
        b"python-canopen CiA 402 peer"
    );
    // Segmented download, read back by SDO and reported by the peer.
    let label = b"left wheel drive, gear 20:1, 4096 cpr";
    let f = c.download(0x2000, 0, label, Timestamp::now()).unwrap();
    sdo_transfer(&mut bus, &mut c, f).unwrap();
    let f = c.upload(0x2000, 0, Timestamp::now()).unwrap();
    assert_eq!(sdo_transfer(&mut bus, &mut c, f).unwrap(), label);
    assert_eq!(
        jstr(&state(&mut peer), 2, "label"),
        String::from_utf8_lossy(label)
    );
    // Expedited download of 1, 2 and 4 bytes.
    for (index, data) in [
        (0x6060u16, vec![3u8]),
        (0x1017, vec![0, 0]),
        (0x60FF, vec![0, 0, 0, 0]),
    ] {
        let f = c.download(index, 0, &data, Timestamp::now()).unwrap();
        sdo_transfer(&mut bus, &mut c, f).unwrap();
    }
    assert_eq!(jnum(&state(&mut peer), 2, "mode"), 3);
    // Aborts, named.
    for (index, sub, write, code) in [
        (0x5555u16, 0u8, None, SdoAbortCode::NO_OBJECT),
        (0x1018, 9, None, SdoAbortCode::NO_SUBINDEX),
        (0x6041, 0, Some(vec![0u8, 0]), SdoAbortCode::READ_ONLY),
        (0x6040, 0, Some(vec![6]), SdoAbortCode::LENGTH_MISMATCH),
        (
            0x1A00,
            1,
            Some(0x1008_0020u32.to_le_bytes().to_vec()),
            SdoAbortCode::NOT_MAPPABLE,
        ),
    ] {
        let f = match &write {
            None => c.upload(index, sub, Timestamp::now()).unwrap(),
            Some(d) => c.download(index, sub, d, Timestamp::now()).unwrap(),
        };
        let e = sdo_transfer(&mut bus, &mut c, f).unwrap_err();
        assert_eq!(e, SdoError::Abort { index, sub, code }, "{e}");
    }
    let e = SdoError::Abort {
        index: 0x5555,
        sub: 0,
        code: SdoAbortCode::NO_OBJECT,
    };
    assert_eq!(
        e.to_string(),
        "SDO 0x5555:00 aborted by the node: 0x06020000 (object does not exist in the object dictionary)"
    );
    // A node that does not exist: timeout.
    let mut nobody = SdoClient::new(NodeId::new(99).unwrap(), Duration::from_millis(300));
    let f = nobody.upload(0x1000, 0, Timestamp::now()).unwrap();
    assert_eq!(
        sdo_transfer(&mut bus, &mut nobody, f),
        Err(SdoError::Timeout {
            index: 0x1000,
            sub: 0
        })
    );
    quit(peer);
    let s = bus.stats();
    assert_eq!((s.malformed, s.truncated), (0, 0), "{s}");
}
