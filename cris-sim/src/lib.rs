#![doc = include_str!("../README.md")]

pub mod cia402;
pub mod create2;
pub mod node;
pub mod odrive;
pub mod pty;
