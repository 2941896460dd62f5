//! PDOs: mapping, packing and unpacking of process data, and the SDO writes that configure a
//! PDO on a node (CiA 301 §7.5.2.35–38).
//!
//! A mapping entry is `index << 16 | sub << 8 | bits` (object 0x1600+n / 0x1A00+n, sub 1..8).
//! Values are packed little endian in mapping order. This implementation maps whole bytes
//! (8, 16, 24, 32 bits per entry), which is what drives use for their process data.

use std::fmt;

use crate::can::frame::CanFrame;

/// One mapped object.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct PdoEntry {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Length in bits (8, 16, 24 or 32).
    pub bits: u8,
}

impl PdoEntry {
    /// An entry.
    pub const fn new(index: u16, sub: u8, bits: u8) -> Self {
        PdoEntry { index, sub, bits }
    }

    /// The value written to a mapping sub-index: `index << 16 | sub << 8 | bits`.
    pub const fn encode(self) -> u32 {
        ((self.index as u32) << 16) | ((self.sub as u32) << 8) | self.bits as u32
    }

    /// The entry of a mapping value.
    pub const fn decode(v: u32) -> Self {
        PdoEntry {
            index: (v >> 16) as u16,
            sub: (v >> 8) as u8,
            bits: v as u8,
        }
    }

    /// Length in bytes.
    pub const fn bytes(self) -> usize {
        (self.bits / 8) as usize
    }
}

/// Why a mapping or a PDO frame is not acceptable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PdoError {
    /// More than 8 entries.
    TooManyEntries {
        /// Entries asked for.
        count: usize,
    },
    /// An entry of 0 bits, more than 32, or not a whole number of bytes.
    BadEntryLength {
        /// The entry's object index.
        index: u16,
        /// Its length in bits.
        bits: u8,
    },
    /// The entries need more than 8 bytes.
    TooLong {
        /// Bytes needed.
        bytes: usize,
    },
    /// A received PDO shorter than its mapping.
    FrameTooShort {
        /// Bytes the mapping needs.
        needed: usize,
        /// Bytes in the frame.
        got: usize,
    },
}

impl fmt::Display for PdoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PdoError::TooManyEntries { count } => {
                write!(f, "{count} mapping entries (at most 8)")
            }
            PdoError::BadEntryLength { index, bits } => write!(
                f,
                "object 0x{index:04X} mapped with {bits} bits (8, 16, 24 or 32 supported)"
            ),
            PdoError::TooLong { bytes } => {
                write!(f, "the mapping needs {bytes} bytes (a PDO has at most 8)")
            }
            PdoError::FrameTooShort { needed, got } => {
                write!(f, "PDO of {got} bytes, its mapping needs {needed}")
            }
        }
    }
}

impl std::error::Error for PdoError {}

/// The mapping of one PDO: up to 8 entries, at most 8 bytes. The default maps nothing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct PdoMapping {
    entries: [PdoEntry; 8],
    count: u8,
}

impl PdoMapping {
    /// A mapping of `entries` in order.
    pub fn new(entries: &[PdoEntry]) -> Result<Self, PdoError> {
        if entries.len() > 8 {
            return Err(PdoError::TooManyEntries {
                count: entries.len(),
            });
        }
        let mut total = 0usize;
        let mut arr = [PdoEntry::new(0, 0, 0); 8];
        for (i, e) in entries.iter().enumerate() {
            if e.bits == 0 || e.bits > 32 || e.bits % 8 != 0 {
                return Err(PdoError::BadEntryLength {
                    index: e.index,
                    bits: e.bits,
                });
            }
            total += e.bytes();
            arr[i] = *e;
        }
        if total > 8 {
            return Err(PdoError::TooLong { bytes: total });
        }
        Ok(PdoMapping {
            entries: arr,
            count: entries.len() as u8,
        })
    }

    /// The entries.
    pub fn entries(&self) -> &[PdoEntry] {
        &self.entries[..usize::from(self.count)]
    }

    /// Bytes of a PDO with this mapping.
    pub fn byte_len(&self) -> usize {
        self.entries().iter().map(|e| e.bytes()).sum()
    }

    /// Packs `values` (one per entry, the low bytes of each are used) into a PDO on `cob_id`.
    pub fn pack(&self, cob_id: u16, values: &[u32]) -> CanFrame {
        let mut d = [0u8; 8];
        let mut at = 0;
        for (e, v) in self
            .entries()
            .iter()
            .zip(values.iter().chain(std::iter::repeat(&0)))
        {
            let n = e.bytes();
            d[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
            at += n;
        }
        CanFrame::std(cob_id, &d[..at])
    }

    /// Unpacks the entries of `data` into `out` (one value per entry, zero-extended). Extra
    /// bytes are ignored, as CiA 301 allows; fewer bytes are an error.
    pub fn unpack(&self, data: &[u8], out: &mut [u32]) -> Result<(), PdoError> {
        let needed = self.byte_len();
        if data.len() < needed {
            return Err(PdoError::FrameTooShort {
                needed,
                got: data.len(),
            });
        }
        let mut at = 0;
        for (e, o) in self.entries().iter().zip(out.iter_mut()) {
            let n = e.bytes();
            let mut b = [0u8; 4];
            b[..n].copy_from_slice(&data[at..at + n]);
            *o = u32::from_le_bytes(b);
            at += n;
        }
        Ok(())
    }
}

/// Receive (master → node) or transmit (node → master).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PdoDirection {
    /// An RPDO: the node receives it (communication 0x1400+n, mapping 0x1600+n).
    Receive,
    /// A TPDO: the node transmits it (communication 0x1800+n, mapping 0x1A00+n).
    Transmit,
}

/// One SDO write of a configuration sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SdoWrite {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// The value (little endian, its low `size` bytes are written).
    pub value: u32,
    /// Bytes: 1, 2 or 4.
    pub size: u8,
}

impl SdoWrite {
    /// A write of `size` bytes of `value` to `index:sub`.
    pub const fn new(index: u16, sub: u8, value: u32, size: u8) -> Self {
        SdoWrite {
            index,
            sub,
            value,
            size,
        }
    }

    /// The bytes to write.
    pub fn bytes(&self) -> ([u8; 4], usize) {
        (self.value.to_le_bytes(), usize::from(self.size.clamp(1, 4)))
    }
}

/// The configuration of one PDO of a node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PdoConfig {
    /// Receive or transmit.
    pub direction: PdoDirection,
    /// The PDO number, 1..=4 (more exist; these have default COB-IDs).
    pub number: u8,
    /// The COB-ID (11 bit).
    pub cob_id: u16,
    /// Transmission type: 255 (or 254) asynchronous/event-driven, 1..240 every n-th SYNC.
    pub transmission_type: u8,
    /// TPDO inhibit time in 100 µs (0: none).
    pub inhibit_time: u16,
    /// TPDO: event timer in ms (0: send on change only). RPDO: deadline monitoring in ms
    /// (0: none): the node reacts when no RPDO arrives for this long.
    pub event_timer_ms: u16,
    /// The mapping.
    pub mapping: PdoMapping,
}

/// A fixed-capacity list of SDO writes (a PDO's configuration sequence has at most 15).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SdoWriteList {
    items: [SdoWrite; 16],
    len: usize,
}

impl SdoWriteList {
    fn new() -> Self {
        SdoWriteList {
            items: [SdoWrite::new(0, 0, 0, 1); 16],
            len: 0,
        }
    }

    fn push(&mut self, w: SdoWrite) {
        if self.len < self.items.len() {
            self.items[self.len] = w;
            self.len += 1;
        }
    }

    /// The writes in order.
    pub fn as_slice(&self) -> &[SdoWrite] {
        &self.items[..self.len]
    }
}

/// Bit 31 of a PDO COB-ID: the PDO is not valid (disabled).
pub const COB_ID_INVALID: u32 = 0x8000_0000;

impl PdoConfig {
    /// The communication parameter object (0x1400+n-1 or 0x1800+n-1).
    pub fn comm_index(&self) -> u16 {
        let base = match self.direction {
            PdoDirection::Receive => 0x1400,
            PdoDirection::Transmit => 0x1800,
        };
        base + u16::from(self.number.saturating_sub(1))
    }

    /// The mapping parameter object (0x1600+n-1 or 0x1A00+n-1).
    pub fn map_index(&self) -> u16 {
        self.comm_index() + 0x200
    }

    /// The SDO writes that configure this PDO, in the order CiA 301 requires: disable it
    /// (COB-ID bit 31), transmission type (and for a TPDO inhibit time and event timer),
    /// mapping count 0, the entries, the count, then the COB-ID without bit 31.
    pub fn sdo_writes(&self) -> SdoWriteList {
        let mut l = SdoWriteList::new();
        let comm = self.comm_index();
        let map = self.map_index();
        let cob = u32::from(self.cob_id);
        l.push(SdoWrite::new(comm, 1, COB_ID_INVALID | cob, 4));
        l.push(SdoWrite::new(comm, 2, u32::from(self.transmission_type), 1));
        match self.direction {
            PdoDirection::Transmit => {
                l.push(SdoWrite::new(comm, 3, u32::from(self.inhibit_time), 2));
                l.push(SdoWrite::new(comm, 5, u32::from(self.event_timer_ms), 2));
            }
            // For an RPDO the event timer is the deadline monitoring (CiA 301 v4.2).
            PdoDirection::Receive if self.event_timer_ms > 0 => {
                l.push(SdoWrite::new(comm, 5, u32::from(self.event_timer_ms), 2));
            }
            PdoDirection::Receive => {}
        }
        l.push(SdoWrite::new(map, 0, 0, 1));
        for (i, e) in self.mapping.entries().iter().enumerate() {
            l.push(SdoWrite::new(map, i as u8 + 1, e.encode(), 4));
        }
        l.push(SdoWrite::new(map, 0, u32::from(self.mapping.count), 1));
        l.push(SdoWrite::new(comm, 1, cob, 4));
        l
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CONTROLWORD: PdoEntry = PdoEntry::new(0x6040, 0, 16);
    const TARGET_VELOCITY: PdoEntry = PdoEntry::new(0x60FF, 0, 32);

    #[test]
    fn entries_encode_like_the_object_dictionary() {
        assert_eq!(CONTROLWORD.encode(), 0x6040_0010);
        assert_eq!(TARGET_VELOCITY.encode(), 0x60FF_0020);
        assert_eq!(PdoEntry::decode(0x6064_0020), PdoEntry::new(0x6064, 0, 32));
    }

    #[test]
    fn pack_and_unpack_a_controlword_and_velocity() {
        let m = PdoMapping::new(&[CONTROLWORD, TARGET_VELOCITY]).unwrap();
        assert_eq!(m.byte_len(), 6);
        let f = m.pack(0x202, &[0x000F, (-1000i32) as u32]);
        assert_eq!(f.to_string(), "202#0F0018FCFFFF");
        let mut out = [0u32; 2];
        m.unpack(f.data(), &mut out).unwrap();
        assert_eq!((out[0], out[1] as i32), (0x000F, -1000));
        assert_eq!(
            m.unpack(&[0x0F, 0x00, 0x18], &mut out),
            Err(PdoError::FrameTooShort { needed: 6, got: 3 })
        );
        let m8 =
            PdoMapping::new(&[PdoEntry::new(0x6061, 0, 8), PdoEntry::new(0x606C, 0, 32)]).unwrap();
        assert_eq!(
            m8.pack(0x282, &[3, 0x1234_5678]).to_string(),
            "282#0378563412"
        );
    }

    #[test]
    fn bad_mappings_are_refused() {
        assert_eq!(
            PdoMapping::new(&[TARGET_VELOCITY, TARGET_VELOCITY, CONTROLWORD]),
            Err(PdoError::TooLong { bytes: 10 })
        );
        assert_eq!(
            PdoMapping::new(&[PdoEntry::new(0x6040, 0, 12)]),
            Err(PdoError::BadEntryLength {
                index: 0x6040,
                bits: 12
            })
        );
        assert_eq!(
            PdoMapping::new(&[PdoEntry::new(0x6040, 0, 8); 9]),
            Err(PdoError::TooManyEntries { count: 9 })
        );
    }

    #[test]
    fn configuration_sequences_follow_cia_301() {
        let rpdo = PdoConfig {
            direction: PdoDirection::Receive,
            number: 1,
            cob_id: 0x202,
            transmission_type: 255,
            inhibit_time: 0,
            event_timer_ms: 0,
            mapping: PdoMapping::new(&[CONTROLWORD, TARGET_VELOCITY]).unwrap(),
        };
        let w = rpdo.sdo_writes();
        assert_eq!(
            w.as_slice(),
            &[
                SdoWrite::new(0x1400, 1, 0x8000_0202, 4),
                SdoWrite::new(0x1400, 2, 255, 1),
                SdoWrite::new(0x1600, 0, 0, 1),
                SdoWrite::new(0x1600, 1, 0x6040_0010, 4),
                SdoWrite::new(0x1600, 2, 0x60FF_0020, 4),
                SdoWrite::new(0x1600, 0, 2, 1),
                SdoWrite::new(0x1400, 1, 0x202, 4),
            ]
        );
        let tpdo = PdoConfig {
            direction: PdoDirection::Transmit,
            number: 2,
            cob_id: 0x283,
            transmission_type: 255,
            inhibit_time: 10,
            event_timer_ms: 20,
            mapping: PdoMapping::new(&[PdoEntry::new(0x606C, 0, 32)]).unwrap(),
        };
        assert_eq!((tpdo.comm_index(), tpdo.map_index()), (0x1801, 0x1A01));
        let w = tpdo.sdo_writes();
        assert_eq!(
            w.as_slice(),
            &[
                SdoWrite::new(0x1801, 1, 0x8000_0283, 4),
                SdoWrite::new(0x1801, 2, 255, 1),
                SdoWrite::new(0x1801, 3, 10, 2),
                SdoWrite::new(0x1801, 5, 20, 2),
                SdoWrite::new(0x1A01, 0, 0, 1),
                SdoWrite::new(0x1A01, 1, 0x606C_0020, 4),
                SdoWrite::new(0x1A01, 0, 1, 1),
                SdoWrite::new(0x1801, 1, 0x283, 4),
            ]
        );
        assert_eq!(SdoWrite::new(0x1801, 3, 10, 2).bytes(), ([10, 0, 0, 0], 2));
    }
}
