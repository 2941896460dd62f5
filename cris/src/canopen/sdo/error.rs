//! Why an SDO transfer fails: the abort codes of CiA 301 (Table 22) with their meanings, and
//! the client's errors. A code table and `Copy` errors; nothing here depends on a driver.

use std::fmt;

/// The largest object the client transfers (segmented), in bytes.
pub const SDO_BUFFER: usize = 64;

/// An SDO abort code (CiA 301 Table 22), displayed with its meaning.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SdoAbortCode(pub u32);

impl SdoAbortCode {
    /// Toggle bit not alternated.
    pub const TOGGLE_NOT_ALTERNATED: SdoAbortCode = SdoAbortCode(0x0503_0000);
    /// SDO protocol timed out.
    pub const TIMEOUT: SdoAbortCode = SdoAbortCode(0x0504_0000);
    /// Client/server command specifier not valid or unknown.
    pub const INVALID_COMMAND: SdoAbortCode = SdoAbortCode(0x0504_0001);
    /// Out of memory.
    pub const OUT_OF_MEMORY: SdoAbortCode = SdoAbortCode(0x0504_0005);
    /// Unsupported access to an object.
    pub const UNSUPPORTED_ACCESS: SdoAbortCode = SdoAbortCode(0x0601_0000);
    /// Attempt to read a write-only object.
    pub const WRITE_ONLY: SdoAbortCode = SdoAbortCode(0x0601_0001);
    /// Attempt to write a read-only object.
    pub const READ_ONLY: SdoAbortCode = SdoAbortCode(0x0601_0002);
    /// Object does not exist in the object dictionary.
    pub const NO_OBJECT: SdoAbortCode = SdoAbortCode(0x0602_0000);
    /// Object cannot be mapped to the PDO.
    pub const NOT_MAPPABLE: SdoAbortCode = SdoAbortCode(0x0604_0041);
    /// The number and length of the objects to be mapped would exceed the PDO length.
    pub const PDO_TOO_LONG: SdoAbortCode = SdoAbortCode(0x0604_0042);
    /// General parameter incompatibility reason.
    pub const PARAMETER_INCOMPATIBLE: SdoAbortCode = SdoAbortCode(0x0604_0043);
    /// Data type does not match, length of service parameter does not match.
    pub const LENGTH_MISMATCH: SdoAbortCode = SdoAbortCode(0x0607_0010);
    /// Sub-index does not exist.
    pub const NO_SUBINDEX: SdoAbortCode = SdoAbortCode(0x0609_0011);
    /// Invalid value for parameter (download only).
    pub const INVALID_VALUE: SdoAbortCode = SdoAbortCode(0x0609_0030);
    /// General error.
    pub const GENERAL: SdoAbortCode = SdoAbortCode(0x0800_0000);
    /// Data cannot be transferred or stored because of the present device state.
    pub const DEVICE_STATE: SdoAbortCode = SdoAbortCode(0x0800_0022);

    /// The meaning of the code, if CiA 301 defines it.
    pub fn name(self) -> Option<&'static str> {
        Some(match self.0 {
            0x0503_0000 => "toggle bit not alternated",
            0x0504_0000 => "SDO protocol timed out",
            0x0504_0001 => "client/server command specifier not valid or unknown",
            0x0504_0002 => "invalid block size",
            0x0504_0003 => "invalid sequence number",
            0x0504_0004 => "CRC error",
            0x0504_0005 => "out of memory",
            0x0601_0000 => "unsupported access to an object",
            0x0601_0001 => "attempt to read a write-only object",
            0x0601_0002 => "attempt to write a read-only object",
            0x0602_0000 => "object does not exist in the object dictionary",
            0x0604_0041 => "object cannot be mapped to the PDO",
            0x0604_0042 => {
                "the number and length of the objects to be mapped would exceed the PDO length"
            }
            0x0604_0043 => "general parameter incompatibility",
            0x0604_0047 => "general internal incompatibility in the device",
            0x0606_0000 => "access failed due to a hardware error",
            0x0607_0010 => "data type does not match, length of service parameter does not match",
            0x0607_0012 => "data type does not match, length of service parameter too high",
            0x0607_0013 => "data type does not match, length of service parameter too low",
            0x0609_0011 => "sub-index does not exist",
            0x0609_0030 => "invalid value for parameter",
            0x0609_0031 => "value of parameter written too high",
            0x0609_0032 => "value of parameter written too low",
            0x0609_0036 => "maximum value is less than minimum value",
            0x060A_0023 => "resource not available: SDO connection",
            0x0800_0000 => "general error",
            0x0800_0020 => "data cannot be transferred or stored to the application",
            0x0800_0021 => "data cannot be transferred or stored because of local control",
            0x0800_0022 => {
                "data cannot be transferred or stored because of the present device state"
            }
            0x0800_0023 => {
                "object dictionary dynamic generation failed or no object dictionary is present"
            }
            0x0800_0024 => "no data available",
            _ => return None,
        })
    }
}

impl fmt::Display for SdoAbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.name() {
            Some(n) => write!(f, "0x{:08X} ({n})", self.0),
            None => write!(f, "0x{:08X} (unknown abort code)", self.0),
        }
    }
}

/// Why an SDO transfer failed. `Copy`, for the hot path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SdoError {
    /// The server aborted the transfer.
    Abort {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The server's reason.
        code: SdoAbortCode,
    },
    /// No response within the timeout (the client sent an abort 0x05040000).
    Timeout {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// A response that does not fit the transfer (wrong command, object or length); the client
    /// aborted.
    Protocol {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The command byte received.
        command: u8,
    },
    /// A segment with the wrong toggle bit; the client aborted.
    ToggleMismatch {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// The object is larger than the client's buffer ([`SDO_BUFFER`]); the client aborted.
    TooLong {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The size announced or reached.
        size: u32,
    },
    /// A transfer is already running on this client.
    Busy,
    /// A download of no bytes, or of more than [`SDO_BUFFER`].
    BadLength {
        /// The length asked for.
        len: usize,
    },
}

impl SdoError {
    /// The object the transfer was about, if any.
    pub fn object(self) -> Option<(u16, u8)> {
        match self {
            SdoError::Abort { index, sub, .. }
            | SdoError::Timeout { index, sub }
            | SdoError::Protocol { index, sub, .. }
            | SdoError::ToggleMismatch { index, sub }
            | SdoError::TooLong { index, sub, .. } => Some((index, sub)),
            SdoError::Busy | SdoError::BadLength { .. } => None,
        }
    }
}

impl fmt::Display for SdoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SdoError::Abort { index, sub, code } => {
                write!(f, "SDO 0x{index:04X}:{sub:02X} aborted by the node: {code}")
            }
            SdoError::Timeout { index, sub } => {
                write!(f, "SDO 0x{index:04X}:{sub:02X}: no response (timed out)")
            }
            SdoError::Protocol {
                index,
                sub,
                command,
            } => write!(
                f,
                "SDO 0x{index:04X}:{sub:02X}: unexpected response (command byte 0x{command:02X})"
            ),
            SdoError::ToggleMismatch { index, sub } => {
                write!(f, "SDO 0x{index:04X}:{sub:02X}: toggle bit not alternated")
            }
            SdoError::TooLong { index, sub, size } => write!(
                f,
                "SDO 0x{index:04X}:{sub:02X}: {size} bytes exceed the client buffer of {SDO_BUFFER}"
            ),
            SdoError::Busy => f.write_str("an SDO transfer is already running"),
            SdoError::BadLength { len } => write!(
                f,
                "an SDO download of {len} bytes (1 to {SDO_BUFFER} are supported)"
            ),
        }
    }
}

impl std::error::Error for SdoError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn abort_codes_are_named() {
        assert_eq!(
            SdoAbortCode::NO_OBJECT.to_string(),
            "0x06020000 (object does not exist in the object dictionary)"
        );
        assert_eq!(
            SdoAbortCode(0x1234_5678).to_string(),
            "0x12345678 (unknown abort code)"
        );
        assert_eq!(
            SdoAbortCode::READ_ONLY.name(),
            Some("attempt to write a read-only object")
        );
        assert_eq!(
            SdoAbortCode::TOGGLE_NOT_ALTERNATED.name(),
            Some("toggle bit not alternated")
        );
        let e = SdoError::Abort {
            index: 0x1A00,
            sub: 1,
            code: SdoAbortCode::NOT_MAPPABLE,
        };
        assert_eq!(
            e.to_string(),
            "SDO 0x1A00:01 aborted by the node: 0x06040041 (object cannot be mapped to the PDO)"
        );
    }
}
