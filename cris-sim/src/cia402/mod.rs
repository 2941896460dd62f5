//! A simulated CiA 402 drive node, written from CiA 301 and CiA 402, for tests and bring-up
//! without hardware. The Python test peer (`test-kit/peers/cia402_peer.py`) implements the same
//! behaviour on python-canopen's `LocalNode`; both follow this specification:
//!
//! - **NMT** slave: boots into Pre-operational with a boot-up message; Start, Stop, Enter
//!   pre-operational; Reset node / Reset communication restore the communication parameters
//!   (PDOs, heartbeat) and send a boot-up message. SDOs are served except in Stopped; PDOs only
//!   in Operational.
//! - **Heartbeat** producer at 0x1017 ms (0: none).
//! - **SDO server**: expedited and segmented upload and download, with abort codes for
//!   unknown objects and sub-indices, read-only and write-only access, wrong lengths,
//!   toggle errors, mappings of unmappable objects; block transfers are aborted.
//! - **PDOs**: RPDO1–2 (0x1400/0x1600…) and TPDO1–2 (0x1800/0x1A00…) configured by SDO with
//!   the CiA 301 rules (mapping changes only with the PDO disabled and sub 0 at zero). The drive
//!   applies received RPDOs through their mapping itself. TPDOs go out every event timer
//!   period and when the statusword changes. RPDO deadline monitoring (0x1400:5): no RPDO for
//!   that long while in Operation enabled is a fault with EMCY 0x8250.
//! - **CiA 402** state machine ([`cris::cia402::DeviceStateMachine`]) driven by the controlword (by RPDO
//!   or SDO); quick stop option code 2 (stop, then Switch on disabled). In profile velocity
//!   mode (0x6060 = 3) and Operation enabled the velocity actual equals the target velocity at
//!   once (no ramp); otherwise it is zero. The position actual integrates the velocity exactly
//!   (integer nanosecond arithmetic) and wraps at 32 bits.
//! - **Faults**: [`DriveSim::inject_fault`] sends an EMCY with the code, goes through Fault
//!   reaction active to Fault (velocity 0); a fault reset clears it and sends EMCY 0x0000.

mod bus;
mod drive;
mod server;

pub use bus::SimBus;
pub use drive::{
    CONSUMER_MAX, DriveSim, DriveSimConfig, DriveSimCounters, DriveSimSnapshot, EMCY_HEARTBEAT,
    EMCY_RPDO_TIMEOUT, Out, STRING_MAX,
};
pub use server::SimServer;
