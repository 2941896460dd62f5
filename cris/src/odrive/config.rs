//! The configuration of the ODrive base.

use std::f64::consts::PI;
use std::time::Duration;

use crate::can::DEFAULT_BITRATE;
use crate::can::slcan::Bitrate;
use crate::error::DeviceError;
use crate::link::OdriveOptions;
use crate::odrive::codec::{Firmware, MAX_NODE};

/// Configuration of the differential base over two ODrive axes. The device string's options
/// ([`OdriveOptions`]) override the matching fields.
#[derive(Clone, Debug, PartialEq)]
pub struct OdriveConfig {
    /// Node id (`axis.config.can.node_id`) of the left wheel's axis, 0..63.
    pub left_node: u8,
    /// Node id of the right wheel's axis.
    pub right_node: u8,
    /// The firmware generation (the heartbeat layout differs).
    pub firmware: Firmware,
    /// Motor turns per wheel turn (1 for hub motors).
    pub gear_ratio: f64,
    /// Wheel diameter \[m\].
    pub wheel_diameter: f64,
    /// Distance between the wheels' contact points \[m\].
    pub wheel_base: f64,
    /// Whether the left axis turns backwards for forward motion.
    pub left_inverted: bool,
    /// Whether the right axis turns backwards for forward motion (mirrored motors).
    pub right_inverted: bool,
    /// Wheel ground speed limit \[m/s\].
    pub max_wheel_speed: f64,
    /// The velocity ramp \[rev/s²\] (input mode VEL_RAMP); 0: passthrough.
    pub ramp: f64,
    /// CAN bitrate of an slcan adapter \[bit/s\].
    pub bitrate: u32,
    /// The bus also carries CANopen: node 0 is refused (its command 0 is CAN id 0x000, the NMT
    /// command), and an NMT frame on the bus with a node-0 axis is a protocol fault.
    pub shared_with_canopen: bool,
    /// Deadman: no velocity command within this time sets the setpoints to zero.
    pub deadman_timeout: Duration,
    /// No heartbeat of an axis within this time (after its first) is a lost axis.
    pub heartbeat_timeout: Duration,
    /// No encoder estimate of an enabled axis within this time is a lost axis.
    pub encoder_timeout: Duration,
    /// Both axes must report closed-loop control within this time of the request.
    pub enable_timeout: Duration,
    /// The closed-loop request is repeated at this interval until the axis reports it.
    pub enable_retry: Duration,
    /// The velocity setpoint is re-sent at this interval even when unchanged (it feeds the
    /// ODrive's watchdog, when one is configured there).
    pub setpoint_refresh: Duration,
    /// The bus voltage and current are requested (remote frame) at this interval; zero: never.
    pub battery_poll: Duration,
    /// An slcan line with no new byte for this long is dropped as truncated.
    pub frame_gap: Duration,
}

impl Default for OdriveConfig {
    fn default() -> Self {
        OdriveConfig {
            left_node: 0,
            right_node: 1,
            firmware: Firmware::V06,
            gear_ratio: 1.0,
            wheel_diameter: 0.165,
            wheel_base: 0.45,
            left_inverted: false,
            right_inverted: true,
            max_wheel_speed: 1.0,
            ramp: 0.0,
            bitrate: DEFAULT_BITRATE,
            shared_with_canopen: false,
            deadman_timeout: Duration::from_millis(500),
            heartbeat_timeout: Duration::from_millis(500),
            encoder_timeout: Duration::from_millis(500),
            enable_timeout: Duration::from_secs(3),
            enable_retry: Duration::from_secs(1),
            setpoint_refresh: Duration::from_millis(100),
            battery_poll: Duration::from_millis(500),
            frame_gap: Duration::from_millis(50),
        }
    }
}

impl OdriveConfig {
    /// This configuration with the options of a device string applied.
    pub fn with_options(mut self, o: &OdriveOptions) -> Self {
        if let Some(v) = o.left {
            self.left_node = v;
        }
        if let Some(v) = o.right {
            self.right_node = v;
        }
        if let Some(v) = o.firmware {
            self.firmware = v;
        }
        if let Some(v) = o.gear_ratio {
            self.gear_ratio = v;
        }
        if let Some(v) = o.wheel_diameter {
            self.wheel_diameter = v;
        }
        if let Some(v) = o.wheel_base {
            self.wheel_base = v;
        }
        if let Some(v) = o.max_wheel_speed {
            self.max_wheel_speed = v;
        }
        if let Some(v) = o.ramp {
            self.ramp = v;
        }
        if let Some(v) = o.bitrate {
            self.bitrate = v;
        }
        if let Some(v) = o.invert {
            (self.left_inverted, self.right_inverted) = v.sides();
        }
        if let Some(v) = o.shared_with_canopen {
            self.shared_with_canopen = v;
        }
        if let Some(v) = o.timeout_ms {
            let t = Duration::from_millis(u64::from(v));
            self.heartbeat_timeout = t;
            self.encoder_timeout = t;
        }
        if let Some(v) = o.enable_ms {
            self.enable_timeout = Duration::from_millis(u64::from(v));
        }
        self
    }

    /// Wheel travel per motor turn \[m\]: π · diameter / gear ratio.
    pub fn metres_per_turn(&self) -> f64 {
        PI * self.wheel_diameter / self.gear_ratio
    }

    pub(super) fn validate(&self, device: &str) -> Result<(), DeviceError> {
        let bad = |reason: String| DeviceError::Config {
            device: device.to_owned(),
            reason,
        };
        for (name, id) in [
            ("left_node", self.left_node),
            ("right_node", self.right_node),
        ] {
            if id > MAX_NODE {
                return Err(bad(format!(
                    "{name} {id} is not a CAN Simple node id (0 to 63)"
                )));
            }
            if id == 0 && self.shared_with_canopen {
                return Err(bad(format!(
                    "{name} 0 on a bus shared with CANopen: its command 0 is CAN id 0x000, the \
                     CANopen NMT command"
                )));
            }
        }
        if self.left_node == self.right_node {
            return Err(bad(format!(
                "left and right axis are the same node ({})",
                self.left_node
            )));
        }
        for (name, v) in [
            ("gear_ratio", self.gear_ratio),
            ("wheel_diameter", self.wheel_diameter),
            ("wheel_base", self.wheel_base),
            ("max_wheel_speed", self.max_wheel_speed),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(format!("{name} must be a positive number, got {v}")));
            }
        }
        if !(self.ramp.is_finite() && self.ramp >= 0.0) {
            return Err(bad(format!(
                "ramp must be 0 or positive, got {}",
                self.ramp
            )));
        }
        for (name, d) in [
            ("deadman_timeout", self.deadman_timeout),
            ("heartbeat_timeout", self.heartbeat_timeout),
            ("encoder_timeout", self.encoder_timeout),
            ("enable_timeout", self.enable_timeout),
            ("enable_retry", self.enable_retry),
            ("setpoint_refresh", self.setpoint_refresh),
            ("frame_gap", self.frame_gap),
        ] {
            if d.is_zero() {
                return Err(bad(format!("{name} must be positive")));
            }
        }
        if Bitrate::from_bps(self.bitrate).is_none() {
            return Err(bad(format!("{} bit/s is not a CAN bitrate", self.bitrate)));
        }
        Ok(())
    }
}
