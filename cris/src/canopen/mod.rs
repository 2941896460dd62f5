//! CANopen (CiA 301) on top of [`crate::can`]: the predefined connection set, NMT, SDO
//! (client and server codec, a non-blocking client), PDO mapping and configuration over SDO,
//! the heartbeat consumer, and EMCY decoding. Pure codecs and small state machines; time is
//! passed in; nothing allocates per frame.
//!
//! The predefined connection set (11-bit identifiers, `node` 1..=127):
//!
//! | COB-ID        | object                                   |
//! |---------------|------------------------------------------|
//! | `0x000`       | NMT command (master → all)               |
//! | `0x080`       | SYNC                                     |
//! | `0x080+node`  | EMCY                                     |
//! | `0x180+node`, `0x280+node`, `0x380+node`, `0x480+node` | TPDO1..4 (node → master) |
//! | `0x200+node`, `0x300+node`, `0x400+node`, `0x500+node` | RPDO1..4 (master → node) |
//! | `0x580+node`  | SDO server → client (response)           |
//! | `0x600+node`  | SDO client → server (request)            |
//! | `0x700+node`  | NMT error control: heartbeat, boot-up    |

pub(crate) mod cob;
pub mod eds;
pub mod emcy;
pub mod heartbeat;
pub(crate) mod nmt;
pub mod pdo;
pub(crate) mod probe;
pub mod sdo;

pub use cob::{
    COB_EMCY, COB_HEARTBEAT, COB_NMT, COB_RPDO1, COB_SDO_RX, COB_SDO_TX, COB_SYNC, COB_TPDO1,
    CanOpenFrame, NodeId, PROFILE_402, classify, encode_heartbeat, encode_nmt, rpdo_cob_id,
    tpdo_cob_id,
};
pub use emcy::{Emcy, EmcyDecodeError};
pub use heartbeat::HeartbeatConsumer;
pub use nmt::{NmtCommand, NmtState};
pub use pdo::{PdoEntry, PdoMapping};
pub use probe::{NodeReport, ProbeError, ProbeReport, probe};
pub use sdo::{SdoAbortCode, SdoClient, SdoError};
