//! The configuration of the CiA 402 base and which wheel a drive turns.

use std::f64::consts::PI;
use std::time::Duration;

use crate::can::DEFAULT_BITRATE;
use crate::can::slcan::Bitrate;
use crate::canopen::cob::NodeId;
use crate::error::DeviceError;
use crate::link::Cia402Options;
pub use crate::types::Side;

/// Configuration of the CiA 402 differential base. The device string's options
/// ([`Cia402Options`]) override the matching fields.
#[derive(Clone, Debug, PartialEq)]
pub struct Cia402Config {
    /// Node id of the left wheel's drive.
    pub left_node: u8,
    /// Node id of the right wheel's drive.
    pub right_node: u8,
    /// Encoder increments per motor revolution (the unit of 0x6064, 0x606C, 0x60FF).
    pub counts_per_rev: u32,
    /// Motor revolutions per wheel revolution.
    pub gear_ratio: f64,
    /// Wheel diameter \[m\].
    pub wheel_diameter: f64,
    /// Distance between the wheels' contact points \[m\].
    pub wheel_base: f64,
    /// Whether the left drive counts backwards (its positive direction drives the robot back).
    pub left_inverted: bool,
    /// Whether the right drive counts backwards (the usual case for a mirrored motor).
    pub right_inverted: bool,
    /// Wheel ground speed limit \[m/s\].
    pub max_wheel_speed: f64,
    /// CAN bitrate of an slcan adapter \[bit/s\] (a SocketCAN interface is set up by the system).
    pub bitrate: u32,
    /// Deadman: no velocity command within this time sets the target velocity to zero.
    pub deadman_timeout: Duration,
    /// The drives' heartbeat period (written to 0x1017).
    pub heartbeat_period: Duration,
    /// Heartbeat consumer timeout: no heartbeat within this time is a lost node.
    pub heartbeat_timeout: Duration,
    /// SDO response timeout during the bring-up.
    pub sdo_timeout: Duration,
    /// Both drives must reach Operation enabled within this time of their NMT start.
    pub enable_timeout: Duration,
    /// The drives send their TPDOs (status, position, velocity) at this period (event timer).
    pub tpdo_period: Duration,
    /// No TPDO within this time (while the drive runs) is a lost node.
    pub pdo_timeout: Duration,
    /// The controlword/target RPDO is re-sent at this interval even when unchanged.
    pub rpdo_refresh: Duration,
    /// RPDO deadline monitoring written to the drives (0x1400:5): a drive that gets no RPDO
    /// for this long stops with an EMCY (the host died). Zero: not configured.
    pub rpdo_deadline: Duration,
    /// An slcan line with no new byte for this long is dropped as truncated.
    pub frame_gap: Duration,
    /// Read the drives' names (0x1008, segmented SDO) during the bring-up.
    pub read_device_name: bool,
    /// The master's node id (1..127): its heartbeat goes out on 0x700 + it, and the drives'
    /// heartbeat consumers (0x1016) watch it.
    pub master_node: u8,
    /// The master's heartbeat period (zero: no heartbeat, and no consumer configured).
    pub master_heartbeat: Duration,
    /// The consumer time written to each drive's 0x1016 entry for the master: a drive that hears
    /// no heartbeat of the master for this long reacts by itself (the host died).
    pub consumer_time: Duration,
    /// The SYNC period (zero: no SYNC, event-driven PDOs). With SYNC the base produces SYNC
    /// (COB-ID 0x080) and configures the PDOs synchronous: RPDO transmission type 1, TPDOs
    /// [`Cia402Config::sync_tx_every`].
    pub sync_period: Duration,
    /// With SYNC, the TPDOs go out every n-th SYNC (transmission type n, 1..240).
    pub sync_tx_every: u8,
    /// The drives' EDS or DCF file: the bring-up then knows which objects exist, which mappings
    /// are fixed and what is mappable before it asks (both drives are of this type).
    pub eds: Option<std::path::PathBuf>,
}

impl Default for Cia402Config {
    fn default() -> Self {
        Cia402Config {
            left_node: 1,
            right_node: 2,
            counts_per_rev: 4096,
            gear_ratio: 10.0,
            wheel_diameter: 0.15,
            wheel_base: 0.40,
            left_inverted: false,
            right_inverted: false,
            max_wheel_speed: 1.0,
            bitrate: DEFAULT_BITRATE,
            deadman_timeout: Duration::from_millis(500),
            heartbeat_period: Duration::from_millis(100),
            heartbeat_timeout: Duration::from_millis(350),
            sdo_timeout: Duration::from_millis(300),
            enable_timeout: Duration::from_secs(2),
            tpdo_period: Duration::from_millis(20),
            pdo_timeout: Duration::from_millis(500),
            rpdo_refresh: Duration::from_millis(100),
            rpdo_deadline: Duration::from_millis(500),
            frame_gap: Duration::from_millis(50),
            read_device_name: true,
            master_node: 0x7F,
            master_heartbeat: Duration::from_millis(100),
            consumer_time: Duration::from_millis(350),
            sync_period: Duration::ZERO,
            sync_tx_every: 1,
            eds: None,
        }
    }
}

impl Cia402Config {
    /// This configuration with the options of a device string applied.
    pub fn with_options(mut self, o: &Cia402Options) -> Self {
        if let Some(v) = o.left {
            self.left_node = v;
        }
        if let Some(v) = o.right {
            self.right_node = v;
        }
        if let Some(v) = o.counts_per_rev {
            self.counts_per_rev = v;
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
        if let Some(v) = o.bitrate {
            self.bitrate = v;
        }
        if let Some(v) = o.invert {
            (self.left_inverted, self.right_inverted) = v.sides();
        }
        if let Some(v) = o.master {
            self.master_node = v;
        }
        if let Some(v) = o.heartbeat_ms {
            self.master_heartbeat = Duration::from_millis(u64::from(v));
        }
        if let Some(v) = o.consumer_ms {
            self.consumer_time = Duration::from_millis(u64::from(v));
        }
        if let Some(v) = o.sync_ms {
            self.sync_period = Duration::from_millis(u64::from(v));
        }
        if let Some(v) = o.sync_tx {
            self.sync_tx_every = v;
        }
        if let Some(v) = &o.eds {
            self.eds = Some(v.clone());
        }
        self
    }

    /// Whether the base produces SYNC and the PDOs are synchronous.
    pub fn sync_enabled(&self) -> bool {
        !self.sync_period.is_zero()
    }

    /// Wheel travel per encoder increment \[m\]: π · diameter / (increments · gear ratio).
    pub fn metres_per_count(&self) -> f64 {
        PI * self.wheel_diameter / (f64::from(self.counts_per_rev) * self.gear_ratio)
    }

    pub(super) fn validate(&self, device: &str) -> Result<(), DeviceError> {
        let bad = |reason: String| DeviceError::Config {
            device: device.to_owned(),
            reason,
        };
        for (name, id) in [
            ("left_node", self.left_node),
            ("right_node", self.right_node),
            ("master_node", self.master_node),
        ] {
            if NodeId::new(id).is_none() {
                return Err(bad(format!("{name} {id} is not a node id (1 to 127)")));
            }
        }
        if self.left_node == self.right_node {
            return Err(bad(format!(
                "left and right drive are the same node ({})",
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
        if self.master_node == self.left_node || self.master_node == self.right_node {
            return Err(bad(format!(
                "the master's node id {} is a drive's: its heartbeat would collide",
                self.master_node
            )));
        }
        if !self.master_heartbeat.is_zero() && self.consumer_time <= self.master_heartbeat {
            return Err(bad(format!(
                "consumer_time ({:?}) must exceed master_heartbeat ({:?})",
                self.consumer_time, self.master_heartbeat
            )));
        }
        if !(1..=240).contains(&self.sync_tx_every) {
            return Err(bad(format!(
                "sync_tx_every {} is not a synchronous transmission type (1..240)",
                self.sync_tx_every
            )));
        }
        if self.counts_per_rev == 0 {
            return Err(bad("counts_per_rev must be positive".into()));
        }
        for (name, d) in [
            ("deadman_timeout", self.deadman_timeout),
            ("heartbeat_period", self.heartbeat_period),
            ("heartbeat_timeout", self.heartbeat_timeout),
            ("sdo_timeout", self.sdo_timeout),
            ("enable_timeout", self.enable_timeout),
            ("tpdo_period", self.tpdo_period),
            ("pdo_timeout", self.pdo_timeout),
            ("rpdo_refresh", self.rpdo_refresh),
            ("frame_gap", self.frame_gap),
        ] {
            if d.is_zero() {
                return Err(bad(format!("{name} must be positive")));
            }
        }
        for (name, d) in [
            ("heartbeat_period", self.heartbeat_period),
            ("tpdo_period", self.tpdo_period),
            ("rpdo_deadline", self.rpdo_deadline),
            ("master_heartbeat", self.master_heartbeat),
            ("consumer_time", self.consumer_time),
            ("sync_period", self.sync_period),
        ] {
            if d.as_millis() > u128::from(u16::MAX) {
                return Err(bad(format!("{name} must be at most 65535 ms")));
            }
        }
        if self.heartbeat_timeout <= self.heartbeat_period {
            return Err(bad(format!(
                "heartbeat_timeout ({:?}) must exceed heartbeat_period ({:?})",
                self.heartbeat_timeout, self.heartbeat_period
            )));
        }
        if !self.rpdo_deadline.is_zero() && self.rpdo_deadline <= self.rpdo_refresh {
            return Err(bad(format!(
                "rpdo_deadline ({:?}) must exceed rpdo_refresh ({:?})",
                self.rpdo_deadline, self.rpdo_refresh
            )));
        }
        if Bitrate::from_bps(self.bitrate).is_none() {
            return Err(bad(format!("{} bit/s is not a CAN bitrate", self.bitrate)));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::DeviceSpec;

    #[test]
    fn configuration_is_checked_and_options_apply() {
        let o =
            DeviceSpec::parse("cia402:socketcan:can0#left=5,right=6,invert=right,gear=20").unwrap();
        let DeviceSpec::Cia402(spec) = o else {
            panic!()
        };
        let c = Cia402Config::default().with_options(&spec.options);
        assert_eq!((c.left_node, c.right_node), (5, 6));
        assert!(!c.left_inverted && c.right_inverted);
        assert_eq!(c.gear_ratio, 20.0);
        let k = c.metres_per_count();
        assert!((k - PI * 0.15 / (4096.0 * 20.0)).abs() < 1e-15);
        let bad = Cia402Config {
            heartbeat_timeout: Duration::from_millis(50),
            ..Cia402Config::default()
        };
        let e = bad.validate("socketcan:can0").unwrap_err().to_string();
        assert!(e.contains("heartbeat_timeout"), "{e}");
        let bad = Cia402Config {
            right_node: 1,
            ..Cia402Config::default()
        };
        let e = bad.validate("socketcan:can0").unwrap_err().to_string();
        assert_eq!(
            e,
            "socketcan:can0: invalid configuration: left and right drive are the same node (1)"
        );
    }
}
