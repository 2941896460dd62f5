//! The Create 2 driver against the emulator on an in-memory link, on synthetic time.

use std::time::Duration;

use cris::create2::codec::opcode;
use cris::create2::{ControlMode, Create2, Create2Config, EncoderGeometry, OiMode};
use cris::{
    BaseCommandError, BaseIoError, Battery, Bumpers, Driver, Fault, LinkIoError, MobileBase,
};
use cris::{Timestamp, Twist};
use cris_sim::create2::{Emulator, EmulatorConfig, EmulatorLink, Injection};

const STEP_MS: u64 = 10;

struct Rig {
    drv: Create2<EmulatorLink>,
    t: Timestamp,
}

impl Rig {
    fn new(emu: EmulatorConfig) -> Rig {
        let link = EmulatorLink::new(Emulator::new(emu));
        let t = Timestamp::from_millis(1000);
        let drv = Create2::with_byte_link(link, Create2Config::default(), t).unwrap();
        Rig { drv, t }
    }

    fn armed() -> Rig {
        let mut r = Rig::new(EmulatorConfig::default());
        r.run(200, None).unwrap();
        assert!(r.drv.is_armed());
        r
    }

    fn emu(&mut self) -> &mut Emulator {
        self.drv.byte_link_mut().emulator_mut()
    }

    /// Runs for `ms` in 10 ms cycles, commanding `twist` every cycle if given.
    fn run(&mut self, ms: u64, twist: Option<Twist>) -> Result<(), BaseIoError> {
        for _ in 0..ms / STEP_MS {
            self.t += Duration::from_millis(STEP_MS);
            let t = self.t;
            self.drv.byte_link_mut().advance(t);
            if let Some(tw) = twist {
                let _ = self.drv.set_twist(tw, t);
            }
            self.drv.update(t)?;
        }
        Ok(())
    }
}

#[test]
fn arms_with_start_safe_and_stream() {
    let mut r = Rig::new(EmulatorConfig::default());
    let s = r.drv.byte_link().emulator().snapshot();
    assert_eq!(s.count(opcode::START), 1);
    assert_eq!(s.mode, OiMode::Passive);
    assert_eq!(s.count(opcode::SAFE), 0, "waits for the settle time");
    r.run(40, None).unwrap();
    assert_eq!(
        r.drv.byte_link().emulator().snapshot().count(opcode::SAFE),
        0
    );
    r.run(20, None).unwrap();
    let s = r.drv.byte_link().emulator().snapshot();
    assert_eq!((s.count(opcode::SAFE), s.count(opcode::STREAM)), (1, 1));
    assert!(s.streaming);
    r.run(30, None).unwrap();
    assert!(r.drv.is_armed());
    assert_eq!(r.drv.oi_mode(), Some(OiMode::Safe));
    assert!((r.drv.battery().voltage - 15.6).abs() < 1e-9);
    assert!((r.drv.battery().capacity - 2.696).abs() < 1e-9);
    assert!(r.drv.battery().current < 0.0);
}

#[test]
fn odometry_matches_ground_truth_within_encoder_resolution() {
    let mut r = Rig::armed();
    let geom = EncoderGeometry::default();
    let k = geom.metres_per_count();
    // Straight, then an arc, then stop.
    r.run(2000, Some(Twist::new(0.25, 0.0))).unwrap();
    r.run(1500, Some(Twist::new(0.2, 0.8))).unwrap();
    r.run(300, Some(Twist::ZERO)).unwrap();
    let snap = r.drv.byte_link().emulator().snapshot();
    assert_eq!(snap.wheels_mm_s, (0, 0));
    let truth = snap.truth_at_last_frame;
    let odo = r.drv.odometry().pose;
    // Each wheel's cumulative count is within one count of the truth, so the heading is
    // within 2 counts / wheel base; the position error is at most the count error plus the
    // heading error times the distance travelled (about 0.7 m).
    let heading_tol = 2.0 * k / geom.wheel_base;
    let pos_tol = 2.0 * k + 0.7 * heading_tol;
    assert!(
        (odo.theta - truth.theta).abs() <= heading_tol,
        "θ {} vs {} (tol {heading_tol})",
        odo.theta,
        truth.theta
    );
    assert!(
        odo.distance_to(&truth) <= pos_tol,
        "{odo:?} vs {truth:?} (tol {pos_tol})"
    );
    assert!(truth.x > 0.6 && truth.y > 0.05, "{truth:?}");
    let s = r.drv.link_stats();
    assert_eq!(s.frames_dropped(), 0);
    assert_eq!(s.garbage_bytes, 0);
}

#[test]
fn velocity_estimate_and_wheel_limit() {
    let mut r = Rig::armed();
    r.run(500, Some(Twist::new(0.3, 0.0))).unwrap();
    let o = r.drv.odometry();
    assert!((o.twist.linear - 0.3).abs() < 0.01, "{o:?}");
    // 0.6 m/s is above the 0.5 m/s wheel limit: limited, curvature kept.
    r.run(500, Some(Twist::new(0.6, 0.6))).unwrap();
    let (right, left) = r.drv.byte_link().emulator().snapshot().wheels_mm_s;
    assert_eq!(right, 500);
    let ratio = (0.6 - 0.6 * 0.1175) / (0.6 + 0.6 * 0.1175);
    assert!((f64::from(left) / 500.0 - ratio).abs() < 0.003);
    assert!(r.drv.link_stats().commands_limited > 0);
    let w = r.drv.wheel_speeds();
    assert!((w.right - 0.5).abs() < 0.01, "{w:?}");
}

#[test]
fn encoder_wraparound_is_seamless() {
    let mut r = Rig::new(EmulatorConfig {
        initial_encoders: (65_000, 65_500),
        ..EmulatorConfig::default()
    });
    r.run(200, None).unwrap();
    r.run(1000, Some(Twist::new(0.4, 0.0))).unwrap();
    r.run(200, Some(Twist::ZERO)).unwrap();
    let snap = r.drv.byte_link().emulator().snapshot();
    assert!(
        snap.encoders.0 < 65_000,
        "left wrapped: {:?}",
        snap.encoders
    );
    let odo = r.drv.odometry().pose;
    assert!(
        (odo.x - snap.truth_at_last_frame.x).abs() < 2.0 * 0.000_445,
        "{odo:?}"
    );
    assert!(odo.theta.abs() < 0.01);
}

#[test]
fn deadman_stops_the_wheels_when_commands_stop() {
    let mut r = Rig::armed();
    r.run(300, Some(Twist::new(0.2, 0.0))).unwrap();
    assert_eq!(
        r.drv.byte_link().emulator().snapshot().wheels_mm_s,
        (200, 200)
    );
    // No more commands: the robot keeps going until the deadman timeout...
    r.run(400, None).unwrap();
    assert_eq!(
        r.drv.byte_link().emulator().snapshot().wheels_mm_s,
        (200, 200)
    );
    // ...and is stopped by the driver after it.
    r.run(200, None).unwrap();
    assert_eq!(r.drv.byte_link().emulator().snapshot().wheels_mm_s, (0, 0));
    assert_eq!(r.drv.link_stats().deadman_stops, 1);
    r.run(500, None).unwrap();
    assert_eq!(r.drv.link_stats().deadman_stops, 1, "counted once");
    // A new command restarts it.
    r.run(100, Some(Twist::new(0.1, 0.0))).unwrap();
    assert_eq!(
        r.drv.byte_link().emulator().snapshot().wheels_mm_s,
        (100, 100)
    );
}

#[test]
fn wheel_drop_is_a_safety_stop_and_reconnect_re_arms() {
    let mut r = Rig::armed();
    r.run(200, Some(Twist::new(0.2, 0.0))).unwrap();
    r.emu().set_wheel_drop(false, true);
    let e = r.run(100, Some(Twist::new(0.2, 0.0))).unwrap_err();
    assert_eq!(e, BaseIoError::WheelDrop);
    assert_eq!(r.drv.fault(), Some(Fault::SafetyStop));
    let snap = r.drv.byte_link().emulator().snapshot();
    assert_eq!(snap.wheels_mm_s, (0, 0));
    assert_eq!(
        snap.mode,
        OiMode::Passive,
        "the robot itself left Safe mode"
    );
    assert_eq!(
        r.drv.set_twist(Twist::new(0.1, 0.0), r.t),
        Err(BaseCommandError::Faulted(Fault::SafetyStop))
    );
    assert_eq!(r.drv.update(r.t), Err(BaseIoError::WheelDrop), "latched");
    let report = r.drv.fault_report().unwrap().to_string();
    assert_eq!(report, "emulator:create2: safety stop: wheel drop");
    r.emu().set_wheel_drop(false, false);
    r.drv.reconnect(r.t).unwrap();
    r.run(200, None).unwrap();
    assert!(r.drv.is_armed());
    assert_eq!(r.drv.byte_link().emulator().mode(), OiMode::Safe);
    r.run(100, Some(Twist::new(0.1, 0.0))).unwrap();
    assert_eq!(
        r.drv.byte_link().emulator().snapshot().wheels_mm_s,
        (100, 100)
    );
    let s = r.drv.link_stats();
    assert_eq!((s.safety_stops, s.reconnects), (1, 1));
}

#[test]
fn cliff_and_mode_loss_are_safety_stops() {
    let mut r = Rig::armed();
    r.emu().set_cliffs([false, false, true, false]);
    assert_eq!(r.run(50, None), Err(BaseIoError::Cliff));
    r.emu().set_cliffs([false; 4]);
    r.drv.reconnect(r.t).unwrap();
    r.run(200, None).unwrap();
    // Someone presses Spot (or a charger is plugged): the robot drops to Passive.
    let t = r.t;
    let mut out = Vec::new();
    r.emu().receive(&[opcode::SPOT], t, &mut out);
    assert_eq!(r.run(50, None), Err(BaseIoError::ModeLost { reported: 1 }));
    assert_eq!(r.drv.fault(), Some(Fault::SafetyStop));
}

#[test]
fn bad_frames_are_counted_exactly_and_do_not_disturb_odometry() {
    let mut r = Rig::armed();
    let before = r.drv.link_stats();
    let sent_before = r.drv.byte_link().emulator().snapshot().counters;
    r.emu().inject(Injection {
        corrupt_every: 7,
        ..Default::default()
    });
    r.run(1500, Some(Twist::new(0.2, 0.0))).unwrap();
    r.emu().inject(Injection::default());
    r.run(100, Some(Twist::new(0.2, 0.0))).unwrap();
    r.emu().inject(Injection {
        truncate_every: 5,
        ..Default::default()
    });
    r.run(1500, Some(Twist::new(0.2, 0.0))).unwrap();
    r.emu().inject(Injection::default());
    r.run(100, Some(Twist::new(0.2, 0.0))).unwrap();
    r.emu().inject(Injection {
        garbage_every: 3,
        ..Default::default()
    });
    r.run(1500, Some(Twist::new(0.2, 0.0))).unwrap();
    r.emu().inject(Injection::default());
    r.run(100, Some(Twist::new(0.2, 0.0))).unwrap();
    r.emu().inject(Injection::default());
    r.run(300, Some(Twist::ZERO)).unwrap();
    let s = r.drv.link_stats();
    let c = r.drv.byte_link().emulator().snapshot().counters;
    assert!(c.frames_corrupted > 10 && c.frames_truncated > 10);
    assert_eq!(
        s.bad_checksum - before.bad_checksum,
        c.frames_corrupted - sent_before.frames_corrupted
    );
    assert_eq!(
        s.truncated - before.truncated,
        c.frames_truncated - sent_before.frames_truncated
    );
    assert_eq!(
        s.garbage_bytes - before.garbage_bytes,
        c.garbage_bytes_sent - sent_before.garbage_bytes_sent
    );
    let delivered = (c.frames_sent - sent_before.frames_sent)
        - (c.frames_corrupted - sent_before.frames_corrupted)
        - (c.frames_truncated - sent_before.frames_truncated);
    assert_eq!(s.frames_ok - before.frames_ok, delivered);
    let last = r.drv.last_rejected().unwrap();
    assert!(!last.is_empty());
    // The encoders are cumulative: dropped frames cost no position.
    let truth = r.drv.byte_link().emulator().snapshot().truth_at_last_frame;
    assert!(r.drv.odometry().pose.distance_to(&truth) < 0.001);
    assert!(r.drv.fault().is_none(), "defects are counted, not fatal");
}

#[test]
fn frames_split_across_reads_are_reassembled() {
    let mut r = Rig::armed();
    r.drv.byte_link_mut().set_max_read(3);
    r.run(500, Some(Twist::new(0.1, 0.0))).unwrap();
    let s = r.drv.link_stats();
    assert!(s.frames_ok > 40, "{s}");
    assert_eq!(s.bytes_discarded, 0);
}

#[test]
fn a_silent_robot_is_a_lost_link_and_garbage_is_a_protocol_fault() {
    let mut r = Rig::armed();
    r.emu().inject(Injection {
        silent: true,
        ..Default::default()
    });
    assert_eq!(r.run(1000, None), Err(BaseIoError::NoData));
    assert_eq!(r.drv.fault(), Some(Fault::LinkLost));
    assert_eq!(r.drv.link_stats().stale, 1);
    let msg = r.drv.fault_report().unwrap().to_string();
    assert!(msg.contains("no byte arrived"), "{msg}");
    r.emu().inject(Injection {
        garbage_only: true,
        ..Default::default()
    });
    r.drv.reconnect(r.t).unwrap();
    assert_eq!(r.run(1000, None), Err(BaseIoError::NoValidFrame));
    assert_eq!(r.drv.fault(), Some(Fault::Protocol));
    assert!(r.drv.link_stats().garbage_bytes > 100);
    r.emu().inject(Injection::default());
    r.drv.reconnect(r.t).unwrap();
    r.run(300, None).unwrap();
    assert!(r.drv.is_armed());
    assert_eq!(r.drv.link_stats().reconnects, 2);
}

#[test]
fn a_stream_that_stops_mid_frame_counts_a_truncated_frame() {
    let mut r = Rig::armed();
    let before = r.drv.link_stats().truncated;
    r.emu().inject(Injection {
        silent: true,
        ..Default::default()
    });
    r.drv.byte_link_mut().inject_bytes(&[19, 30, 7, 0, 9]);
    r.run(100, None).unwrap();
    assert_eq!(
        r.drv.link_stats().truncated,
        before + 1,
        "flushed after the frame gap"
    );
}

#[test]
fn unplugged_cable_is_a_lost_link_recovered_after_replug() {
    let mut r = Rig::armed();
    r.run(300, Some(Twist::new(0.2, 0.0))).unwrap();
    r.drv.byte_link_mut().unplug();
    let e = r.run(20, Some(Twist::new(0.2, 0.0))).unwrap_err();
    assert_eq!(e, BaseIoError::Link(LinkIoError::Closed));
    assert_eq!(r.drv.fault(), Some(Fault::LinkLost));
    let err = r.drv.reconnect(r.t).unwrap_err().to_string();
    assert!(err.starts_with("emulator:create2: cannot open"), "{err}");
    assert_eq!(r.drv.fault(), Some(Fault::LinkLost), "still faulted");
    r.drv.byte_link_mut().replug();
    r.drv.reconnect(r.t).unwrap();
    let x_before = r.drv.odometry().pose.x;
    r.run(200, None).unwrap();
    assert!(r.drv.is_armed());
    r.run(500, Some(Twist::new(0.2, 0.0))).unwrap();
    assert!(r.drv.odometry().pose.x > x_before + 0.05);
    let s = r.drv.link_stats();
    assert_eq!((s.link_lost, s.reconnects), (1, 1));
}

#[test]
fn shutdown_stops_wheels_and_the_oi() {
    let mut r = Rig::armed();
    r.run(200, Some(Twist::new(0.2, 0.0))).unwrap();
    r.drv.shutdown().unwrap();
    let t = r.t;
    r.drv.byte_link_mut().advance(t);
    let s = r.drv.byte_link().emulator().snapshot();
    assert_eq!(s.wheels_mm_s, (0, 0));
    assert_eq!(s.mode, OiMode::Off);
    assert_eq!(s.last_opcode, Some(opcode::STOP));
    assert_eq!(s.count(opcode::STOP), 1);
    assert!(!s.streaming);
}

#[test]
fn rejects_non_finite_commands_and_bad_configuration() {
    let mut r = Rig::armed();
    assert_eq!(
        r.drv.set_twist(Twist::new(0.1, f64::INFINITY), r.t),
        Err(BaseCommandError::NonFinite)
    );
    assert_eq!(r.drv.link_stats().commands_rejected, 1);
    let link = EmulatorLink::new(Emulator::new(EmulatorConfig::default()));
    let cfg = Create2Config {
        max_wheel_speed: 0.7,
        ..Create2Config::default()
    };
    let e = Create2::with_byte_link(link, cfg, Timestamp::ZERO)
        .err()
        .unwrap()
        .to_string();
    assert_eq!(
        e,
        "emulator:create2: invalid configuration: max_wheel_speed must be in (0, 0.5] m/s, got 0.7"
    );
}

#[test]
fn full_mode_arms_and_ignores_cliffs_when_told() {
    let link = EmulatorLink::new(Emulator::new(EmulatorConfig::default()));
    let cfg = Create2Config {
        control_mode: ControlMode::Full,
        stop_on_cliff: false,
        ..Create2Config::default()
    };
    let t = Timestamp::from_millis(5);
    let mut r = Rig {
        drv: Create2::with_byte_link(link, cfg, t).unwrap(),
        t,
    };
    r.run(200, None).unwrap();
    assert_eq!(r.drv.oi_mode(), Some(OiMode::Full));
    r.emu().set_cliffs([true; 4]);
    r.run(200, Some(Twist::new(0.1, 0.0))).unwrap();
    assert!(r.drv.bumpers().any_cliff());
    assert_eq!(
        r.drv.byte_link().emulator().snapshot().wheels_mm_s,
        (100, 100)
    );
}
