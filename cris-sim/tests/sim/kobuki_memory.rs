//! The Kobuki driver against the emulator on an in-memory link, on synthetic time.

use std::time::Duration;

use cris::kobuki::codec::{encode_base_control, twist_to_base_control};
use cris::kobuki::{Kobuki, KobukiConfig};
use cris::{
    BaseCommandError, BaseIoError, Battery, Bumpers, Driver, Fault, MobileBase, Timestamp, Twist,
};
use cris_sim::kobuki::{KobukiEmulator, KobukiEmulatorConfig, KobukiLink, KobukiSnapshot};

const STEP_MS: u64 = 10;

struct Rig {
    drv: Kobuki<KobukiLink>,
    t: Timestamp,
}

impl Rig {
    fn with(emu: KobukiEmulatorConfig, cfg: KobukiConfig) -> Rig {
        let t = Timestamp::from_millis(1000);
        let mut link = KobukiLink::new(KobukiEmulator::new(emu));
        link.advance(t);
        Rig {
            drv: Kobuki::with_byte_link(link, cfg, t).unwrap(),
            t,
        }
    }

    fn new() -> Rig {
        Rig::with(KobukiEmulatorConfig::default(), KobukiConfig::default())
    }

    fn ready() -> Rig {
        let mut r = Rig::new();
        r.run(100, None).unwrap();
        assert!(r.drv.is_ready());
        r
    }

    fn snap(&self) -> KobukiSnapshot {
        self.drv.byte_link().emulator().snapshot()
    }

    fn emu(&mut self) -> &mut KobukiEmulator {
        self.drv.byte_link_mut().emulator_mut()
    }

    fn tick(&mut self, twist: Option<Twist>) -> Result<(), BaseIoError> {
        self.t += Duration::from_millis(STEP_MS);
        let t = self.t;
        self.drv.byte_link_mut().advance(t);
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
}

#[test]
fn ready_at_the_first_packet_with_versions_and_battery() {
    let mut r = Rig::ready();
    let v = r.drv.versions();
    assert_eq!(v.hardware, Some((1, 0, 4)));
    assert_eq!(v.firmware, Some((1, 2, 0)));
    assert_eq!(v.udid, Some([0x0016_2A3B, 0x3450_5747, 0x1234_5678]));
    assert!((r.drv.battery().voltage - 16.5).abs() < 1e-9);
    assert_eq!(r.drv.battery().capacity, 0.0, "unknown unless configured");
    assert_eq!(r.snap().counters.answers, 1);
    r.run(1000, None).unwrap();
    let l = r.drv.link_stats();
    assert!(l.frames_ok >= 50, "{l}");
    assert_eq!(l.frames_dropped() + l.garbage_bytes, 0, "{l}");
    let k = r.drv.kobuki_stats();
    assert_eq!(k.bad_sub_payloads, 0);
    assert!(
        k.other_sub_payloads >= 5 * 50,
        "docking IR, inertia, cliff, current, gyro, GPI"
    );
}

#[test]
fn twists_go_out_as_the_specs_base_control_and_odometry_follows_the_encoders() {
    let mut r = Rig::ready();
    for (v, w) in [(0.2, 0.5), (0.2, -0.5), (-0.2, 0.5), (0.1, 0.0), (0.0, 1.0)] {
        r.run(200, Some(Twist::new(v, w))).unwrap();
        let want = twist_to_base_control(v, w);
        assert_eq!(r.snap().command, want, "({v}, {w})");
        assert_eq!(r.drv.last_command(), Some(want));
    }
    // The spec's bytes for (0.2, 0.5): speed 257, radius 400.
    assert_eq!(
        encode_base_control(257, 400),
        [0xAA, 0x55, 0x06, 0x01, 0x04, 0x01, 0x01, 0x90, 0x01, 0x92]
    );
    // Odometry against the emulator's exact pose: within the encoder resolution.
    let mut r = Rig::ready();
    r.run(3000, Some(Twist::new(0.25, 0.4))).unwrap();
    r.run(200, Some(Twist::ZERO)).unwrap();
    let truth = r.snap().truth;
    let pose = r.drv.odometry().pose;
    assert!(truth.x > 0.3, "{truth:?}");
    assert!(
        pose.distance_to(&truth) < 0.005 && (pose.theta - truth.theta).abs() < 0.01,
        "{pose:?} vs {truth:?}"
    );
    r.run(500, Some(Twist::new(0.2, 0.0))).unwrap();
    let v = r.drv.odometry().twist.linear;
    assert!(
        (v - 0.2).abs() < 0.005,
        "velocity on the robot's time stamps: {v}"
    );
}

#[test]
fn encoders_and_time_stamps_wrap_seamlessly() {
    let emu = KobukiEmulatorConfig {
        encoders: (65_000, 500),
        timestamp: 65_000,
        ..KobukiEmulatorConfig::default()
    };
    let mut r = Rig::with(emu, KobukiConfig::default());
    r.run(100, None).unwrap();
    r.run(2000, Some(Twist::new(0.2, 0.0))).unwrap();
    let s = r.snap();
    assert!(s.encoders.0 < 65_000, "wrapped: {:?}", s.encoders);
    assert!(s.timestamp < 65_000, "wrapped: {}", s.timestamp);
    let (x, tx) = (r.drv.odometry().pose.x, s.truth.x);
    assert!((x - tx).abs() < 0.002, "{x} vs {tx}");
    assert!((r.drv.odometry().twist.linear - 0.2).abs() < 0.005);
}

#[test]
fn bumpers_wheel_drops_and_cliffs_map_to_the_interface() {
    let mut r = Rig::ready();
    r.emu().set_bumper(0x02);
    r.run(50, None).unwrap();
    let b = r.drv.bumpers();
    assert!(
        b.bump_left && b.bump_right,
        "the centre bumper presses both"
    );
    r.emu().set_bumper(0x01);
    r.run(50, None).unwrap();
    let b = r.drv.bumpers();
    assert!(!b.bump_left && b.bump_right);
    r.emu().set_bumper(0);
    r.emu().set_cliff(0x04);
    let e = r.run(50, Some(Twist::new(0.1, 0.0))).unwrap_err();
    assert_eq!(e, BaseIoError::Cliff);
    assert_eq!(e.fault(), Fault::SafetyStop);
    assert!(r.drv.bumpers().cliff_left && !r.drv.bumpers().cliff_right);
    assert_eq!(r.snap().command, (0, 0), "stopped");
    assert_eq!(
        r.drv.set_twist(Twist::new(0.1, 0.0), r.t),
        Err(BaseCommandError::Faulted(Fault::SafetyStop))
    );
    r.emu().set_cliff(0);
    r.drv.reconnect(r.t).unwrap();
    r.run(100, Some(Twist::new(0.1, 0.0))).unwrap();
    assert_eq!(r.snap().command, (100, 0));
    r.emu().set_wheel_drop(0x02);
    let e = r.run(50, None).unwrap_err();
    assert_eq!(e, BaseIoError::WheelDrop);
    assert!(r.drv.bumpers().wheel_drop_left);
}

#[test]
fn deadman_stops_the_robot() {
    let mut r = Rig::ready();
    r.run(200, Some(Twist::new(0.2, 0.0))).unwrap();
    assert_eq!(r.snap().command, (200, 0));
    r.run(600, None).unwrap();
    assert_eq!(r.snap().command, (0, 0));
    assert_eq!(r.drv.link_stats().deadman_stops, 1);
}

#[test]
fn injected_defects_are_counted_exactly() {
    let mut r = Rig::ready();
    r.emu().corrupt(3);
    r.run(200, None).unwrap();
    r.emu().garbage(2);
    r.run(200, None).unwrap();
    r.emu().truncate(2);
    r.run(300, None).unwrap();
    let l = r.drv.link_stats();
    let c = r.snap().counters;
    assert_eq!(c.corrupted, 3);
    assert_eq!(l.bad_checksum, 3, "{l}");
    assert_eq!(l.garbage_bytes, 10, "{l}");
    assert_eq!(l.truncated, 2, "{l}");
    // Every packet sent but the five damaged ones arrived; the answer to Request Extra is one
    // of them (30 bytes), the feedback packets are 75 bytes each.
    assert_eq!(l.frames_ok, c.packets_sent - 5, "{l} {c:?}");
    assert_eq!(
        l.bytes_received,
        l.bytes_discarded + 75 * (c.packets_sent - 5 - 1) + 30,
        "every byte accounted for: {l}"
    );
}

#[test]
fn silence_and_garbage_only_are_stale_streams() {
    let mut r = Rig::ready();
    r.emu().set_silent(true);
    let e = r.run(2000, None).unwrap_err();
    assert_eq!(e, BaseIoError::NoData);
    assert_eq!(e.fault(), Fault::LinkLost);
    r.emu().set_silent(false);
    r.emu().set_garbage_only(true);
    r.drv.reconnect(r.t).unwrap();
    let e = r.run(2000, None).unwrap_err();
    assert_eq!(e, BaseIoError::NoValidFrame);
    assert!(
        r.drv
            .fault_report()
            .unwrap()
            .to_string()
            .starts_with("emulator:kobuki: protocol fault: bytes arrive but no valid frame"),
        "{}",
        r.drv.fault_report().unwrap()
    );
    r.emu().set_garbage_only(false);
    r.drv.reconnect(r.t).unwrap();
    r.run(200, None).unwrap();
    assert!(r.drv.is_ready());
}

#[test]
fn limits_keep_the_curvature_and_shutdown_stops() {
    let mut r = Rig::ready();
    r.run(100, Some(Twist::new(5.0, 0.0))).unwrap();
    assert_eq!(
        r.snap().command,
        (700, 0),
        "0.7 m/s, the Kobuki's top speed"
    );
    assert!(r.drv.link_stats().commands_limited > 0);
    r.drv.shutdown().unwrap();
    r.run(100, None).unwrap();
    assert_eq!(r.snap().command, (0, 0));
    let bad = KobukiConfig {
        max_wheel_speed: 1.0,
        ..KobukiConfig::default()
    };
    let e = Kobuki::with_byte_link(
        KobukiLink::new(KobukiEmulator::new(KobukiEmulatorConfig::default())),
        bad,
        r.t,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("max_wheel_speed must be in (0, 0.7]"), "{e}");
}
