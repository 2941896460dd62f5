//! A differential base over two ODrive axes in closed-loop velocity control.

use std::fmt;
use std::time::Duration;

use crate::can::{CanBus, CanFrame, CanId, CanStats, open_bus};
use crate::error::{BaseCommandError, BaseIoError, DeviceError, Fault, LinkIoError};
use crate::limit::check_twist;
use crate::link::OdriveSpec;
use crate::odrive::codec::{
    self, Firmware, Heartbeat, INPUT_PASSTHROUGH, INPUT_VEL_RAMP, VELOCITY_CONTROL, axis_state, cmd,
};
use crate::odrive::config::OdriveConfig;
use crate::stats::LinkStats;
use crate::time::Timestamp;
use crate::traits::{Battery, Bumpers, Driver, MobileBase};
use crate::types::{
    BaseLimits, BatteryState, BumperState, Odometry, Pose2D, Side, Twist, WheelSpeeds,
};

/// Reads per update at most this many frames (bounds the work of one step).
const MAX_FRAMES_PER_UPDATE: usize = 256;
/// At most this many pending frames are discarded at a restart (a link flooding faster than it
/// is read must not hold the restart forever).
const MAX_STALE_FRAMES: usize = 1 << 16;

/// Counters of the CAN Simple layer, cumulative since the driver was opened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OdriveStats {
    /// Heartbeats received.
    pub heartbeats: u64,
    /// Heartbeat losses.
    pub heartbeat_lost: u64,
    /// Encoder estimates received.
    pub encoder_estimates: u64,
    /// Velocity setpoints sent (Set_Input_Vel).
    pub setpoints_sent: u64,
    /// Axis state requests sent (Set_Axis_State).
    pub state_requests: u64,
    /// Clear_Errors sent.
    pub clear_errors: u64,
    /// Remote frames (Get requests) sent.
    pub requests_sent: u64,
    /// Answers to them received (bus voltage and current, errors).
    pub answers: u64,
    /// Frames of other nodes or commands (not an error).
    pub frames_ignored: u64,
    /// Frames of our axes with the wrong length, or remote where data was expected.
    pub bad_length: u64,
    /// CANopen NMT frames (id 0x000) seen on the bus.
    pub canopen_nmt_seen: u64,
    /// Times both axes reached closed-loop control.
    pub enables: u64,
    /// Frames discarded unread when the bring-up restarted ([`Driver::reconnect`]): they
    /// described the axes before the restart.
    pub stale_discarded: u64,
}

impl fmt::Display for OdriveStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "heartbeats {} (lost {}), encoder estimates {}, setpoints sent {}, state requests {}, \
             clear errors {}, requests {} (answered {}), ignored frames {}, bad length {}, \
             CANopen NMT seen {}, enables {}, stale frames discarded at a restart {}",
            self.heartbeats,
            self.heartbeat_lost,
            self.encoder_estimates,
            self.setpoints_sent,
            self.state_requests,
            self.clear_errors,
            self.requests_sent,
            self.answers,
            self.frames_ignored,
            self.bad_length,
            self.canopen_nmt_seen,
            self.enables,
            self.stale_discarded
        )
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    /// Nothing sent yet.
    Start,
    /// Closed-loop control requested; waiting for the heartbeat to report it.
    Arming { since: Timestamp, asked: Timestamp },
    /// In closed-loop control: following the velocity command.
    Enabled,
    /// Released (IDLE requested).
    Released,
}

#[derive(Clone, Copy, Debug)]
struct Axis {
    node: u8,
    side: Side,
    inverted: bool,
    stage: Stage,
    heartbeat: Option<Heartbeat>,
    heartbeat_at: Option<Timestamp>,
    heartbeat_expired: bool,
    position: Option<f32>,
    velocity: f32,
    encoder_at: Timestamp,
    setpoint: f32,
    sent: Option<f32>,
    sent_at: Timestamp,
    last_error: Option<(u32, u32)>,
}

impl Axis {
    fn new(node: u8, side: Side, inverted: bool, now: Timestamp) -> Self {
        Axis {
            node,
            side,
            inverted,
            stage: Stage::Start,
            heartbeat: None,
            heartbeat_at: None,
            heartbeat_expired: false,
            position: None,
            velocity: 0.0,
            encoder_at: now,
            setpoint: 0.0,
            sent: None,
            sent_at: now,
            last_error: None,
        }
    }

    fn sign(&self) -> f64 {
        if self.inverted { -1.0 } else { 1.0 }
    }

    fn restart(&mut self, now: Timestamp) {
        *self = Axis::new(self.node, self.side, self.inverted, now);
    }
}

/// The driver's view of one axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisInfo {
    /// The CAN Simple node id.
    pub node: u8,
    /// The wheel.
    pub side: Side,
    /// The axis state of the last heartbeat.
    pub state: Option<u8>,
    /// The axis error of the last heartbeat.
    pub axis_error: u32,
    /// The last position estimate \[motor turns\].
    pub position: Option<f32>,
    /// The last velocity estimate \[motor turns/s\].
    pub velocity: f32,
    /// The velocity setpoint last sent \[motor turns/s\].
    pub setpoint: f32,
    /// Whether the axis is in closed-loop control and the driver commands it.
    pub enabled: bool,
    /// The last Get_Error answer (0.6: active errors, disarm reason).
    pub last_error: Option<(u32, u32)>,
}

/// A differential base over two ODrive axes (device strings
/// `odrive:slcan:/dev/ttyACM0@115200#left=0,right=1`, `odrive:socketcan:can0#left=0,right=1`).
///
/// # Bring-up (non-blocking, in [`Driver::update`])
///
/// Per axis: Clear_Errors, Set_Controller_Mode (velocity control; input mode passthrough, or
/// velocity ramp with `ramp=`), Set_Input_Vel 0, Set_Axis_State closed-loop control (repeated
/// every [`OdriveConfig::enable_retry`]); the axis is enabled when its heartbeat reports
/// closed-loop control without an error. The axes must be calibrated already (the ODrive's own
/// startup configuration): the driver does not run calibration sequences.
///
/// # Running
///
/// Set_Input_Vel carries each wheel's velocity in motor turns per second, on change and every
/// [`OdriveConfig::setpoint_refresh`]. Odometry integrates the encoder position estimates
/// (cyclic Get_Encoder_Estimates, 10 ms by default on an ODrive); the twist comes from the
/// velocity estimates. The bus voltage and current are requested by remote frame every
/// [`OdriveConfig::battery_poll`] and reported as the battery. **Deadman**: no velocity command
/// within [`OdriveConfig::deadman_timeout`] sets the setpoints to zero.
///
/// # Faults
///
/// | error                         | fault class  | when                                        |
/// |-------------------------------|--------------|---------------------------------------------|
/// | `HeartbeatLost { node }`      | `LinkLost`   | no heartbeat within the timeout (after the first) |
/// | `EncoderTimeout { node }`     | `LinkLost`   | no encoder estimate while enabled            |
/// | `AxisError { .. }`            | `SafetyStop` | the heartbeat reports an axis error (or, 0.5, an error flag) |
/// | `AxisStateLost { .. }`        | `SafetyStop` | the axis left closed-loop control by itself  |
/// | `ClosedLoopTimeout { .. }`    | `Protocol`   | not in closed-loop control within the enable timeout |
/// | `OdriveNodeZeroOnCanOpen`     | `Protocol`   | a CANopen NMT frame on the bus with an axis at node 0 |
///
/// On a fault the driver sends velocity 0 and latches the error; [`Driver::reconnect`] clears
/// the axes' errors and brings them back to closed-loop control. [`Driver::shutdown`] sends
/// velocity 0 and IDLE. Dropping the driver sends velocity 0.
///
/// # Bumpers
///
/// An ODrive has none: [`Bumpers::bumpers`] reports nothing pressed.
#[derive(Debug)]
pub struct OdriveBase<B: CanBus = Box<dyn CanBus>> {
    bus: B,
    device: String,
    cfg: OdriveConfig,
    axes: [Axis; 2],
    pose: Pose2D,
    baseline: [Option<f32>; 2],
    travel: (f64, f64),
    wheels: WheelSpeeds,
    odometry_stamp: Timestamp,
    command: WheelSpeeds,
    last_command: Timestamp,
    deadman_tripped: bool,
    fault: Option<BaseIoError>,
    last_frame_at: Timestamp,
    enabled: bool,
    battery: BatteryState,
    next_battery: Timestamp,
    stats: LinkStats,
    od: OdriveStats,
}

impl OdriveBase<Box<dyn CanBus>> {
    /// Opens the bus of an `odrive:` device (its options override `cfg`). Cold path; the
    /// bring-up itself runs in [`Driver::update`].
    pub fn open(spec: &OdriveSpec, cfg: OdriveConfig, now: Timestamp) -> Result<Self, DeviceError> {
        let cfg = cfg.with_options(&spec.options);
        cfg.validate(&spec.link.to_string())?;
        let bus = open_bus(&spec.link, cfg.bitrate)?;
        OdriveBase::with_bus(bus, cfg, now)
    }
}

impl<B: CanBus> OdriveBase<B> {
    /// Drives the base over any CAN bus (an slcan adapter, a SocketCAN socket, or an in-memory
    /// bus of simulated axes in tests).
    pub fn with_bus(bus: B, cfg: OdriveConfig, now: Timestamp) -> Result<Self, DeviceError> {
        let device = bus.name().to_owned();
        cfg.validate(&device)?;
        let axes = [
            Axis::new(cfg.left_node, Side::Left, cfg.left_inverted, now),
            Axis::new(cfg.right_node, Side::Right, cfg.right_inverted, now),
        ];
        Ok(OdriveBase {
            bus,
            device,
            axes,
            pose: Pose2D::ORIGIN,
            baseline: [None; 2],
            travel: (0.0, 0.0),
            wheels: WheelSpeeds::default(),
            odometry_stamp: now,
            command: WheelSpeeds::default(),
            last_command: now,
            deadman_tripped: true,
            fault: None,
            last_frame_at: now,
            enabled: false,
            battery: BatteryState::default(),
            next_battery: now,
            stats: LinkStats::default(),
            od: OdriveStats::default(),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &OdriveConfig {
        &self.cfg
    }

    /// Whether both axes are in closed-loop control and follow the velocity command.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// The driver's view of one axis.
    pub fn axis(&self, side: Side) -> AxisInfo {
        let a = &self.axes[side as usize];
        AxisInfo {
            node: a.node,
            side: a.side,
            state: a.heartbeat.map(|h| h.state),
            axis_error: a.heartbeat.map_or(0, |h| h.axis_error),
            position: a.position,
            velocity: a.velocity,
            setpoint: a.setpoint,
            enabled: a.stage == Stage::Enabled,
            last_error: a.last_error,
        }
    }

    /// The CAN Simple counters.
    pub fn odrive_stats(&self) -> OdriveStats {
        self.od
    }

    /// The bus counters.
    pub fn bus_stats(&self) -> CanStats {
        self.bus.stats()
    }

    /// The distance each wheel travelled since the driver was opened \[m\] (left, right;
    /// forward positive), from the position estimates.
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

    fn send(&mut self, f: &CanFrame) -> Result<bool, LinkIoError> {
        self.bus.send(f)
    }

    fn which(&self, node: u8) -> Option<usize> {
        self.axes.iter().position(|a| a.node == node)
    }

    fn on_frame(&mut self, f: &CanFrame, now: Timestamp) -> Result<(), BaseIoError> {
        let CanId::Standard(id) = f.id() else {
            self.od.frames_ignored += 1;
            return Ok(());
        };
        if id == 0x000 && !f.is_remote() && f.data().len() == 2 {
            // A CANopen NMT command: an axis at node 0 takes it as its own command 0.
            self.od.canopen_nmt_seen += 1;
            if let Some(i) = self.which(0) {
                return Err(BaseIoError::OdriveNodeZeroOnCanOpen {
                    node: self.axes[i].node,
                });
            }
            return Ok(());
        }
        let (node, command) = codec::split_id(id);
        let Some(i) = self.which(node) else {
            self.od.frames_ignored += 1;
            return Ok(());
        };
        if f.is_remote() {
            // Requests are the host's business (a second host on the bus); not an answer.
            self.od.frames_ignored += 1;
            return Ok(());
        }
        let fw = self.cfg.firmware;
        match command {
            cmd::HEARTBEAT => {
                let Ok(h) = Heartbeat::decode(f, fw) else {
                    self.od.bad_length += 1;
                    return Ok(());
                };
                self.od.heartbeats += 1;
                let a = &mut self.axes[i];
                a.heartbeat = Some(h);
                a.heartbeat_at = Some(now);
                a.heartbeat_expired = false;
            }
            cmd::GET_ENCODER_ESTIMATES => {
                let Ok((p, v)) = codec::decode_encoder_estimates(f) else {
                    self.od.bad_length += 1;
                    return Ok(());
                };
                self.od.encoder_estimates += 1;
                let a = &mut self.axes[i];
                a.position = Some(p);
                a.velocity = v;
                a.encoder_at = now;
            }
            cmd::GET_BUS_VOLTAGE_CURRENT => {
                let Ok((v, c)) = codec::decode_bus_voltage_current(f) else {
                    self.od.bad_length += 1;
                    return Ok(());
                };
                self.od.answers += 1;
                self.battery.voltage = f64::from(v);
                // The bus current is what the controller draws: the battery discharges.
                self.battery.current = -f64::from(c);
                self.battery.stamp = now;
            }
            cmd::GET_ERROR if fw == Firmware::V06 => {
                let Ok(e) = codec::decode_error(f) else {
                    self.od.bad_length += 1;
                    return Ok(());
                };
                self.od.answers += 1;
                self.axes[i].last_error = Some(e);
            }
            // Our own commands echoed by a second host, other messages: not ours to read.
            _ => self.od.frames_ignored += 1,
        }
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

    fn turns_per_second(&self, v: f64, a: &Axis) -> f32 {
        (v * a.sign() / self.cfg.metres_per_turn()) as f32
    }

    /// The first frames of the bring-up of axis `i`.
    fn begin(&mut self, i: usize, now: Timestamp) -> Result<(), LinkIoError> {
        let node = self.axes[i].node;
        let fw = self.cfg.firmware;
        let input = if self.cfg.ramp > 0.0 {
            INPUT_VEL_RAMP
        } else {
            INPUT_PASSTHROUGH
        };
        self.send(&codec::clear_errors(node, fw))?;
        self.od.clear_errors += 1;
        self.send(&codec::set_controller_mode(node, VELOCITY_CONTROL, input))?;
        self.send(&codec::set_input_vel(node, 0.0, 0.0))?;
        self.od.setpoints_sent += 1;
        self.send(&codec::set_axis_state(
            node,
            axis_state::CLOSED_LOOP_CONTROL,
        ))?;
        self.od.state_requests += 1;
        let a = &mut self.axes[i];
        a.stage = Stage::Arming {
            since: now,
            asked: now,
        };
        a.encoder_at = now;
        a.sent = Some(0.0);
        a.sent_at = now;
        Ok(())
    }

    fn check_axis(&mut self, i: usize, now: Timestamp) -> Result<(), BaseIoError> {
        let node = self.axes[i].node;
        let fw = self.cfg.firmware;
        {
            let a = &mut self.axes[i];
            if let Some(t) = a.heartbeat_at
                && !a.heartbeat_expired
                && now.saturating_since(t) > self.cfg.heartbeat_timeout
            {
                a.heartbeat_expired = true;
                self.od.heartbeat_lost += 1;
                self.stats.stale += 1;
                return Err(BaseIoError::HeartbeatLost { node });
            }
        }
        let a = self.axes[i];
        let hb = a.heartbeat;
        let error = |h: &Heartbeat| BaseIoError::AxisError {
            node,
            error: h.axis_error,
            flags: h.flags(),
            fw,
        };
        match a.stage {
            Stage::Start => self.begin(i, now)?,
            Stage::Arming { since, asked } => {
                if let Some(h) = hb {
                    if h.has_error() && now.saturating_since(since) > self.cfg.enable_retry {
                        // Clear_Errors went first; an error that stays is real.
                        return Err(error(&h));
                    }
                    if h.state == axis_state::CLOSED_LOOP_CONTROL && !h.has_error() {
                        self.axes[i].stage = Stage::Enabled;
                        self.axes[i].encoder_at = now;
                        return Ok(());
                    }
                }
                if now.saturating_since(since) > self.cfg.enable_timeout {
                    return Err(BaseIoError::ClosedLoopTimeout {
                        node,
                        state: hb.map_or(axis_state::UNDEFINED, |h| h.state),
                    });
                }
                if now.saturating_since(asked) >= self.cfg.enable_retry {
                    self.send(&codec::set_axis_state(
                        node,
                        axis_state::CLOSED_LOOP_CONTROL,
                    ))?;
                    self.od.state_requests += 1;
                    self.axes[i].stage = Stage::Arming { since, asked: now };
                }
            }
            Stage::Enabled => {
                if let Some(h) = hb {
                    if h.has_error() {
                        return Err(error(&h));
                    }
                    if h.state != axis_state::CLOSED_LOOP_CONTROL {
                        return Err(BaseIoError::AxisStateLost {
                            node,
                            state: h.state,
                        });
                    }
                }
                if now.saturating_since(a.encoder_at) > self.cfg.encoder_timeout {
                    self.stats.stale += 1;
                    return Err(BaseIoError::EncoderTimeout { node });
                }
            }
            Stage::Released => {}
        }
        Ok(())
    }

    fn send_setpoints(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        for i in 0..2 {
            let a = self.axes[i];
            if !matches!(a.stage, Stage::Arming { .. } | Stage::Enabled) {
                continue;
            }
            let sp = if self.enabled {
                let v = match a.side {
                    Side::Left => self.command.left,
                    Side::Right => self.command.right,
                };
                self.turns_per_second(v, &a)
            } else {
                0.0
            };
            let due =
                a.sent != Some(sp) || now.saturating_since(a.sent_at) >= self.cfg.setpoint_refresh;
            if due {
                let sent = self.send(&codec::set_input_vel(a.node, sp, 0.0))?;
                let a = &mut self.axes[i];
                a.setpoint = sp;
                if sent {
                    a.sent = Some(sp);
                    a.sent_at = now;
                    self.od.setpoints_sent += 1;
                }
            }
        }
        Ok(())
    }

    fn poll_battery(&mut self, now: Timestamp) -> Result<(), LinkIoError> {
        if self.cfg.battery_poll.is_zero() || now < self.next_battery {
            return Ok(());
        }
        self.next_battery = now + self.cfg.battery_poll;
        let node = self.axes[0].node;
        if self.send(&codec::request(node, cmd::GET_BUS_VOLTAGE_CURRENT))? {
            self.od.requests_sent += 1;
        }
        Ok(())
    }

    fn integrate(&mut self, now: Timestamp) {
        let k = self.cfg.metres_per_turn();
        let (l, r) = (&self.axes[0], &self.axes[1]);
        self.wheels = WheelSpeeds {
            left: f64::from(l.velocity) * k * l.sign(),
            right: f64::from(r.velocity) * k * r.sign(),
        };
        let mut d = [0.0; 2];
        let mut moved = false;
        for (i, di) in d.iter_mut().enumerate() {
            let a = &self.axes[i];
            let Some(p) = a.position else {
                continue;
            };
            match self.baseline[i] {
                None => self.baseline[i] = Some(p),
                Some(b) if b != p => {
                    *di = (f64::from(p) - f64::from(b)) * k * a.sign();
                    self.baseline[i] = Some(p);
                    moved = true;
                }
                Some(_) => {}
            }
        }
        if moved {
            let (dl, dr) = (d[0], d[1]);
            self.pose
                .integrate(0.5 * (dl + dr), (dr - dl) / self.cfg.wheel_base);
            self.travel.0 += dl;
            self.travel.1 += dr;
        }
        self.odometry_stamp = now;
    }

    fn step(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        self.pump_rx(now)?;
        if self.axes.iter().all(|a| a.stage == Stage::Released) {
            self.bus.flush()?;
            return Ok(());
        }
        for i in 0..2 {
            self.check_axis(i, now)?;
        }
        let both = self.axes.iter().all(|a| a.stage == Stage::Enabled);
        if both && !self.enabled {
            self.od.enables += 1;
            tracing::info!(device = %self.device, "both axes in closed-loop control");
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
        self.send_setpoints(now)?;
        self.poll_battery(now)?;
        self.bus.flush()?;
        self.integrate(now);
        Ok(())
    }

    /// Best effort: velocity 0 to both axes now.
    fn send_zero(&mut self) {
        for i in 0..2 {
            let a = self.axes[i];
            if matches!(a.stage, Stage::Arming { .. } | Stage::Enabled)
                && self
                    .bus
                    .send(&codec::set_input_vel(a.node, 0.0, 0.0))
                    .unwrap_or(false)
            {
                self.od.setpoints_sent += 1;
                let a = &mut self.axes[i];
                a.setpoint = 0.0;
                a.sent = Some(0.0);
            }
        }
        let _ = self.bus.flush();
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
            // Ask for the error details (0.6: active errors and disarm reason) for the report.
            if let BaseIoError::AxisError { node, .. } = e
                && self.cfg.firmware == Firmware::V06
                && self
                    .bus
                    .send(&codec::request(node, cmd::GET_ERROR))
                    .unwrap_or(false)
            {
                self.od.requests_sent += 1;
            }
        }
    }
}

impl<B: CanBus> Driver for OdriveBase<B> {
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
        // What is already received describes the axes before the restart: a heartbeat of the
        // closed loop they have left since, say, which would let the bring-up take an axis for
        // enabled and then see it leave (the frames queue up while nobody updates the driver).
        // The bring-up starts from what the axes say after it; the discarded frames are counted.
        for _ in 0..MAX_STALE_FRAMES {
            match self.bus.recv() {
                Ok(Some(_)) => self.od.stale_discarded += 1,
                _ => break,
            }
        }
        for a in &mut self.axes {
            a.restart(now);
        }
        self.baseline = [None; 2];
        self.wheels = WheelSpeeds::default();
        self.command = WheelSpeeds::default();
        self.fault = None;
        self.enabled = false;
        self.deadman_tripped = true;
        self.last_command = now;
        self.last_frame_at = now;
        self.stats.reconnects += 1;
        tracing::info!(device = %self.device, "bring-up restarted");
        Ok(())
    }

    fn shutdown(&mut self) -> Result<(), DeviceError> {
        let write = |device: &str, error| DeviceError::Write {
            device: device.to_owned(),
            error,
        };
        for i in 0..2 {
            let node = self.axes[i].node;
            self.bus
                .send(&codec::set_input_vel(node, 0.0, 0.0))
                .map_err(|e| write(&self.device, e))?;
            self.od.setpoints_sent += 1;
            self.bus
                .send(&codec::set_axis_state(node, axis_state::IDLE))
                .map_err(|e| write(&self.device, e))?;
            self.od.state_requests += 1;
            let a = &mut self.axes[i];
            a.stage = Stage::Released;
            a.setpoint = 0.0;
        }
        self.enabled = false;
        self.command = WheelSpeeds::default();
        // Cold path: give the link a moment if its output is full.
        for _ in 0..200 {
            self.bus.flush().map_err(|e| write(&self.device, e))?;
            if self.bus.tx_pending() == 0 {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Err(write(&self.device, LinkIoError::Os(nix::libc::EAGAIN)))
    }

    fn link_stats(&self) -> LinkStats {
        let b = self.bus.stats();
        LinkStats {
            bytes_received: b.bytes_received,
            bytes_sent: b.bytes_sent,
            frames_ok: b.frames_received.saturating_sub(self.od.bad_length),
            truncated: b.truncated,
            malformed: b.malformed + b.fd_frames_dropped + self.od.bad_length,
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

impl<B: CanBus> MobileBase for OdriveBase<B> {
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

impl<B: CanBus> Bumpers for OdriveBase<B> {
    /// An ODrive has no bumpers: nothing is ever pressed.
    fn bumpers(&self) -> BumperState {
        BumperState {
            stamp: self.odometry_stamp,
            ..BumperState::default()
        }
    }
}

impl<B: CanBus> Battery for OdriveBase<B> {
    /// The DC bus voltage and current of the left axis's board (capacity unknown: 0).
    fn battery(&self) -> BatteryState {
        self.battery
    }
}

impl<B: CanBus> Drop for OdriveBase<B> {
    /// Dropping the driver sends velocity 0 (best effort). [`Driver::shutdown`] also idles the
    /// axes.
    fn drop(&mut self) {
        self.send_zero();
    }
}
