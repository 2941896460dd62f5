//! The classic CAN frame and its identifier: plain `Copy` values, no heap.

use std::fmt;

/// The largest standard (11-bit) identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;
/// The largest extended (29-bit) identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// A CAN identifier: standard (11 bit) or extended (29 bit).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CanId {
    /// An 11-bit identifier (0..=0x7FF).
    Standard(u16),
    /// A 29-bit identifier (0..=0x1FFF_FFFF).
    Extended(u32),
}

impl CanId {
    /// A standard identifier, if `id` fits in 11 bits.
    pub const fn standard(id: u16) -> Option<CanId> {
        if id <= MAX_STANDARD_ID {
            Some(CanId::Standard(id))
        } else {
            None
        }
    }

    /// An extended identifier, if `id` fits in 29 bits.
    pub const fn extended(id: u32) -> Option<CanId> {
        if id <= MAX_EXTENDED_ID {
            Some(CanId::Extended(id))
        } else {
            None
        }
    }

    /// The numeric identifier.
    pub const fn raw(self) -> u32 {
        match self {
            CanId::Standard(id) => id as u32,
            CanId::Extended(id) => id,
        }
    }

    /// Whether this is a 29-bit identifier.
    pub const fn is_extended(self) -> bool {
        matches!(self, CanId::Extended(_))
    }
}

impl fmt::Display for CanId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanId::Standard(id) => write!(f, "{id:03X}"),
            CanId::Extended(id) => write!(f, "{id:08X}"),
        }
    }
}

/// Why a [`CanFrame`] cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CanFrameError {
    /// More than 8 data bytes (classic CAN).
    TooLong {
        /// The length asked for.
        len: usize,
    },
    /// The identifier does not fit its format.
    IdOutOfRange {
        /// The identifier.
        id: u32,
        /// Whether it was meant as an extended identifier.
        extended: bool,
    },
}

impl fmt::Display for CanFrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanFrameError::TooLong { len } => {
                write!(f, "{len} data bytes, a classic CAN frame has at most 8")
            }
            CanFrameError::IdOutOfRange {
                id,
                extended: false,
            } => {
                write!(f, "identifier 0x{id:X} does not fit 11 bits")
            }
            CanFrameError::IdOutOfRange { id, extended: true } => {
                write!(f, "identifier 0x{id:X} does not fit 29 bits")
            }
        }
    }
}

impl std::error::Error for CanFrameError {}

/// A classic CAN frame: identifier, data or remote request, 0 to 8 bytes. `Copy`, 20 bytes, no
/// heap. Displays like candump: `123#DEADBEEF`, `12345678#01`, `123#R2`.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    rtr: bool,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A data frame with `data` (at most 8 bytes).
    pub fn new(id: CanId, data: &[u8]) -> Result<CanFrame, CanFrameError> {
        check_id(id)?;
        if data.len() > 8 {
            return Err(CanFrameError::TooLong { len: data.len() });
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Ok(CanFrame {
            id,
            rtr: false,
            len: data.len() as u8,
            data: d,
        })
    }

    /// A data frame with a standard identifier; `None` if `id` or `data` is out of range.
    pub fn standard(id: u16, data: &[u8]) -> Option<CanFrame> {
        CanFrame::new(CanId::standard(id)?, data).ok()
    }

    /// A remote transmission request for `dlc` bytes (at most 8).
    pub fn remote(id: CanId, dlc: u8) -> Result<CanFrame, CanFrameError> {
        check_id(id)?;
        if dlc > 8 {
            return Err(CanFrameError::TooLong {
                len: usize::from(dlc),
            });
        }
        Ok(CanFrame {
            id,
            rtr: true,
            len: dlc,
            data: [0; 8],
        })
    }

    /// A standard data frame built by this crate from constants: the identifier is masked to
    /// 11 bits and at most 8 bytes are taken (callers stay within both; checked in debug).
    pub(crate) fn std(cob: u16, data: &[u8]) -> CanFrame {
        debug_assert!(cob <= MAX_STANDARD_ID && data.len() <= 8);
        let len = data.len().min(8);
        let mut d = [0u8; 8];
        d[..len].copy_from_slice(&data[..len]);
        CanFrame {
            id: CanId::Standard(cob & MAX_STANDARD_ID),
            rtr: false,
            len: len as u8,
            data: d,
        }
    }

    /// The identifier.
    pub const fn id(&self) -> CanId {
        self.id
    }

    /// The numeric identifier (11 or 29 bits).
    pub const fn raw_id(&self) -> u32 {
        self.id.raw()
    }

    /// Whether this is a remote transmission request.
    pub const fn is_remote(&self) -> bool {
        self.rtr
    }

    /// The data length code (0 to 8); for a remote frame the length requested.
    pub const fn dlc(&self) -> u8 {
        self.len
    }

    /// The data bytes (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        if self.rtr {
            &[]
        } else {
            &self.data[..usize::from(self.len)]
        }
    }
}

fn check_id(id: CanId) -> Result<(), CanFrameError> {
    match id {
        CanId::Standard(v) if v > MAX_STANDARD_ID => Err(CanFrameError::IdOutOfRange {
            id: u32::from(v),
            extended: false,
        }),
        CanId::Extended(v) if v > MAX_EXTENDED_ID => Err(CanFrameError::IdOutOfRange {
            id: v,
            extended: true,
        }),
        _ => Ok(()),
    }
}

impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}#", self.id)?;
        if self.rtr {
            return write!(f, "R{}", self.len);
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CanFrame({self})")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_check_their_ranges_and_display_like_candump() {
        let f = CanFrame::new(CanId::Standard(0x123), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        assert_eq!(f.to_string(), "123#DEADBEEF");
        assert_eq!(f.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
        assert_eq!((f.dlc(), f.raw_id(), f.is_remote()), (4, 0x123, false));
        let e = CanFrame::new(CanId::Extended(0x1234_5678), &[1]).unwrap();
        assert_eq!(e.to_string(), "12345678#01");
        assert!(e.id().is_extended());
        let r = CanFrame::remote(CanId::Standard(0x7FF), 2).unwrap();
        assert_eq!(r.to_string(), "7FF#R2");
        assert!(r.data().is_empty());
        assert_eq!(
            CanFrame::new(CanId::Standard(0x800), &[]),
            Err(CanFrameError::IdOutOfRange {
                id: 0x800,
                extended: false
            })
        );
        assert_eq!(
            CanFrame::new(CanId::Extended(0x2000_0000), &[])
                .unwrap_err()
                .to_string(),
            "identifier 0x20000000 does not fit 29 bits"
        );
        assert_eq!(
            CanFrame::new(CanId::Standard(1), &[0; 9]),
            Err(CanFrameError::TooLong { len: 9 })
        );
        assert!(CanFrame::remote(CanId::Standard(1), 9).is_err());
        assert_eq!(
            CanFrame::standard(0x700, &[5]).unwrap().to_string(),
            "700#05"
        );
        assert!(CanFrame::standard(0x800, &[]).is_none());
        assert_eq!(std::mem::size_of::<CanFrame>(), 20);
    }
}
