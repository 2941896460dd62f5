//! The ODrive base against simulated axes on an in-memory bus, on synthetic time.

use std::time::Duration;

use cris::can::{CanBus, CanFrame};
use cris::odrive::codec::{axis_state, cmd};
use cris::odrive::{Firmware, OdriveBase, OdriveConfig};
use cris::{
    BaseIoError, Battery, Bumpers, Driver, Fault, MobileBase, Side, Timestamp, Twist, WheelSpeeds,
};
use cris_sim::odrive::{AxisSim, AxisSimConfig, AxisSimSnapshot, OdriveSimBus};

const STEP_MS: u64 = 5;
const LEFT: u8 = 1;
const RIGHT: u8 = 2;

struct Rig {
    drv: OdriveBase<OdriveSimBus>,
    t: Timestamp,
}

fn cfg() -> OdriveConfig {
    OdriveConfig {
        left_node: LEFT,
        right_node: RIGHT,
        ..OdriveConfig::default()
    }
}

impl Rig {
    fn with(bus: OdriveSimBus, cfg: OdriveConfig, t: Timestamp) -> Rig {
        Rig {
            drv: OdriveBase::with_bus(bus, cfg, t).unwrap(),
            t,
        }
    }

    fn new(fw: Firmware) -> Rig {
        let t = Timestamp::from_millis(1000);
        let c = OdriveConfig {
            firmware: fw,
            ..cfg()
        };
        Rig::with(OdriveSimBus::pair(LEFT, RIGHT, fw, t), c, t)
    }

    fn enabled() -> Rig {
        let mut r = Rig::new(Firmware::V06);
        r.run_until(2000, None, |d| d.is_enabled()).unwrap();
        r
    }

    fn snap(&self, node: u8) -> AxisSimSnapshot {
        self.drv.bus().snapshot(node).unwrap()
    }

    fn tick(&mut self, twist: Option<Twist>) -> Result<(), BaseIoError> {
        self.t += Duration::from_millis(STEP_MS);
        let t = self.t;
        self.drv.bus_mut().advance(t);
        if let Some(tw) = twist {
            let _ = self.drv.set_twist(tw, t);
        }
        self.drv.update(t)
    }

    fn run(&mut self, ms: u64, twist: Option<Twist>) -> Result<(), BaseIoError> {
        for _ in 0..ms / STEP_MS {
            self.tick(twist)?;
        }
        Ok(())
    }

    fn run_until(
        &mut self,
        ms: u64,
        twist: Option<Twist>,
        mut pred: impl FnMut(&OdriveBase<OdriveSimBus>) -> bool,
    ) -> Result<u64, BaseIoError> {
        for i in 0..ms / STEP_MS {
            self.tick(twist)?;
            if pred(&self.drv) {
                return Ok(i * STEP_MS);
            }
        }
        panic!("condition not reached within {ms} ms");
    }
}

#[test]
fn brings_both_axes_to_closed_loop_velocity_control() {
    for fw in [Firmware::V06, Firmware::V05] {
        let mut r = Rig::new(fw);
        r.run_until(2000, None, |d| d.is_enabled()).unwrap();
        for node in [LEFT, RIGHT] {
            let s = r.snap(node);
            assert_eq!(s.state, axis_state::CLOSED_LOOP_CONTROL, "{fw}: {s:?}");
            assert_eq!((s.control_mode, s.input_mode), (2, 1));
            assert_eq!(s.counters.clear_errors, 1);
            assert_eq!(s.counters.bad_frames, 0, "every frame of the right length");
        }
        let a = r.drv.axis(Side::Left);
        assert!(a.enabled && a.state == Some(8) && a.axis_error == 0);
        assert_eq!(r.drv.odrive_stats().enables, 1);
        assert!(!r.drv.bumpers().any_bump());
    }
}

#[test]
fn a_twist_sets_exact_setpoints_and_odometry_follows_the_encoders() {
    let mut r = Rig::enabled();
    let c = r.drv.config().clone();
    let k = c.metres_per_turn();
    let (l0, r0) = (r.snap(LEFT).position, r.snap(RIGHT).position);
    let twist = Twist::new(0.3, 0.4);
    r.run(2000, Some(twist)).unwrap();
    let w = WheelSpeeds::from_twist(twist, c.wheel_base);
    assert_eq!(r.snap(LEFT).input_vel, (w.left / k) as f32);
    assert_eq!(
        r.snap(RIGHT).input_vel,
        (-w.right / k) as f32,
        "the right axis is inverted"
    );
    r.run_until(1000, Some(Twist::ZERO), |d| {
        d.axis(Side::Left).velocity == 0.0 && d.axis(Side::Right).velocity == 0.0
    })
    .unwrap();
    r.run(100, Some(Twist::ZERO)).unwrap();
    let (tl, tr) = r.drv.wheel_travel();
    let (sl, sr) = (r.snap(LEFT), r.snap(RIGHT));
    // The encoder estimates travel as f32: the odometry is exact to their resolution.
    let el = (f64::from(sl.position as f32) - f64::from(l0 as f32)) * k;
    let er = -(f64::from(sr.position as f32) - f64::from(r0 as f32)) * k;
    assert!(
        (tl - el).abs() < 1e-6 && (tr - er).abs() < 1e-6,
        "{tl} {el} {tr} {er}"
    );
    assert!(r.drv.odometry().pose.x > 0.4, "{:?}", r.drv.odometry());
    // The bus voltage and current answer the driver's remote frames.
    let b = r.drv.battery();
    assert_eq!((b.voltage, b.current), (24.0, -0.800000011920929));
    assert!(r.drv.odrive_stats().answers > 0);
}

#[test]
fn deadman_zeroes_the_setpoints() {
    let mut r = Rig::enabled();
    r.run(200, Some(Twist::new(0.2, 0.0))).unwrap();
    assert!(r.snap(LEFT).input_vel > 0.0);
    r.run(700, None).unwrap();
    assert_eq!(r.snap(LEFT).input_vel, 0.0);
    assert_eq!(r.drv.link_stats().deadman_stops, 1);
    assert_eq!(r.snap(LEFT).state, 8, "still in closed loop");
}

#[test]
fn an_axis_error_is_a_safety_stop_cleared_on_reconnect() {
    let mut r = Rig::enabled();
    r.run(200, Some(Twist::new(0.2, 0.0))).unwrap();
    r.drv
        .bus_mut()
        .node_mut(RIGHT)
        .unwrap()
        .inject_error(0x2000 | 0x20);
    let e = r.run(500, Some(Twist::new(0.2, 0.0))).unwrap_err();
    assert_eq!(e.fault(), Fault::SafetyStop);
    assert_eq!(
        r.drv.fault_report().unwrap().to_string(),
        "sim-odrive: safety stop: axis 2: ODrive error DRV_FAULT | MOTOR_OVER_TEMP (axis error \
         0x2020, firmware 0.6)"
    );
    assert_eq!(r.snap(LEFT).input_vel, 0.0, "the other wheel stopped");
    // The driver asked for the details.
    r.run(20, None).unwrap_err();
    assert_eq!(r.drv.axis(Side::Right).last_error, Some((0x2020, 0x2020)));
    r.drv.reconnect(r.t).unwrap();
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    assert_eq!(r.snap(RIGHT).axis_error, 0);
    assert_eq!(r.snap(RIGHT).counters.clear_errors, 2);
}

#[test]
fn estop_from_elsewhere_and_a_state_change_are_safety_stops() {
    let mut r = Rig::enabled();
    // Another host requests IDLE on the left axis.
    r.drv.bus_mut().with_node(LEFT, |a, out| {
        cris_sim::node::SimNode::receive(
            a,
            &cris::odrive::codec::set_axis_state(LEFT, axis_state::IDLE),
            Timestamp::from_millis(0),
            out,
        );
    });
    let e = r.run(500, None).unwrap_err();
    assert_eq!(
        e,
        BaseIoError::AxisStateLost {
            node: LEFT,
            state: axis_state::IDLE
        }
    );
    assert_eq!(
        e.to_string(),
        "safety stop: axis 1 left closed-loop control (reports IDLE)"
    );
    r.drv.reconnect(r.t).unwrap();
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    let estop = cris::odrive::codec::estop(LEFT);
    r.drv.bus_mut().send(&estop).unwrap();
    let e = r.run(500, None).unwrap_err();
    assert!(
        e.to_string().contains("ESTOP_REQUESTED"),
        "{}",
        r.drv.fault_report().unwrap()
    );
}

#[test]
fn a_silent_axis_is_a_lost_heartbeat_and_reconnect_brings_it_back() {
    let mut r = Rig::enabled();
    r.drv.bus_mut().node_mut(RIGHT).unwrap().set_silent(true);
    let e = r.run(2000, Some(Twist::new(0.1, 0.0))).unwrap_err();
    assert!(
        matches!(
            e,
            BaseIoError::HeartbeatLost { node: RIGHT }
                | BaseIoError::EncoderTimeout { node: RIGHT }
        ),
        "{e}"
    );
    assert_eq!(e.fault(), Fault::LinkLost);
    r.drv.bus_mut().node_mut(RIGHT).unwrap().set_silent(false);
    r.drv.reconnect(r.t).unwrap();
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
}

#[test]
fn an_axis_that_never_arms_is_named() {
    let t = Timestamp::from_millis(1000);
    let slow = |node| {
        AxisSim::new(AxisSimConfig {
            node,
            arming_delay: Duration::from_secs(60),
            ..AxisSimConfig::default()
        })
        .unwrap()
    };
    let bus = OdriveSimBus::new(vec![slow(LEFT), slow(RIGHT)], t, "sim-odrive");
    let mut r = Rig::with(bus, cfg(), t);
    let e = r.run(5000, None).unwrap_err();
    assert_eq!(
        e.to_string(),
        "protocol fault: axis 1 did not enter closed-loop control (reports IDLE; is it calibrated?)"
    );
    // Not calibrated: the request itself fails with an axis error.
    let raw = |node| {
        AxisSim::new(AxisSimConfig {
            node,
            calibrated: false,
            ..AxisSimConfig::default()
        })
        .unwrap()
    };
    let bus = OdriveSimBus::new(vec![raw(LEFT), raw(RIGHT)], t, "sim-odrive");
    let mut r = Rig::with(bus, cfg(), t);
    let e = r.run(5000, None).unwrap_err();
    assert!(
        matches!(
            e,
            BaseIoError::AxisError {
                node: LEFT,
                error: 1,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn node_zero_and_canopen_do_not_share_a_bus() {
    let t = Timestamp::from_millis(1000);
    let shared = OdriveConfig {
        left_node: 0,
        shared_with_canopen: true,
        ..cfg()
    };
    let e = OdriveBase::with_bus(OdriveSimBus::pair(0, RIGHT, Firmware::V06, t), shared, t)
        .err()
        .unwrap()
        .to_string();
    assert_eq!(
        e,
        "sim-odrive: invalid configuration: left_node 0 on a bus shared with CANopen: its command \
         0 is CAN id 0x000, the CANopen NMT command"
    );
    // Not declared, but an NMT command shows up: refused at run time.
    let c = OdriveConfig {
        left_node: 0,
        ..cfg()
    };
    let mut r = Rig::with(OdriveSimBus::pair(0, RIGHT, Firmware::V06, t), c, t);
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    r.drv
        .bus_mut()
        .inject(CanFrame::standard(0x000, &[0x01, 0x00]).unwrap());
    let e = r.run(100, None).unwrap_err();
    assert_eq!(e, BaseIoError::OdriveNodeZeroOnCanOpen { node: 0 });
    assert_eq!(e.fault(), Fault::Protocol);
    // The device string refuses it with the column.
    let e =
        cris::DeviceSpec::parse("odrive:socketcan:can0#left=0,right=1,shared=canopen").unwrap_err();
    assert_eq!(e.column, 23, "{e}");
    assert!(e.message.contains("CANopen NMT"), "{e}");
}

#[test]
fn shutdown_idles_the_axes() {
    let mut r = Rig::enabled();
    r.run(200, Some(Twist::new(0.2, 0.0))).unwrap();
    r.drv.shutdown().unwrap();
    r.run(100, None).unwrap();
    for node in [LEFT, RIGHT] {
        let s = r.snap(node);
        assert_eq!(
            (s.state, s.input_vel, s.velocity),
            (axis_state::IDLE, 0.0, 0.0)
        );
    }
    let _ = cmd::HEARTBEAT;
}
