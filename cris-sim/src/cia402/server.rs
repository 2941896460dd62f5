//! Simulated drives served on a real CAN bus from a thread on the wall clock.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use cris::Timestamp;
use cris::can::{CanBus, CanFrame, CanStats, DEFAULT_BITRATE, SlcanBus};

use super::drive::{DriveSim, DriveSimSnapshot};
use crate::pty::{PtyMaster, set_alias};

/// Simulated drives served on a real CAN bus (an slcan pty, a SocketCAN interface) from a
/// thread on the wall clock: the far end of the cable for bring-up and tests.
#[derive(Debug)]
pub struct SimServer {
    drives: Arc<Mutex<Vec<DriveSim>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<CanStats>>,
    path: Option<PathBuf>,
    alias: Option<PathBuf>,
}

impl SimServer {
    /// Serves `drives` on `bus`, stepping them about every millisecond.
    pub fn spawn(bus: Box<dyn CanBus>, drives: Vec<DriveSim>) -> std::io::Result<SimServer> {
        let drives = Arc::new(Mutex::new(drives));
        let stop = Arc::new(AtomicBool::new(false));
        let (d, s) = (Arc::clone(&drives), Arc::clone(&stop));
        let thread = std::thread::Builder::new()
            .name("cia402-sim".into())
            .spawn(move || serve(bus, d, s))?;
        Ok(SimServer {
            drives,
            stop,
            thread: Some(thread),
            path: None,
            alias: None,
        })
    }

    /// Serves `drives` over slcan on a new pty; a driver opens [`SimServer::path`] (the
    /// symbolic link `alias` if given). The far end speaks slcan as a second host would (it
    /// sends `C`, `S8`, `O` first, which a driver counts as other messages).
    pub fn spawn_pty(drives: Vec<DriveSim>, alias: Option<&Path>) -> std::io::Result<SimServer> {
        let (master, path) = PtyMaster::open()?;
        if let Some(a) = alias {
            set_alias(a, &path)?;
        }
        let bus = SlcanBus::with_byte_link(master, DEFAULT_BITRATE)
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        let mut s = SimServer::spawn(Box::new(bus), drives)?;
        s.path = Some(path);
        s.alias = alias.map(|a| a.to_owned());
        Ok(s)
    }

    /// The path to open (the alias if there is one, else the pty slave), for a pty server.
    pub fn path(&self) -> Option<&Path> {
        self.alias.as_deref().or(self.path.as_deref())
    }

    /// Locks the drives (to inject faults, read state).
    pub fn lock(&self) -> MutexGuard<'_, Vec<DriveSim>> {
        self.drives.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A snapshot of the drive of `node`.
    pub fn snapshot(&self, node: u8) -> Option<DriveSimSnapshot> {
        self.lock()
            .iter()
            .find(|d| d.node().get() == node)
            .map(DriveSim::snapshot)
    }

    /// Injects a fault with EMCY `code` into the drive of `node` (sent at the next step).
    pub fn inject_fault(&self, node: u8, code: u16) {
        if let Some(d) = self.lock().iter_mut().find(|d| d.node().get() == node) {
            d.schedule_fault(code);
        }
    }

    /// Stops serving; returns the bus counters of the server's side.
    pub fn stop(mut self) -> CanStats {
        self.halt()
    }

    fn halt(&mut self) -> CanStats {
        self.stop.store(true, Ordering::SeqCst);
        let stats = self
            .thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default();
        if let Some(a) = &self.alias {
            let _ = std::fs::remove_file(a);
        }
        stats
    }
}

impl Drop for SimServer {
    fn drop(&mut self) {
        self.halt();
    }
}

fn serve(
    mut bus: Box<dyn CanBus>,
    drives: Arc<Mutex<Vec<DriveSim>>>,
    stop: Arc<AtomicBool>,
) -> CanStats {
    let mut out: Vec<CanFrame> = Vec::with_capacity(256);
    {
        let now = Timestamp::now();
        let mut ds = drives.lock().unwrap_or_else(|p| p.into_inner());
        for d in ds.iter_mut() {
            d.boot(now, &mut |f| out.push(f));
        }
    }
    while !stop.load(Ordering::SeqCst) {
        let now = Timestamp::now();
        let mut ds = drives.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            match bus.recv() {
                Ok(Some(f)) => {
                    for d in ds.iter_mut() {
                        d.receive(&f, now, &mut |o| out.push(o));
                    }
                }
                Ok(None) => break,
                Err(_) => break,
            }
        }
        for d in ds.iter_mut() {
            d.step(now, &mut |o| out.push(o));
        }
        drop(ds);
        for f in out.drain(..) {
            let _ = bus.send(&f);
        }
        let _ = bus.flush();
        std::thread::sleep(Duration::from_millis(1));
    }
    bus.stats()
}
