//! Errors and fault classification.
//!
//! Hot paths (a driver's `update`, `set_twist`, frame decoding) return small `Copy` enums that
//! never allocate: [`BaseIoError`], [`BaseCommandError`], [`LinkIoError`], [`FrameDecodeError`].
//! Cold paths (opening a device, reconnecting, describing a fault for a log) return
//! [`DeviceError`], which names the device (its link string) and, where a frame is involved, the
//! frame's bytes in hex.
//!
//! Every hot-path error maps to one [`Fault`] class, which a component uses to decide its
//! lifecycle transition: any fault moves the owning component to Error, and `on_recover` calls
//! the driver's `reconnect`.
//!
//! The protocol code tables the messages name (NMT states, SDO aborts, EMCY meanings, CiA 402
//! statuswords) come from modules that import nothing of the drivers, so that every driver can
//! import this module without a cycle.

use std::fmt;

use crate::canopen::emcy::code_name;
use crate::canopen::nmt::NmtState;
use crate::canopen::sdo::error::SdoError;
use crate::cia402::state::{Statusword, object_name};
use crate::link::SpecParseError;
use crate::odrive::codec::{AxisErrors, Firmware, axis_state_name};
use crate::world::WorldParseError;

/// The class of a driver fault, as seen by the component lifecycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Fault {
    /// The link to the robot is gone or silent: unplugged cable, closed device, no bytes within
    /// the stale timeout. Recovery reopens the link and re-arms the robot.
    LinkLost,
    /// A safety condition stopped the base: a wheel dropped, a cliff sensor fired, or the robot
    /// left its commanded mode by itself. The driver has commanded zero wheel speed. Recovery
    /// re-arms the robot once the condition is gone.
    SafetyStop,
    /// The robot answers but not in the expected protocol: bytes arrive and none form a valid
    /// frame (wrong baud rate, wrong device), or it never confirmed the commanded mode.
    Protocol,
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Fault::LinkLost => "link lost",
            Fault::SafetyStop => "safety stop",
            Fault::Protocol => "protocol fault",
        })
    }
}

/// A failed read or write on a byte link.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LinkIoError {
    /// The other end hung up (cable unplugged, pty master closed, device removed).
    Closed,
    /// The operating system reported an error (an `errno` value).
    Os(i32),
}

impl fmt::Display for LinkIoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkIoError::Closed => f.write_str("the link was closed (hang-up)"),
            LinkIoError::Os(errno) => write!(
                f,
                "I/O error: {} (errno {errno})",
                nix::errno::Errno::from_raw(*errno).desc()
            ),
        }
    }
}

/// Why a driver's `update` step failed. Each value belongs to one [`Fault`] class; once raised
/// the error is latched and returned by every `update` until `reconnect` succeeds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BaseIoError {
    /// Reading or writing the link failed.
    Link(LinkIoError),
    /// No byte at all arrived within the stale-stream timeout.
    NoData,
    /// Bytes arrived but no valid frame within the stale-stream timeout.
    NoValidFrame,
    /// A wheel-drop sensor fired.
    WheelDrop,
    /// A cliff sensor fired.
    Cliff,
    /// The robot reported an operating mode other than the commanded one (an OI mode number).
    ModeLost {
        /// The mode the robot reported (0 Off, 1 Passive, 2 Safe, 3 Full).
        reported: u8,
    },
    /// The robot never confirmed the commanded mode after (re)arming.
    ArmTimeout,
    /// CANopen: a node's heartbeat stopped (none within the consumer timeout).
    HeartbeatLost {
        /// The node id.
        node: u8,
    },
    /// CANopen: a node sends heartbeats but no process data (TPDO) within the PDO timeout.
    PdoTimeout {
        /// The node id.
        node: u8,
    },
    /// CANopen: an SDO transfer of the bring-up failed (a timeout is a lost link; an abort or
    /// a protocol error is a protocol fault).
    Sdo {
        /// The node id.
        node: u8,
        /// What failed.
        error: SdoError,
    },
    /// CANopen: the node's device type (0x1000) is not the CiA 402 drive profile.
    WrongDevice {
        /// The node id.
        node: u8,
        /// Object 0x1000 as read.
        device_type: u32,
    },
    /// CiA 402: the drive did not reach Operation enabled within the enable timeout.
    EnableTimeout {
        /// The node id.
        node: u8,
        /// The last statusword (0 if none arrived).
        statusword: u16,
    },
    /// CiA 402: the drive reports a fault (an EMCY error code, or the statusword's Fault state;
    /// `code` is the EMCY error code, 0 if none was sent).
    DriveFault {
        /// The node id.
        node: u8,
        /// The EMCY error code.
        code: u16,
    },
    /// CiA 402: the drive left Operation enabled by itself (quick stop input, disabled locally).
    DriveStateLost {
        /// The node id.
        node: u8,
        /// The statusword.
        statusword: u16,
    },
    /// CANopen: a PDO whose mapping is fixed (read back from the drive) does not carry an
    /// object the base needs.
    PdoMappingLacks {
        /// The node id.
        node: u8,
        /// The mapping object (0x1600, 0x1A00...); for a missing TPDO object, 0x1A00.
        pdo: u16,
        /// The object that is missing.
        object: u16,
    },
    /// CANopen: a mapping read back from the drive cannot be used: an entry that is not whole
    /// bytes of at most 32 bits, more than 8 bytes, or (RPDO) an object the base cannot fill.
    PdoMappingUnusable {
        /// The node id.
        node: u8,
        /// The mapping object.
        pdo: u16,
        /// The entry (`index << 16 | sub << 8 | bits`).
        entry: u32,
    },
    /// CANopen: a TPDO has no event timer (0x18xx:05) and SYNC is off: it would not be sent
    /// periodically.
    PdoNoEventTimer {
        /// The node id.
        node: u8,
        /// The communication parameter object (0x1800...).
        pdo: u16,
    },
    /// ODrive: the heartbeat reports an axis error (or, with firmware 0.5, an error flag of the
    /// motor, encoder or controller).
    AxisError {
        /// The node id of the axis.
        node: u8,
        /// Axis_Error.
        error: u32,
        /// 0.5's error flags (bit 0 motor, 1 encoder, 2 controller).
        flags: u8,
        /// The firmware, whose table names the error bits.
        fw: Firmware,
    },
    /// ODrive: the axis left closed-loop control by itself.
    AxisStateLost {
        /// The node id of the axis.
        node: u8,
        /// The axis state it reports.
        state: u8,
    },
    /// ODrive: the axis did not report closed-loop control within the enable timeout.
    ClosedLoopTimeout {
        /// The node id of the axis.
        node: u8,
        /// The axis state it reports (0 if no heartbeat came).
        state: u8,
    },
    /// ODrive: an enabled axis sends no encoder estimates.
    EncoderTimeout {
        /// The node id of the axis.
        node: u8,
    },
    /// ODrive: a CANopen NMT frame (CAN id 0x000) is on the bus and an axis has node id 0, so
    /// it takes that frame as its own command 0.
    OdriveNodeZeroOnCanOpen {
        /// The node id (0).
        node: u8,
    },
    /// CANopen: the node left NMT Operational by itself (it reports another state, or booted).
    NmtStateLost {
        /// The node id.
        node: u8,
        /// The NMT state byte of its heartbeat (0 boot-up, 4 Stopped, 0x7F Pre-operational).
        state: u8,
    },
}

impl BaseIoError {
    /// The fault class of this error.
    pub fn fault(self) -> Fault {
        match self {
            BaseIoError::Link(_) | BaseIoError::NoData => Fault::LinkLost,
            BaseIoError::WheelDrop | BaseIoError::Cliff | BaseIoError::ModeLost { .. } => {
                Fault::SafetyStop
            }
            BaseIoError::NoValidFrame | BaseIoError::ArmTimeout => Fault::Protocol,
            BaseIoError::HeartbeatLost { .. }
            | BaseIoError::PdoTimeout { .. }
            | BaseIoError::EncoderTimeout { .. } => Fault::LinkLost,
            BaseIoError::AxisError { .. } | BaseIoError::AxisStateLost { .. } => Fault::SafetyStop,
            BaseIoError::ClosedLoopTimeout { .. } | BaseIoError::OdriveNodeZeroOnCanOpen { .. } => {
                Fault::Protocol
            }
            BaseIoError::Sdo {
                error: SdoError::Timeout { .. },
                ..
            } => Fault::LinkLost,
            BaseIoError::Sdo { .. }
            | BaseIoError::WrongDevice { .. }
            | BaseIoError::EnableTimeout { .. }
            | BaseIoError::PdoMappingLacks { .. }
            | BaseIoError::PdoMappingUnusable { .. }
            | BaseIoError::PdoNoEventTimer { .. } => Fault::Protocol,
            BaseIoError::DriveFault { .. }
            | BaseIoError::DriveStateLost { .. }
            | BaseIoError::NmtStateLost { .. } => Fault::SafetyStop,
        }
    }
}

impl From<LinkIoError> for BaseIoError {
    fn from(e: LinkIoError) -> Self {
        BaseIoError::Link(e)
    }
}

impl fmt::Display for BaseIoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BaseIoError::Link(e) => write!(f, "{}: {e}", Fault::LinkLost),
            BaseIoError::NoData => write!(
                f,
                "{}: no byte arrived within the stale-stream timeout",
                Fault::LinkLost
            ),
            BaseIoError::NoValidFrame => write!(
                f,
                "{}: bytes arrive but no valid frame within the stale-stream timeout",
                Fault::Protocol
            ),
            BaseIoError::WheelDrop => write!(f, "{}: wheel drop", Fault::SafetyStop),
            BaseIoError::Cliff => write!(f, "{}: cliff sensor", Fault::SafetyStop),
            BaseIoError::ModeLost { reported } => write!(
                f,
                "{}: the robot left the commanded mode (reports mode {reported})",
                Fault::SafetyStop
            ),
            BaseIoError::ArmTimeout => write!(
                f,
                "{}: the robot did not confirm the commanded mode",
                Fault::Protocol
            ),
            BaseIoError::HeartbeatLost { node } => write!(
                f,
                "{}: node {node}: heartbeat lost (none within the consumer timeout)",
                Fault::LinkLost
            ),
            BaseIoError::PdoTimeout { node } => write!(
                f,
                "{}: node {node}: no process data (TPDO) within the PDO timeout",
                Fault::LinkLost
            ),
            BaseIoError::Sdo { node, error } => {
                write!(f, "{}: node {node}: {error}", self.fault())
            }
            BaseIoError::WrongDevice { node, device_type } => write!(
                f,
                "{}: node {node} is not a CiA 402 drive (device type 0x{device_type:08X}, profile {})",
                Fault::Protocol,
                device_type & 0xFFFF
            ),
            BaseIoError::EnableTimeout { node, statusword } => write!(
                f,
                "{}: node {node} did not reach Operation enabled (statusword {})",
                Fault::Protocol,
                Statusword(*statusword)
            ),
            BaseIoError::DriveFault { node, code: 0 } => write!(
                f,
                "{}: node {node}: drive fault (statusword Fault, no EMCY code)",
                Fault::SafetyStop
            ),
            BaseIoError::DriveFault { node, code } => write!(
                f,
                "{}: node {node}: drive fault, EMCY 0x{code:04X} ({})",
                Fault::SafetyStop,
                code_name(*code)
            ),
            BaseIoError::DriveStateLost { node, statusword } => write!(
                f,
                "{}: node {node} left Operation enabled (statusword {})",
                Fault::SafetyStop,
                Statusword(*statusword)
            ),
            BaseIoError::PdoMappingLacks { node, pdo, object } => write!(
                f,
                "{}: node {node}: the fixed mapping 0x{pdo:04X} does not carry 0x{object:04X} ({})",
                Fault::Protocol,
                object_name(*object)
            ),
            BaseIoError::PdoMappingUnusable { node, pdo, entry } => write!(
                f,
                "{}: node {node}: the fixed mapping 0x{pdo:04X} has the entry 0x{entry:08X} \
                 (0x{:04X}:{:02X}, {} bits), which the base cannot use",
                Fault::Protocol,
                entry >> 16,
                (entry >> 8) & 0xFF,
                entry & 0xFF
            ),
            BaseIoError::PdoNoEventTimer { node, pdo } => write!(
                f,
                "{}: node {node}: 0x{pdo:04X} has no event timer (sub-index 5) and SYNC is off: \
                 the TPDO would not be sent periodically (enable SYNC, e.g. `#sync=10`)",
                Fault::Protocol
            ),
            BaseIoError::AxisError {
                node,
                error,
                flags,
                fw,
            } => fmt_axis_error(f, *node, *error, *flags, *fw),
            BaseIoError::AxisStateLost { node, state } => write!(
                f,
                "{}: axis {node} left closed-loop control (reports {})",
                Fault::SafetyStop,
                axis_state_name(*state)
            ),
            BaseIoError::ClosedLoopTimeout { node, state } => write!(
                f,
                "{}: axis {node} did not enter closed-loop control (reports {}; is it calibrated?)",
                Fault::Protocol,
                axis_state_name(*state)
            ),
            BaseIoError::EncoderTimeout { node } => write!(
                f,
                "{}: axis {node}: no encoder estimate within the timeout",
                Fault::LinkLost
            ),
            BaseIoError::OdriveNodeZeroOnCanOpen { node } => write!(
                f,
                "{}: axis {node}: a CANopen NMT command (CAN id 0x000) is on the bus, which node 0 \
                 takes as its command 0: give the axis another node id",
                Fault::Protocol
            ),
            BaseIoError::NmtStateLost { node, state } => match NmtState::from_code(*state) {
                Some(NmtState::BootUp) => write!(
                    f,
                    "{}: node {node} rebooted (boot-up message)",
                    Fault::SafetyStop
                ),
                Some(s) => write!(
                    f,
                    "{}: node {node} left NMT Operational (reports {s})",
                    Fault::SafetyStop
                ),
                None => write!(
                    f,
                    "{}: node {node} left NMT Operational (reports state 0x{state:02X})",
                    Fault::SafetyStop
                ),
            },
        }
    }
}

/// [`BaseIoError::AxisError`]'s message.
fn fmt_axis_error(
    f: &mut fmt::Formatter<'_>,
    node: u8,
    error: u32,
    flags: u8,
    fw: Firmware,
) -> fmt::Result {
    write!(
        f,
        "{}: axis {node}: ODrive error {} (axis error 0x{error:X}, firmware {fw})",
        Fault::SafetyStop,
        AxisErrors { bits: error, fw }
    )?;
    for (bit, what) in [(1, "motor"), (2, "encoder"), (4, "controller")] {
        if flags & bit != 0 {
            write!(f, ", {what} error flag")?;
        }
    }
    Ok(())
}

impl std::error::Error for BaseIoError {}

/// Why a velocity command was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BaseCommandError {
    /// A component of the twist is NaN or infinite.
    NonFinite,
    /// The driver is faulted; call `reconnect` first. The base is held at zero.
    Faulted(Fault),
}

impl fmt::Display for BaseCommandError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BaseCommandError::NonFinite => f.write_str("the twist is not finite"),
            BaseCommandError::Faulted(fault) => {
                write!(f, "the driver is faulted ({fault}); reconnect first")
            }
        }
    }
}

impl std::error::Error for BaseCommandError {}

/// Why a byte sequence is not a valid frame (pure decoding, no allocation).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FrameDecodeError {
    /// Fewer bytes than the smallest frame, or fewer than the header announces.
    TooShort {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// The first byte is not the frame header.
    NotSync {
        /// The byte found.
        found: u8,
    },
    /// More bytes than the header announces.
    TrailingBytes {
        /// Bytes announced (header + length + payload + checksum).
        expected: usize,
        /// Bytes present.
        got: usize,
    },
    /// The bytes do not sum to zero modulo 256.
    BadChecksum {
        /// The sum of all bytes modulo 256 (zero for a valid frame).
        sum: u8,
    },
    /// A packet id that the protocol does not define.
    UnknownPacket {
        /// The id.
        id: u8,
        /// Its offset in the frame.
        offset: usize,
    },
    /// A packet's data runs past the payload announced by the header.
    PacketOverrun {
        /// The id.
        id: u8,
        /// Its offset in the frame.
        offset: usize,
    },
    /// The frame's packets differ from the requested stream layout.
    LayoutMismatch {
        /// Offset of the first differing byte.
        offset: usize,
        /// The packet id expected there.
        expected: u8,
        /// The byte found.
        found: u8,
    },
}

impl fmt::Display for FrameDecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FrameDecodeError::TooShort { needed, got } => {
                write!(f, "frame too short: {got} bytes, {needed} needed")
            }
            FrameDecodeError::NotSync { found } => {
                write!(f, "frame does not start with 0x13 but 0x{found:02X}")
            }
            FrameDecodeError::TrailingBytes { expected, got } => {
                write!(
                    f,
                    "frame has {got} bytes but its header announces {expected}"
                )
            }
            FrameDecodeError::BadChecksum { sum } => {
                write!(f, "bad checksum: bytes sum to 0x{sum:02X}, not 0x00")
            }
            FrameDecodeError::UnknownPacket { id, offset } => {
                write!(f, "unknown packet id {id} at offset {offset}")
            }
            FrameDecodeError::PacketOverrun { id, offset } => write!(
                f,
                "packet {id} at offset {offset} runs past the announced length"
            ),
            FrameDecodeError::LayoutMismatch {
                offset,
                expected,
                found,
            } => write!(
                f,
                "packet id {found} at offset {offset} where the stream layout has {expected}"
            ),
        }
    }
}

impl std::error::Error for FrameDecodeError {}

/// How the stream parser classified a dropped candidate frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RejectKind {
    /// Complete and well formed, but the checksum is wrong.
    BadChecksum,
    /// Cut short: a valid frame starts inside it, or the stream went quiet before its end.
    Truncated,
    /// Its packet structure is wrong (unknown packet, length mismatch, layout mismatch).
    Malformed,
}

impl fmt::Display for RejectKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            RejectKind::BadChecksum => "bad checksum",
            RejectKind::Truncated => "truncated frame",
            RejectKind::Malformed => "malformed frame",
        })
    }
}

/// The number of leading bytes a [`RejectedFrame`] keeps.
pub const REJECTED_KEEP: usize = 48;

/// A copy of the last frame the parser dropped, kept without allocation for later reporting.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RejectedFrame {
    /// Why it was dropped.
    pub kind: RejectKind,
    bytes: [u8; REJECTED_KEEP],
    kept: u8,
    len: u16,
}

impl RejectedFrame {
    /// Records `frame` (only its first [`REJECTED_KEEP`] bytes are kept).
    pub fn new(kind: RejectKind, frame: &[u8]) -> Self {
        let kept = frame.len().min(REJECTED_KEEP);
        let mut bytes = [0u8; REJECTED_KEEP];
        bytes[..kept].copy_from_slice(&frame[..kept]);
        RejectedFrame {
            kind,
            bytes,
            kept: kept as u8,
            len: u16::try_from(frame.len()).unwrap_or(u16::MAX),
        }
    }

    /// The kept bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.kept)]
    }

    /// The length of the dropped frame (may exceed the kept bytes).
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether the dropped frame was empty (never the case for a recorded frame).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl fmt::Display for RejectedFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({} bytes): {}",
            self.kind,
            self.len,
            Hex(self.bytes())
        )?;
        if self.len() > self.bytes().len() {
            f.write_str(" …")?;
        }
        Ok(())
    }
}

/// Formats bytes as upper-case hex pairs separated by spaces: `13 05 1D`.
#[derive(Clone, Copy)]
pub struct Hex<'a>(pub &'a [u8]);

impl fmt::Display for Hex<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, b) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for Hex<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

/// Owned bytes that display as hex, for cold-path errors.
#[derive(Clone, PartialEq, Eq)]
pub struct HexBytes(pub Vec<u8>);

impl fmt::Display for HexBytes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        Hex(&self.0).fmt(f)
    }
}

impl fmt::Debug for HexBytes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        Hex(&self.0).fmt(f)
    }
}

fn rejected_suffix(r: &Option<RejectedFrame>) -> String {
    match r {
        Some(r) => format!("; last dropped frame: {r}"),
        None => String::new(),
    }
}

/// A cold-path error: opening, configuring or recovering a device, or a fault described for a log.
/// Every variant names the device by its link string.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// The device could not be opened.
    #[error("{device}: cannot open: {cause}")]
    Open {
        /// The link string.
        device: String,
        /// The operating system's reason (part of the message, so not repeated as a source).
        cause: std::io::Error,
    },
    /// The device opened but could not be configured (not a tty, unsupported baud rate...).
    #[error("{device}: cannot configure the serial line: {cause}")]
    Configure {
        /// The link string.
        device: String,
        /// The operating system's reason (part of the message).
        cause: std::io::Error,
    },
    /// A fault of a running driver, with the last dropped frame if there was one.
    #[error("{device}: {error}{}", rejected_suffix(.last_rejected))]
    Fault {
        /// The link string.
        device: String,
        /// The latched hot-path error.
        error: BaseIoError,
        /// The last frame the parser dropped, if any.
        last_rejected: Option<RejectedFrame>,
    },
    /// A frame was rejected.
    #[error("{device}: {kind}: {frame}")]
    Frame {
        /// The link string.
        device: String,
        /// Why it was rejected.
        kind: RejectKind,
        /// The frame bytes (at most the first 48).
        frame: HexBytes,
    },
    /// Writing to the device failed.
    #[error("{device}: cannot write: {error}")]
    Write {
        /// The link string.
        device: String,
        /// The failure.
        error: LinkIoError,
    },
    /// The link or device kind is parsed but has no driver yet.
    #[error("{device}: {what} is not supported yet")]
    Unsupported {
        /// The link string.
        device: String,
        /// What is missing.
        what: &'static str,
    },
    /// A configuration value is out of range.
    #[error("{device}: invalid configuration: {reason}")]
    Config {
        /// The link string.
        device: String,
        /// What is wrong.
        reason: String,
    },
    /// Another process owns the device (one owner per device: the `lock` module).
    #[error("{device}: in use by {owner}; one owner per device (lock {})", .lock.display())]
    InUse {
        /// The link string.
        device: String,
        /// Who holds it.
        owner: Owner,
        /// The lock that is held (a lock file, or `/proc/locks` for a tty's own lock).
        lock: std::path::PathBuf,
    },
    /// The device's lock could not be taken (the runtime directory is unusable, ...).
    #[error("{device}: cannot lock the device: {reason}")]
    Lock {
        /// The link string.
        device: String,
        /// What failed.
        reason: String,
    },
    /// A device or link string could not be parsed.
    #[error(transparent)]
    Spec(#[from] SpecParseError),
    /// A world description could not be parsed.
    #[error(transparent)]
    World(#[from] WorldParseError),
}

impl DeviceError {
    /// The dropped frame recorded in `r`, as a cold-path error naming `device`.
    pub fn from_rejected(device: &str, r: &RejectedFrame) -> Self {
        DeviceError::Frame {
            device: device.to_owned(),
            kind: r.kind,
            frame: HexBytes(r.bytes().to_vec()),
        }
    }
}

/// Who holds a device (see [`DeviceError::InUse`]).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Owner {
    /// The owner's process id, when it could be found.
    pub pid: Option<u32>,
    /// Its command line (from `/proc/<pid>/cmdline`), when readable.
    pub command: Option<String>,
}

impl std::fmt::Display for Owner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.pid, &self.command) {
            (Some(p), Some(c)) => write!(f, "pid {p} ({c})"),
            (Some(p), None) => write!(f, "pid {p}"),
            (None, _) => f.write_str("another process (its pid is not known)"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_io_error_has_a_fault_class() {
        assert_eq!(
            BaseIoError::Link(LinkIoError::Closed).fault(),
            Fault::LinkLost
        );
        assert_eq!(BaseIoError::NoData.fault(), Fault::LinkLost);
        assert_eq!(BaseIoError::NoValidFrame.fault(), Fault::Protocol);
        assert_eq!(BaseIoError::ArmTimeout.fault(), Fault::Protocol);
        assert_eq!(BaseIoError::WheelDrop.fault(), Fault::SafetyStop);
        assert_eq!(BaseIoError::Cliff.fault(), Fault::SafetyStop);
        assert_eq!(
            BaseIoError::ModeLost { reported: 1 }.fault(),
            Fault::SafetyStop
        );
    }

    #[test]
    fn cold_errors_name_the_device_and_the_frame() {
        let r = RejectedFrame::new(RejectKind::BadChecksum, &[0x13, 0x05, 0x1D, 0x02, 0x19]);
        let e = DeviceError::Fault {
            device: "serial:/dev/ttyUSB0@115200".into(),
            error: BaseIoError::NoValidFrame,
            last_rejected: Some(r),
        };
        let s = e.to_string();
        assert!(
            s.starts_with("serial:/dev/ttyUSB0@115200: protocol fault"),
            "{s}"
        );
        assert!(s.ends_with("bad checksum (5 bytes): 13 05 1D 02 19"), "{s}");
        let f = DeviceError::from_rejected("serial:/dev/x", &r).to_string();
        assert_eq!(f, "serial:/dev/x: bad checksum: 13 05 1D 02 19");
        let e = LinkIoError::Os(nix::libc::EIO).to_string();
        assert!(e.contains("errno 5"), "{e}");
    }

    #[test]
    fn rejected_frame_keeps_a_bounded_prefix() {
        let long = [0xAAu8; 100];
        let r = RejectedFrame::new(RejectKind::Malformed, &long);
        assert_eq!(r.len(), 100);
        assert_eq!(r.bytes().len(), REJECTED_KEEP);
        assert!(r.to_string().ends_with('…'));
    }
}
