//! CiA 402 (IEC 61800-7-201) drives: the controlword/statusword state machine, profile
//! velocity mode and a differential base over two drives ([`Cia402Base`]). (A drive simulator
//! written to the same specification is in the `opros-cris-sim` crate.)
//!
//! # The state machine
//!
//! ```text
//!  Not ready to switch on ──(1, automatic)──▶ Switch on disabled ◀────────────────┐
//!                                              │  ▲                              │
//!                                Shutdown 0x06 (2) │ (7) Disable voltage 0x00 /   │ (15) Fault
//!                                              ▼  │     Quick stop 0x02          │ reset 0x80
//!                                          Ready to switch on                    │ (rising)
//!                                              │  ▲                              │
//!                                Switch on 0x07 (3) │ (6) Shutdown 0x06           Fault
//!                                              ▼  │                              ▲ (14, auto)
//!                                             Switched on                Fault reaction active
//!                                              │  ▲                              ▲ (13, any
//!                         Enable operation 0x0F (4) │ (5) Disable operation 0x07  │  state)
//!                                              ▼  │
//!                                          Operation enabled ──(11) Quick stop 0x02──▶ Quick stop active
//!                                                  (8) Shutdown → Ready, (9) Disable voltage →
//!                                                  Switch on disabled; (12) from Quick stop active
//!                                                  to Switch on disabled when stopped
//! ```
//!
//! The statusword's bits 0–3, 5, 6 name the state ([`State::from_statusword`]); the master walks
//! the chain with [`enable_controlword`]. Profile velocity mode (0x6060 = 3): target velocity
//! 0x60FF, velocity actual 0x606C, position actual 0x6064 (all in encoder increments).

mod base;
mod config;
mod drive;
mod plan;
pub(crate) mod state;

pub use base::Cia402Base;
pub use config::{Cia402Config, Side};
pub use drive::{Cia402Stats, ConsumerMissing, DriveCapabilities, DriveInfo, HostWatchdog};
pub use plan::{OdHints, Slot};
pub use state::{
    CW_ENABLE_OPERATION, CW_ENABLE_VOLTAGE, CW_FAULT_RESET, CW_HALT, CW_QUICK_STOP, CW_SWITCH_ON,
    Command, DeviceStateMachine, MODE_PROFILE_VELOCITY, SW_REMOTE, SW_TARGET_REACHED,
    SW_VOLTAGE_ENABLED, SW_WARNING, State, Statusword, command, enable_controlword, object,
    object_name,
};
