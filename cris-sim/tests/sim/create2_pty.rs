//! The Create 2 driver against the emulator behind a pseudo-terminal, on the wall clock: the
//! scenarios of the in-memory tests through a real tty, the zero-allocation proof, the probe,
//! and a cross-check of the emulator with pycreate2 (a third-party OI client).

use std::time::{Duration, Instant};

use cris::create2::codec::opcode;
use cris::create2::{ControlMode, Create2, Create2Config, OiMode, ProbeError, probe};
use cris::{
    BaseIoError, Battery, Bumpers, Driver, Fault, Link, LinkIoError, MobileBase, Timestamp, Twist,
};
use cris_sim::create2::{EmulatorConfig, Injection, PtyEmulator};
use test_kit::alloc::allocations_in;

/// Driver settings for tests on a loaded machine: the timeouts that are not under test are long
/// enough that a starved test thread does not trip them.
fn relaxed() -> Create2Config {
    Create2Config {
        deadman_timeout: Duration::from_secs(3),
        stale_timeout: Duration::from_secs(3),
        arm_timeout: Duration::from_secs(5),
        ..Create2Config::default()
    }
}

fn open(emu: &PtyEmulator, cfg: Create2Config) -> Create2 {
    Create2::open(&emu.link(), cfg, Timestamp::now()).expect("open the emulator's pty")
}

/// Runs the driver's update every 5 ms for `dur`, commanding `twist` each cycle if given.
/// Returns the first error.
fn run(drv: &mut Create2, dur: Duration, twist: Option<Twist>) -> Result<(), BaseIoError> {
    let end = Instant::now() + dur;
    while Instant::now() < end {
        let now = Timestamp::now();
        if let Some(t) = twist {
            let _ = drv.set_twist(t, now);
        }
        drv.update(now)?;
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// Runs until `pred` holds (or `limit` passes, which fails the test with `what`).
fn run_until(
    drv: &mut Create2,
    limit: Duration,
    twist: Option<Twist>,
    what: &str,
    mut pred: impl FnMut(&mut Create2) -> bool,
) {
    let end = Instant::now() + limit;
    loop {
        let now = Timestamp::now();
        if let Some(t) = twist {
            let _ = drv.set_twist(t, now);
        }
        drv.update(now)
            .unwrap_or_else(|e| panic!("{what}: update failed: {e}"));
        if pred(drv) {
            return;
        }
        assert!(Instant::now() < end, "{what}: not reached within {limit:?}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn armed(emu: &PtyEmulator, cfg: Create2Config) -> Create2 {
    let mut drv = open(emu, cfg);
    run_until(&mut drv, Duration::from_secs(10), None, "arming", |d| {
        d.is_armed()
    });
    drv
}

// ---------------------------------------------------------------------------------------------
// The driver against the emulator over a pty.

#[test]
fn pty_odometry_matches_ground_truth_within_encoder_resolution() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let mut drv = armed(&emu, relaxed());
    run(
        &mut drv,
        Duration::from_millis(1500),
        Some(Twist::new(0.2, 0.0)),
    )
    .unwrap();
    run(
        &mut drv,
        Duration::from_millis(1000),
        Some(Twist::new(0.15, 0.6)),
    )
    .unwrap();
    // Stop, and let a few frames with the robot at rest arrive.
    run_until(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::ZERO),
        "stop",
        |_| emu.snapshot().wheels_mm_s == (0, 0),
    );
    run(&mut drv, Duration::from_millis(200), Some(Twist::ZERO)).unwrap();
    let snap = emu.snapshot();
    let truth = snap.truth_at_last_frame;
    let odo = drv.odometry().pose;
    let geom = drv.config().geometry;
    let k = geom.metres_per_count();
    let travelled = 0.2 * 1.5 + 0.15 * 1.0 + 0.1;
    let heading_tol = 2.0 * k / geom.wheel_base;
    let pos_tol = 2.0 * k + travelled * heading_tol;
    assert!(truth.x > 0.25, "the robot moved: {truth:?}");
    assert!(
        (odo.theta - truth.theta).abs() <= heading_tol,
        "heading {odo:?} vs {truth:?}"
    );
    assert!(
        odo.distance_to(&truth) <= pos_tol,
        "odometry {odo:?} vs truth {truth:?}, tolerance {pos_tol} m"
    );
    let s = drv.link_stats();
    assert_eq!(s.frames_dropped(), 0, "{s}");
    assert!(s.frames_ok > 100, "{s}");
    assert_eq!(snap.counters.bytes_unsent, 0);
}

#[test]
fn pty_mode_transitions() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    assert_eq!(emu.snapshot().mode, OiMode::Off);
    let mut drv = open(&emu, relaxed());
    assert!(
        emu.wait_until(Duration::from_secs(5), |s| s.mode == OiMode::Passive),
        "Start puts the robot in Passive"
    );
    run_until(&mut drv, Duration::from_secs(10), None, "arming", |d| {
        d.is_armed()
    });
    assert_eq!(emu.snapshot().mode, OiMode::Safe);
    assert_eq!(drv.oi_mode(), Some(OiMode::Safe));
    drv.shutdown().unwrap();
    assert!(
        emu.wait_until(Duration::from_secs(5), |s| s.mode == OiMode::Off),
        "Stop puts it in Off"
    );
    assert_eq!(emu.snapshot().last_opcode, Some(opcode::STOP));
    // Re-arm after a shutdown.
    drv.reconnect(Timestamp::now()).unwrap();
    run_until(&mut drv, Duration::from_secs(10), None, "re-arming", |d| {
        d.is_armed()
    });
    assert_eq!(emu.snapshot().mode, OiMode::Safe);
    let s = emu.snapshot();
    assert_eq!((s.count(opcode::START), s.count(opcode::SAFE)), (2, 2));
    // Full mode.
    let emu2 = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let _full = armed(
        &emu2,
        Create2Config {
            control_mode: ControlMode::Full,
            ..relaxed()
        },
    );
    assert_eq!(emu2.snapshot().mode, OiMode::Full);
}

#[test]
fn pty_deadman_stops_the_wheels() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let cfg = Create2Config {
        deadman_timeout: Duration::from_millis(300),
        ..relaxed()
    };
    let mut drv = armed(&emu, cfg);
    // Command until the robot moves; remember when the last command was given.
    let give_up = Instant::now() + Duration::from_secs(10);
    let last_command = loop {
        let at = Instant::now();
        let now = Timestamp::now();
        drv.set_twist(Twist::new(0.1, 0.0), now).unwrap();
        drv.update(now).unwrap();
        if emu.snapshot().wheels_mm_s == (100, 100) {
            break at;
        }
        assert!(Instant::now() < give_up, "the robot did not start moving");
        std::thread::sleep(Duration::from_millis(5));
    };
    // Commands stop; updates go on.
    run_until(&mut drv, Duration::from_secs(10), None, "deadman", |_| {
        emu.snapshot().wheels_mm_s == (0, 0)
    });
    assert!(
        last_command.elapsed() >= Duration::from_millis(300),
        "not before the timeout"
    );
    assert_eq!(drv.link_stats().deadman_stops, 1);
    assert!(drv.fault().is_none(), "the deadman is not a fault");
}

#[test]
fn pty_bad_input_is_counted_exactly_and_recovered_from() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let mut drv = armed(&emu, relaxed());
    let twist = Some(Twist::new(0.1, 0.0));
    let base = drv.link_stats();
    let c0 = emu.snapshot().counters;
    for inj in [
        Injection {
            corrupt_every: 4,
            ..Default::default()
        },
        Injection {
            truncate_every: 3,
            ..Default::default()
        },
        Injection {
            garbage_every: 2,
            ..Default::default()
        },
    ] {
        emu.with(|e| e.inject(inj));
        run(&mut drv, Duration::from_millis(600), twist).unwrap();
        // Clean frames between the phases, so that no defect touches one of another kind
        // (a truncated frame followed by garbage would count as malformed).
        emu.with(|e| e.inject(Injection::default()));
        run(&mut drv, Duration::from_millis(100), twist).unwrap();
    }
    // Defects stop here; whatever was sent before is in the driver after a few clean frames.
    let c1 = emu.with(|e| {
        e.inject(Injection::default());
        e.snapshot().counters
    });
    let ok_at_c1 = drv.link_stats().frames_ok;
    run_until(
        &mut drv,
        Duration::from_secs(10),
        twist,
        "clean frames",
        |d| d.link_stats().frames_ok > ok_at_c1 + 5,
    );
    let s = drv.link_stats();
    assert!(c1.frames_corrupted - c0.frames_corrupted > 3, "{c1:?}");
    assert!(c1.frames_truncated - c0.frames_truncated > 3, "{c1:?}");
    assert_eq!(
        s.bad_checksum - base.bad_checksum,
        c1.frames_corrupted - c0.frames_corrupted,
        "{s}"
    );
    assert_eq!(
        s.truncated - base.truncated,
        c1.frames_truncated - c0.frames_truncated,
        "{s}"
    );
    assert_eq!(
        s.garbage_bytes - base.garbage_bytes,
        c1.garbage_bytes_sent - c0.garbage_bytes_sent,
        "{s}"
    );
    assert_eq!(s.malformed, 0);
    assert_eq!(emu.snapshot().counters.bytes_unsent, 0);
    assert!(drv.fault().is_none());
    let r = drv.last_rejected().unwrap();
    assert!(!r.is_empty());
    // Encoders are cumulative: no position is lost with the dropped frames.
    run_until(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::ZERO),
        "stop",
        |_| emu.snapshot().wheels_mm_s == (0, 0),
    );
    run(&mut drv, Duration::from_millis(100), Some(Twist::ZERO)).unwrap();
    let truth = emu.snapshot().truth_at_last_frame;
    assert!(drv.odometry().pose.distance_to(&truth) < 0.001);
}

#[test]
fn pty_stopped_stream_and_garbage_only_fault_and_recover() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let cfg = Create2Config {
        stale_timeout: Duration::from_millis(300),
        ..relaxed()
    };
    let mut drv = armed(&emu, cfg);
    emu.with(|e| {
        e.inject(Injection {
            silent: true,
            ..Default::default()
        })
    });
    let e = run(&mut drv, Duration::from_secs(10), None).unwrap_err();
    assert_eq!(e, BaseIoError::NoData);
    assert_eq!(drv.fault(), Some(Fault::LinkLost));
    let report = drv.fault_report().unwrap().to_string();
    assert!(
        report.starts_with(&format!("{}: link lost", emu.link())),
        "{report}"
    );
    emu.with(|e| {
        e.inject(Injection {
            garbage_only: true,
            ..Default::default()
        })
    });
    drv.reconnect(Timestamp::now()).unwrap();
    let e = run(&mut drv, Duration::from_secs(10), None).unwrap_err();
    assert_eq!(e, BaseIoError::NoValidFrame);
    assert_eq!(drv.fault(), Some(Fault::Protocol));
    emu.with(|e| e.inject(Injection::default()));
    drv.reconnect(Timestamp::now()).unwrap();
    run_until(&mut drv, Duration::from_secs(10), None, "re-armed", |d| {
        d.is_armed()
    });
    let s = drv.link_stats();
    assert_eq!((s.stale, s.reconnects), (2, 2));
    assert!(s.garbage_bytes > 0);
}

#[test]
fn pty_unplugged_cable_is_reported_and_recovered_after_replug() {
    let dir = tempfile::tempdir().unwrap();
    let alias = dir.path().join("create2");
    let mut emu = PtyEmulator::spawn_at(EmulatorConfig::default(), &alias).unwrap();
    let mut drv = armed(&emu, relaxed());
    run(
        &mut drv,
        Duration::from_millis(300),
        Some(Twist::new(0.1, 0.0)),
    )
    .unwrap();
    // Pull the cable: the pty master closes.
    emu.unplug();
    let e = run(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::new(0.1, 0.0)),
    )
    .unwrap_err();
    assert_eq!(e, BaseIoError::Link(LinkIoError::Closed));
    assert_eq!(drv.fault(), Some(Fault::LinkLost));
    let err = drv.reconnect(Timestamp::now()).unwrap_err().to_string();
    assert!(
        err.starts_with(&format!("serial:{}@115200: cannot open", alias.display())),
        "{err}"
    );
    // Plug it back in (a new pty behind the same name) and recover.
    emu.replug().unwrap();
    drv.reconnect(Timestamp::now()).unwrap();
    run_until(&mut drv, Duration::from_secs(10), None, "re-armed", |d| {
        d.is_armed()
    });
    let x = drv.odometry().pose.x;
    run_until(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::new(0.1, 0.0)),
        "moving again",
        |d| d.odometry().pose.x > x + 0.02,
    );
    let s = drv.link_stats();
    assert_eq!((s.link_lost, s.reconnects), (1, 1));
}

#[test]
fn pty_wheel_drop_and_bumps() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let mut drv = armed(&emu, relaxed());
    emu.with(|e| e.set_bumps(true, false));
    run_until(&mut drv, Duration::from_secs(10), None, "bump seen", |d| {
        d.bumpers().bump_left && !d.bumpers().bump_right
    });
    assert!(drv.fault().is_none(), "a bump is data, not a fault");
    emu.with(|e| e.set_wheel_drop(true, true));
    let e = run(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::new(0.1, 0.0)),
    )
    .unwrap_err();
    assert_eq!(e, BaseIoError::WheelDrop);
    assert_eq!(emu.snapshot().wheels_mm_s, (0, 0));
    assert!(drv.battery().voltage > 10.0);
}

#[test]
fn steady_state_frame_io_does_not_allocate() {
    // A fast stream (1 kHz) to push thousands of frames through the pty quickly.
    let emu = PtyEmulator::spawn(EmulatorConfig {
        stream_period: Duration::from_millis(1),
        ..EmulatorConfig::default()
    })
    .unwrap();
    let cfg = Create2Config {
        stream_period: Duration::from_millis(1),
        ..relaxed()
    };
    let mut drv = armed(&emu, cfg);
    // Warm-up.
    run(
        &mut drv,
        Duration::from_millis(200),
        Some(Twist::new(0.1, 0.05)),
    )
    .unwrap();
    let start_frames = drv.link_stats().frames_ok;
    let twist = Twist::new(0.1, 0.05);
    let (result, allocations) = allocations_in(|| {
        let deadline = Instant::now() + Duration::from_secs(120);
        let mut cycles = 0u64;
        while drv.link_stats().frames_ok < start_frames + 3000 && Instant::now() < deadline {
            let now = Timestamp::now();
            drv.set_twist(twist, now)
                .map_err(|_| BaseIoError::ArmTimeout)?;
            drv.update(now)?;
            let _ = (
                drv.odometry(),
                drv.bumpers(),
                drv.battery(),
                drv.wheel_speeds(),
            );
            cycles += 1;
            std::thread::sleep(Duration::from_micros(500));
        }
        Ok::<u64, BaseIoError>(cycles)
    });
    let cycles = result.unwrap();
    let frames = drv.link_stats().frames_ok - start_frames;
    assert!(frames >= 3000, "{frames} frames in {cycles} cycles");
    assert_eq!(
        allocations, 0,
        "{allocations} allocations over {frames} frames"
    );
    // The counter works (so that zero means zero).
    let (_, n) = allocations_in(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert_eq!(n, 1);
}

// ---------------------------------------------------------------------------------------------
// Probe.

#[test]
fn probe_reports_what_answers_or_exactly_why_nothing_does() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    // The emulator starts in Off: the probe wakes it with Start.
    let r = probe(&emu.link(), Duration::from_secs(2)).unwrap();
    assert_eq!(r.mode, OiMode::Passive);
    assert!(r.woken_with_start);
    assert!((r.voltage - 15.6).abs() < 1e-9 && (r.capacity - 2.696).abs() < 1e-9);
    let text = r.to_string();
    assert!(text.contains("mode Passive (woken with Start)"), "{text}");
    // A robot already in Safe mode keeps it and reports it.
    let mut drv = armed(&emu, relaxed());
    drv.shutdown().unwrap();
    drop(drv);
    assert!(emu.wait_until(Duration::from_secs(5), |s| s.mode == OiMode::Off));
    emu.with(|e| {
        let mut out = Vec::new();
        e.receive(&[128, 131], Timestamp::now(), &mut out);
    });
    let r = probe(&emu.link(), Duration::from_secs(2)).unwrap();
    assert_eq!(r.mode, OiMode::Safe);
    assert!(!r.woken_with_start);

    // No such device.
    let e = probe(
        &Link::parse("serial:/dev/no-such-create2").unwrap(),
        Duration::from_millis(200),
    )
    .unwrap_err();
    assert!(matches!(e, ProbeError::Open(_)));
    assert_eq!(
        e.to_string(),
        "serial:/dev/no-such-create2@115200: cannot open: No such file or directory (os error 2)"
    );

    // A tty where nothing answers.
    let silent = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    silent.with(|e| {
        e.inject(Injection {
            silent: true,
            ..Default::default()
        })
    });
    let e = probe(&silent.link(), Duration::from_millis(400)).unwrap_err();
    assert!(matches!(e, ProbeError::NoBytes { .. }), "{e}");
    assert!(e.to_string().contains("no byte arrived"), "{e}");

    // Garbage only.
    let noisy = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    noisy.with(|e| {
        e.inject(Injection {
            garbage_only: true,
            ..Default::default()
        })
    });
    let e = probe(&noisy.link(), Duration::from_millis(600)).unwrap_err();
    match &e {
        ProbeError::GarbageOnly { bytes, garbage, .. } => {
            assert!(*bytes > 0 && *garbage > 0, "{e}");
        }
        other => panic!("expected garbage only, got {other}"),
    }
    assert!(e.to_string().contains("garbage only"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// Cross-check of the emulator with pycreate2 (a third-party OI client).

#[test]
fn pycreate2_cross_check() {
    let Some(py) = test_kit::python::require("pycreate2 cross-check") else {
        return;
    };
    let emu = PtyEmulator::spawn(EmulatorConfig {
        initial_encoders: (1000, 2000),
        ..EmulatorConfig::default()
    })
    .unwrap();
    let out = test_kit::python::command(&py, "pycreate2_check.py")
        .arg(emu.path())
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", py.display()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "pycreate2 script failed ({}):\n{stdout}\n{stderr}",
        out.status
    );
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .unwrap_or_else(|| panic!("no RESULT line:\n{stdout}\n{stderr}"));
    let v: serde_json::Value = serde_json::from_str(line).unwrap();
    let get = |phase: &str, key: &str| v[phase][key].as_f64().unwrap_or(f64::NAN);
    // What pycreate2 decoded from packet 100.
    assert_eq!(
        get("before", "mode"),
        2.0,
        "Safe after start()+safe(): {line}"
    );
    assert_eq!(get("before", "voltage"), 15_600.0);
    assert_eq!(get("before", "capacity"), 2_696.0);
    assert_eq!(get("before", "enc_left"), 1000.0);
    assert_eq!(get("before", "enc_right"), 2000.0);
    assert_eq!(get("moving", "vel_right"), 100.0);
    assert_eq!(get("moving", "vel_left"), 100.0);
    assert_eq!(get("stopped", "vel_right"), 0.0);
    assert!(get("moving", "current") < 0.0);
    // Encoders moved by 100 mm/s over the driving time, within 15 % (the script's own timing).
    let k_mm = EmulatorConfig::default().geometry.metres_per_count() * 1000.0;
    let counts = get("stopped", "enc_left") - get("before", "enc_left");
    let expected = 100.0 * v["drive_seconds"].as_f64().unwrap_or(f64::NAN) / k_mm;
    assert!(
        (counts - expected).abs() < 0.15 * expected,
        "left encoder moved {counts} counts, expected about {expected}"
    );
    // What the emulator saw: pycreate2's whole session including its shutdown in __del__.
    let s = emu.snapshot();
    assert_eq!(
        s.counters.unknown_bytes, 0,
        "every byte pycreate2 sent was understood"
    );
    assert!(s.count(opcode::START) >= 1 && s.count(opcode::SAFE) >= 1);
    assert!(
        s.count(opcode::DRIVE_DIRECT) >= 3,
        "drive, stop, and drive_stop in __del__"
    );
    assert!(s.count(opcode::SENSORS) >= 3);
    assert!(
        s.count(opcode::SONG) >= 4 && s.count(opcode::PLAY) >= 4,
        "clearSongMemory"
    );
    assert!(s.count(opcode::LEDS) >= 1 && s.count(opcode::DIGIT_LEDS_ASCII) >= 1);
    assert_eq!(s.last_opcode, Some(opcode::STOP));
    assert_eq!(s.mode, OiMode::Off);
    assert_eq!(s.encoders.0 as f64, get("stopped", "enc_left"));
    println!("pycreate2 cross-check: {line}");
}
