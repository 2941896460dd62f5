//! Simulated CAN nodes on a bus: the trait every simulated node implements ([`SimNode`]), an
//! in-memory bus of nodes on the caller's time line ([`NodeBus`]), and a server of nodes on a
//! real bus from a thread on the wall clock ([`NodeServer`]). The CiA 402 drives and the ODrive
//! axes are served by the same two.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use cris::can::{CanBus, CanFrame, CanStats, DEFAULT_BITRATE, SlcanBus};
use cris::{DeviceError, LinkIoError, Timestamp};

use crate::pty::{PtyMaster, set_alias};

/// Frames out of a simulated node.
pub type Out<'a> = &'a mut dyn FnMut(CanFrame);

/// A simulated CAN node: time is passed in, frames go out through a callback.
pub trait SimNode: Send + 'static {
    /// Its node id (the CANopen node id, the CAN Simple axis id).
    fn node_id(&self) -> u8;
    /// Powers up.
    fn boot(&mut self, now: Timestamp, out: Out<'_>);
    /// Advances to `now` (periodic messages, internal dynamics).
    fn step(&mut self, now: Timestamp, out: Out<'_>);
    /// Handles a frame from the bus.
    fn receive(&mut self, frame: &CanFrame, now: Timestamp, out: Out<'_>);
}

/// Capacity of the in-memory receive queue.
const SIM_QUEUE: usize = 4096;

/// Simulated nodes on an in-memory bus, on the caller's time line: the driver's frames go to
/// every node at once; the nodes' frames queue up for the driver. [`NodeBus::advance`] steps
/// the nodes. The queue is pre-sized, so steady-state traffic allocates nothing.
#[derive(Debug)]
pub struct NodeBus<N> {
    nodes: Vec<N>,
    rx: VecDeque<CanFrame>,
    now: Timestamp,
    name: String,
    stats: CanStats,
    unplugged: bool,
    queue_dropped: u64,
}

fn push(rx: &mut VecDeque<CanFrame>, dropped: &mut u64, f: CanFrame) {
    if rx.len() < SIM_QUEUE {
        rx.push_back(f);
    } else {
        *dropped += 1;
    }
}

impl<N: SimNode> NodeBus<N> {
    /// Boots `nodes` at `now` on a bus named `name`.
    pub fn new(nodes: Vec<N>, now: Timestamp, name: &str) -> Self {
        let mut b = NodeBus {
            nodes,
            rx: VecDeque::with_capacity(SIM_QUEUE),
            now,
            name: name.to_owned(),
            stats: CanStats::default(),
            unplugged: false,
            queue_dropped: 0,
        };
        let (rx, dropped) = (&mut b.rx, &mut b.queue_dropped);
        for n in &mut b.nodes {
            n.boot(now, &mut |f| push(rx, dropped, f));
        }
        b
    }

    /// Steps every node to `now`.
    pub fn advance(&mut self, now: Timestamp) {
        self.now = now;
        let (rx, dropped) = (&mut self.rx, &mut self.queue_dropped);
        for n in &mut self.nodes {
            n.step(now, &mut |f| push(rx, dropped, f));
        }
    }

    /// The nodes.
    pub fn nodes(&self) -> &[N] {
        &self.nodes
    }

    /// The node with id `id`.
    pub fn node(&self, id: u8) -> Option<&N> {
        self.nodes.iter().find(|n| n.node_id() == id)
    }

    /// The node with id `id`, mutably.
    pub fn node_mut(&mut self, id: u8) -> Option<&mut N> {
        self.nodes.iter_mut().find(|n| n.node_id() == id)
    }

    /// Runs `f` on the node `id` with a way to send frames.
    pub fn with_node(&mut self, id: u8, f: impl FnOnce(&mut N, Out<'_>)) {
        let (rx, dropped) = (&mut self.rx, &mut self.queue_dropped);
        if let Some(n) = self.nodes.iter_mut().find(|n| n.node_id() == id) {
            f(n, &mut |fr| push(rx, dropped, fr));
        }
    }

    /// Puts a raw frame on the bus towards the driver (bad frames, other nodes' traffic).
    pub fn inject(&mut self, frame: CanFrame) {
        push(&mut self.rx, &mut self.queue_dropped, frame);
    }

    /// Pulls the cable: reads and writes fail with a hang-up until [`NodeBus::replug`].
    pub fn unplug(&mut self) {
        self.unplugged = true;
    }

    /// Plugs the cable back in.
    pub fn replug(&mut self) {
        self.unplugged = false;
    }

    /// Frames the nodes produced that did not fit the receive queue.
    pub fn queue_dropped(&self) -> u64 {
        self.queue_dropped
    }
}

impl<N: SimNode> CanBus for NodeBus<N> {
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
        let (rx, dropped) = (&mut self.rx, &mut self.queue_dropped);
        for n in &mut self.nodes {
            n.receive(frame, now, &mut |f| push(rx, dropped, f));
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

/// Simulated nodes served on a real CAN bus (an slcan pty, a SocketCAN interface) from a thread
/// on the wall clock: the far end of the cable for bring-up and tests.
#[derive(Debug)]
pub struct NodeServer<N> {
    nodes: Arc<Mutex<Vec<N>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<CanStats>>,
    path: Option<PathBuf>,
    alias: Option<PathBuf>,
}

impl<N: SimNode> NodeServer<N> {
    /// Serves `nodes` on `bus`, stepping them about every millisecond.
    pub fn spawn(bus: Box<dyn CanBus>, nodes: Vec<N>) -> std::io::Result<Self> {
        let nodes = Arc::new(Mutex::new(nodes));
        let stop = Arc::new(AtomicBool::new(false));
        let (d, s) = (Arc::clone(&nodes), Arc::clone(&stop));
        let thread = std::thread::Builder::new()
            .name("can-node-sim".into())
            .spawn(move || serve(bus, d, s))?;
        Ok(NodeServer {
            nodes,
            stop,
            thread: Some(thread),
            path: None,
            alias: None,
        })
    }

    /// Serves `nodes` over slcan on a new pty; a driver opens [`NodeServer::path`] (the
    /// symbolic link `alias` if given). The far end speaks slcan as a second host would (it
    /// sends `C`, `S8`, `O` first, which a driver counts as other messages).
    pub fn spawn_pty(nodes: Vec<N>, alias: Option<&Path>) -> std::io::Result<Self> {
        let (master, path) = PtyMaster::open()?;
        if let Some(a) = alias {
            set_alias(a, &path)?;
        }
        let bus = SlcanBus::with_byte_link(master, DEFAULT_BITRATE)
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        let mut s = NodeServer::spawn(Box::new(bus), nodes)?;
        s.path = Some(path);
        s.alias = alias.map(|a| a.to_owned());
        Ok(s)
    }

    /// The path to open (the alias if there is one, else the pty slave), for a pty server.
    pub fn path(&self) -> Option<&Path> {
        self.alias.as_deref().or(self.path.as_deref())
    }

    /// Locks the nodes (to inject faults, read state).
    pub fn lock(&self) -> MutexGuard<'_, Vec<N>> {
        self.nodes.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Runs `f` on the node `id`, if there is one.
    pub fn with_node<R>(&self, id: u8, f: impl FnOnce(&mut N) -> R) -> Option<R> {
        self.lock().iter_mut().find(|n| n.node_id() == id).map(f)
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

impl<N> Drop for NodeServer<N> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(a) = &self.alias {
            let _ = std::fs::remove_file(a);
        }
    }
}

fn serve<N: SimNode>(
    mut bus: Box<dyn CanBus>,
    nodes: Arc<Mutex<Vec<N>>>,
    stop: Arc<AtomicBool>,
) -> CanStats {
    let mut out: Vec<CanFrame> = Vec::with_capacity(256);
    {
        let now = Timestamp::now();
        let mut ns = nodes.lock().unwrap_or_else(|p| p.into_inner());
        for n in ns.iter_mut() {
            n.boot(now, &mut |f| out.push(f));
        }
    }
    while !stop.load(Ordering::SeqCst) {
        let now = Timestamp::now();
        let mut ns = nodes.lock().unwrap_or_else(|p| p.into_inner());
        while let Ok(Some(f)) = bus.recv() {
            for n in ns.iter_mut() {
                n.receive(&f, now, &mut |o| out.push(o));
            }
        }
        for n in ns.iter_mut() {
            n.step(now, &mut |o| out.push(o));
        }
        drop(ns);
        for f in out.drain(..) {
            let _ = bus.send(&f);
        }
        let _ = bus.flush();
        std::thread::sleep(Duration::from_millis(1));
    }
    bus.stats()
}
