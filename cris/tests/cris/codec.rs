//! Codec vectors of the slcan framing and the CANopen frames (pure; more beside the code), and
//! the zero-allocation proof of the slcan codec and parser.

use cris::can::slcan::{self, MAX_LINE, SlcanMessage};
use cris::can::{CanFrame, CanId, SlcanParser};
use cris::canopen::sdo::SdoAbortCode;
use cris::canopen::{CanOpenFrame, NodeId, classify};
use test_kit::alloc::allocations_in;

#[test]
fn slcan_and_canopen_frame_vectors() {
    let mut b = [0u8; MAX_LINE];
    let line = |b: &mut [u8; MAX_LINE], f: &CanFrame| {
        let n = slcan::encode_frame(f, b).unwrap();
        String::from_utf8(b[..n].to_vec()).unwrap()
    };
    let f = CanFrame::new(CanId::Standard(0x123), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
    assert_eq!(line(&mut b, &f), "t1234DEADBEEF\r");
    let e = CanFrame::new(CanId::Extended(0x0ABC_DEF1), &[1, 2, 3]).unwrap();
    assert_eq!(line(&mut b, &e), "T0ABCDEF13010203\r");
    assert_eq!(
        line(
            &mut b,
            &CanFrame::remote(CanId::Standard(0x701), 1).unwrap()
        ),
        "r7011\r"
    );
    assert_eq!(
        line(&mut b, &CanFrame::remote(CanId::Extended(0x10), 0).unwrap()),
        "R000000100\r"
    );
    let n = slcan::encode(&SlcanMessage::SetBitrate(slcan::Bitrate::M1), &mut b).unwrap();
    assert_eq!(&b[..n], b"S8\r");
    let n = slcan::encode(&SlcanMessage::Open, &mut b).unwrap();
    assert_eq!(&b[..n], b"O\r");
    let n = slcan::encode(&SlcanMessage::Close, &mut b).unwrap();
    assert_eq!(&b[..n], b"C\r");
    assert_eq!(slcan::decode(&[0x07]), Ok(SlcanMessage::Error));
    // SDO expedited download of the controlword 0x000F to node 2, its response, an abort.
    let node = NodeId::new(2).unwrap();
    let req = cris::canopen::sdo::encode_download_expedited(node, 0x6040, 0, &[0x0F, 0]).unwrap();
    assert_eq!(line(&mut b, &req), "t60282B4060000F000000\r");
    let resp = cris::canopen::sdo::encode_download_response(node, 0x6040, 0);
    assert_eq!(line(&mut b, &resp), "t58286040600000000000\r");
    let up = cris::canopen::sdo::encode_upload_initiated(node, 0x1008, 0, 27);
    assert_eq!(line(&mut b, &up), "t5828410810001B000000\r");
    let abort = cris::canopen::sdo::encode_server_abort(node, 0x5555, 0, SdoAbortCode::NO_OBJECT);
    assert_eq!(line(&mut b, &abort), "t58288055550000000206\r");
    // RPDO1 of node 2: controlword 0x000F, target velocity +17387 increments/s.
    let m = cris::canopen::PdoMapping::new(&[
        cris::canopen::PdoEntry::new(0x6040, 0, 16),
        cris::canopen::PdoEntry::new(0x60FF, 0, 32),
    ])
    .unwrap();
    let pdo = m.pack(0x202, &[0x000F, 17_387]);
    assert_eq!(line(&mut b, &pdo), "t20260F00EB430000\r");
    assert_eq!(classify(&pdo), CanOpenFrame::Rpdo(1, node));
    // The CiA 402 enable sequence.
    let mut d = cris::cia402::DeviceStateMachine::new();
    d.boot();
    let mut seq = Vec::new();
    let mut last = 0;
    while d.state() != cris::cia402::State::OperationEnabled {
        let cw = cris::cia402::enable_controlword(d.state(), last);
        seq.push(cw);
        d.on_controlword(cw);
        last = cw;
    }
    assert_eq!(seq, [0x0006, 0x0007, 0x000F]);
}

// ---------------------------------------------------------------------------------------------
// Zero allocation in steady state: the slcan codec and parser.

#[test]
fn slcan_frame_io_does_not_allocate_per_frame() {
    // The codec and the parser (the drivers over them: in the opros-cris-sim tests).
    let frames: Vec<CanFrame> = (0..64u16)
        .map(|i| CanFrame::standard(0x180 + i, &i.to_le_bytes()).unwrap())
        .collect();
    let mut parser = SlcanParser::new();
    let mut line = [0u8; MAX_LINE];
    let mut parse_round = |parser: &mut SlcanParser| {
        let mut n_ok = 0;
        for f in &frames {
            let n = slcan::encode_frame(f, &mut line).unwrap();
            parser.push(&line[..n]);
            while let Some(m) = parser.next_message() {
                if matches!(m, SlcanMessage::Frame { .. }) {
                    n_ok += 1;
                }
            }
        }
        n_ok
    };
    parse_round(&mut parser);
    let (n, allocs) = allocations_in(|| (0..200).map(|_| parse_round(&mut parser)).sum::<usize>());
    assert_eq!(n, 200 * frames.len());
    assert_eq!(allocs, 0, "{allocs} allocations over {n} slcan frames");
}
