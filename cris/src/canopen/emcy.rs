//! Emergency messages (EMCY, CiA 301 §7.2.7): error code, error register, manufacturer bytes.

use std::fmt;

use crate::can::frame::CanFrame;
use crate::canopen::cob::{COB_EMCY, NodeId};

/// One emergency message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Emcy {
    /// The error code (0x0000: error reset or no error).
    pub code: u16,
    /// The error register (object 0x1001): bit 0 generic, 1 current, 2 voltage, 3 temperature,
    /// 4 communication, 5 device profile, 7 manufacturer.
    pub register: u8,
    /// Five manufacturer-specific bytes.
    pub vendor: [u8; 5],
}

/// Why an EMCY frame does not decode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct EmcyDecodeError {
    /// The frame's length (EMCY frames have 8 bytes).
    pub len: usize,
}

impl fmt::Display for EmcyDecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "EMCY frame of {} bytes (8 expected)", self.len)
    }
}

impl std::error::Error for EmcyDecodeError {}

/// The meaning of an EMCY error code: the CiA 301 class, or a CiA 402 drive code where one is
/// defined (the most common ones).
pub fn code_name(code: u16) -> &'static str {
    match code {
        0x0000 => "error reset or no error",
        0x1000 => "generic error",
        0x2310 => "continuous over-current",
        0x2320 => "short circuit or earth leakage",
        0x3210 => "DC link over-voltage",
        0x3220 => "DC link under-voltage",
        0x4210 => "excess temperature of the device",
        0x4310 => "excess temperature of the drive",
        0x5441 => "enable input (safe torque off) is off",
        0x7121 => "motor blocked",
        0x7305 => "incremental sensor 1 fault",
        0x8110 => "CAN overrun (objects lost)",
        0x8120 => "CAN in error passive mode",
        0x8130 => "life guard or heartbeat error",
        0x8140 => "recovered from bus off",
        0x8210 => "PDO not processed due to length error",
        0x8611 => "following error",
        _ => match code >> 12 {
            0x1 => "generic error",
            0x2 => "current",
            0x3 => "voltage",
            0x4 => "temperature",
            0x5 => "device hardware",
            0x6 => "device software",
            0x7 => "additional modules",
            0x8 if code >> 8 == 0x81 => "communication",
            0x8 if code >> 8 == 0x82 => "protocol error",
            0x8 => "monitoring",
            0x9 => "external error",
            0xF if code >> 8 == 0xF0 => "additional functions",
            0xF if code >> 8 == 0xFF => "device specific",
            _ => "unknown error class",
        },
    }
}

impl Emcy {
    /// Decodes an EMCY frame.
    pub fn decode(frame: &CanFrame) -> Result<Emcy, EmcyDecodeError> {
        let d = frame.data();
        if d.len() != 8 {
            return Err(EmcyDecodeError { len: d.len() });
        }
        Ok(Emcy {
            code: u16::from_le_bytes([d[0], d[1]]),
            register: d[2],
            vendor: [d[3], d[4], d[5], d[6], d[7]],
        })
    }

    /// The EMCY frame of `node`.
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let c = self.code.to_le_bytes();
        let v = self.vendor;
        CanFrame::std(
            COB_EMCY + u16::from(node.get()),
            &[c[0], c[1], self.register, v[0], v[1], v[2], v[3], v[4]],
        )
    }

    /// Whether this message reports an error (not a reset).
    pub fn is_error(&self) -> bool {
        self.code != 0
    }

    /// The meaning of the code.
    pub fn name(&self) -> &'static str {
        code_name(self.code)
    }
}

impl fmt::Display for Emcy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "EMCY 0x{:04X} ({}), error register 0x{:02X}",
            self.code,
            self.name(),
            self.register
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_names_and_round_trips() {
        let f = CanFrame::standard(0x082, &[0x10, 0x23, 0x03, 1, 2, 3, 4, 5]).unwrap();
        let e = Emcy::decode(&f).unwrap();
        assert_eq!(
            (e.code, e.register, e.vendor),
            (0x2310, 0x03, [1, 2, 3, 4, 5])
        );
        assert_eq!(
            e.to_string(),
            "EMCY 0x2310 (continuous over-current), error register 0x03"
        );
        assert_eq!(e.encode(NodeId::new(2).unwrap()), f);
        assert!(e.is_error());
        assert_eq!(code_name(0x0000), "error reset or no error");
        assert_eq!(code_name(0x4999), "temperature");
        assert_eq!(code_name(0x8130), "life guard or heartbeat error");
        assert_eq!(code_name(0x81AA), "communication");
        assert_eq!(code_name(0xFF01), "device specific");
        assert_eq!(
            Emcy::decode(&CanFrame::standard(0x082, &[0, 0]).unwrap()),
            Err(EmcyDecodeError { len: 2 })
        );
    }
}
