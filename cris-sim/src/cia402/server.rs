//! Simulated drives served on a real CAN bus from a thread on the wall clock.

use super::drive::{DriveSim, DriveSimSnapshot};
use crate::node::NodeServer;

/// Simulated CiA 402 drives served on a real CAN bus ([`NodeServer`] of [`DriveSim`]s).
pub type SimServer = NodeServer<DriveSim>;

impl NodeServer<DriveSim> {
    /// A snapshot of the drive of `node`.
    pub fn snapshot(&self, node: u8) -> Option<DriveSimSnapshot> {
        self.with_node(node, |d| d.snapshot())
    }

    /// Injects a fault with EMCY `code` into the drive of `node` (sent at the next step).
    pub fn inject_fault(&self, node: u8, code: u16) {
        self.with_node(node, |d| d.schedule_fault(code));
    }
}
