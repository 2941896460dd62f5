//! NMT (CiA 301 §7.2.8): the commands of the master and the states a node reports in its
//! heartbeat. Code tables only; the frames are built in [`super::cob`].

use std::fmt;

/// An NMT command (the first byte of an NMT frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NmtCommand {
    /// 0x01: start (enter Operational).
    Start,
    /// 0x02: stop (enter Stopped).
    Stop,
    /// 0x80: enter Pre-operational.
    EnterPreOperational,
    /// 0x81: reset the application (all parameters to their power-on values).
    ResetNode,
    /// 0x82: reset communication (communication parameters to their power-on values).
    ResetCommunication,
}

impl NmtCommand {
    /// The command specifier.
    pub const fn code(self) -> u8 {
        match self {
            NmtCommand::Start => 0x01,
            NmtCommand::Stop => 0x02,
            NmtCommand::EnterPreOperational => 0x80,
            NmtCommand::ResetNode => 0x81,
            NmtCommand::ResetCommunication => 0x82,
        }
    }

    /// The command of a specifier.
    pub const fn from_code(code: u8) -> Option<NmtCommand> {
        Some(match code {
            0x01 => NmtCommand::Start,
            0x02 => NmtCommand::Stop,
            0x80 => NmtCommand::EnterPreOperational,
            0x81 => NmtCommand::ResetNode,
            0x82 => NmtCommand::ResetCommunication,
            _ => return None,
        })
    }
}

/// The NMT state a node reports in its heartbeat.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NmtState {
    /// 0x00: boot-up (the node has just (re)started; sent once).
    BootUp,
    /// 0x04: Stopped.
    Stopped,
    /// 0x05: Operational (PDOs run).
    Operational,
    /// 0x7F: Pre-operational (SDO only).
    PreOperational,
}

impl NmtState {
    /// The state byte.
    pub const fn code(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }

    /// The state of a byte (the toggle bit 7 of node guarding is ignored).
    pub const fn from_code(code: u8) -> Option<NmtState> {
        Some(match code & 0x7F {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            _ => return None,
        })
    }
}

impl fmt::Display for NmtState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            NmtState::BootUp => "boot-up",
            NmtState::Stopped => "Stopped",
            NmtState::Operational => "Operational",
            NmtState::PreOperational => "Pre-operational",
        })
    }
}
