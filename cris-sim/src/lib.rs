#![doc = include_str!("../README.md")]
#![deny(missing_docs)]

pub mod cia402;
pub mod create2;
pub mod kobuki;
pub mod node;
pub mod odrive;
pub mod pty;
pub mod serial_robot;
