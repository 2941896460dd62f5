//! CAN Simple, the ODrive's CAN protocol (firmware 0.5.x on ODrive 3.6, 0.6.x on ODrive Pro /
//! S1): pure functions from and to [`CanFrame`]s.
//!
//! An 11-bit identifier is `node << 5 | command` (node 0..63, command 0..31); multi-byte values
//! are little endian, floats IEEE-754 `f32`. Every data frame the host sends is 8 bytes (DLC
//! 8), except the ones the firmware's message table declares shorter (Estop; Clear_Errors: 0
//! bytes in 0.5, 1 in 0.6). A *Get* message is answered to a remote frame (RTR, sent with DLC
//! 8) of its identifier, or sent cyclically. The heartbeat's last three bytes differ between
//! the versions ([`Heartbeat`]).

use std::fmt;

use crate::can::frame::{CanFrame, CanId};

/// The firmware generation: the heartbeat layout and a few command meanings differ.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Firmware {
    /// 0.5.x (ODrive 3.6, open source): heartbeat bytes 5–7 are error flags.
    V05,
    /// 0.6.x (ODrive Pro, S1, Micro): heartbeat byte 5 is the procedure result.
    #[default]
    V06,
}

impl Firmware {
    /// `0.5` or `0.6`.
    pub fn as_str(self) -> &'static str {
        match self {
            Firmware::V05 => "0.5",
            Firmware::V06 => "0.6",
        }
    }
}

impl fmt::Display for Firmware {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Command identifiers (the low 5 bits of the CAN id).
pub mod cmd {
    /// 0.6: Get_Version (in 0.5 reserved for CANopen NMT).
    pub const GET_VERSION: u8 = 0x00;
    /// Heartbeat (ODrive → host, cyclic).
    pub const HEARTBEAT: u8 = 0x01;
    /// Estop: the axis disarms with `ESTOP_REQUESTED`.
    pub const ESTOP: u8 = 0x02;
    /// 0.6: Get_Error (active errors, disarm reason); 0.5: Get_Motor_Error.
    pub const GET_ERROR: u8 = 0x03;
    /// Set_Axis_State (u32 requested state).
    pub const SET_AXIS_STATE: u8 = 0x07;
    /// Get_Encoder_Estimates (f32 position \[rev\], f32 velocity \[rev/s\]).
    pub const GET_ENCODER_ESTIMATES: u8 = 0x09;
    /// Set_Controller_Mode (i32 control mode, i32 input mode).
    pub const SET_CONTROLLER_MODE: u8 = 0x0B;
    /// Set_Input_Vel (f32 velocity \[rev/s\], f32 torque feed-forward \[Nm\]).
    pub const SET_INPUT_VEL: u8 = 0x0D;
    /// Set_Limits (f32 velocity limit \[rev/s\], f32 current limit \[A\]).
    pub const SET_LIMITS: u8 = 0x0F;
    /// Get_Bus_Voltage_Current (f32 V, f32 A).
    pub const GET_BUS_VOLTAGE_CURRENT: u8 = 0x17;
    /// Clear_Errors.
    pub const CLEAR_ERRORS: u8 = 0x18;
}

/// Axis states.
pub mod axis_state {
    /// Undefined.
    pub const UNDEFINED: u8 = 0;
    /// Idle: the motor is not driven.
    pub const IDLE: u8 = 1;
    /// Running the startup sequence.
    pub const STARTUP_SEQUENCE: u8 = 2;
    /// Full calibration.
    pub const FULL_CALIBRATION_SEQUENCE: u8 = 3;
    /// Motor calibration.
    pub const MOTOR_CALIBRATION: u8 = 4;
    /// Encoder index search.
    pub const ENCODER_INDEX_SEARCH: u8 = 6;
    /// Encoder offset calibration.
    pub const ENCODER_OFFSET_CALIBRATION: u8 = 7;
    /// Closed-loop control: the controller follows the input.
    pub const CLOSED_LOOP_CONTROL: u8 = 8;
}

/// The name of an axis state.
pub fn axis_state_name(s: u8) -> &'static str {
    match s {
        0 => "UNDEFINED",
        1 => "IDLE",
        2 => "STARTUP_SEQUENCE",
        3 => "FULL_CALIBRATION_SEQUENCE",
        4 => "MOTOR_CALIBRATION",
        5 => "SENSORLESS_CONTROL",
        6 => "ENCODER_INDEX_SEARCH",
        7 => "ENCODER_OFFSET_CALIBRATION",
        8 => "CLOSED_LOOP_CONTROL",
        9 => "LOCKIN_SPIN",
        10 => "ENCODER_DIR_FIND",
        11 => "HOMING",
        12 => "ENCODER_HALL_POLARITY_CALIBRATION",
        13 => "ENCODER_HALL_PHASE_CALIBRATION",
        14 => "ANTICOGGING_CALIBRATION",
        _ => "(unknown state)",
    }
}

/// Control mode 2: velocity control.
pub const VELOCITY_CONTROL: i32 = 2;
/// Input mode 1: passthrough (the setpoint at once).
pub const INPUT_PASSTHROUGH: i32 = 1;
/// Input mode 2: velocity ramp (the setpoint at the configured ramp rate).
pub const INPUT_VEL_RAMP: i32 = 2;

/// The highest node id (6 bits).
pub const MAX_NODE: u8 = 0x3F;

/// The CAN identifier of `command` for `node`.
pub const fn can_id(node: u8, command: u8) -> u16 {
    ((node as u16 & 0x3F) << 5) | (command as u16 & 0x1F)
}

/// (node, command) of a standard identifier.
pub const fn split_id(id: u16) -> (u8, u8) {
    (((id >> 5) & 0x3F) as u8, (id & 0x1F) as u8)
}

fn frame8(node: u8, command: u8, a: [u8; 4], b: [u8; 4]) -> CanFrame {
    let mut d = [0u8; 8];
    d[..4].copy_from_slice(&a);
    d[4..].copy_from_slice(&b);
    CanFrame::std(can_id(node, command), &d)
}

/// Set_Axis_State(`state`).
pub fn set_axis_state(node: u8, state: u8) -> CanFrame {
    frame8(
        node,
        cmd::SET_AXIS_STATE,
        u32::from(state).to_le_bytes(),
        [0; 4],
    )
}

/// Set_Controller_Mode(`control`, `input`).
pub fn set_controller_mode(node: u8, control: i32, input: i32) -> CanFrame {
    frame8(
        node,
        cmd::SET_CONTROLLER_MODE,
        control.to_le_bytes(),
        input.to_le_bytes(),
    )
}

/// Set_Input_Vel(`vel` rev/s, `torque_ff` Nm).
pub fn set_input_vel(node: u8, vel: f32, torque_ff: f32) -> CanFrame {
    frame8(
        node,
        cmd::SET_INPUT_VEL,
        vel.to_le_bytes(),
        torque_ff.to_le_bytes(),
    )
}

/// Set_Limits(`vel_limit` rev/s, `current_limit` A).
pub fn set_limits(node: u8, vel_limit: f32, current_limit: f32) -> CanFrame {
    frame8(
        node,
        cmd::SET_LIMITS,
        vel_limit.to_le_bytes(),
        current_limit.to_le_bytes(),
    )
}

/// Clear_Errors: no data in 0.5, one byte (identify = 0) in 0.6.
pub fn clear_errors(node: u8, fw: Firmware) -> CanFrame {
    let data: &[u8] = match fw {
        Firmware::V05 => &[],
        Firmware::V06 => &[0],
    };
    CanFrame::std(can_id(node, cmd::CLEAR_ERRORS), data)
}

/// Estop (no data).
pub fn estop(node: u8) -> CanFrame {
    CanFrame::std(can_id(node, cmd::ESTOP), &[])
}

/// A request (remote frame, DLC 8) for the Get message `command`.
pub fn request(node: u8, command: u8) -> CanFrame {
    // An 11-bit id and DLC 8 always make a valid remote frame.
    CanFrame::remote(CanId::Standard(can_id(node, command)), 8)
        .unwrap_or_else(|_| CanFrame::std(can_id(node, command), &[]))
}

/// A decoding failure (the frame is counted, never trusted).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum OdriveDecodeError {
    /// Not 8 data bytes.
    Length {
        /// The bytes present.
        got: usize,
    },
    /// A remote frame where data was expected.
    Remote,
}

fn data8(f: &CanFrame) -> Result<[u8; 8], OdriveDecodeError> {
    if f.is_remote() {
        return Err(OdriveDecodeError::Remote);
    }
    let d = f.data();
    if d.len() != 8 {
        return Err(OdriveDecodeError::Length { got: d.len() });
    }
    let mut a = [0u8; 8];
    a.copy_from_slice(d);
    Ok(a)
}

fn u32_at(d: &[u8; 8], at: usize) -> u32 {
    u32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]])
}

fn f32_at(d: &[u8; 8], at: usize) -> f32 {
    f32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]])
}

/// A heartbeat (command 0x01).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Heartbeat {
    /// Axis_Error (bits of the firmware version's error table).
    pub axis_error: u32,
    /// Axis_State.
    pub state: u8,
    /// 0.5: motor error flag (byte 5 bit 0).
    pub motor_error: bool,
    /// 0.5: encoder error flag (byte 6 bit 0).
    pub encoder_error: bool,
    /// 0.5: controller error flag (byte 7 bit 0).
    pub controller_error: bool,
    /// 0.6: procedure result (byte 5: 0 success, 1 busy, 2 cancelled, 3 disarmed, ...).
    pub procedure_result: u8,
    /// Trajectory done (0.5: byte 7 bit 7; 0.6: byte 6 bit 0).
    pub trajectory_done: bool,
}

impl Heartbeat {
    /// Decodes a heartbeat of firmware `fw`.
    pub fn decode(f: &CanFrame, fw: Firmware) -> Result<Heartbeat, OdriveDecodeError> {
        let d = data8(f)?;
        let mut h = Heartbeat {
            axis_error: u32_at(&d, 0),
            state: d[4],
            ..Heartbeat::default()
        };
        match fw {
            Firmware::V05 => {
                h.motor_error = d[5] & 1 != 0;
                h.encoder_error = d[6] & 1 != 0;
                h.controller_error = d[7] & 1 != 0;
                h.trajectory_done = d[7] & 0x80 != 0;
            }
            Firmware::V06 => {
                h.procedure_result = d[5];
                h.trajectory_done = d[6] & 1 != 0;
            }
        }
        Ok(h)
    }

    /// Encodes it as firmware `fw` sends it (for simulators).
    pub fn encode(&self, node: u8, fw: Firmware) -> CanFrame {
        let mut b = [0u8; 4];
        b[0] = self.state;
        match fw {
            Firmware::V05 => {
                b[1] = u8::from(self.motor_error);
                b[2] = u8::from(self.encoder_error);
                b[3] = u8::from(self.controller_error) | (u8::from(self.trajectory_done) << 7);
            }
            Firmware::V06 => {
                b[1] = self.procedure_result;
                b[2] = u8::from(self.trajectory_done);
            }
        }
        frame8(node, cmd::HEARTBEAT, self.axis_error.to_le_bytes(), b)
    }

    /// Whether the heartbeat reports an error (the axis error, or in 0.5 an error flag).
    pub fn has_error(&self) -> bool {
        self.axis_error != 0 || self.motor_error || self.encoder_error || self.controller_error
    }

    /// The error flags of 0.5 as one byte (bit 0 motor, 1 encoder, 2 controller).
    pub fn flags(&self) -> u8 {
        u8::from(self.motor_error)
            | (u8::from(self.encoder_error) << 1)
            | (u8::from(self.controller_error) << 2)
    }
}

/// Get_Encoder_Estimates (command 0x09): position \[rev\] and velocity \[rev/s\].
pub fn decode_encoder_estimates(f: &CanFrame) -> Result<(f32, f32), OdriveDecodeError> {
    let d = data8(f)?;
    Ok((f32_at(&d, 0), f32_at(&d, 4)))
}

/// Encodes Get_Encoder_Estimates (for simulators).
pub fn encode_encoder_estimates(node: u8, pos: f32, vel: f32) -> CanFrame {
    frame8(
        node,
        cmd::GET_ENCODER_ESTIMATES,
        pos.to_le_bytes(),
        vel.to_le_bytes(),
    )
}

/// Get_Bus_Voltage_Current (command 0x17): V, A.
pub fn decode_bus_voltage_current(f: &CanFrame) -> Result<(f32, f32), OdriveDecodeError> {
    let d = data8(f)?;
    Ok((f32_at(&d, 0), f32_at(&d, 4)))
}

/// Encodes Get_Bus_Voltage_Current (for simulators).
pub fn encode_bus_voltage_current(node: u8, v: f32, a: f32) -> CanFrame {
    frame8(
        node,
        cmd::GET_BUS_VOLTAGE_CURRENT,
        v.to_le_bytes(),
        a.to_le_bytes(),
    )
}

/// 0.6 Get_Error (command 0x03): active errors, disarm reason.
pub fn decode_error(f: &CanFrame) -> Result<(u32, u32), OdriveDecodeError> {
    let d = data8(f)?;
    Ok((u32_at(&d, 0), u32_at(&d, 4)))
}

/// Encodes 0.6 Get_Error (for simulators).
pub fn encode_error(node: u8, active: u32, disarm_reason: u32) -> CanFrame {
    frame8(
        node,
        cmd::GET_ERROR,
        active.to_le_bytes(),
        disarm_reason.to_le_bytes(),
    )
}

/// The names of the axis error bits set in `e` (firmware `fw`'s table), for messages.
pub struct AxisErrors {
    /// The bits.
    pub bits: u32,
    /// The firmware whose table names them.
    pub fw: Firmware,
}

const ERRORS_05: &[(u32, &str)] = &[
    (0x1, "INVALID_STATE"),
    (0x40, "MOTOR_FAILED"),
    (0x80, "SENSORLESS_ESTIMATOR_FAILED"),
    (0x100, "ENCODER_FAILED"),
    (0x200, "CONTROLLER_FAILED"),
    (0x800, "WATCHDOG_TIMER_EXPIRED"),
    (0x1000, "MIN_ENDSTOP_PRESSED"),
    (0x2000, "MAX_ENDSTOP_PRESSED"),
    (0x4000, "ESTOP_REQUESTED"),
    (0x20000, "HOMING_WITHOUT_ENDSTOP"),
    (0x40000, "OVER_TEMP"),
    (0x80000, "UNKNOWN_POSITION"),
];

const ERRORS_06: &[(u32, &str)] = &[
    (0x1, "INITIALIZING"),
    (0x2, "SYSTEM_LEVEL"),
    (0x4, "TIMING_ERROR"),
    (0x8, "MISSING_ESTIMATE"),
    (0x10, "BAD_CONFIG"),
    (0x20, "DRV_FAULT"),
    (0x40, "MISSING_INPUT"),
    (0x100, "DC_BUS_OVER_VOLTAGE"),
    (0x200, "DC_BUS_UNDER_VOLTAGE"),
    (0x400, "DC_BUS_OVER_CURRENT"),
    (0x800, "DC_BUS_OVER_REGEN_CURRENT"),
    (0x1000, "CURRENT_LIMIT_VIOLATION"),
    (0x2000, "MOTOR_OVER_TEMP"),
    (0x4000, "INVERTER_OVER_TEMP"),
    (0x8000, "VELOCITY_LIMIT_VIOLATION"),
    (0x10000, "POSITION_LIMIT_VIOLATION"),
    (0x100_0000, "WATCHDOG_TIMER_EXPIRED"),
    (0x200_0000, "ESTOP_REQUESTED"),
    (0x400_0000, "SPINOUT_DETECTED"),
    (0x800_0000, "BRAKE_RESISTOR_DISARMED"),
    (0x1000_0000, "THERMISTOR_DISCONNECTED"),
    (0x4000_0000, "CALIBRATION_ERROR"),
];

/// The ESTOP_REQUESTED bit of `fw`.
pub fn estop_requested_bit(fw: Firmware) -> u32 {
    match fw {
        Firmware::V05 => 0x4000,
        Firmware::V06 => 0x200_0000,
    }
}

/// The WATCHDOG_TIMER_EXPIRED bit of `fw`.
pub fn watchdog_bit(fw: Firmware) -> u32 {
    match fw {
        Firmware::V05 => 0x800,
        Firmware::V06 => 0x100_0000,
    }
}

impl fmt::Display for AxisErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let table = match self.fw {
            Firmware::V05 => ERRORS_05,
            Firmware::V06 => ERRORS_06,
        };
        let mut rest = self.bits;
        let mut first = true;
        for &(bit, name) in table {
            if self.bits & bit != 0 {
                if !first {
                    f.write_str(" | ")?;
                }
                f.write_str(name)?;
                first = false;
                rest &= !bit;
            }
        }
        if rest != 0 {
            if !first {
                f.write_str(" | ")?;
            }
            write!(f, "0x{rest:X}")?;
        }
        if self.bits == 0 {
            f.write_str("none")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_and_commands_match_the_protocol_documentation() {
        // docs/can-protocol.rst: node 1, Set_Input_Vel → 0x02D.
        assert_eq!(can_id(1, cmd::SET_INPUT_VEL), 0x02D);
        assert_eq!(can_id(1, 0x0C), 0x02C);
        assert_eq!(split_id(0x02D), (1, 0x0D));
        assert_eq!(can_id(0x3F, 0x1F), 0x7FF);
    }

    #[test]
    fn frames_as_recorded_from_the_odrive_can_mock() {
        // The recorded exchange with odrive-can 2.1.0's mock (node 0, firmware 0.6 messages).
        assert_eq!(
            set_controller_mode(0, VELOCITY_CONTROL, INPUT_PASSTHROUGH).to_string(),
            "00B#0200000001000000"
        );
        assert_eq!(
            set_axis_state(0, axis_state::CLOSED_LOOP_CONTROL).to_string(),
            "007#0800000000000000"
        );
        assert_eq!(
            set_input_vel(0, 2.0, 0.0).to_string(),
            "00D#0000004000000000"
        );
        let hb = CanFrame::standard(0x001, &[0, 0, 0, 0, 1, 0, 1, 0]).unwrap();
        let h = Heartbeat::decode(&hb, Firmware::V06).unwrap();
        assert_eq!((h.state, h.axis_error, h.trajectory_done), (1, 0, true));
        assert_eq!(h.encode(0, Firmware::V06), hb);
        let enc =
            CanFrame::standard(0x009, &[0x5B, 0x6F, 0xCF, 0x3D, 0x20, 0xD2, 0x80, 0x3F]).unwrap();
        let (p, v) = decode_encoder_estimates(&enc).unwrap();
        assert!(
            (p - 0.1013).abs() < 1e-4 && (v - 1.0064).abs() < 1e-4,
            "{p} {v}"
        );
        assert_eq!(request(0, cmd::GET_ENCODER_ESTIMATES).to_string(), "009#R8");
        assert_eq!(clear_errors(1, Firmware::V06).to_string(), "038#00");
        assert_eq!(clear_errors(1, Firmware::V05).to_string(), "038#");
        assert_eq!(estop(1).to_string(), "022#");
    }

    #[test]
    fn the_heartbeat_layout_differs_between_versions() {
        // 0.5: flags in bytes 5..7; 0.6: procedure result and trajectory done.
        let f = CanFrame::standard(0x021, &[0x40, 0, 0, 0, 8, 1, 1, 0x81]).unwrap();
        let h = Heartbeat::decode(&f, Firmware::V05).unwrap();
        assert!(h.motor_error && h.encoder_error && h.controller_error && h.trajectory_done);
        assert_eq!(h.flags(), 7);
        assert_eq!(h.encode(1, Firmware::V05), f);
        let h6 = Heartbeat::decode(&f, Firmware::V06).unwrap();
        assert_eq!(h6.procedure_result, 1);
        assert!(h6.trajectory_done && !h6.motor_error);
        assert_eq!(
            Heartbeat::decode(&CanFrame::standard(0x021, &[0; 4]).unwrap(), Firmware::V06),
            Err(OdriveDecodeError::Length { got: 4 })
        );
        assert_eq!(
            AxisErrors {
                bits: 0x4040,
                fw: Firmware::V05
            }
            .to_string(),
            "MOTOR_FAILED | ESTOP_REQUESTED"
        );
        assert_eq!(
            AxisErrors {
                bits: 0x0100_0000 | 0x8000_0000,
                fw: Firmware::V06
            }
            .to_string(),
            "WATCHDOG_TIMER_EXPIRED | 0x80000000"
        );
    }
}
