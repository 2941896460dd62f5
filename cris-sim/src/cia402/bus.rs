//! Simulated drives on an in-memory bus, on the caller's time line.

use std::collections::VecDeque;

use cris::can::{CanBus, CanFrame, CanStats};
use cris::{DeviceError, LinkIoError, Timestamp};

use super::drive::{DriveSim, DriveSimConfig, DriveSimSnapshot, Out};

/// Simulated drives on an in-memory bus, on the caller's time line: the driver's frames go to
/// every drive at once; the drives' frames queue up for the driver. [`SimBus::advance`] steps
/// the drives. The queue is pre-sized, so steady-state traffic allocates nothing.
#[derive(Debug)]
pub struct SimBus {
    drives: Vec<DriveSim>,
    rx: VecDeque<CanFrame>,
    now: Timestamp,
    name: String,
    stats: CanStats,
    unplugged: bool,
}

/// Capacity of the in-memory receive queue.
const SIM_QUEUE: usize = 4096;

impl SimBus {
    /// Boots `drives` at `now` on a bus named `name`.
    pub fn new(drives: Vec<DriveSim>, now: Timestamp, name: &str) -> SimBus {
        let mut b = SimBus {
            drives,
            rx: VecDeque::with_capacity(SIM_QUEUE),
            now,
            name: name.to_owned(),
            stats: CanStats::default(),
            unplugged: false,
        };
        let rx = &mut b.rx;
        for d in &mut b.drives {
            d.boot(now, &mut |f| push(rx, f));
        }
        b
    }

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

    /// Steps every drive to `now`.
    pub fn advance(&mut self, now: Timestamp) {
        self.now = now;
        let rx = &mut self.rx;
        for d in &mut self.drives {
            d.step(now, &mut |f| push(rx, f));
        }
    }

    /// The drives.
    pub fn drives(&self) -> &[DriveSim] {
        &self.drives
    }

    /// The drive of `node`.
    pub fn drive_mut(&mut self, node: u8) -> Option<&mut DriveSim> {
        self.drives.iter_mut().find(|d| d.node().get() == node)
    }

    /// A snapshot of the drive of `node`.
    pub fn snapshot(&self, node: u8) -> Option<DriveSimSnapshot> {
        self.drives
            .iter()
            .find(|d| d.node().get() == node)
            .map(DriveSim::snapshot)
    }

    /// Runs `f` on the drive of `node` with a way to send frames.
    pub fn with_drive(&mut self, node: u8, f: impl FnOnce(&mut DriveSim, Out<'_>)) {
        let rx = &mut self.rx;
        if let Some(d) = self.drives.iter_mut().find(|d| d.node().get() == node) {
            f(d, &mut |fr| push(rx, fr));
        }
    }

    /// Puts a raw frame on the bus towards the driver (bad frames, other nodes' traffic).
    pub fn inject(&mut self, frame: CanFrame) {
        push(&mut self.rx, frame);
    }

    /// Pulls the cable: reads and writes fail with a hang-up until [`SimBus::replug`].
    pub fn unplug(&mut self) {
        self.unplugged = true;
    }

    /// Plugs the cable back in.
    pub fn replug(&mut self) {
        self.unplugged = false;
    }
}

fn push(rx: &mut VecDeque<CanFrame>, f: CanFrame) {
    if rx.len() < SIM_QUEUE {
        rx.push_back(f);
    }
}

impl CanBus for SimBus {
    fn recv(&mut self) -> Result<Option<CanFrame>, LinkIoError> {
        if self.unplugged {
            return Err(LinkIoError::Closed);
        }
        let f = self.rx.pop_front();
        if f.is_some() {
            self.stats.frames_received += 1;
        }
        Ok(f)
    }

    fn send(&mut self, frame: &CanFrame) -> Result<bool, LinkIoError> {
        if self.unplugged {
            return Err(LinkIoError::Closed);
        }
        self.stats.frames_sent += 1;
        let now = self.now;
        let rx = &mut self.rx;
        for d in &mut self.drives {
            d.receive(frame, now, &mut |f| push(rx, f));
        }
        Ok(true)
    }

    fn reopen(&mut self) -> Result<(), DeviceError> {
        if self.unplugged {
            return Err(DeviceError::Open {
                device: self.name.clone(),
                cause: std::io::Error::from_raw_os_error(nix::libc::ENODEV),
            });
        }
        self.rx.clear();
        Ok(())
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn stats(&self) -> CanStats {
        self.stats
    }
}
