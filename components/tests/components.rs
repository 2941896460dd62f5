//! The robot components over real transports and real (emulated) robots: one component drives
//! the simulated base or an iRobot Create 2 (emulated behind a pseudo-terminal), chosen by its
//! device string alone; driver faults map to the lifecycle; the bumper safety stops the base.

use std::sync::Arc;
use std::time::{Duration, Instant};

use components::robot::{BumperSensor, Cruise, RobotProcessor};
use cris::create2::OiMode;
use cris_sim::create2::{EmulatorConfig, PtyEmulator};
use rt_executor::{
    ComponentSpec, Container, ContainerConfig, ExecutionMode, MigrationPolicy, PeriodicSpec,
    Request, State,
};
use shm_ports::{Connection, ShmPorts};

mod vision;

fn namespace(tag: &str) -> String {
    format!("ct{}{tag}", std::process::id())
}

fn mode(period_ms: u64) -> ExecutionMode {
    let mut p = PeriodicSpec::new(Duration::from_millis(period_ms), 30);
    // Test machines are shared: a late cycle is counted, never acted upon.
    p.on_overrun = MigrationPolicy::Ignore;
    ExecutionMode::Periodic(p)
}

/// A container with RobotProcessor on `device`, a Cruise at 0.2 m/s and, if `safety`, a
/// BumperSensor, wired through the shared-memory transport.
fn robot(device: &str, world: Option<&str>, safety: bool, tag: &str) -> (Container, String) {
    let ns = namespace(tag);
    let mut conns = vec![Connection::service(
        ("cruise", "WheelControl"),
        ("base", "WheelControl"),
    )];
    if safety {
        conns.push(Connection::event(("base", "bumper"), ("safety", "bumper")));
        conns.push(Connection::service(
            ("safety", "WheelControl"),
            ("base", "WheelControl"),
        ));
    }
    let transport = ShmPorts::builder()
        .namespace(&ns)
        .connections(conns)
        .create()
        .unwrap();
    let mut c = Container::new(ContainerConfig {
        lock_memory: false,
        prefault_stack: 64 * 1024,
        ..ContainerConfig::default()
    });
    c.set_port_provider(Arc::new(transport));
    let mut cfg = cris::RobotConfig::default();
    if let Some(w) = world {
        cfg.sim.world = cris::sim::World::parse(w).unwrap();
    }
    c.add(
        ComponentSpec::new("base", mode(10)),
        Box::new(RobotProcessor::new(device, cfg)),
    )
    .unwrap();
    c.add(
        ComponentSpec::new("cruise", mode(20)),
        Box::new(Cruise::new(0.2, 0.0)),
    )
    .unwrap();
    if safety {
        c.add(
            ComponentSpec::new("safety", mode(10)),
            Box::new(BumperSensor::new(false)),
        )
        .unwrap();
    }
    (c, ns)
}

fn metric(c: &Container, component: &str, name: &str) -> u64 {
    c.report()
        .components
        .iter()
        .find(|x| x.name == component)
        .and_then(|x| x.metrics.get(name).copied())
        .unwrap_or(0)
}

fn wait(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t = Instant::now();
    while t.elapsed() < timeout {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    f()
}

#[test]
fn the_same_component_drives_a_create2_over_serial() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let device = format!("create2:serial:{}@115200", emu.path().display());
    let (mut c, ns) = robot(&device, None, false, "c2");
    c.initialize().unwrap();
    c.start().unwrap();
    // The driver armed the robot (Start, Safe) and Cruise's 0.2 m/s reaches the wheels as
    // Drive Direct 200/200 mm/s.
    assert!(
        emu.wait_until(Duration::from_secs(10), |s| s.mode == OiMode::Safe
            && s.wheels_mm_s == (200, 200)),
        "{:?}",
        emu.snapshot().wheels_mm_s
    );
    assert!(emu.wait_until(Duration::from_secs(10), |s| s.truth.x > 0.05));
    assert!(metric(&c, "cruise", "accepted") > 0);
    c.stop().unwrap();
    // Stopping the component stops the robot.
    assert!(emu.wait_until(Duration::from_secs(5), |s| s.wheels_mm_s == (0, 0)));
    c.destroy().unwrap();
    drop(c);
    let _ = shm_ports::remove_namespace(&ns);
}

#[test]
fn a_lost_link_puts_the_component_in_error_and_recover_reconnects() {
    let dir = tempfile_dir();
    let alias = dir.join("create2");
    let mut emu = PtyEmulator::spawn_at(EmulatorConfig::default(), &alias).unwrap();
    let device = format!("create2:serial:{}@115200", alias.display());
    let (mut c, ns) = robot(&device, None, false, "lost");
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(emu.wait_until(Duration::from_secs(10), |s| s.wheels_mm_s == (200, 200)));
    emu.unplug();
    assert!(
        wait(Duration::from_secs(10), || c.state("base")
            == Some(State::Error)),
        "state {:?}",
        c.state("base")
    );
    let fault = c
        .report()
        .components
        .iter()
        .find(|x| x.name == "base")
        .and_then(|x| x.last_fault.clone())
        .unwrap();
    assert!(fault.contains("on_execute"), "{fault}");
    // While unplugged, recover fails and names the device; the component stays in Error.
    let e = c.request("base", Request::Recover).unwrap_err().to_string();
    assert!(e.contains(&alias.display().to_string()), "{e}");
    assert_eq!(c.state("base"), Some(State::Error));
    emu.replug().unwrap();
    assert_eq!(c.request("base", Request::Recover).unwrap(), State::Ready);
    assert_eq!(c.request("base", Request::Start).unwrap(), State::Active);
    assert!(
        emu.wait_until(Duration::from_secs(10), |s| s.mode == OiMode::Safe
            && s.wheels_mm_s == (200, 200))
    );
    c.stop().unwrap();
    c.destroy().unwrap();
    drop(c);
    let _ = shm_ports::remove_namespace(&ns);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_bumper_safety_stops_the_simulated_base_at_the_wall() {
    // A wall 0.5 m ahead; the base (radius 0.17 m) touches it after ~0.33 m.
    let (mut c, ns) = robot("sim", Some("rect:0.5,-1,0.6,1"), true, "bump");
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(
        wait(Duration::from_secs(20), || metric(
            &c,
            "base",
            "emergency_stops"
        ) >= 1),
        "no emergency stop"
    );
    assert!(wait(Duration::from_secs(10), || metric(
        &c, "cruise", "refused"
    ) >= 5));
    c.stop().unwrap();
    assert_eq!(metric(&c, "safety", "stops"), 1, "one press, one stop");
    assert_eq!(metric(&c, "safety", "failed_calls"), 0);
    let r = c.report();
    let safety = r.components.iter().find(|x| x.name == "safety").unwrap();
    assert!(safety.counters.events >= 1);
    assert!(r.components.iter().all(|x| x.state == State::Inactive));
    c.destroy().unwrap();
    drop(c);
    let _ = shm_ports::remove_namespace(&ns);
}

fn tempfile_dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!(
        "opros-components-{}-{}",
        std::process::id(),
        Instant::now().elapsed().as_nanos()
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}
