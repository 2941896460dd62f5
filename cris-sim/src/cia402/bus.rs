//! Simulated drives on an in-memory bus, on the caller's time line.

use cris::Timestamp;

use super::drive::{DriveSim, DriveSimConfig, DriveSimSnapshot, Out};
use crate::node::NodeBus;

/// Simulated CiA 402 drives on an in-memory bus ([`NodeBus`] of [`DriveSim`]s).
pub type SimBus = NodeBus<DriveSim>;

impl NodeBus<DriveSim> {
    /// Two drives with default configuration, as nodes `left` and `right`.
    pub fn pair(left: u8, right: u8, now: Timestamp) -> SimBus {
        let mk = |node| {
            DriveSim::new(&DriveSimConfig {
                node,
                ..DriveSimConfig::default()
            })
        };
        let drives = [mk(left), mk(right)].into_iter().flatten().collect();
        SimBus::new(drives, now, "sim-can")
    }

    /// The drives.
    pub fn drives(&self) -> &[DriveSim] {
        self.nodes()
    }

    /// The drive of `node`.
    pub fn drive_mut(&mut self, node: u8) -> Option<&mut DriveSim> {
        self.node_mut(node)
    }

    /// A snapshot of the drive of `node`.
    pub fn snapshot(&self, node: u8) -> Option<DriveSimSnapshot> {
        self.node(node).map(DriveSim::snapshot)
    }

    /// Runs `f` on the drive of `node` with a way to send frames.
    pub fn with_drive(&mut self, node: u8, f: impl FnOnce(&mut DriveSim, Out<'_>)) {
        self.with_node(node, f);
    }
}
