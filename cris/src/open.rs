//! Opening a robot from a device string.

use crate::cia402::{Cia402Base, Cia402Config};
use crate::create2::{Create2, Create2Config};
use crate::error::DeviceError;
use crate::kobuki::{Kobuki, KobukiConfig};
use crate::link::DeviceSpec;
use crate::odrive::{OdriveBase, OdriveConfig};
use crate::sim::{SimBase, SimConfig};
use crate::time::Timestamp;
use crate::traits::Robot;

/// Configuration for every driver; [`open_robot`] uses the part that matches the device.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RobotConfig {
    /// For `sim`.
    pub sim: SimConfig,
    /// For `create2:...`.
    pub create2: Create2Config,
    /// For `cia402:...` (the device string's options override it).
    pub cia402: Cia402Config,
    /// For `odrive:...` (the device string's options override it).
    pub odrive: OdriveConfig,
    /// For `kobuki:...`.
    pub kobuki: KobukiConfig,
}

/// Opens the robot named by a device string (the profile's `cris_device`: `sim`,
/// `create2:serial:/dev/ttyUSB0@115200`, `create2:/dev/ttyUSB0`,
/// `cia402:slcan:/dev/ttyACM0@1000000#left=2,right=3`, `cia402:socketcan:can0#left=2,right=3`).
/// Cold path.
pub fn open_device(
    device: &str,
    cfg: &RobotConfig,
    now: Timestamp,
) -> Result<Box<dyn Robot>, DeviceError> {
    open_robot(&DeviceSpec::parse(device)?, cfg, now)
}

/// Opens the robot of a parsed device string. Cold path.
pub fn open_robot(
    spec: &DeviceSpec,
    cfg: &RobotConfig,
    now: Timestamp,
) -> Result<Box<dyn Robot>, DeviceError> {
    match spec {
        DeviceSpec::Sim => Ok(Box::new(SimBase::open(cfg.sim.clone(), now)?)),
        DeviceSpec::Create2(link) => Ok(Box::new(Create2::open(link, cfg.create2.clone(), now)?)),
        DeviceSpec::Cia402(c) => Ok(Box::new(Cia402Base::open(c, cfg.cia402.clone(), now)?)),
        DeviceSpec::ODrive(o) => Ok(Box::new(OdriveBase::open(o, cfg.odrive.clone(), now)?)),
        DeviceSpec::Kobuki(link) => Ok(Box::new(Kobuki::open(link, cfg.kobuki.clone(), now)?)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Twist;

    #[test]
    fn opens_sim_and_refuses_the_rest_clearly() {
        let now = Timestamp::from_millis(1);
        let mut r = open_device("sim", &RobotConfig::default(), now).unwrap();
        assert_eq!(r.device(), "sim");
        r.set_twist(Twist::new(0.1, 0.0), now).unwrap();
        r.update(Timestamp::from_millis(100)).unwrap();
        assert!(r.odometry().pose.x > 0.0);
        // This host has no CAN interface of that name: the error names the link.
        let e = open_device("cia402:socketcan:nosuchcan7", &RobotConfig::default(), now)
            .err()
            .unwrap()
            .to_string();
        assert!(e.starts_with("socketcan:nosuchcan7: cannot open:"), "{e}");
        let e = open_device(
            "cia402:slcan:/dev/no-such-adapter#left=2,right=3",
            &RobotConfig::default(),
            now,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.starts_with("slcan:/dev/no-such-adapter@115200: cannot open: No such file"),
            "{e}"
        );
        let e = open_device("odrive:socketcan:nosuchcan7", &RobotConfig::default(), now)
            .err()
            .unwrap()
            .to_string();
        assert!(e.starts_with("socketcan:nosuchcan7: cannot open:"), "{e}");
        let e = open_device(
            "create2:serial:/dev/nonexistent-tty",
            &RobotConfig::default(),
            now,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.starts_with("serial:/dev/nonexistent-tty@115200: cannot open"),
            "{e}"
        );
        let e = open_device("robot", &RobotConfig::default(), now)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("unknown device `robot`"), "{e}");
    }
}
