//! Feeds arbitrary bytes, in arbitrary chunks, to the slcan streaming parser and checks that it
//! never panics, never buffers a line longer than any slcan message, returns only messages
//! that encode back to a line that decodes to the same message, resynchronises on `\r`, and
//! accounts for every byte.
#![no_main]

use cris::can::slcan::{self, MAX_LINE, SlcanMessage};
use cris::can::{CanFrame, SlcanParser};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&ctl, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(ctl & 0x3F) + 1;
    let flush_between = ctl & 0x40 != 0;
    let mut p = SlcanParser::new();
    let check = |m: SlcanMessage| {
        let mut b = [0u8; MAX_LINE];
        let n = slcan::encode(&m, &mut b).expect("every message fits a line");
        let line = if m == SlcanMessage::Error { &b[..n] } else { &b[..n - 1] };
        assert_eq!(slcan::decode(line), Ok(m), "re-encoding {m:?}");
    };
    for c in bytes.chunks(chunk) {
        let mut rest = c;
        while !rest.is_empty() {
            let n = p.push(rest);
            rest = &rest[n..];
            while let Some(m) = p.next_message() {
                check(m);
            }
            assert!(p.buffered() < MAX_LINE);
            if n == 0 {
                break;
            }
        }
        if flush_between {
            p.flush_partial();
        }
    }
    let s = p.stats();
    assert_eq!(
        s.bytes_received,
        s.bytes_delivered + s.bytes_discarded + p.buffered() as u64
    );
    assert_eq!(s.rx_overflow, 0);
    // Whatever came before, a CR and then a valid line yield that frame.
    p.push(b"\r");
    while p.next_message().is_some() {}
    let f = CanFrame::standard(0x123, &[0xDE, 0xAD]).unwrap();
    let mut b = [0u8; MAX_LINE];
    let n = slcan::encode_frame(&f, &mut b).unwrap();
    p.push(&b[..n]);
    let mut got = None;
    while let Some(m) = p.next_message() {
        if let SlcanMessage::Frame { frame, .. } = m {
            got = Some(frame);
        }
    }
    assert_eq!(got, Some(f), "resynchronised on CR");
    p.discard_all();
    let s = p.stats();
    assert_eq!(s.bytes_received, s.bytes_delivered + s.bytes_discarded);
});
