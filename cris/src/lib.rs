#![doc = include_str!("../README.md")]
#![deny(missing_docs)]

pub mod bringup;
pub mod byte_link;
pub mod can;
pub mod canopen;
pub mod cia402;
pub mod create2;
pub mod error;
pub mod kobuki;
pub mod limit;
pub mod link;
pub mod lock;
pub mod odrive;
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
pub use types::{
    BaseLimits, BatteryState, BumperState, Odometry, Pose2D, Side, Twist, WheelSpeeds,
};
