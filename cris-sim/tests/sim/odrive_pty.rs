//! The ODrive base over slcan on a pseudo-terminal, on the wall clock: against two mocks of the
//! PyPI package odrive-can (third party; what its mock can and cannot show is in
//! `test-kit/peers/odrive_mock_peer.py`), against the Rust axis simulator, and the
//! zero-allocation proof of its CAN frame I/O.

use std::path::Path;
use std::time::{Duration, Instant};

use cris::odrive::{OdriveBase, OdriveConfig};
use cris::{
    BaseIoError, Battery, DeviceSpec, Driver, Fault, MobileBase, Side, Timestamp, Twist,
    WheelSpeeds,
};
use cris_sim::odrive::{AxisSim, AxisSimConfig, OdriveServer};
use test_kit::alloc::allocations_in;
use test_kit::pty::PtyCable;
use test_kit::python::{self, PyPeer};

fn open_base(path: &Path, cfg: OdriveConfig) -> OdriveBase {
    let spec = match DeviceSpec::parse(&format!(
        "odrive:slcan:{}#left={},right={}",
        path.display(),
        cfg.left_node,
        cfg.right_node
    ))
    .unwrap()
    {
        DeviceSpec::ODrive(s) => s,
        other => panic!("{other}"),
    };
    OdriveBase::open(&spec, cfg, Timestamp::now()).unwrap()
}

/// Timeouts for a loaded machine and a python peer (the mock's heartbeat is every 200 ms, and
/// its handler sleeps 0.5 s on a state request).
fn relaxed() -> OdriveConfig {
    OdriveConfig {
        left_node: 1,
        right_node: 2,
        heartbeat_timeout: Duration::from_millis(2000),
        encoder_timeout: Duration::from_millis(2000),
        enable_timeout: Duration::from_secs(15),
        enable_retry: Duration::from_secs(3),
        deadman_timeout: Duration::from_secs(3),
        ..OdriveConfig::default()
    }
}

fn step(drv: &mut OdriveBase, twist: Option<Twist>) -> Result<(), BaseIoError> {
    let now = Timestamp::now();
    if let Some(t) = twist {
        let _ = drv.set_twist(t, now);
    }
    let r = drv.update(now);
    std::thread::sleep(Duration::from_millis(5));
    r
}

fn run(drv: &mut OdriveBase, dur: Duration, twist: Option<Twist>) -> Result<(), BaseIoError> {
    let end = Instant::now() + dur;
    while Instant::now() < end {
        step(drv, twist)?;
    }
    Ok(())
}

fn run_until(
    drv: &mut OdriveBase,
    limit: Duration,
    twist: Option<Twist>,
    what: &str,
    mut pred: impl FnMut(&mut OdriveBase) -> bool,
) {
    let end = Instant::now() + limit;
    loop {
        if let Err(e) = step(drv, twist) {
            panic!(
                "{what}: update failed: {}",
                drv.fault_report().map_or(e.to_string(), |r| r.to_string())
            );
        }
        if pred(drv) {
            return;
        }
        assert!(Instant::now() < end, "{what}: not reached within {limit:?}");
    }
}

fn state(peer: &mut PyPeer) -> serde_json::Value {
    peer.send("state");
    serde_json::from_str(&peer.expect("STATE ", Duration::from_secs(10))).unwrap()
}

fn field(s: &serde_json::Value, node: u8, key: &str) -> serde_json::Value {
    s[node.to_string()][key].clone()
}

#[test]
fn odrive_can_mock_enables_follows_setpoints_and_is_watched() {
    let Some(py) = python::require("ODrive base against odrive-can's ODriveCANMock") else {
        return;
    };
    let cable = PtyCable::new().unwrap();
    let b = cable.b().display().to_string();
    let mut peer = PyPeer::spawn(&py, "odrive_mock_peer.py", &[&b]).unwrap();
    peer.expect("READY", Duration::from_secs(30));
    let cfg = relaxed();
    let k = cfg.metres_per_turn();
    let mut drv = open_base(cable.a(), cfg.clone());
    let t0 = Instant::now();
    run_until(
        &mut drv,
        Duration::from_secs(30),
        None,
        "closed loop",
        |d| d.is_enabled(),
    );
    println!("odrive-can mock: closed loop after {:?}", t0.elapsed());
    let s = state(&mut peer);
    for node in [1u8, 2] {
        assert_eq!(field(&s, node, "axis_state"), "CLOSED_LOOP_CONTROL", "{s}");
        assert_eq!(field(&s, node, "control_mode"), "VELOCITY_CONTROL");
        assert_eq!(field(&s, node, "input_mode"), "PASSTHROUGH");
    }
    // The setpoints are the commanded wheel speeds in turns/s, exactly (as f32 on the wire).
    let twist = Twist::new(0.3, 0.5);
    let w = WheelSpeeds::from_twist(twist, cfg.wheel_base);
    // Waits for the state, not a time: the mock may lag on a loaded machine.
    let want = [(w.left / k) as f32, (-w.right / k) as f32];
    let setpoints = |s: &serde_json::Value| {
        [1u8, 2].map(|node| field(s, node, "setpoint").as_f64().unwrap_or(f64::NAN) as f32)
    };
    let t0 = Instant::now();
    run(&mut drv, Duration::from_millis(500), Some(twist)).unwrap();
    let mut s = state(&mut peer);
    let travelled = |d: &OdriveBase| d.wheel_travel().0 > 0.15 && d.wheel_travel().1 > 0.15;
    while (setpoints(&s) != want || drv.odometry().twist.linear <= 0.1 || !travelled(&drv))
        && t0.elapsed() < Duration::from_secs(30)
    {
        run(&mut drv, Duration::from_millis(100), Some(twist)).unwrap();
        s = state(&mut peer);
    }
    let sp = |node| field(&s, node, "setpoint").as_f64().unwrap() as f32;
    assert_eq!(sp(1), (w.left / k) as f32, "{s}");
    assert_eq!(
        sp(2),
        (-w.right / k) as f32,
        "the right axis is inverted: {s}"
    );
    assert!(drv.odometry().twist.linear > 0.1, "{:?}", drv.odometry());
    // At rest, the odometry equals the mock's own integrated positions (f32 on the wire).
    run_until(
        &mut drv,
        Duration::from_secs(20),
        Some(Twist::ZERO),
        "stop",
        |d| d.axis(Side::Left).velocity == 0.0 && d.axis(Side::Right).velocity == 0.0,
    );
    run(&mut drv, Duration::from_millis(300), Some(Twist::ZERO)).unwrap();
    let s = state(&mut peer);
    let (tl, tr) = drv.wheel_travel();
    let pl = field(&s, 1, "position").as_f64().unwrap();
    let pr = field(&s, 2, "position").as_f64().unwrap();
    assert!(
        (tl - pl * k).abs() < 1e-5 && (tr + pr * k).abs() < 1e-5,
        "driver travel ({tl}, {tr}) m vs the mock's positions ({}, {}) m",
        pl * k,
        -pr * k
    );
    assert!(tl > 0.1 && tr > 0.1, "{tl} {tr}");
    // What the mock cannot show: it answers remote frames with zeros.
    let od = drv.odrive_stats();
    assert!(od.requests_sent > 0 && od.answers > 0, "{od}");
    assert_eq!(
        drv.battery().voltage,
        0.0,
        "the mock answers Get_Bus_Voltage_Current with 0"
    );
    // Released: velocity 0 and IDLE (the mock takes 0.5 s for a state change).
    drv.shutdown().unwrap();
    let end = Instant::now() + Duration::from_secs(10);
    loop {
        let s = state(&mut peer);
        if field(&s, 1, "axis_state") == "IDLE" && field(&s, 2, "axis_state") == "IDLE" {
            assert_eq!(field(&s, 1, "setpoint"), 0.0);
            break;
        }
        assert!(Instant::now() < end, "not idle: {s}");
        std::thread::sleep(Duration::from_millis(100));
    }
    // A restart of the bring-up: what queued up while the driver was not updated (the mock's
    // heartbeats of the closed loop before its IDLE, then of IDLE) is discarded, not taken for
    // the axes' state now (a stale closed-loop heartbeat made the bring-up take an axis for
    // enabled, then see it "leave" closed-loop control).
    drv.reconnect(Timestamp::now()).unwrap();
    assert!(
        drv.odrive_stats().stale_discarded > 0,
        "{}",
        drv.odrive_stats()
    );
    run_until(
        &mut drv,
        Duration::from_secs(30),
        None,
        "closed loop again",
        |d| d.is_enabled(),
    );
    // The mock dies: its heartbeat stops, a lost link.
    peer.kill();
    let end = Instant::now() + Duration::from_secs(10);
    let e = loop {
        if let Err(e) = step(&mut drv, None) {
            break e;
        }
        assert!(Instant::now() < end, "no fault after the mock died");
    };
    assert_eq!(e.fault(), Fault::LinkLost, "{e}");
    println!("odrive-can mock: {}", drv.fault_report().unwrap());
    println!("odrive-can mock: {od}; {}", drv.link_stats());
    let l = drv.link_stats();
    assert_eq!((l.malformed, l.truncated), (0, 0), "{l}");
}

fn axes(left: u8, right: u8) -> Vec<AxisSim> {
    [left, right]
        .into_iter()
        .map(|node| {
            AxisSim::new(AxisSimConfig {
                node,
                ..AxisSimConfig::default()
            })
            .unwrap()
        })
        .collect()
}

#[test]
fn rust_axis_simulator_over_slcan_and_frame_io_does_not_allocate() {
    let server = OdriveServer::spawn_pty(axes(1, 2), None).unwrap();
    let path = server.path().unwrap().to_owned();
    let mut drv = open_base(&path, relaxed());
    run_until(
        &mut drv,
        Duration::from_secs(20),
        None,
        "closed loop",
        |d| d.is_enabled(),
    );
    let twist = Twist::new(0.2, 0.1);
    run(&mut drv, Duration::from_millis(600), Some(twist)).unwrap();
    assert_eq!(
        drv.battery().voltage,
        24.0,
        "the simulator answers with its bus voltage"
    );
    let start = drv.link_stats().frames_ok;
    let (result, allocs) = allocations_in(|| {
        let deadline = Instant::now() + Duration::from_secs(120);
        let mut cycles = 0u64;
        while drv.link_stats().frames_ok < start + 3000 && Instant::now() < deadline {
            let now = Timestamp::now();
            drv.set_twist(twist, now)
                .map_err(|_| BaseIoError::ArmTimeout)?;
            drv.update(now)?;
            std::hint::black_box((drv.odometry(), drv.wheel_speeds(), drv.axis(Side::Left)));
            cycles += 1;
            std::thread::sleep(Duration::from_micros(500));
        }
        Ok::<u64, BaseIoError>(cycles)
    });
    let cycles = result.unwrap();
    let frames = drv.link_stats().frames_ok - start;
    assert!(frames >= 3000, "{frames} frames in {cycles} cycles");
    assert_eq!(
        allocs, 0,
        "{allocs} allocations over {frames} CAN frames in {cycles} cycles"
    );
    let s = server.snapshot(1).unwrap();
    assert!(s.position > 0.0 && s.counters.bad_frames == 0, "{s:?}");
    drv.shutdown().unwrap();
}
