//! A simulated ODrive axis, written from the CAN Simple protocol documentation (firmware 0.5.6
//! and 0.6.x), for tests and bring-up without hardware. The third-party mock of the PyPI package
//! `odrive-can` is the cross-check (see `test-kit/peers/odrive_mock_peer.py`); this simulator
//! also does what that mock cannot: real values in answers to remote frames, axis errors,
//! Estop, Clear_Errors, a watchdog, the 0.5 heartbeat layout.
//!
//! - **States**: IDLE at power-up; Set_Axis_State CLOSED_LOOP_CONTROL arms the axis after
//!   [`AxisSimConfig::arming_delay`] (refused with an axis error when it is not calibrated, or
//!   while an error is active); IDLE disarms; any other state request is an INVALID_STATE
//!   error.
//! - **Control**: in closed-loop velocity control the velocity follows Set_Input_Vel at once
//!   (input mode PASSTHROUGH) or at [`AxisSimConfig::vel_ramp_rate`] (VEL_RAMP); otherwise it is
//!   zero. The position integrates the velocity (f64 inside, f32 on the wire).
//! - **Messages**: heartbeat every [`AxisSimConfig::heartbeat_period`], encoder estimates every
//!   [`AxisSimConfig::encoder_period`]; remote frames of Heartbeat, Get_Encoder_Estimates,
//!   Get_Bus_Voltage_Current, and (0.6) Get_Error and Get_Version are answered with the real
//!   values. Data frames of the wrong length are ignored and counted, as the firmware does.
//! - **Errors**: Estop sets ESTOP_REQUESTED and disarms; [`AxisSim::inject_error`] sets error
//!   bits and disarms; Clear_Errors clears them. The watchdog (off by default) disarms with
//!   WATCHDOG_TIMER_EXPIRED when no frame for the axis arrives in time (fw 0.5 feeds it on every
//!   frame addressed to the node).

use std::time::Duration;

use cris::Timestamp;
use cris::can::{CanFrame, CanId};
use cris::odrive::Firmware;
use cris::odrive::codec::{
    self, Heartbeat, INPUT_PASSTHROUGH, INPUT_VEL_RAMP, VELOCITY_CONTROL, axis_state, cmd,
    estop_requested_bit, watchdog_bit,
};

use crate::node::{NodeBus, NodeServer, Out, SimNode};

/// Configuration of a simulated axis.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisSimConfig {
    /// The node id (0..63).
    pub node: u8,
    /// The firmware generation to speak.
    pub firmware: Firmware,
    /// Heartbeat period (ODrive default 100 ms).
    pub heartbeat_period: Duration,
    /// Encoder estimate period (ODrive default 10 ms).
    pub encoder_period: Duration,
    /// Time from a closed-loop request to closed-loop control.
    pub arming_delay: Duration,
    /// The velocity ramp of input mode VEL_RAMP \[turns/s²\].
    pub vel_ramp_rate: f64,
    /// The position at power-up \[turns\].
    pub initial_position: f64,
    /// The DC bus voltage \[V\] and current \[A\].
    pub bus: (f32, f32),
    /// Whether the motor and encoder are calibrated (otherwise closed loop is refused).
    pub calibrated: bool,
    /// The watchdog timeout (`None`: off, the ODrive default).
    pub watchdog: Option<Duration>,
}

impl Default for AxisSimConfig {
    fn default() -> Self {
        AxisSimConfig {
            node: 0,
            firmware: Firmware::V06,
            heartbeat_period: Duration::from_millis(100),
            encoder_period: Duration::from_millis(10),
            arming_delay: Duration::from_millis(20),
            vel_ramp_rate: 10.0,
            initial_position: 0.0,
            bus: (24.0, 0.8),
            calibrated: true,
            watchdog: None,
        }
    }
}

/// Counters of a simulated axis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AxisSimCounters {
    /// Frames for this node.
    pub frames_received: u64,
    /// Frames of the wrong length (ignored).
    pub bad_frames: u64,
    /// Heartbeats sent.
    pub heartbeats: u64,
    /// Encoder estimates sent (cyclic and answered).
    pub estimates: u64,
    /// Remote frames answered.
    pub requests_answered: u64,
    /// Set_Axis_State received.
    pub state_requests: u64,
    /// Set_Input_Vel received.
    pub setpoints: u64,
    /// Clear_Errors received.
    pub clear_errors: u64,
    /// Estop received.
    pub estops: u64,
    /// Watchdog expiries.
    pub watchdog_expired: u64,
}

/// A copy of a simulated axis's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisSimSnapshot {
    /// The node id.
    pub node: u8,
    /// The axis state.
    pub state: u8,
    /// Axis_Error.
    pub axis_error: u32,
    /// Control mode.
    pub control_mode: i32,
    /// Input mode.
    pub input_mode: i32,
    /// The last Set_Input_Vel \[turns/s\].
    pub input_vel: f32,
    /// The velocity \[turns/s\].
    pub velocity: f64,
    /// The position \[turns\].
    pub position: f64,
    /// Counters.
    pub counters: AxisSimCounters,
}

/// One simulated ODrive axis. Time is passed in; frames go out through a callback.
#[derive(Clone, Debug)]
pub struct AxisSim {
    cfg: AxisSimConfig,
    state: u8,
    axis_error: u32,
    control_mode: i32,
    input_mode: i32,
    input_vel: f32,
    velocity: f64,
    position: f64,
    arming_at: Option<Timestamp>,
    last_step: Option<Timestamp>,
    next_heartbeat: Timestamp,
    next_estimate: Timestamp,
    last_frame: Option<Timestamp>,
    silent: bool,
    counters: AxisSimCounters,
}

impl AxisSim {
    /// An axis; `None` if the node id is not 0..63.
    pub fn new(cfg: AxisSimConfig) -> Option<AxisSim> {
        if cfg.node > codec::MAX_NODE {
            return None;
        }
        Some(AxisSim {
            state: axis_state::IDLE,
            axis_error: 0,
            control_mode: VELOCITY_CONTROL,
            input_mode: INPUT_PASSTHROUGH,
            input_vel: 0.0,
            velocity: 0.0,
            position: cfg.initial_position,
            arming_at: None,
            last_step: None,
            next_heartbeat: Timestamp::ZERO,
            next_estimate: Timestamp::ZERO,
            last_frame: None,
            silent: false,
            counters: AxisSimCounters::default(),
            cfg,
        })
    }

    /// A copy of the state.
    pub fn snapshot(&self) -> AxisSimSnapshot {
        AxisSimSnapshot {
            node: self.cfg.node,
            state: self.state,
            axis_error: self.axis_error,
            control_mode: self.control_mode,
            input_mode: self.input_mode,
            input_vel: self.input_vel,
            velocity: self.velocity,
            position: self.position,
            counters: self.counters,
        }
    }

    /// An error occurs (bits of the firmware's table): the axis disarms to IDLE.
    pub fn inject_error(&mut self, bits: u32) {
        self.axis_error |= bits;
        self.disarm();
    }

    /// Plays dead (sends nothing, ignores everything) or comes back.
    pub fn set_silent(&mut self, silent: bool) {
        self.silent = silent;
    }

    fn disarm(&mut self) {
        self.state = axis_state::IDLE;
        self.arming_at = None;
        self.velocity = 0.0;
    }

    fn emit(&mut self, out: Out<'_>, f: CanFrame) {
        if !self.silent {
            out(f);
        }
    }

    fn heartbeat(&self) -> Heartbeat {
        Heartbeat {
            axis_error: self.axis_error,
            state: self.state,
            trajectory_done: true,
            ..Heartbeat::default()
        }
    }

    fn send_estimates(&mut self, out: Out<'_>) {
        self.counters.estimates += 1;
        let f = codec::encode_encoder_estimates(
            self.cfg.node,
            self.position as f32,
            self.velocity as f32,
        );
        self.emit(out, f);
    }

    fn expected_len(&self, command: u8) -> Option<usize> {
        Some(match command {
            cmd::ESTOP => 0,
            cmd::CLEAR_ERRORS => match self.cfg.firmware {
                Firmware::V05 => 0,
                Firmware::V06 => 1,
            },
            cmd::SET_AXIS_STATE
            | cmd::SET_CONTROLLER_MODE
            | cmd::SET_INPUT_VEL
            | cmd::SET_LIMITS => 8,
            _ => return None,
        })
    }

    fn answer(&mut self, command: u8, out: Out<'_>) {
        let node = self.cfg.node;
        let f = match (command, self.cfg.firmware) {
            (cmd::HEARTBEAT, fw) => self.heartbeat().encode(node, fw),
            (cmd::GET_ENCODER_ESTIMATES, _) => {
                self.send_estimates(out);
                self.counters.requests_answered += 1;
                return;
            }
            (cmd::GET_BUS_VOLTAGE_CURRENT, _) => {
                codec::encode_bus_voltage_current(node, self.cfg.bus.0, self.cfg.bus.1)
            }
            (cmd::GET_ERROR, Firmware::V06) => {
                codec::encode_error(node, self.axis_error, self.axis_error)
            }
            (cmd::GET_VERSION, Firmware::V06) => {
                // Protocol 2, hardware 3.6, firmware 0.6.11.
                let id = codec::can_id(node, cmd::GET_VERSION);
                let Some(f) = CanFrame::standard(id, &[2, 3, 6, 0, 0, 6, 11, 0]) else {
                    return;
                };
                f
            }
            _ => return,
        };
        self.counters.requests_answered += 1;
        self.emit(out, f);
    }
}

impl SimNode for AxisSim {
    fn node_id(&self) -> u8 {
        self.cfg.node
    }

    fn boot(&mut self, now: Timestamp, _out: Out<'_>) {
        self.disarm();
        self.next_heartbeat = now;
        self.next_estimate = now;
        self.last_step = Some(now);
    }

    fn step(&mut self, now: Timestamp, out: Out<'_>) {
        let dt = self.last_step.map_or(0.0, |t| now.secs_since(t)).min(10.0);
        self.last_step = Some(now);
        if let Some(t) = self.arming_at
            && now >= t
        {
            self.arming_at = None;
            self.state = axis_state::CLOSED_LOOP_CONTROL;
        }
        if let (Some(w), Some(last)) = (self.cfg.watchdog, self.last_frame)
            && self.state == axis_state::CLOSED_LOOP_CONTROL
            && now.saturating_since(last) > w
        {
            self.counters.watchdog_expired += 1;
            self.inject_error(watchdog_bit(self.cfg.firmware));
        }
        let target = if self.state == axis_state::CLOSED_LOOP_CONTROL
            && self.control_mode == VELOCITY_CONTROL
        {
            f64::from(self.input_vel)
        } else {
            0.0
        };
        self.velocity = match self.input_mode {
            INPUT_VEL_RAMP if self.state == axis_state::CLOSED_LOOP_CONTROL => {
                let step = self.cfg.vel_ramp_rate * dt;
                self.velocity + (target - self.velocity).clamp(-step, step)
            }
            _ => target,
        };
        self.position += self.velocity * dt;
        if now >= self.next_heartbeat {
            self.counters.heartbeats += 1;
            let f = self.heartbeat().encode(self.cfg.node, self.cfg.firmware);
            self.emit(out, f);
            self.next_heartbeat = now + self.cfg.heartbeat_period;
        }
        if now >= self.next_estimate {
            self.send_estimates(out);
            self.next_estimate = now + self.cfg.encoder_period;
        }
    }

    fn receive(&mut self, frame: &CanFrame, now: Timestamp, out: Out<'_>) {
        let CanId::Standard(id) = frame.id() else {
            return;
        };
        let (node, command) = codec::split_id(id);
        if self.silent || node != self.cfg.node {
            return;
        }
        self.counters.frames_received += 1;
        self.last_frame = Some(now);
        if frame.is_remote() {
            self.answer(command, out);
            return;
        }
        let d = frame.data();
        if let Some(n) = self.expected_len(command)
            && d.len() != n
        {
            self.counters.bad_frames += 1;
            return;
        }
        let word = |at: usize| u32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]]);
        match command {
            cmd::SET_AXIS_STATE => {
                self.counters.state_requests += 1;
                match word(0) {
                    1 => self.disarm(),
                    8 if self.axis_error != 0 => {}
                    8 if !self.cfg.calibrated => {
                        // Not calibrated: the request fails with an error.
                        self.axis_error |= 0x1;
                    }
                    8 if self.state != axis_state::CLOSED_LOOP_CONTROL => {
                        self.arming_at = Some(now + self.cfg.arming_delay);
                    }
                    8 => {}
                    _ => self.axis_error |= 0x1,
                }
            }
            cmd::SET_CONTROLLER_MODE => {
                self.control_mode = word(0) as i32;
                self.input_mode = word(4) as i32;
            }
            cmd::SET_INPUT_VEL => {
                self.counters.setpoints += 1;
                self.input_vel = f32::from_bits(word(0));
            }
            cmd::CLEAR_ERRORS => {
                self.counters.clear_errors += 1;
                self.axis_error = 0;
            }
            cmd::ESTOP => {
                self.counters.estops += 1;
                self.inject_error(estop_requested_bit(self.cfg.firmware));
            }
            _ => {}
        }
    }
}

/// Simulated axes on an in-memory bus, on the caller's time line.
pub type OdriveSimBus = NodeBus<AxisSim>;

/// Simulated axes served on a real CAN bus from a thread.
pub type OdriveServer = NodeServer<AxisSim>;

impl NodeBus<AxisSim> {
    /// Two axes with default configuration (firmware `fw`), as nodes `left` and `right`.
    pub fn pair(left: u8, right: u8, fw: Firmware, now: Timestamp) -> OdriveSimBus {
        let axes = [left, right]
            .into_iter()
            .filter_map(|node| {
                AxisSim::new(AxisSimConfig {
                    node,
                    firmware: fw,
                    ..AxisSimConfig::default()
                })
            })
            .collect();
        OdriveSimBus::new(axes, now, "sim-odrive")
    }

    /// A snapshot of the axis `node`.
    pub fn snapshot(&self, node: u8) -> Option<AxisSimSnapshot> {
        self.node(node).map(AxisSim::snapshot)
    }
}

impl NodeServer<AxisSim> {
    /// A snapshot of the axis `node`.
    pub fn snapshot(&self, node: u8) -> Option<AxisSimSnapshot> {
        self.with_node(node, |a| a.snapshot())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_axis_arms_follows_the_setpoint_and_disarms_on_estop() {
        let t0 = Timestamp::from_millis(1000);
        let mut a = AxisSim::new(AxisSimConfig {
            node: 3,
            ..AxisSimConfig::default()
        })
        .unwrap();
        let mut sent = Vec::new();
        a.boot(t0, &mut |f| sent.push(f));
        a.receive(
            &codec::set_axis_state(3, axis_state::CLOSED_LOOP_CONTROL),
            t0,
            &mut |f| sent.push(f),
        );
        a.receive(&codec::set_input_vel(3, 2.0, 0.0), t0, &mut |f| {
            sent.push(f)
        });
        let mut t = t0;
        for _ in 0..100 {
            t += Duration::from_millis(10);
            a.step(t, &mut |f| sent.push(f));
        }
        let s = a.snapshot();
        assert_eq!(s.state, axis_state::CLOSED_LOOP_CONTROL);
        assert_eq!(s.velocity, 2.0);
        // Armed at the step of 20 ms, which integrates its 10 ms: 99 steps at 2 turns/s.
        assert!((s.position - 2.0 * 0.99).abs() < 1e-9, "{s:?}");
        // A frame of the wrong length is ignored.
        a.receive(
            &CanFrame::standard(codec::can_id(3, cmd::SET_INPUT_VEL), &[0; 4]).unwrap(),
            t,
            &mut |f| sent.push(f),
        );
        assert_eq!(a.snapshot().counters.bad_frames, 1);
        a.receive(&codec::estop(3), t, &mut |f| sent.push(f));
        let s = a.snapshot();
        assert_eq!((s.state, s.axis_error), (axis_state::IDLE, 0x200_0000));
        a.receive(&codec::clear_errors(3, Firmware::V06), t, &mut |f| {
            sent.push(f)
        });
        assert_eq!(a.snapshot().axis_error, 0);
        // Remote frames are answered with the real values.
        sent.clear();
        a.receive(
            &codec::request(3, cmd::GET_BUS_VOLTAGE_CURRENT),
            t,
            &mut |f| sent.push(f),
        );
        assert_eq!(
            codec::decode_bus_voltage_current(&sent[0]).unwrap(),
            (24.0, 0.8)
        );
    }
}
