//! CRIS, the common robot interface set: the interfaces one component uses to drive any
//! mobile base, and their drivers.
//!
//! - Interfaces ([`traits`]): [`MobileBase`] (twist command, odometry, wheel speeds),
//!   [`Bumpers`] (bumps, wheel drops, cliffs), [`Battery`], all on top of [`Driver`] (the
//!   periodic non-blocking, allocation-free [`Driver::update`] step, faults, `reconnect`,
//!   counters). [`Robot`] combines them; [`open_device`] opens one from a device string.
//! - Plain `Copy` values ([`types`]): [`Twist`], [`Pose2D`], [`Odometry`], [`WheelSpeeds`],
//!   [`BumperState`], [`BatteryState`], [`BaseLimits`].
//! - Errors ([`error`]): hot-path `Copy` enums ([`BaseIoError`], [`BaseCommandError`]), the
//!   cold-path [`DeviceError`] naming the device and the frame, the [`Fault`] classes that map
//!   to the component lifecycle. Counters: [`LinkStats`].
//! - Drivers: the simulated base ([`sim`]), the iRobot Create 2 ([`create2`], with its
//!   codec, stream parser, encoder odometry, probe and an emulator), and a differential base
//!   over two CiA 402 drives ([`cia402`], with a drive simulator).
//! - CAN ([`can`]): the frame type, the slcan codec and streaming parser, the slcan and
//!   SocketCAN buses. CANopen ([`canopen`]): NMT, SDO, PDO, heartbeat, EMCY, a bus probe.
//! - Links ([`link`]): `sim`, `serial:/dev/ttyUSB0@115200`, `slcan:/dev/ttyACM0@115200`,
//!   `socketcan:can0`. Byte links ([`byte_link`]): the raw serial tty ([`serial`]).
//!
//! Time is always passed in ([`Timestamp`]); no driver reads the clock, so tests are
//! deterministic.

pub mod bringup;
pub mod byte_link;
pub mod can;
pub mod canopen;
pub mod cia402;
pub mod create2;
pub mod error;
pub mod limit;
pub mod link;
mod open;
pub mod rng;
pub mod rx_buffer;
pub mod serial;
pub mod sim;
pub mod stats;
pub mod time;
pub mod traits;
pub mod types;
pub mod world;

pub use byte_link::ByteLink;
pub use error::{
    BaseCommandError, BaseIoError, DeviceError, Fault, FrameDecodeError, LinkIoError, RejectKind,
    RejectedFrame,
};
pub use link::{DeviceSpec, Link, SpecParseError};
pub use open::{RobotConfig, open_device, open_robot};
pub use serial::SerialPort;
pub use stats::LinkStats;
pub use time::Timestamp;
pub use traits::{Battery, Bumpers, Driver, MobileBase, Robot};
pub use types::{BaseLimits, BatteryState, BumperState, Odometry, Pose2D, Twist, WheelSpeeds};
