//! The predefined connection set (CiA 301 §7.3.5): node ids, COB-IDs, the sorting of frames
//! by object, and the NMT and heartbeat frames.

use std::fmt;

use crate::can::frame::{CanFrame, CanId};
use crate::canopen::nmt::{NmtCommand, NmtState};

/// A CANopen node id, 1..=127.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(u8);

impl NodeId {
    /// The node id `id`, if it is in 1..=127.
    pub const fn new(id: u8) -> Option<NodeId> {
        if id >= 1 && id <= 127 {
            Some(NodeId(id))
        } else {
            None
        }
    }

    /// The number.
    pub const fn get(self) -> u8 {
        self.0
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// The COB-ID of the NMT command.
pub const COB_NMT: u16 = 0x000;
/// The COB-ID of SYNC.
pub const COB_SYNC: u16 = 0x080;
/// The base of EMCY COB-IDs (`+ node`).
pub const COB_EMCY: u16 = 0x080;
/// The base of TPDO1 (`+ node`); TPDOn is `0x180 + 0x100 * (n - 1) + node`.
pub const COB_TPDO1: u16 = 0x180;
/// The base of RPDO1 (`+ node`); RPDOn is `0x200 + 0x100 * (n - 1) + node`.
pub const COB_RPDO1: u16 = 0x200;
/// The base of SDO responses, server to client (`+ node`).
pub const COB_SDO_TX: u16 = 0x580;
/// The base of SDO requests, client to server (`+ node`).
pub const COB_SDO_RX: u16 = 0x600;
/// The base of heartbeats and boot-up messages (`+ node`).
pub const COB_HEARTBEAT: u16 = 0x700;

/// The default COB-ID of TPDO `n` (1..=4) of `node`.
pub const fn tpdo_cob_id(n: u8, node: NodeId) -> u16 {
    COB_TPDO1 + 0x100 * (n as u16 - 1) + node.0 as u16
}

/// The default COB-ID of RPDO `n` (1..=4) of `node`.
pub const fn rpdo_cob_id(n: u8, node: NodeId) -> u16 {
    COB_RPDO1 + 0x100 * (n as u16 - 1) + node.0 as u16
}

fn std_frame(cob: u16, data: &[u8]) -> CanFrame {
    CanFrame::std(cob, data)
}

/// The NMT frame `cmd` for `node` (`None`: all nodes).
pub fn encode_nmt(cmd: NmtCommand, node: Option<NodeId>) -> CanFrame {
    std_frame(COB_NMT, &[cmd.code(), node.map_or(0, NodeId::get)])
}

/// The heartbeat (or, with [`NmtState::BootUp`], boot-up) frame of `node`.
pub fn encode_heartbeat(node: NodeId, state: NmtState) -> CanFrame {
    std_frame(COB_HEARTBEAT + u16::from(node.get()), &[state.code()])
}

/// A frame sorted by the predefined connection set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CanOpenFrame {
    /// An NMT command to a node (`None`: all).
    Nmt {
        /// The command byte (see [`NmtCommand::from_code`]).
        command: u8,
        /// The addressed node, `None` for all.
        node: Option<NodeId>,
    },
    /// SYNC.
    Sync,
    /// An emergency message of a node.
    Emcy(NodeId),
    /// TPDO `n` (1..=4) of a node.
    Tpdo(u8, NodeId),
    /// RPDO `n` (1..=4) of a node.
    Rpdo(u8, NodeId),
    /// An SDO response of a node's server.
    SdoResponse(NodeId),
    /// An SDO request to a node's server.
    SdoRequest(NodeId),
    /// A heartbeat or boot-up message of a node.
    Heartbeat(NodeId),
    /// Anything else (extended identifiers, remote frames of other objects, ids outside the
    /// predefined set).
    Other,
}

/// Sorts `frame` by the predefined connection set.
pub fn classify(frame: &CanFrame) -> CanOpenFrame {
    let CanId::Standard(cob) = frame.id() else {
        return CanOpenFrame::Other;
    };
    if cob == COB_NMT {
        let d = frame.data();
        return match d {
            [command, node] => CanOpenFrame::Nmt {
                command: *command,
                node: NodeId::new(*node),
            },
            _ => CanOpenFrame::Other,
        };
    }
    if cob == COB_SYNC {
        return CanOpenFrame::Sync;
    }
    let function = cob & 0x780;
    let Some(node) = NodeId::new((cob & 0x7F) as u8) else {
        return CanOpenFrame::Other;
    };
    match function {
        0x080 => CanOpenFrame::Emcy(node),
        0x180 | 0x280 | 0x380 | 0x480 => {
            CanOpenFrame::Tpdo(((function - 0x180) / 0x100 + 1) as u8, node)
        }
        0x200 | 0x300 | 0x400 | 0x500 => {
            CanOpenFrame::Rpdo(((function - 0x200) / 0x100 + 1) as u8, node)
        }
        0x580 => CanOpenFrame::SdoResponse(node),
        0x600 => CanOpenFrame::SdoRequest(node),
        0x700 => CanOpenFrame::Heartbeat(node),
        _ => CanOpenFrame::Other,
    }
}

/// The CiA 402 device profile number in the low 16 bits of object 0x1000 (device type).
pub const PROFILE_402: u16 = 402;

#[cfg(test)]
mod tests {
    use super::*;

    fn n(id: u8) -> NodeId {
        NodeId::new(id).unwrap()
    }

    #[test]
    fn nmt_and_heartbeat_vectors() {
        assert_eq!(
            encode_nmt(NmtCommand::Start, Some(n(2))).to_string(),
            "000#0102"
        );
        assert_eq!(
            encode_nmt(NmtCommand::EnterPreOperational, None).to_string(),
            "000#8000"
        );
        assert_eq!(
            encode_nmt(NmtCommand::ResetCommunication, Some(n(127))).to_string(),
            "000#827F"
        );
        assert_eq!(
            encode_heartbeat(n(3), NmtState::Operational).to_string(),
            "703#05"
        );
        assert_eq!(
            encode_heartbeat(n(3), NmtState::BootUp).to_string(),
            "703#00"
        );
        assert_eq!(
            encode_heartbeat(n(3), NmtState::PreOperational).to_string(),
            "703#7F"
        );
        for c in [0x01, 0x02, 0x80, 0x81, 0x82] {
            assert_eq!(NmtCommand::from_code(c).unwrap().code(), c);
        }
        assert_eq!(NmtCommand::from_code(0x03), None);
        assert_eq!(NmtState::from_code(0x85), Some(NmtState::Operational));
        assert_eq!(NmtState::from_code(0x01), None);
        assert!(NodeId::new(0).is_none() && NodeId::new(128).is_none());
    }

    #[test]
    fn the_predefined_connection_set() {
        let f = |id: u16| classify(&CanFrame::standard(id, &[0; 8]).unwrap());
        assert_eq!(
            classify(&encode_nmt(NmtCommand::Start, Some(n(5)))),
            CanOpenFrame::Nmt {
                command: 1,
                node: Some(n(5))
            }
        );
        assert_eq!(f(0x080), CanOpenFrame::Sync);
        assert_eq!(f(0x082), CanOpenFrame::Emcy(n(2)));
        assert_eq!(f(0x182), CanOpenFrame::Tpdo(1, n(2)));
        assert_eq!(f(0x283), CanOpenFrame::Tpdo(2, n(3)));
        assert_eq!(f(0x4FF), CanOpenFrame::Tpdo(4, n(127)));
        assert_eq!(f(0x202), CanOpenFrame::Rpdo(1, n(2)));
        assert_eq!(f(0x502), CanOpenFrame::Rpdo(4, n(2)));
        assert_eq!(f(0x582), CanOpenFrame::SdoResponse(n(2)));
        assert_eq!(f(0x602), CanOpenFrame::SdoRequest(n(2)));
        assert_eq!(f(0x702), CanOpenFrame::Heartbeat(n(2)));
        assert_eq!(f(0x700), CanOpenFrame::Other, "node 0 does not exist");
        assert_eq!(f(0x7E5), CanOpenFrame::Other, "LSS");
        assert_eq!(
            classify(&CanFrame::new(CanId::Extended(0x182), &[]).unwrap()),
            CanOpenFrame::Other
        );
        assert_eq!(tpdo_cob_id(2, n(3)), 0x283);
        assert_eq!(rpdo_cob_id(1, n(3)), 0x203);
    }
}
