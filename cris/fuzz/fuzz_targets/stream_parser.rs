//! Feeds arbitrary bytes, in arbitrary chunks, to the Create 2 stream parser, with and without
//! the driver's layout, and checks that it never panics, never returns a frame whose checksum
//! or structure is wrong, and accounts for every byte.
#![no_main]

use cris::create2::codec::{frame_sum, StreamFrame};
use cris::create2::{StreamLayout, StreamParser, DRIVER_STREAM};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&ctl, bytes)) = data.split_first() else {
        return;
    };
    let layout = if ctl & 0x80 != 0 {
        StreamLayout::new(&DRIVER_STREAM).ok()
    } else {
        None
    };
    let chunk = usize::from(ctl & 0x3F) + 1;
    let flush_between = ctl & 0x40 != 0;
    let mut p = StreamParser::new(layout);
    let mut delivered = 0u64;
    for c in bytes.chunks(chunk) {
        let mut rest = c;
        while !rest.is_empty() {
            let n = p.push(rest);
            rest = &rest[n..];
            while let Some(f) = p.next_frame() {
                assert_eq!(frame_sum(f.bytes()), 0, "a frame with a wrong checksum");
                assert!(StreamFrame::decode(f.bytes()).is_ok(), "a malformed frame");
                if let Some(l) = &layout {
                    assert_eq!(f.bytes().len(), l.frame_len());
                    let ids: Vec<u8> = {
                        let mut v = Vec::new();
                        let mut i = 2;
                        let payload_end = f.bytes().len() - 1;
                        while i < payload_end {
                            let id = f.bytes()[i];
                            v.push(id);
                            i += 1 + cris::create2::codec::packet_size(id).unwrap_or(0);
                        }
                        v
                    };
                    assert_eq!(ids.as_slice(), l.ids());
                }
                delivered += f.bytes().len() as u64;
            }
            if n == 0 {
                break;
            }
        }
        if flush_between {
            p.flush_partial();
            while let Some(f) = p.next_frame() {
                assert_eq!(frame_sum(f.bytes()), 0);
                delivered += f.bytes().len() as u64;
            }
        }
    }
    let s = p.stats();
    assert_eq!(s.bytes_received, delivered + s.bytes_discarded + p.buffered() as u64);
    p.discard_all();
    let s = p.stats();
    assert_eq!(s.bytes_received, delivered + s.bytes_discarded);
    assert_eq!(s.rx_overflow, 0);
});
