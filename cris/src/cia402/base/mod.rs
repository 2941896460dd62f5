//! A differential base over two CiA 402 drives in profile velocity mode.

mod bring_up;

use std::time::Duration;

use crate::can::{CanBus, CanFrame, CanStats, open_bus};
use crate::canopen::cob::{COB_SYNC, CanOpenFrame, NodeId, classify, encode_heartbeat, encode_nmt};
use crate::canopen::emcy::Emcy;
use crate::canopen::nmt::{NmtCommand, NmtState};
use crate::canopen::sdo::{SdoError, SdoProgress};
use crate::cia402::config::{Cia402Config, Side};
use crate::cia402::drive::{Cia402Stats, Drive, DriveInfo, Stage};
use crate::cia402::plan::{OdHints, Slot};
use crate::cia402::state::{MODE_PROFILE_VELOCITY, command, object};
use crate::error::{BaseCommandError, BaseIoError, DeviceError, Fault, LinkIoError};
use crate::limit::check_twist;
use crate::link::Cia402Spec;
use crate::stats::LinkStats;
use crate::time::Timestamp;
use crate::traits::{Battery, Bumpers, Driver, MobileBase};
use crate::types::{BaseLimits, BatteryState, BumperState, Odometry, Pose2D, Twist, WheelSpeeds};

/// Reads per update at most this many frames (bounds the work of one step).
const MAX_FRAMES_PER_UPDATE: usize = 256;

/// A differential base over two CiA 402 drives (device strings
/// `cia402:slcan:/dev/ttyACM0@1000000#left=2,right=3`, `cia402:socketcan:can0#left=2,right=3`).
///
/// # Bring-up (non-blocking, in [`Driver::update`])
///
/// For each drive, through its own SDO channel and in parallel: NMT *Enter pre-operational*;
/// read 0x1000 (must be the CiA 402 profile) and 0x1008 (name, segmented; optional); write
/// 0x1017 (heartbeat period); configure RPDO1 (controlword 0x6040 + target velocity 0x60FF,
/// with deadline monitoring 0x1400:5), TPDO1 (statusword 0x6041 + position actual 0x6064) and
/// TPDO2 (velocity actual 0x606C), both event-driven at [`Cia402Config::tpdo_period`]; write
/// 0x6060 = 3 (profile velocity) and 0x60FF = 0; NMT *Start*. Then the controlword walks the
/// state machine (0x06, 0x07, 0x0F; a Fault first gets a fault reset 0x00 → 0x80) until the
/// statusword reports Operation enabled. When both drives are enabled ([`Cia402Base::is_enabled`])
/// the velocity command goes out.
///
/// # Running
///
/// The RPDO carries controlword 0x0F and the wheel's target velocity; it is sent on change and
/// every [`Cia402Config::rpdo_refresh`]. Odometry integrates the position actual values
/// (32-bit wraparound handled); the twist comes from the velocity actual values. **Deadman**:
/// no velocity command within [`Cia402Config::deadman_timeout`] sets the target to zero.
///
/// # Faults
///
/// Heartbeat lost, no TPDO, or an SDO timeout: [`Fault::LinkLost`]. An EMCY error, the
/// statusword leaving Operation enabled, or the node leaving NMT Operational:
/// [`Fault::SafetyStop`]. An SDO abort, a wrong device type, or a drive that does not enable:
/// [`Fault::Protocol`]. On a fault the driver sends target velocity 0 and latches the error;
/// [`Driver::reconnect`] runs the bring-up again (reopening the bus if it was lost).
///
/// # Bumpers and battery
///
/// Drives have neither: [`Bumpers::bumpers`] reports nothing pressed, [`Battery::battery`]
/// reports zeros with capacity 0 (unknown). A robot with bumpers adds them as another device.
#[derive(Debug)]
pub struct Cia402Base<B: CanBus = Box<dyn CanBus>> {
    bus: B,
    device: String,
    cfg: Cia402Config,
    drives: [Drive; 2],
    pose: Pose2D,
    baseline: Option<(i32, i32)>,
    travel: (f64, f64),
    wheels: WheelSpeeds,
    odometry_stamp: Timestamp,
    command: WheelSpeeds,
    last_command: Timestamp,
    deadman_tripped: bool,
    fault: Option<BaseIoError>,
    last_frame_at: Timestamp,
    enabled: bool,
    master: Option<NodeId>,
    next_heartbeat: Timestamp,
    next_sync: Timestamp,
    /// After [`Driver::shutdown`]: the master's heartbeat stops (the drives no longer watch it).
    silent: bool,
    stats: LinkStats,
    can: Cia402Stats,
}

impl Cia402Base<Box<dyn CanBus>> {
    /// Opens the bus of a `cia402:` device (its options override `cfg`). Cold path; the
    /// bring-up itself runs in [`Driver::update`].
    pub fn open(spec: &Cia402Spec, cfg: Cia402Config, now: Timestamp) -> Result<Self, DeviceError> {
        let cfg = cfg.with_options(&spec.options);
        let name = spec.link.to_string();
        cfg.validate(&name)?;
        // Read the EDS before taking the bus: a bad file is reported without touching the drives.
        let hints = hints_of(&cfg, &name)?;
        let bus = open_bus(&spec.link, cfg.bitrate)?;
        Cia402Base::with_bus_and_hints(bus, cfg, hints, now)
    }
}

impl<B: CanBus> Cia402Base<B> {
    /// Drives the base over any CAN bus (an slcan adapter, a SocketCAN socket, or an in-memory
    /// bus of simulated drives in tests).
    pub fn with_bus(bus: B, cfg: Cia402Config, now: Timestamp) -> Result<Self, DeviceError> {
        let hints = hints_of(&cfg, bus.name())?;
        Cia402Base::with_bus_and_hints(bus, cfg, hints, now)
    }

    /// Drives the base over any CAN bus, with what is known of the drives' object
    /// dictionaries.
    pub fn with_bus_and_hints(
        bus: B,
        cfg: Cia402Config,
        hints: OdHints,
        now: Timestamp,
    ) -> Result<Self, DeviceError> {
        let device = bus.name().to_owned();
        cfg.validate(&device)?;
        let node = |id: u8| {
            NodeId::new(id).ok_or_else(|| DeviceError::Config {
                device: device.clone(),
                reason: format!("{id} is not a node id"),
            })
        };
        let drives = [
            Drive::new(
                node(cfg.left_node)?,
                Side::Left,
                cfg.left_inverted,
                &cfg,
                hints,
                now,
            ),
            Drive::new(
                node(cfg.right_node)?,
                Side::Right,
                cfg.right_inverted,
                &cfg,
                hints,
                now,
            ),
        ];
        Ok(Cia402Base {
            bus,
            device,
            drives,
            pose: Pose2D::ORIGIN,
            baseline: None,
            travel: (0.0, 0.0),
            wheels: WheelSpeeds::default(),
            odometry_stamp: now,
            command: WheelSpeeds::default(),
            last_command: now,
            deadman_tripped: true,
            fault: None,
            last_frame_at: now,
            enabled: false,
            master: if cfg.master_heartbeat.is_zero() {
                None
            } else {
                NodeId::new(cfg.master_node)
            },
            next_heartbeat: now,
            next_sync: now,
            silent: false,
            stats: LinkStats::default(),
            can: Cia402Stats::default(),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Cia402Config {
        &self.cfg
    }

    /// Whether both drives are in Operation enabled and follow the velocity command.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// The driver's view of one drive.
    pub fn drive(&self, side: Side) -> DriveInfo {
        self.drives[side as usize].info()
    }

    /// The CANopen counters.
    pub fn can_stats(&self) -> Cia402Stats {
        self.can
    }

    /// The bus counters.
    pub fn bus_stats(&self) -> CanStats {
        self.bus.stats()
    }

    /// The distance each wheel travelled since the driver was opened \[m\] (left, right;
    /// forward positive), from the position actual values.
    pub fn wheel_travel(&self) -> (f64, f64) {
        self.travel
    }

    /// The bus.
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// The bus, mutably (tests drive an in-memory bus through this).
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    fn send(&mut self, f: &CanFrame) -> Result<(), LinkIoError> {
        self.bus.send(f)?;
        Ok(())
    }

    fn pump_rx(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        let mut got = false;
        for _ in 0..MAX_FRAMES_PER_UPDATE {
            let Some(f) = self.bus.recv()? else {
                break;
            };
            got = true;
            self.on_frame(&f, now)?;
        }
        if got {
            self.last_frame_at = now;
        } else if now.saturating_since(self.last_frame_at) > self.cfg.frame_gap {
            self.bus.flush_partial();
        }
        Ok(())
    }

    fn which(&self, node: NodeId) -> Option<usize> {
        self.drives.iter().position(|d| d.id == node)
    }

    /// A TPDO of drive `i` in `slot`: its values by the mapping in use.
    fn on_tpdo(&mut self, i: usize, slot: Slot, f: &CanFrame, now: Timestamp) {
        let d = &mut self.drives[i];
        let m = d.caps.mappings[slot as usize];
        let mut v = [0u32; 8];
        if m.unpack(f.data(), &mut v).is_err() {
            self.can.bad_length += 1;
            return;
        }
        let measured = d.caps.velocity_measured;
        for (e, &x) in m.entries().iter().zip(v.iter()) {
            match e.index {
                object::STATUSWORD => d.statusword = Some(x as u16),
                object::POSITION_ACTUAL => {
                    let p = x as i32;
                    if !measured {
                        // No 0x606C: the velocity from the position's change over time.
                        if let Some((p0, t0)) = d.last_position {
                            let dt = now.secs_since(t0);
                            if dt > 0.0 {
                                d.velocity = (f64::from(p.wrapping_sub(p0)) / dt).round() as i32;
                            }
                        }
                        d.last_position = Some((p, now));
                    }
                    d.position = Some(p);
                }
                object::VELOCITY_ACTUAL => d.velocity = x as i32,
                _ => {}
            }
        }
        d.tpdo_at = now;
        self.can.tpdos += 1;
    }

    fn on_frame(&mut self, f: &CanFrame, now: Timestamp) -> Result<(), BaseIoError> {
        if !f.is_remote()
            && let crate::can::CanId::Standard(cob) = f.id()
        {
            for i in 0..2 {
                if let Some(slot) = self.drives[i].tpdo_slot(cob) {
                    self.on_tpdo(i, slot, f, now);
                    return Ok(());
                }
            }
        }
        let kind = classify(f);
        let node = match kind {
            CanOpenFrame::SdoResponse(n) | CanOpenFrame::Heartbeat(n) | CanOpenFrame::Emcy(n) => n,
            _ => {
                self.can.frames_ignored += 1;
                return Ok(());
            }
        };
        let Some(i) = self.which(node) else {
            self.can.frames_ignored += 1;
            return Ok(());
        };
        if f.is_remote() {
            self.can.frames_ignored += 1;
            return Ok(());
        }
        match kind {
            CanOpenFrame::Heartbeat(_) => {
                let state = match f.data() {
                    [b] => NmtState::from_code(*b),
                    _ => None,
                };
                let Some(state) = state else {
                    self.can.bad_length += 1;
                    return Ok(());
                };
                self.can.heartbeats += 1;
                let d = &mut self.drives[i];
                d.hb.on_heartbeat(state, now);
                if d.stage == Stage::Enabled {
                    let settled =
                        now.saturating_since(d.started_at) > 2 * self.cfg.heartbeat_period;
                    if state == NmtState::BootUp || (state != NmtState::Operational && settled) {
                        d.nmt_lost = Some(state.code());
                    }
                }
            }
            CanOpenFrame::Emcy(_) => {
                let Ok(e) = Emcy::decode(f) else {
                    self.can.bad_length += 1;
                    return Ok(());
                };
                self.can.emcy += 1;
                let d = &mut self.drives[i];
                d.last_emcy = Some(e);
                // While the drive runs, an error stops the base. During the bring-up the enable
                // sequence resets the fault; one that persists ends as a drive fault when the
                // enable timeout expires.
                if e.is_error() && d.stage == Stage::Enabled {
                    return Err(BaseIoError::DriveFault {
                        node: node.get(),
                        code: e.code,
                    });
                }
            }
            CanOpenFrame::SdoResponse(_) => {
                if f.data().len() != 8 {
                    self.can.bad_length += 1;
                    return Ok(());
                }
                let p = self.drives[i].sdo.on_response(f, now);
                self.on_sdo(i, p, now)?;
            }
            _ => self.can.frames_ignored += 1,
        }
        Ok(())
    }

    fn counts_per_second(&self, v: f64, d: &Drive) -> i32 {
        let c = v * d.sign() / self.cfg.metres_per_count();
        c.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }

    /// The RPDO of drive `i` carrying `cw` and `target`, by the mapping in use.
    fn rpdo_frame(&self, i: usize, cw: u16, target: i32) -> CanFrame {
        let d = &self.drives[i];
        let m = d.caps.mappings[Slot::Rpdo1 as usize];
        let mut v = [0u32; 8];
        for (e, x) in m.entries().iter().zip(v.iter_mut()) {
            *x = match e.index {
                object::CONTROLWORD => u32::from(cw),
                object::TARGET_VELOCITY => target as u32,
                object::MODES_OF_OPERATION => u32::from(MODE_PROFILE_VELOCITY as u8),
                _ => 0,
            };
        }
        m.pack(d.cobs[Slot::Rpdo1 as usize], &v[..m.entries().len()])
    }

    /// With SYNC: one SYNC now, so that synchronous drives apply the RPDOs just sent (cold
    /// path: shutdown, quick stop).
    fn sync_now(&mut self) -> Result<(), LinkIoError> {
        if self.cfg.sync_enabled() && self.bus.send(&CanFrame::std(COB_SYNC, &[]))? {
            self.can.syncs += 1;
        }
        Ok(())
    }

    /// The master's heartbeat and SYNC, when due.
    fn produce(&mut self, now: Timestamp) -> Result<(), LinkIoError> {
        if let Some(master) = self.master
            && !self.silent
            && now >= self.next_heartbeat
        {
            if self
                .bus
                .send(&encode_heartbeat(master, NmtState::Operational))?
            {
                self.can.master_heartbeats += 1;
            }
            self.next_heartbeat = now + self.cfg.master_heartbeat;
        }
        if self.cfg.sync_enabled() && now >= self.next_sync {
            if self.bus.send(&CanFrame::std(COB_SYNC, &[]))? {
                self.can.syncs += 1;
            }
            // Keep the period; after a long gap, restart from now rather than send a burst.
            let next = self.next_sync + self.cfg.sync_period;
            self.next_sync = if next > now {
                next
            } else {
                now + self.cfg.sync_period
            };
        }
        Ok(())
    }

    fn send_rpdos(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        for i in 0..2 {
            let d = &self.drives[i];
            if !matches!(d.stage, Stage::Enabling { .. } | Stage::Enabled) {
                continue;
            }
            let target = if self.enabled {
                let v = match d.side {
                    Side::Left => self.command.left,
                    Side::Right => self.command.right,
                };
                self.counts_per_second(v, d)
            } else {
                0
            };
            let due = d.sent != Some((d.cw, target))
                || now.saturating_since(d.sent_at) >= self.cfg.rpdo_refresh;
            if due {
                let f = self.rpdo_frame(i, d.cw, target);
                let sent = self.bus.send(&f)?;
                let d = &mut self.drives[i];
                d.target = target;
                if sent {
                    d.sent = Some((d.cw, target));
                    d.sent_at = now;
                    self.can.rpdos_sent += 1;
                }
            }
        }
        Ok(())
    }

    fn integrate(&mut self, now: Timestamp) {
        let (Some(l), Some(r)) = (self.drives[0].position, self.drives[1].position) else {
            return;
        };
        let k = self.cfg.metres_per_count();
        let (sl, sr) = (self.drives[0].sign(), self.drives[1].sign());
        self.wheels = WheelSpeeds {
            left: f64::from(self.drives[0].velocity) * k * sl,
            right: f64::from(self.drives[1].velocity) * k * sr,
        };
        match self.baseline {
            None => self.baseline = Some((l, r)),
            Some((bl, br)) if (bl, br) != (l, r) => {
                let dl = f64::from(l.wrapping_sub(bl)) * k * sl;
                let dr = f64::from(r.wrapping_sub(br)) * k * sr;
                self.pose
                    .integrate(0.5 * (dl + dr), (dr - dl) / self.cfg.wheel_base);
                self.travel.0 += dl;
                self.travel.1 += dr;
                self.baseline = Some((l, r));
            }
            Some(_) => {}
        }
        self.odometry_stamp = now;
    }

    fn step(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        self.pump_rx(now)?;
        if self.drives.iter().all(|d| d.stage == Stage::Released) {
            self.produce(now)?;
            self.bus.flush()?;
            return Ok(());
        }
        for i in 0..2 {
            self.check_drive(i, now)?;
        }
        let both = self.drives.iter().all(|d| d.stage == Stage::Enabled);
        if both && !self.enabled {
            self.can.enables += 1;
            tracing::info!(device = %self.device, "both drives in Operation enabled");
        }
        self.enabled = both;
        if !self.deadman_tripped
            && now.saturating_since(self.last_command) > self.cfg.deadman_timeout
        {
            self.deadman_tripped = true;
            if self.command != WheelSpeeds::default() {
                self.stats.deadman_stops += 1;
            }
            self.command = WheelSpeeds::default();
        }
        // The RPDOs first: synchronous drives apply them at the SYNC that follows.
        self.send_rpdos(now)?;
        self.produce(now)?;
        self.bus.flush()?;
        self.integrate(now);
        Ok(())
    }

    /// Quick stop (controlword 0x02) to both drives now: they brake on their quick stop ramp
    /// (0x6085) and, with quick stop option code 2, end in Switch on disabled. The base is
    /// released like after [`Driver::shutdown`] (the drives stay NMT Operational);
    /// [`Driver::reconnect`] brings it back. Cold path.
    pub fn quick_stop(&mut self) -> Result<(), DeviceError> {
        for i in 0..2 {
            let d = &self.drives[i];
            if matches!(d.stage, Stage::Enabling { .. } | Stage::Enabled) {
                let f = self.rpdo_frame(i, command::QUICK_STOP, 0);
                self.bus.send(&f).map_err(|error| DeviceError::Write {
                    device: self.device.clone(),
                    error,
                })?;
                self.can.rpdos_sent += 1;
            }
            let d = &mut self.drives[i];
            d.stage = Stage::Released;
            d.cw = command::QUICK_STOP;
            d.target = 0;
        }
        self.sync_now().map_err(|error| DeviceError::Write {
            device: self.device.clone(),
            error,
        })?;
        self.enabled = false;
        self.command = WheelSpeeds::default();
        self.bus.flush().map_err(|error| DeviceError::Write {
            device: self.device.clone(),
            error,
        })
    }

    /// Best effort: target velocity 0 to both drives now (keeps the controlword).
    fn send_zero(&mut self) {
        for i in 0..2 {
            let d = &self.drives[i];
            if matches!(d.stage, Stage::Enabling { .. } | Stage::Enabled) {
                let f = self.rpdo_frame(i, d.cw, 0);
                if self.bus.send(&f).unwrap_or(false) {
                    self.can.rpdos_sent += 1;
                }
                let d = &mut self.drives[i];
                d.target = 0;
                d.sent = Some((d.cw, 0));
            }
        }
        let _ = self.bus.flush();
    }

    /// One SDO download to drive `i`, waiting for its answer (cold path: shutdown). The
    /// master's heartbeat goes on meanwhile. Gives up after the SDO timeout.
    fn sdo_write_blocking(
        &mut self,
        i: usize,
        index: u16,
        sub: u8,
        data: &[u8],
    ) -> Result<(), SdoError> {
        let t = self.last_frame_at;
        self.drives[i].sdo.reset();
        let f = self.drives[i].sdo.download(index, sub, data, t)?;
        let node = self.drives[i].id;
        let send = |bus: &mut B, f: &CanFrame| bus.send(f).and_then(|_| bus.flush());
        send(&mut self.bus, &f).map_err(|_| SdoError::Timeout { index, sub })?;
        let hb_every = self.cfg.master_heartbeat.as_millis().max(1) as u64;
        for ms in 0..self.cfg.sdo_timeout.as_millis().max(1) as u64 {
            while let Ok(Some(r)) = self.bus.recv() {
                if classify(&r) != CanOpenFrame::SdoResponse(node) {
                    continue;
                }
                match self.drives[i].sdo.on_response(&r, t) {
                    SdoProgress::Done => {
                        self.can.sdo_transfers += 1;
                        return Ok(());
                    }
                    SdoProgress::Send(next) => {
                        let _ = send(&mut self.bus, &next);
                    }
                    SdoProgress::Failed { error, .. } => {
                        self.can.sdo_aborts += 1;
                        return Err(error);
                    }
                    SdoProgress::Ignored => {}
                }
            }
            if let Some(master) = self.master
                && ms % hb_every == 0
                && ms > 0
                && self
                    .bus
                    .send(&encode_heartbeat(master, NmtState::Operational))
                    .unwrap_or(false)
            {
                self.can.master_heartbeats += 1;
                let _ = self.bus.flush();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        self.drives[i].sdo.reset();
        self.can.sdo_timeouts += 1;
        Err(SdoError::Timeout { index, sub })
    }

    fn raise(&mut self, e: BaseIoError) {
        match e.fault() {
            Fault::LinkLost => {
                if matches!(e, BaseIoError::Link(_)) {
                    self.stats.link_lost += 1;
                }
            }
            Fault::SafetyStop => self.stats.safety_stops += 1,
            Fault::Protocol => {}
        }
        tracing::warn!(device = %self.device, "{e}");
        self.fault = Some(e);
        self.enabled = false;
        self.command = WheelSpeeds::default();
        self.deadman_tripped = true;
        if !matches!(e, BaseIoError::Link(_)) {
            self.send_zero();
        }
    }
}

impl<B: CanBus> Driver for Cia402Base<B> {
    fn device(&self) -> &str {
        &self.device
    }

    fn update(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        if let Some(e) = self.fault {
            if !matches!(e, BaseIoError::Link(_)) {
                // Keep draining so that the counters stay current; faults are latched.
                for _ in 0..MAX_FRAMES_PER_UPDATE {
                    match self.bus.recv() {
                        Ok(Some(f)) => {
                            let _ = self.on_frame(&f, now);
                        }
                        _ => break,
                    }
                }
                // The host lives: its heartbeat goes on, so that the drives' consumers do not
                // report a dead master while the fault is handled.
                let _ = self.produce(now);
                let _ = self.bus.flush();
            }
            return Err(e);
        }
        match self.step(now) {
            Ok(()) => Ok(()),
            Err(e) => {
                self.raise(e);
                Err(e)
            }
        }
    }

    fn latched_error(&self) -> Option<BaseIoError> {
        self.fault
    }

    fn reconnect(&mut self, now: Timestamp) -> Result<(), DeviceError> {
        if matches!(self.fault, Some(BaseIoError::Link(_))) {
            self.bus.reopen()?;
        }
        for d in &mut self.drives {
            d.restart(now);
        }
        self.baseline = None;
        self.wheels = WheelSpeeds::default();
        self.command = WheelSpeeds::default();
        self.fault = None;
        self.enabled = false;
        self.deadman_tripped = true;
        self.last_command = now;
        self.last_frame_at = now;
        self.silent = false;
        self.next_heartbeat = now;
        self.next_sync = now;
        self.stats.reconnects += 1;
        tracing::info!(device = %self.device, "bring-up restarted");
        Ok(())
    }

    /// Releases the drives in order: Shutdown (0x06) with target 0; each drive's heartbeat
    /// consumer entry for the master cleared (so that the master's silence from now on is not
    /// a lost host); NMT pre-operational; the master's heartbeat stops.
    fn shutdown(&mut self) -> Result<(), DeviceError> {
        for i in 0..2 {
            let d = &self.drives[i];
            if matches!(d.stage, Stage::Enabling { .. } | Stage::Enabled) {
                let f = self.rpdo_frame(i, command::SHUTDOWN, 0);
                self.bus.send(&f).map_err(|error| DeviceError::Write {
                    device: self.device.clone(),
                    error,
                })?;
                self.can.rpdos_sent += 1;
            }
        }
        self.sync_now().map_err(|error| DeviceError::Write {
            device: self.device.clone(),
            error,
        })?;
        for i in 0..2 {
            if let Some((sub, _)) = self.drives[i].caps.consumer
                && self
                    .fault
                    .is_none_or(|e| !matches!(e, BaseIoError::Link(_)))
            {
                match self.sdo_write_blocking(i, 0x1016, sub, &[0; 4]) {
                    Ok(()) => self.drives[i].caps.consumer = None,
                    Err(e) => tracing::warn!(
                        device = %self.device,
                        node = %self.drives[i].id,
                        "the heartbeat consumer was not cleared: {e}"
                    ),
                }
            }
        }
        for i in 0..2 {
            let id = self.drives[i].id;
            self.bus
                .send(&encode_nmt(NmtCommand::EnterPreOperational, Some(id)))
                .map_err(|error| DeviceError::Write {
                    device: self.device.clone(),
                    error,
                })?;
            self.can.nmt_sent += 1;
            let d = &mut self.drives[i];
            d.stage = Stage::Released;
            d.cw = command::SHUTDOWN;
            d.target = 0;
        }
        self.enabled = false;
        self.silent = true;
        self.command = WheelSpeeds::default();
        // Cold path: give the link a moment if its output is full.
        for _ in 0..200 {
            self.bus.flush().map_err(|error| DeviceError::Write {
                device: self.device.clone(),
                error,
            })?;
            if self.bus.tx_pending() == 0 {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Err(DeviceError::Write {
            device: self.device.clone(),
            error: LinkIoError::Os(nix::libc::EAGAIN),
        })
    }

    fn link_stats(&self) -> LinkStats {
        let b = self.bus.stats();
        LinkStats {
            bytes_received: b.bytes_received,
            bytes_sent: b.bytes_sent,
            frames_ok: b.frames_received.saturating_sub(self.can.bad_length),
            truncated: b.truncated,
            malformed: b.malformed + b.fd_frames_dropped + self.can.bad_length,
            garbage_bytes: b.garbage_bytes,
            bytes_discarded: b.bytes_discarded,
            rx_overflow: b.rx_overflow,
            tx_dropped: b.tx_dropped,
            ..self.stats
        }
    }

    fn fault_report(&self) -> Option<DeviceError> {
        self.fault.map(|error| DeviceError::Fault {
            device: self.device.clone(),
            error,
            last_rejected: self.bus.last_rejected(),
        })
    }
}

impl<B: CanBus> MobileBase for Cia402Base<B> {
    fn set_twist(&mut self, twist: Twist, now: Timestamp) -> Result<(), BaseCommandError> {
        self.command = check_twist(twist, &self.limits(), self.fault, &mut self.stats)?;
        self.last_command = now;
        self.deadman_tripped = false;
        Ok(())
    }

    fn stop(&mut self, now: Timestamp) {
        self.command = WheelSpeeds::default();
        self.last_command = now;
    }

    fn odometry(&self) -> Odometry {
        Odometry {
            pose: self.pose,
            twist: self.wheels.to_twist(self.cfg.wheel_base),
            stamp: self.odometry_stamp,
        }
    }

    fn reset_odometry(&mut self, pose: Pose2D) {
        self.pose = pose;
    }

    fn wheel_speeds(&self) -> WheelSpeeds {
        self.wheels
    }

    fn limits(&self) -> BaseLimits {
        BaseLimits::differential(self.cfg.wheel_base, self.cfg.max_wheel_speed)
    }
}

impl<B: CanBus> Bumpers for Cia402Base<B> {
    /// Drives have no bumpers: nothing is ever pressed.
    fn bumpers(&self) -> BumperState {
        BumperState {
            stamp: self.odometry_stamp,
            ..BumperState::default()
        }
    }
}

impl<B: CanBus> Battery for Cia402Base<B> {
    /// Drives report no battery: zeros, capacity 0 (unknown).
    fn battery(&self) -> BatteryState {
        BatteryState {
            stamp: self.odometry_stamp,
            ..BatteryState::default()
        }
    }
}

/// The hints of the configured EDS file, or none.
fn hints_of(cfg: &Cia402Config, device: &str) -> Result<OdHints, DeviceError> {
    match &cfg.eds {
        Some(p) => OdHints::from_eds_file(p, device),
        None => Ok(OdHints::default()),
    }
}

impl<B: CanBus> Drop for Cia402Base<B> {
    /// Dropping the driver sends target velocity 0 (best effort); the drives' RPDO deadline
    /// monitoring then disables them once no master refreshes them. [`Driver::shutdown`]
    /// releases them explicitly.
    fn drop(&mut self) {
        self.send_zero();
    }
}
