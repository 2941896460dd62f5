//! The CiA 402 base over slcan on a pseudo-terminal, on the wall clock: against two
//! python-canopen drives (a null-modem cable between the base and the peer), against the Rust
//! drive simulator, and the zero-allocation proof of CAN frame I/O through the whole driver.

use std::path::Path;
use std::time::{Duration, Instant};

use cris::can::CanBus;
use cris::canopen::NodeId;
use cris::canopen::sdo::{SdoClient, SdoProgress};
use cris::cia402::{Cia402Base, Cia402Config, Side};
use cris::{BaseIoError, DeviceSpec, Driver, Fault, MobileBase, Timestamp, Twist};
use cris_sim::cia402::{DriveSim, DriveSimConfig, SimBus, SimServer};
use test_kit::alloc::allocations_in;
use test_kit::pty::PtyCable;
use test_kit::python::{self, PyPeer};

fn jnum(v: &serde_json::Value, node: u8, key: &str) -> i64 {
    v[node.to_string()][key]
        .as_i64()
        .unwrap_or_else(|| panic!("no {key} of node {node} in {v}"))
}

fn jstr(v: &serde_json::Value, node: u8, key: &str) -> String {
    v[node.to_string()][key].as_str().unwrap_or("").to_owned()
}

/// Asks the peer for its state: `STATE {json}`.
fn state(peer: &mut PyPeer) -> serde_json::Value {
    peer.send("state");
    serde_json::from_str(&peer.expect("STATE ", Duration::from_secs(10))).unwrap()
}

/// Asks the peer to quit; returns its last state and checks that it exited cleanly.
fn quit(mut peer: PyPeer) -> serde_json::Value {
    peer.send("quit");
    let s = peer.expect("STATE ", Duration::from_secs(10));
    let status = peer.wait().unwrap();
    assert!(
        status.success(),
        "the peer exited with {status}:\n{}",
        peer.stderr()
    );
    serde_json::from_str(&s).unwrap()
}

// ---------------------------------------------------------------------------------------------
// Driver helpers on the wall clock.

/// Timeouts for a loaded machine and a python peer; the ones under test are set per test.
fn relaxed() -> Cia402Config {
    Cia402Config {
        left_node: 2,
        right_node: 3,
        right_inverted: true,
        heartbeat_period: Duration::from_millis(100),
        heartbeat_timeout: Duration::from_millis(1500),
        sdo_timeout: Duration::from_secs(2),
        enable_timeout: Duration::from_secs(10),
        tpdo_period: Duration::from_millis(50),
        pdo_timeout: Duration::from_secs(3),
        rpdo_deadline: Duration::from_secs(3),
        deadman_timeout: Duration::from_secs(3),
        // The drives' heartbeat consumers watch this test's thread, which a busy machine keeps
        // off the CPU for longer than the default 350 ms: a drive would then fault with EMCY
        // 0x8130 (life guard or heartbeat error), which is right for a robot and wrong here.
        consumer_time: Duration::from_secs(3),
        ..Cia402Config::default()
    }
}

fn open_base(path: &Path, cfg: Cia402Config) -> Cia402Base {
    let spec = match DeviceSpec::parse(&format!(
        "cia402:slcan:{}#left={},right={}",
        path.display(),
        cfg.left_node,
        cfg.right_node
    ))
    .unwrap()
    {
        DeviceSpec::Cia402(s) => s,
        other => panic!("{other}"),
    };
    Cia402Base::open(&spec, cfg, Timestamp::now()).unwrap()
}

fn step(drv: &mut Cia402Base, twist: Option<Twist>) -> Result<(), BaseIoError> {
    let now = Timestamp::now();
    if let Some(t) = twist {
        let _ = drv.set_twist(t, now);
    }
    let r = drv.update(now);
    std::thread::sleep(Duration::from_millis(5));
    r
}

fn run(drv: &mut Cia402Base, dur: Duration, twist: Option<Twist>) -> Result<(), BaseIoError> {
    let end = Instant::now() + dur;
    while Instant::now() < end {
        step(drv, twist)?;
    }
    Ok(())
}

fn run_until(
    drv: &mut Cia402Base,
    limit: Duration,
    twist: Option<Twist>,
    what: &str,
    mut pred: impl FnMut(&mut Cia402Base) -> bool,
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

/// Runs until `update` fails; returns the error.
fn run_until_fault(drv: &mut Cia402Base, limit: Duration, twist: Option<Twist>) -> BaseIoError {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if let Err(e) = step(drv, twist) {
            return e;
        }
    }
    panic!("no fault within {limit:?}");
}

/// Reconnects until the base is enabled again (the peer may take a while to come up).
fn recover(drv: &mut Cia402Base, limit: Duration) {
    let end = Instant::now() + limit;
    'outer: while Instant::now() < end {
        drv.reconnect(Timestamp::now()).unwrap();
        loop {
            match step(drv, None) {
                Err(_) => {
                    std::thread::sleep(Duration::from_millis(200));
                    continue 'outer;
                }
                Ok(()) if drv.is_enabled() => return,
                Ok(()) => {}
            }
            if Instant::now() >= end {
                break 'outer;
            }
        }
    }
    panic!(
        "not enabled again within {limit:?}: {:?}",
        drv.fault_report().map(|e| e.to_string())
    );
}

// ---------------------------------------------------------------------------------------------
// The CiA 402 base against two python-canopen LocalNodes.

#[test]
fn python_canopen_drives_enable_move_stop_fault_and_recover() {
    let Some(py) = python::require("CiA 402 base against python-canopen drives") else {
        return;
    };
    let cable = PtyCable::new().unwrap();
    let b = cable.b().display().to_string();
    // The left drive starts near the top of the 32-bit range: it wraps while driving.
    let positions = format!("{},{}", i32::MAX - 20_000, -5_000);
    let mut peer = PyPeer::spawn(&py, "cia402_peer.py", &[&b, "--positions", &positions]).unwrap();
    let ready: serde_json::Value =
        serde_json::from_str(&peer.expect("READY ", Duration::from_secs(30))).unwrap();
    let (p0l, p0r) = (jnum(&ready, 2, "position"), jnum(&ready, 3, "position"));
    let cfg = Cia402Config {
        deadman_timeout: Duration::from_millis(400),
        ..relaxed()
    };
    let k = cfg.metres_per_count();
    let wheel_base = cfg.wheel_base;
    let mut drv = open_base(cable.a(), cfg);

    // Bring-up: both LocalNodes reach Operation enabled.
    let t0 = Instant::now();
    run_until(&mut drv, Duration::from_secs(30), None, "enable", |d| {
        d.is_enabled()
    });
    println!("python peers: enabled after {:?}", t0.elapsed());
    for side in [Side::Left, Side::Right] {
        assert_eq!(drv.drive(side).name(), Some("python-canopen CiA 402 peer"));
        assert_eq!(drv.drive(side).device_type, Some(0x0002_0192));
    }
    let s = state(&mut peer);
    for node in [2u8, 3] {
        assert_eq!(jnum(&s, node, "nmt"), 5, "Operational: {s}");
        assert_eq!(jstr(&s, node, "state"), "Operation enabled");
        assert_eq!(jnum(&s, node, "mode"), 3);
        assert_eq!(jnum(&s, node, "heartbeat_ms"), 100);
        assert_eq!(jnum(&s, node, "controlword"), 0x0F);
        assert_eq!(jnum(&s, node, "rpdo1_cob"), 0x200 + i64::from(node));
        assert_eq!(
            s[node.to_string()]["tpdo1_map"],
            serde_json::json!([0x6041_0010u32, 0x6064_0020u32])
        );
    }

    // A twist: straight, then an arc; then stop.
    // (Waits for states, not times: the peer may lag on a loaded machine.)
    let v = (0.2 / k).round() as i64;
    let t0 = Instant::now();
    run(
        &mut drv,
        Duration::from_millis(500),
        Some(Twist::new(0.2, 0.0)),
    )
    .unwrap();
    let mut s = state(&mut peer);
    while (jnum(&s, 2, "target"), jnum(&s, 3, "target")) != (v, -v)
        && t0.elapsed() < Duration::from_secs(30)
    {
        run(
            &mut drv,
            Duration::from_millis(100),
            Some(Twist::new(0.2, 0.0)),
        )
        .unwrap();
        s = state(&mut peer);
    }
    assert_eq!(jnum(&s, 2, "target"), v);
    assert_eq!(jnum(&s, 3, "target"), -v, "the right drive is inverted");
    // On for 0.3 m: the left position wraps past i32::MAX (20 000 increments, 0.23 m, ahead).
    run_until(
        &mut drv,
        Duration::from_secs(30),
        Some(Twist::new(0.2, 0.0)),
        "0.3 m straight",
        |d| d.wheel_travel().0 > 0.3,
    );
    run_until(
        &mut drv,
        Duration::from_secs(30),
        Some(Twist::new(0.1, 0.5)),
        "an arc",
        |d| d.odometry().pose.theta > 0.3,
    );
    run_until(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::ZERO),
        "stop",
        |d| d.drive(Side::Left).velocity == 0 && d.drive(Side::Right).velocity == 0,
    );
    run(&mut drv, Duration::from_millis(400), Some(Twist::ZERO)).unwrap();
    let s = state(&mut peer);
    let (pl, pr) = (jnum(&s, 2, "position"), jnum(&s, 3, "position"));
    assert!(pl < 0, "the left position wrapped past i32::MAX: {pl}");
    let wrap = |a: i64, b: i64| f64::from((a as i32).wrapping_sub(b as i32));
    let (peer_l, peer_r) = (wrap(pl, p0l) * k, -wrap(pr, p0r) * k);
    let (tl, tr) = drv.wheel_travel();
    assert!(
        (tl - peer_l).abs() < 1e-9 && (tr - peer_r).abs() < 1e-9,
        "driver travel ({tl}, {tr}) m vs the peers' integrated positions ({peer_l}, {peer_r}) m"
    );
    let pose = drv.odometry().pose;
    let theta = cris::types::normalize_angle((tr - tl) / wheel_base);
    assert!((pose.theta - theta).abs() < 1e-9, "{pose:?} vs θ {theta}");
    assert!(pose.x > 0.3 && pose.y > 0.0, "{pose:?}");
    assert!((drv.drive(Side::Left).position.unwrap() as i64 - pl).abs() == 0);
    println!(
        "python peers: positions L {pl} R {pr}; travel L {tl:.4} m R {tr:.4} m; pose x {:.4} y {:.4} θ {:.4}",
        pose.x, pose.y, pose.theta
    );

    // Deadman: commands stop, the driver zeroes the targets itself.
    run(
        &mut drv,
        Duration::from_millis(300),
        Some(Twist::new(0.1, 0.0)),
    )
    .unwrap();
    // The last command: the instant is taken before the driver's timestamp of it, so the deadman
    // cannot trip less than 400 ms after it.
    let last_command = Instant::now();
    drv.set_twist(Twist::new(0.1, 0.0), Timestamp::now())
        .unwrap();
    assert_ne!(jnum(&state(&mut peer), 2, "target"), 0);
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        step(&mut drv, None).unwrap();
        if jnum(&state(&mut peer), 2, "target") == 0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the deadman did not stop the wheels"
        );
    }
    assert!(last_command.elapsed() >= Duration::from_millis(400));
    let s = state(&mut peer);
    assert_eq!((jnum(&s, 3, "target"), jnum(&s, 2, "velocity")), (0, 0));
    assert_eq!(jstr(&s, 2, "state"), "Operation enabled", "still enabled");
    assert_eq!(drv.link_stats().deadman_stops, 1);

    // A drive fault (EMCY 0x2310): a safety stop; reconnect resets it.
    peer.send("fault 2 0x2310");
    peer.expect("OK", Duration::from_secs(5));
    let e = run_until_fault(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::new(0.1, 0.0)),
    );
    assert_eq!(
        e,
        BaseIoError::DriveFault {
            node: 2,
            code: 0x2310
        }
    );
    assert_eq!(e.fault(), Fault::SafetyStop);
    assert_eq!(
        jnum(&state(&mut peer), 3, "target"),
        0,
        "the other wheel stopped"
    );
    recover(&mut drv, Duration::from_secs(30));
    let s = state(&mut peer);
    assert_eq!(jstr(&s, 2, "state"), "Operation enabled");
    assert_eq!(jnum(&s, 2, "error_code"), 0);
    assert!(drv.can_stats().fault_resets >= 1);

    // The peer dies: heartbeat lost, a lost link.
    peer.kill();
    let e = run_until_fault(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::new(0.1, 0.0)),
    );
    assert!(
        matches!(e, BaseIoError::HeartbeatLost { .. }),
        "{}",
        drv.fault_report().unwrap()
    );
    assert_eq!(drv.fault(), Some(Fault::LinkLost));
    println!("python peers: {}", drv.fault_report().unwrap());

    // A new peer comes up: the driver recovers.
    let mut peer = PyPeer::spawn(&py, "cia402_peer.py", &[&b]).unwrap();
    peer.expect("READY", Duration::from_secs(30));
    recover(&mut drv, Duration::from_secs(40));
    run(
        &mut drv,
        Duration::from_millis(500),
        Some(Twist::new(0.1, 0.0)),
    )
    .unwrap();
    let s = state(&mut peer);
    assert_eq!(jnum(&s, 2, "target"), (0.1 / k).round() as i64);
    assert!(jnum(&s, 2, "position") > 0, "the new drive moves: {s}");

    // Shutdown releases the drives.
    drv.shutdown().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let s = quit(peer);
    for node in [2u8, 3] {
        assert_eq!(jstr(&s, node, "state"), "Ready to switch on");
        assert_eq!(jnum(&s, node, "nmt"), 127, "Pre-operational");
        assert_eq!(jnum(&s, node, "target"), 0);
    }
    let l = drv.link_stats();
    let c = drv.can_stats();
    assert_eq!((l.malformed, l.truncated), (0, 0), "{l}");
    assert!(l.reconnects >= 2, "{l}");
    println!("python peers: {l}");
    println!("python peers: CANopen {c}");
    println!(
        "python peers: cable dropped {} bytes while an end was absent",
        cable.dropped()
    );
}

// ---------------------------------------------------------------------------------------------
// The CiA 402 base against the Rust drive simulator over slcan on a pty (no python needed).

fn sim_drives(left: u8, right: u8) -> Vec<DriveSim> {
    [left, right]
        .into_iter()
        .map(|node| {
            DriveSim::new(&DriveSimConfig {
                node,
                ..DriveSimConfig::default()
            })
            .unwrap()
        })
        .collect()
}

#[test]
fn rust_simulator_over_slcan_enables_drives_and_reports_faults() {
    let server = SimServer::spawn_pty(sim_drives(2, 3), None).unwrap();
    let path = server.path().unwrap().to_owned();
    let mut drv = open_base(&path, relaxed());
    run_until(&mut drv, Duration::from_secs(20), None, "enable", |d| {
        d.is_enabled()
    });
    assert_eq!(
        drv.drive(Side::Right).name(),
        Some("opros simulated CiA 402 drive")
    );
    run(
        &mut drv,
        Duration::from_millis(800),
        Some(Twist::new(0.25, 0.0)),
    )
    .unwrap();
    run_until(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::ZERO),
        "stop",
        |d| d.drive(Side::Left).velocity == 0 && d.drive(Side::Right).velocity == 0,
    );
    run(&mut drv, Duration::from_millis(200), Some(Twist::ZERO)).unwrap();
    let k = drv.config().metres_per_count();
    let l = server.snapshot(2).unwrap();
    let r = server.snapshot(3).unwrap();
    let (tl, tr) = drv.wheel_travel();
    assert!(
        (tl - f64::from(l.position) * k).abs() < 1e-9,
        "{tl} vs {l:?}"
    );
    assert!(
        (tr + f64::from(r.position) * k).abs() < 1e-9,
        "{tr} vs {r:?}"
    );
    assert!(tl > 0.1, "{tl}");
    server.inject_fault(3, 0x4310);
    let e = run_until_fault(&mut drv, Duration::from_secs(10), None);
    assert_eq!(
        e,
        BaseIoError::DriveFault {
            node: 3,
            code: 0x4310
        }
    );
    assert_eq!(
        drv.fault_report().unwrap().to_string(),
        format!(
            "slcan:{}@115200: safety stop: node 3: drive fault, EMCY 0x4310 (excess temperature of the drive)",
            path.display()
        )
    );
    recover(&mut drv, Duration::from_secs(20));
    drv.shutdown().unwrap();
    let s = drv.link_stats();
    assert_eq!(
        (s.malformed, s.truncated, s.garbage_bytes),
        (0, 0, 0),
        "{s}"
    );
    assert_eq!(drv.bus_stats().adapter_errors, 0);
}

#[test]
fn can_frame_io_does_not_allocate_per_frame() {
    // 2. SDO transfers (expedited and segmented) against a simulated drive in memory.
    let t = Timestamp::from_millis(1);
    let mut bus = SimBus::new(sim_drives(2, 3), t, "sim");
    while bus.recv().unwrap().is_some() {}
    let node = NodeId::new(2).unwrap();
    let mut c = SdoClient::new(node, Duration::from_secs(1));
    let sdo_round = |bus: &mut SimBus, c: &mut SdoClient| {
        let mut done = 0;
        for step in 0..3 {
            let first = match step {
                0 => c.upload(0x1008, 0, t),
                1 => c.download(0x2000, 0, b"a label of 20 bytes!", t),
                _ => c.upload(0x6041, 0, t),
            }
            .unwrap();
            bus.send(&first).unwrap();
            while let Some(f) = bus.recv().unwrap() {
                match c.on_response(&f, t) {
                    SdoProgress::Send(n) => {
                        bus.send(&n).unwrap();
                    }
                    SdoProgress::Done => done += 1,
                    SdoProgress::Failed { error, .. } => panic!("{error}"),
                    SdoProgress::Ignored => {}
                }
            }
        }
        done
    };
    sdo_round(&mut bus, &mut c);
    let (done, allocs) =
        allocations_in(|| (0..300).map(|_| sdo_round(&mut bus, &mut c)).sum::<usize>());
    assert_eq!(done, 900);
    assert_eq!(allocs, 0, "{allocs} allocations over {done} SDO transfers");

    // 3. The whole driver in steady state (RPDOs out; TPDOs, heartbeats in) over slcan on a pty,
    //    the simulated drives on their own thread.
    let server = SimServer::spawn_pty(sim_drives(2, 3), None).unwrap();
    let path = server.path().unwrap().to_owned();
    let cfg = Cia402Config {
        tpdo_period: Duration::from_millis(2),
        ..relaxed()
    };
    let mut drv = open_base(&path, cfg);
    run_until(&mut drv, Duration::from_secs(20), None, "enable", |d| {
        d.is_enabled()
    });
    let twist = Twist::new(0.2, 0.1);
    run(&mut drv, Duration::from_millis(300), Some(twist)).unwrap();
    let start = drv.link_stats().frames_ok;
    let (result, allocs) = allocations_in(|| {
        let deadline = Instant::now() + Duration::from_secs(120);
        let mut cycles = 0u64;
        while drv.link_stats().frames_ok < start + 3000 && Instant::now() < deadline {
            let now = Timestamp::now();
            drv.set_twist(twist, now)
                .map_err(|_| BaseIoError::ArmTimeout)?;
            drv.update(now)?;
            std::hint::black_box((drv.odometry(), drv.wheel_speeds(), drv.drive(Side::Left)));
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
    assert!(drv.can_stats().rpdos_sent > 10);
}

// ---------------------------------------------------------------------------------------------
// Real object dictionaries: python-canopen LocalNodes built from EDS files.

fn eds_file(name: &str) -> std::path::PathBuf {
    python::peer_script(&format!("eds/{name}"))
}

/// Starts the two python-canopen drives of `eds` on end B of `cable`.
fn eds_peer(py: &Path, cable: &PtyCable, eds: &Path) -> PyPeer {
    let b = cable.b().display().to_string();
    let e = eds.display().to_string();
    let mut peer = PyPeer::spawn(py, "cia402_peer.py", &[&b, "--eds", &e]).unwrap();
    peer.expect("READY ", Duration::from_secs(30));
    peer
}

/// The target velocity of `side` for `twist`, in increments/s, as the base computes it.
fn expected_target(cfg: &Cia402Config, twist: Twist, side: Side) -> i64 {
    let w = cris::WheelSpeeds::from_twist(twist, cfg.wheel_base);
    let (v, sign) = match side {
        Side::Left => (w.left, if cfg.left_inverted { -1.0 } else { 1.0 }),
        Side::Right => (w.right, if cfg.right_inverted { -1.0 } else { 1.0 }),
    };
    (v * sign / cfg.metres_per_count()).round() as i64
}

#[test]
fn python_canopen_drives_without_rpdo_deadline_watch_the_masters_heartbeat() {
    let Some(py) = python::require("CiA 402 base against python-canopen drives from an EDS") else {
        return;
    };
    let eds = eds_file("opros-drive402-hb.eds");
    let cable = PtyCable::new().unwrap();
    let mut peer = eds_peer(&py, &cable, &eds);
    // The consumer time is generous: a python peer on a loaded machine must never see a gap
    // that long while the master lives.
    let cfg = Cia402Config {
        eds: Some(eds.clone()),
        consumer_time: Duration::from_millis(1000),
        ..relaxed()
    };
    let mut drv = open_base(cable.a(), cfg.clone());
    run_until(&mut drv, Duration::from_secs(30), None, "enable", |d| {
        d.is_enabled()
    });
    for side in [Side::Left, Side::Right] {
        let d = drv.drive(side);
        assert_eq!(d.name(), Some("opros EDS drive 402-hb"));
        assert!(d.caps.rpdo_deadline_absent, "{:?}", d.caps);
        assert_eq!(d.caps.consumer, Some((1, 1000)));
        assert_eq!(
            d.caps.host_watchdog(),
            cris::cia402::HostWatchdog::Heartbeat
        );
    }
    let s = state(&mut peer);
    for node in [2u8, 3] {
        assert_eq!(
            s[node.to_string()]["rpdo1_deadline"],
            serde_json::Value::Null
        );
        assert_eq!(
            s[node.to_string()]["consumer"],
            serde_json::json!([[1, 127, 1000]])
        );
    }
    // Driven: the targets are exact for the commanded twist.
    let twist = Twist::new(0.2, 0.3);
    // The peer applies an RPDO on its own threads: wait until both drives run at the target.
    let settled = |s: &serde_json::Value| {
        [(2u8, Side::Left), (3, Side::Right)]
            .into_iter()
            .all(|(node, side)| {
                let got = jnum(s, node, "target");
                (got - expected_target(&cfg, twist, side)).abs() <= 1
                    && jnum(s, node, "velocity") == got
            })
    };
    let t0 = Instant::now();
    run(&mut drv, Duration::from_millis(500), Some(twist)).unwrap();
    let mut s = state(&mut peer);
    while !settled(&s) && t0.elapsed() < Duration::from_secs(30) {
        run(&mut drv, Duration::from_millis(100), Some(twist)).unwrap();
        s = state(&mut peer);
    }
    for (node, side) in [(2u8, Side::Left), (3, Side::Right)] {
        let want = expected_target(&cfg, twist, side);
        let got = jnum(&s, node, "target");
        assert!(
            (got - want).abs() <= 1,
            "node {node}: target {got}, expected {want}"
        );
        assert_eq!(jnum(&s, node, "velocity"), got, "{s}");
        assert_eq!(jstr(&s, node, "state"), "Operation enabled");
    }
    // The master lives for two consumer times more: no consumer times out.
    run(&mut drv, 2 * cfg.consumer_time, Some(twist)).unwrap();
    let s = state(&mut peer);
    for node in [2u8, 3] {
        assert_eq!(jstr(&s, node, "state"), "Operation enabled", "{s}");
        assert_eq!(
            s[node.to_string()]["counters"]["consumer_timeouts"],
            0,
            "{s}"
        );
    }
    // Released in order; the consumer entry is cleared, so the master's silence afterwards is
    // no lost host.
    drv.shutdown().unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    let s = quit(peer);
    for node in [2u8, 3] {
        assert_eq!(jstr(&s, node, "state"), "Ready to switch on", "{s}");
        assert_eq!(jnum(&s, node, "nmt"), 127);
        assert_eq!(jnum(&s, node, "target"), 0);
        assert_eq!(s[node.to_string()]["consumer"], serde_json::json!([]));
        assert_eq!(
            s[node.to_string()]["counters"]["consumer_timeouts"],
            0,
            "the consumer never timed out: {s}"
        );
    }
    let c = drv.can_stats();
    assert!(c.master_heartbeats > 10, "{c}");
    println!("python EDS drives: CANopen {c}");
}

#[test]
fn python_canopen_drives_with_fixed_mappings_and_sync() {
    let Some(py) = python::require("CiA 402 base against python-canopen drives with fixed PDOs")
    else {
        return;
    };
    let eds = eds_file("opros-drive402-fixed.eds");
    let cable = PtyCable::new().unwrap();
    let mut peer = eds_peer(&py, &cable, &eds);
    // The TPDOs of this drive have no event timer: without SYNC the bring-up names that.
    let cfg = Cia402Config {
        eds: Some(eds.clone()),
        consumer_time: Duration::from_millis(1000),
        ..relaxed()
    };
    let mut drv = open_base(cable.a(), cfg.clone());
    let e = run_until_fault(&mut drv, Duration::from_secs(30), None);
    assert_eq!(
        e,
        BaseIoError::PdoNoEventTimer {
            node: 2,
            pdo: 0x1800
        },
        "{e}"
    );
    drop(drv);
    let cfg = Cia402Config {
        sync_period: Duration::from_millis(20),
        ..cfg
    };
    let mut drv = open_base(cable.a(), cfg.clone());
    run_until(&mut drv, Duration::from_secs(30), None, "enable", |d| {
        d.is_enabled()
    });
    let caps = drv.drive(Side::Left).caps;
    assert_eq!(caps.fixed_mapping, [true, true, true], "{caps:?}");
    assert!(caps.velocity_measured, "0x606C in the fixed TPDO1");
    let twist = Twist::new(-0.15, 0.2);
    let settled = |s: &serde_json::Value, drv: &Cia402Base| {
        (drv.odometry().twist.linear + 0.15).abs() < 0.01
            && [(2u8, Side::Left), (3, Side::Right)]
                .into_iter()
                .all(|(node, side)| {
                    (jnum(s, node, "target") - expected_target(&cfg, twist, side)).abs() <= 1
                        && s[node.to_string()]["counters"]["syncs"]
                            .as_u64()
                            .unwrap_or(0)
                            > 20
                })
    };
    let t0 = Instant::now();
    run(&mut drv, Duration::from_millis(500), Some(twist)).unwrap();
    let mut s = state(&mut peer);
    while !settled(&s, &drv) && t0.elapsed() < Duration::from_secs(30) {
        run(&mut drv, Duration::from_millis(100), Some(twist)).unwrap();
        s = state(&mut peer);
    }
    for (node, side) in [(2u8, Side::Left), (3, Side::Right)] {
        let want = expected_target(&cfg, twist, side);
        let got = jnum(&s, node, "target");
        assert!(
            (got - want).abs() <= 1,
            "node {node}: target {got}, expected {want}"
        );
        assert!(s[node.to_string()]["counters"]["syncs"].as_u64().unwrap() > 20);
    }
    let v = drv.odometry().twist;
    assert!((v.linear + 0.15).abs() < 0.01, "velocity from TPDO1: {v:?}");
    drv.shutdown().unwrap();
    let s = quit(peer);
    assert_eq!(jstr(&s, 2, "state"), "Ready to switch on");
}

#[test]
fn python_canopen_drives_from_a_shipped_eds() {
    // e35.eds of python-canopen's distribution: a CiA 402 servo with neither an RPDO deadline
    // nor a heartbeat consumer, its RPDO synchronous by default (transmission type 1).
    let Some(e35) = python::canopen_sdist_file("a shipped EDS", "examples/eds/e35.eds") else {
        return;
    };
    let Some(py) = python::require("CiA 402 base against python-canopen drives from e35.eds")
    else {
        return;
    };
    let cable = PtyCable::new().unwrap();
    let mut peer = eds_peer(&py, &cable, &e35);
    let cfg = Cia402Config {
        eds: Some(e35.clone()),
        ..relaxed()
    };
    let mut drv = open_base(cable.a(), cfg.clone());
    run_until(&mut drv, Duration::from_secs(30), None, "enable", |d| {
        d.is_enabled()
    });
    let caps = drv.drive(Side::Left).caps;
    assert_eq!(
        caps.host_watchdog(),
        cris::cia402::HostWatchdog::None,
        "{caps:?}"
    );
    assert_eq!(
        caps.consumer_missing, None,
        "known from the EDS: nothing asked"
    );
    assert!(caps.rpdo_deadline_absent);
    let twist = Twist::new(0.1, 0.0);
    run(&mut drv, Duration::from_millis(1000), Some(twist)).unwrap();
    let s = state(&mut peer);
    assert_eq!(
        jnum(&s, 2, "target"),
        expected_target(&cfg, twist, Side::Left)
    );
    assert_eq!(drv.can_stats().sdo_aborts, 0, "{}", drv.can_stats());
    drv.shutdown().unwrap();
    quit(peer);
}

// ---------------------------------------------------------------------------------------------
// The host dies: `kill -9` of the master process while python-canopen drives watch its heartbeat.

/// The environment variable that makes [`kill_9_master`] a master: the pty path of its end of
/// the cable.
const MASTER_LINK: &str = "OPROS_TEST_CIA402_MASTER_LINK";
/// The consumer time the master configures in the drives for this test \[ms\].
const KILL_CONSUMER_MS: u64 = 1000;

fn kill_9_config(eds: &Path) -> Cia402Config {
    Cia402Config {
        eds: Some(eds.to_owned()),
        consumer_time: Duration::from_millis(KILL_CONSUMER_MS),
        ..relaxed()
    }
}

const KILL_TWIST: Twist = Twist {
    linear: 0.2,
    angular: -0.3,
};

/// The master process of [`python_canopen_drives_stop_by_themselves_after_kill_9_of_the_master`]
/// (run by it, in a process of its own): enables the drives on the pty named by
/// `OPROS_TEST_CIA402_MASTER_LINK`, prints `MASTER ENABLED`, then drives until it is killed.
#[test]
#[ignore = "the master process of the kill -9 test, which runs it"]
fn kill_9_master() {
    let link = std::env::var_os(MASTER_LINK).expect("OPROS_TEST_CIA402_MASTER_LINK");
    let eds = eds_file("opros-drive402-hb.eds");
    let mut drv = open_base(Path::new(&link), kill_9_config(&eds));
    run_until(&mut drv, Duration::from_secs(60), None, "enable", |d| {
        d.is_enabled()
    });
    println!("MASTER ENABLED");
    loop {
        if let Err(e) = step(&mut drv, Some(KILL_TWIST)) {
            // Printed on stderr: the test reports it if the master ends before it is killed.
            panic!(
                "master: {}",
                drv.fault_report().map_or(e.to_string(), |r| r.to_string())
            );
        }
    }
}

#[test]
fn python_canopen_drives_stop_by_themselves_after_kill_9_of_the_master() {
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let Some(py) = python::require("CiA 402 drives watching the heartbeat of a killed master")
    else {
        return;
    };
    let eds = eds_file("opros-drive402-hb.eds");
    let cfg = kill_9_config(&eds);
    let cable = PtyCable::new().unwrap();
    let mut peer = eds_peer(&py, &cable, &eds);
    // The master: this test binary again, running only `kill_9_master`.
    let mut master = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "cia402_pty::kill_9_master", "--ignored"])
        .args(["--nocapture", "--test-threads=1"])
        .env(MASTER_LINK, cable.a())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = nix::unistd::Pid::from_raw(i32::try_from(master.id()).unwrap());
    let stdout = master.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    // Reads the master's stdout to the end (a full pipe would stall its heartbeat).
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            // libtest prints `test NAME ... ` before it, on the same line.
            if line.ends_with("MASTER ENABLED") {
                let _ = tx.send(());
            }
        }
    });
    if rx.recv_timeout(Duration::from_secs(90)).is_err() {
        let _ = master.kill();
        let out = master.wait_with_output().unwrap();
        panic!(
            "the master did not enable the drives:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // Driven by a live master: targets exact, the consumer configured, no timeout, while the
    // master lives for at least three consumer times of the drives' own clock.
    let want = |side| expected_target(&cfg, KILL_TWIST, side);
    let driven = |s: &serde_json::Value| {
        [(2u8, Side::Left), (3, Side::Right)]
            .into_iter()
            .all(|(node, side)| (jnum(s, node, "target") - want(side)).abs() <= 1)
    };
    let t0 = Instant::now();
    let mut s = state(&mut peer);
    while !driven(&s) {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "targets {} and {}, expected {} and {}",
            jnum(&s, 2, "target"),
            jnum(&s, 3, "target"),
            want(Side::Left),
            want(Side::Right)
        );
        std::thread::sleep(Duration::from_millis(20));
        s = state(&mut peer);
    }
    let alive_since = Instant::now();
    let mut polls = 0;
    while alive_since.elapsed() < Duration::from_millis(3 * KILL_CONSUMER_MS) || polls < 10 {
        for node in [2u8, 3] {
            let n = &s[node.to_string()];
            assert_eq!(
                n["consumer"],
                serde_json::json!([[1, 127, KILL_CONSUMER_MS]])
            );
            assert_eq!(n["counters"]["consumer_timeouts"], 0, "master alive: {s}");
            assert_eq!(jstr(&s, node, "state"), "Operation enabled", "{s}");
        }
        assert!(driven(&s), "{s}");
        assert_eq!(
            master.try_wait().unwrap(),
            None,
            "the master ended by itself"
        );
        std::thread::sleep(Duration::from_millis(100));
        s = state(&mut peer);
        polls += 1;
    }
    // kill -9: no shutdown, no last frame; only the drives' consumers can notice.
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGKILL).unwrap();
    let status = master.wait().unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(status.signal(), Some(9), "{status}");
    let t0 = Instant::now();
    let timed_out = |s: &serde_json::Value| {
        [2u8, 3].into_iter().all(|node| {
            s[node.to_string()]["counters"]["consumer_timeouts"] != 0
                // Quick stop active, then Switch on disabled at the drive's next step.
                && jstr(s, node, "state") == "Switch on disabled"
        })
    };
    let mut s = state(&mut peer);
    while !timed_out(&s) {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no consumer timeout after the master was killed: {s}"
        );
        std::thread::sleep(Duration::from_millis(20));
        s = state(&mut peer);
    }
    let s = quit(peer);
    for node in [2u8, 3] {
        let n = &s[node.to_string()];
        let silence = n["consumer_silence_ms"].as_f64().unwrap();
        // The drive reacted on its consumer time (0x1016), not earlier (a live master is never
        // silent that long, above) and not on anything else: 0x6007 = 3, quick stop.
        assert!(
            silence > KILL_CONSUMER_MS as f64,
            "silence {silence} ms: {s}"
        );
        assert_eq!(n["counters"]["consumer_timeouts"], 1, "{s}");
        assert_eq!(jstr(&s, node, "state"), "Switch on disabled", "{s}");
        assert_eq!(jnum(&s, node, "velocity"), 0, "{s}");
        assert_eq!(jnum(&s, node, "nmt"), 127, "pre-operational: {s}");
        assert!(
            n["emcy_log"]
                .as_array()
                .is_some_and(|l| l.contains(&serde_json::json!(0x8130))),
            "EMCY 0x8130 (heartbeat consumer timeout): {s}"
        );
        println!(
            "node {node}: consumer timeout {silence:.0} ms after the killed master's last \
             heartbeat (consumer time {KILL_CONSUMER_MS} ms)"
        );
    }
}
