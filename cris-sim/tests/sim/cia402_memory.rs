//! The CiA 402 base against simulated drives on an in-memory bus, on synthetic time.

use std::time::Duration;

use cris::can::{CanBus, CanFrame};
use cris::canopen::{NmtCommand, NmtState, NodeId, encode_nmt};
use cris::cia402::{Cia402Base, Cia402Config, HostWatchdog, Side, State};
use cris::{
    BaseCommandError, BaseIoError, Battery, Bumpers, Driver, Fault, LinkIoError, MobileBase,
    Timestamp, Twist,
};
use cris_sim::cia402::{DriveSim, DriveSimConfig, DriveSimSnapshot, SimBus};

const STEP_MS: u64 = 5;
const LEFT: u8 = 2;
const RIGHT: u8 = 3;

struct Rig {
    drv: Cia402Base<SimBus>,
    t: Timestamp,
}

fn cfg() -> Cia402Config {
    Cia402Config {
        left_node: LEFT,
        right_node: RIGHT,
        right_inverted: true,
        ..Cia402Config::default()
    }
}

impl Rig {
    fn with(bus: SimBus, cfg: Cia402Config, t: Timestamp) -> Rig {
        Rig {
            drv: Cia402Base::with_bus(bus, cfg, t).unwrap(),
            t,
        }
    }

    fn new() -> Rig {
        let t = Timestamp::from_millis(1000);
        Rig::with(SimBus::pair(LEFT, RIGHT, t), cfg(), t)
    }

    fn enabled() -> Rig {
        let mut r = Rig::new();
        r.run_until(2000, None, |d| d.is_enabled()).unwrap();
        r
    }

    fn bus(&mut self) -> &mut SimBus {
        self.drv.bus_mut()
    }

    fn snap(&self, node: u8) -> DriveSimSnapshot {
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
        mut pred: impl FnMut(&Cia402Base<SimBus>) -> bool,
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
fn brings_both_drives_to_operation_enabled() {
    let mut r = Rig::new();
    let took = r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    assert!(took < 500, "took {took} ms of synthetic time");
    for node in [LEFT, RIGHT] {
        let s = r.snap(node);
        assert_eq!(s.nmt, NmtState::Operational);
        assert_eq!(s.state, State::OperationEnabled);
        assert_eq!(s.mode, 3, "profile velocity");
        assert_eq!(s.heartbeat_ms, 100);
        assert_eq!(s.controlword, 0x000F);
        assert!(s.counters.rpdos > 0 && s.counters.tpdos > 0);
        assert_eq!(s.counters.sdo_aborts, 0, "{s:?}");
    }
    let l = r.drv.drive(Side::Left);
    assert_eq!(l.node, NodeId::new(LEFT).unwrap());
    assert_eq!(l.name(), Some("opros simulated CiA 402 drive"));
    assert_eq!(l.device_type, Some(0x0002_0192));
    assert!(l.enabled);
    assert_eq!(l.state(), Some(State::OperationEnabled));
    let c = r.drv.can_stats();
    assert_eq!(c.enables, 1);
    assert_eq!(c.sdo_aborts + c.sdo_timeouts + c.bad_length, 0, "{c}");
    assert!(c.sdo_transfers >= 2 * 28, "{c}");
    // The controlwords the drives saw: 0x06, 0x07, 0x0F (and refreshes of the same).
    assert!(r.snap(LEFT).counters.controlwords >= 3);
    assert!(!r.drv.bumpers().any_bump() && !r.drv.bumpers().safety_condition());
    assert_eq!(r.drv.battery().capacity, 0.0);
}

#[test]
fn a_twist_moves_the_wheels_and_odometry_follows_the_positions() {
    let mut r = Rig::enabled();
    let k = r.drv.config().metres_per_count();
    let (l0, r0) = (r.snap(LEFT).position, r.snap(RIGHT).position);
    r.run(2000, Some(Twist::new(0.2, 0.0))).unwrap();
    let (sl, sr) = (r.snap(LEFT), r.snap(RIGHT));
    let expect = (0.2 / k).round() as i32;
    assert_eq!(sl.target_velocity, expect);
    assert_eq!(sr.target_velocity, -expect, "the right drive is inverted");
    // Stop and let the last TPDOs arrive.
    r.run(300, Some(Twist::ZERO)).unwrap();
    let (sl, sr) = (r.snap(LEFT), r.snap(RIGHT));
    assert_eq!((sl.velocity, sr.velocity), (0, 0));
    let travel = r.drv.wheel_travel();
    assert!(
        (travel.0 - f64::from(sl.position.wrapping_sub(l0)) * k).abs() < 1e-9,
        "left travel {travel:?} vs drive position {}",
        sl.position
    );
    assert!((travel.1 + f64::from(sr.position.wrapping_sub(r0)) * k).abs() < 1e-9);
    let o = r.drv.odometry();
    assert!((o.pose.x - travel.0).abs() < 1e-9, "{o:?}");
    assert!(o.pose.y.abs() < 1e-9 && o.pose.theta.abs() < 1e-9);
    assert!((o.pose.x - 0.4).abs() < 0.01, "0.2 m/s for 2 s: {o:?}");
    // A turn in place.
    r.run(1000, Some(Twist::new(0.0, 1.0))).unwrap();
    let w = r.drv.wheel_speeds();
    assert!(
        (w.left + 0.2).abs() < 1e-3 && (w.right - 0.2).abs() < 1e-3,
        "{w:?}"
    );
    assert!((r.drv.odometry().twist.angular - 1.0).abs() < 0.01);
    r.run(300, Some(Twist::ZERO)).unwrap();
    let theta = r.drv.odometry().pose.theta;
    assert!((theta - 1.0).abs() < 0.03, "{theta}");
}

#[test]
fn position_wraparound_is_seamless() {
    let t = Timestamp::from_millis(1000);
    let mk = |node, p| {
        DriveSim::new(&DriveSimConfig {
            node,
            initial_position: p,
            ..DriveSimConfig::default()
        })
        .unwrap()
    };
    let bus = SimBus::new(
        vec![mk(LEFT, i32::MAX - 50_000), mk(RIGHT, i32::MIN + 50_000)],
        t,
        "sim",
    );
    let mut r = Rig::with(bus, cfg(), t);
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    r.run(1500, Some(Twist::new(0.5, 0.0))).unwrap();
    r.run(300, Some(Twist::ZERO)).unwrap();
    assert!(r.snap(LEFT).position < 0, "left wrapped past i32::MAX");
    assert!(
        r.snap(RIGHT).position > 0,
        "right (inverted) wrapped past i32::MIN"
    );
    let x = r.drv.odometry().pose.x;
    assert!((x - 0.75).abs() < 0.01, "{x}");
    assert!(r.drv.odometry().pose.theta.abs() < 1e-9);
}

#[test]
fn deadman_zeroes_the_target_when_commands_stop() {
    let mut r = Rig::enabled();
    r.run(200, Some(Twist::new(0.1, 0.0))).unwrap();
    assert_ne!(r.snap(LEFT).target_velocity, 0);
    r.run(400, None).unwrap();
    assert_ne!(
        r.snap(LEFT).target_velocity,
        0,
        "within the deadman timeout"
    );
    r.run(200, None).unwrap();
    assert_eq!(r.snap(LEFT).target_velocity, 0);
    assert_eq!(r.snap(RIGHT).target_velocity, 0);
    assert_eq!(r.snap(LEFT).state, State::OperationEnabled, "still enabled");
    assert_eq!(r.drv.link_stats().deadman_stops, 1);
    r.run(500, None).unwrap();
    assert_eq!(r.drv.link_stats().deadman_stops, 1, "counted once");
    r.run(50, Some(Twist::new(0.1, 0.0))).unwrap();
    assert_ne!(r.snap(LEFT).target_velocity, 0, "a new command restarts");
}

#[test]
fn a_silent_node_is_a_lost_heartbeat_and_reconnect_brings_it_back() {
    let mut r = Rig::enabled();
    r.run(100, Some(Twist::new(0.1, 0.0))).unwrap();
    r.bus().drive_mut(RIGHT).unwrap().set_silent(true);
    let e = r.run(1000, Some(Twist::new(0.1, 0.0))).unwrap_err();
    // The TPDOs stop at the same time; whichever timeout comes first, it is a lost link.
    assert!(
        e == BaseIoError::HeartbeatLost { node: RIGHT }
            || e == BaseIoError::PdoTimeout { node: RIGHT },
        "{e}"
    );
    assert_eq!(
        e,
        BaseIoError::HeartbeatLost { node: RIGHT },
        "350 ms < 500 ms"
    );
    assert_eq!(r.drv.fault(), Some(Fault::LinkLost));
    assert_eq!(
        r.snap(LEFT).target_velocity,
        0,
        "the other wheel was stopped"
    );
    assert_eq!(
        r.drv.set_twist(Twist::new(0.1, 0.0), r.t),
        Err(BaseCommandError::Faulted(Fault::LinkLost))
    );
    assert_eq!(
        r.drv.fault_report().unwrap().to_string(),
        "sim-can: link lost: node 3: heartbeat lost (none within the consumer timeout)"
    );
    // Still dead: the bring-up times out on the first SDO.
    r.drv.reconnect(r.t).unwrap();
    let e = r.run(1000, None).unwrap_err();
    assert!(
        matches!(
            e,
            BaseIoError::Sdo {
                node: RIGHT,
                error: cris::canopen::SdoError::Timeout {
                    index: 0x1000,
                    sub: 0
                }
            }
        ),
        "{e}"
    );
    assert_eq!(e.fault(), Fault::LinkLost);
    // Back.
    r.bus().drive_mut(RIGHT).unwrap().set_silent(false);
    r.drv.reconnect(r.t).unwrap();
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    r.run(200, Some(Twist::new(0.1, 0.0))).unwrap();
    assert_ne!(r.snap(RIGHT).target_velocity, 0);
    let s = r.drv.link_stats();
    assert_eq!(s.reconnects, 2);
    assert_eq!(r.drv.can_stats().heartbeat_lost, 1);
    assert_eq!(r.drv.can_stats().sdo_timeouts, 1);
}

#[test]
fn an_emcy_fault_is_a_safety_stop_cleared_by_a_fault_reset_on_reconnect() {
    let mut r = Rig::enabled();
    r.run(100, Some(Twist::new(0.1, 0.0))).unwrap();
    r.bus()
        .with_drive(LEFT, |d, out| d.inject_fault(0x2310, out));
    let e = r.run(100, Some(Twist::new(0.1, 0.0))).unwrap_err();
    assert_eq!(
        e,
        BaseIoError::DriveFault {
            node: LEFT,
            code: 0x2310
        }
    );
    assert_eq!(e.fault(), Fault::SafetyStop);
    assert_eq!(
        e.to_string(),
        "safety stop: node 2: drive fault, EMCY 0x2310 (continuous over-current)"
    );
    assert_eq!(r.snap(RIGHT).target_velocity, 0);
    r.run(50, None).unwrap_err();
    assert_eq!(r.snap(LEFT).state, State::Fault);
    assert_eq!(r.drv.drive(Side::Left).last_emcy.unwrap().code, 0x2310);
    r.drv.reconnect(r.t).unwrap();
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    assert_eq!(r.snap(LEFT).state, State::OperationEnabled);
    assert_eq!(r.snap(LEFT).error_code, 0);
    assert_eq!(r.drv.can_stats().fault_resets, 1);
    assert_eq!(
        r.drv.drive(Side::Left).last_emcy.unwrap().code,
        0,
        "the reset EMCY"
    );
    assert_eq!(r.drv.link_stats().safety_stops, 1);
}

#[test]
fn a_local_quick_stop_and_an_nmt_stop_are_safety_stops() {
    let mut r = Rig::enabled();
    r.bus().drive_mut(RIGHT).unwrap().quick_stop_input();
    let e = r.run(100, None).unwrap_err();
    assert!(
        matches!(e, BaseIoError::DriveStateLost { node: RIGHT, .. }),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("left Operation enabled (statusword 0x02"),
        "{e}"
    );
    r.drv.reconnect(r.t).unwrap();
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    // Another master stops node 2.
    r.run(300, None).unwrap();
    let t = r.t;
    r.bus().with_drive(LEFT, |d, out| {
        d.receive(&encode_nmt(NmtCommand::Stop, None), t, out)
    });
    let e = r.run(300, None).unwrap_err();
    // Stopped: no more TPDOs and a heartbeat saying Stopped.
    assert_eq!(
        e,
        BaseIoError::NmtStateLost {
            node: LEFT,
            state: 4
        }
    );
    assert_eq!(
        e.to_string(),
        "safety stop: node 2 left NMT Operational (reports Stopped)"
    );
}

#[test]
fn bring_up_faults_wrong_device_and_missing_node() {
    let t = Timestamp::from_millis(1000);
    let io = DriveSim::new(&DriveSimConfig {
        node: RIGHT,
        device_type: 0x0000_0191, // CiA 401 I/O module
        ..DriveSimConfig::default()
    })
    .unwrap();
    let nameless = || {
        DriveSim::new(&DriveSimConfig {
            node: LEFT,
            name: String::new(),
            ..DriveSimConfig::default()
        })
        .unwrap()
    };
    let right = DriveSim::new(&DriveSimConfig {
        node: RIGHT,
        ..DriveSimConfig::default()
    })
    .unwrap();
    // A drive without a name is fine (0x1008 aborts with "no data available").
    let mut r = Rig::with(SimBus::new(vec![nameless(), right], t, "sim"), cfg(), t);
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    assert_eq!(r.drv.drive(Side::Left).name(), None);
    assert_eq!(
        r.drv.drive(Side::Right).name(),
        Some("opros simulated CiA 402 drive")
    );
    assert_eq!(r.drv.can_stats().sdo_aborts, 1);

    let mut r = Rig::with(SimBus::new(vec![nameless(), io], t, "sim"), cfg(), t);
    let e = r.run(1000, None).unwrap_err();
    assert_eq!(
        e,
        BaseIoError::WrongDevice {
            node: RIGHT,
            device_type: 0x191
        }
    );
    assert_eq!(e.fault(), Fault::Protocol);
    assert_eq!(
        e.to_string(),
        "protocol fault: node 3 is not a CiA 402 drive (device type 0x00000191, profile 401)"
    );

    // Only one drive on the bus.
    let mut r = Rig::with(SimBus::pair(LEFT, 9, t), cfg(), t);
    let e = r.run(2000, None).unwrap_err();
    assert!(matches!(e, BaseIoError::Sdo { node: RIGHT, .. }), "{e}");
    assert_eq!(e.fault(), Fault::LinkLost);
    assert_eq!(
        e.to_string(),
        "link lost: node 3: SDO 0x1000:00: no response (timed out)"
    );
}

#[test]
fn bad_frames_are_counted_not_fatal() {
    let mut r = Rig::enabled();
    let before = r.drv.link_stats();
    for f in [
        CanFrame::standard(0x182, &[0x37]).unwrap(), // TPDO1 too short
        CanFrame::standard(0x702, &[0x05, 0x00]).unwrap(), // heartbeat of 2 bytes
        CanFrame::standard(0x702, &[0x33]).unwrap(), // undefined NMT state
        CanFrame::standard(0x082, &[0x10, 0x23]).unwrap(), // EMCY of 2 bytes
        CanFrame::standard(0x582, &[0x60]).unwrap(), // SDO of 1 byte
    ] {
        r.bus().inject(f);
    }
    r.bus()
        .inject(CanFrame::standard(0x18A, &[1, 2, 3]).unwrap()); // another node's TPDO
    r.run(100, Some(Twist::new(0.1, 0.0))).unwrap();
    let s = r.drv.link_stats();
    assert_eq!(s.malformed - before.malformed, 5);
    assert_eq!(r.drv.can_stats().bad_length, 5);
    assert!(r.drv.can_stats().frames_ignored >= 1);
    assert!(r.drv.fault().is_none());
}

#[test]
fn an_unplugged_bus_is_a_lost_link_recovered_after_replug() {
    let mut r = Rig::enabled();
    r.bus().unplug();
    let e = r.run(20, Some(Twist::new(0.1, 0.0))).unwrap_err();
    assert_eq!(e, BaseIoError::Link(LinkIoError::Closed));
    let err = r.drv.reconnect(r.t).unwrap_err().to_string();
    assert!(err.starts_with("sim-can: cannot open"), "{err}");
    assert_eq!(r.drv.fault(), Some(Fault::LinkLost), "still faulted");
    r.bus().replug();
    r.drv.reconnect(r.t).unwrap();
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    let x0 = r.drv.odometry().pose.x;
    r.run(500, Some(Twist::new(0.2, 0.0))).unwrap();
    r.run(100, Some(Twist::ZERO)).unwrap();
    assert!(
        r.drv.odometry().pose.x > x0 + 0.09,
        "odometry continues after the reconnect"
    );
    let s = r.drv.link_stats();
    assert_eq!((s.link_lost, s.reconnects), (1, 1));
}

#[test]
fn shutdown_releases_the_drives() {
    let mut r = Rig::enabled();
    r.run(100, Some(Twist::new(0.1, 0.0))).unwrap();
    r.drv.shutdown().unwrap();
    let t = r.t;
    r.bus().advance(t);
    for node in [LEFT, RIGHT] {
        let s = r.snap(node);
        assert_eq!(s.state, State::ReadyToSwitchOn);
        assert_eq!(s.nmt, NmtState::PreOperational);
        assert_eq!((s.target_velocity, s.velocity), (0, 0));
    }
    // Released drives stay quiet; no RPDO deadline fault follows.
    r.run(1000, None).unwrap();
    assert_eq!(r.snap(LEFT).counters.rpdo_timeouts, 0);
    // And the base can be brought up again.
    r.drv.reconnect(r.t).unwrap();
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
}

#[test]
fn quick_stop_brakes_both_drives_and_reconnect_re_enables() {
    let mut r = Rig::enabled();
    r.run(200, Some(Twist::new(0.2, 0.0))).unwrap();
    assert_ne!(r.snap(LEFT).velocity, 0);
    r.drv.quick_stop().unwrap();
    assert!(!r.drv.is_enabled());
    let t = r.t;
    r.bus().advance(t);
    for node in [LEFT, RIGHT] {
        let s = r.snap(node);
        assert_eq!(s.controlword, 0x0002);
        assert_eq!(s.velocity, 0);
        assert_eq!(s.state, State::SwitchOnDisabled, "option code 2: {s:?}");
        assert_eq!(s.nmt, NmtState::Operational);
    }
    r.run(300, Some(Twist::new(0.2, 0.0))).unwrap();
    assert_eq!(
        r.snap(LEFT).target_velocity,
        0,
        "released: commands do not go out"
    );
    r.drv.reconnect(r.t).unwrap();
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    r.run(100, Some(Twist::new(0.2, 0.0))).unwrap();
    assert_ne!(r.snap(LEFT).velocity, 0);
}

#[test]
fn the_drive_faults_itself_when_the_host_stops_refreshing() {
    // The master's heartbeat off: the RPDO deadline (0x1400:5, 500 ms) catches the dead host.
    let t = Timestamp::from_millis(1000);
    let quiet = Cia402Config {
        master_heartbeat: Duration::ZERO,
        ..cfg()
    };
    let mut r = Rig::with(SimBus::pair(LEFT, RIGHT, t), quiet, t);
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    assert_eq!(
        r.drv.drive(Side::Left).caps.host_watchdog(),
        HostWatchdog::RpdoDeadline
    );
    r.run(100, Some(Twist::new(0.1, 0.0))).unwrap();
    // The host hangs: the simulated drives keep running on their own time.
    for _ in 0..200 {
        r.t += Duration::from_millis(5);
        let t = r.t;
        r.bus().advance(t);
    }
    let s = r.snap(LEFT);
    assert_eq!(s.state, State::Fault);
    assert_eq!(s.error_code, cris_sim::cia402::EMCY_RPDO_TIMEOUT);
    assert_eq!(s.velocity, 0);
    assert_eq!(s.counters.consumer_timeouts, 0, "nothing to consume");
    let e = r.run(10, None).unwrap_err();
    assert!(
        matches!(e, BaseIoError::DriveFault { code: 0x8250, .. }),
        "{e}"
    );
    r.drv.reconnect(r.t).unwrap();
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();

    // With the master's heartbeat (the default) the consumer (350 ms) is first.
    let mut r = Rig::enabled();
    let caps = r.drv.drive(Side::Left).caps;
    assert_eq!(caps.consumer, Some((1, 350)));
    assert_eq!(caps.host_watchdog(), HostWatchdog::Both);
    assert_eq!(r.snap(LEFT).consumer[0], (0x7F << 16) | 350);
    r.run(100, Some(Twist::new(0.1, 0.0))).unwrap();
    for _ in 0..100 {
        r.t += Duration::from_millis(5);
        let t = r.t;
        r.bus().advance(t);
    }
    let s = r.snap(LEFT);
    assert_eq!(s.state, State::Fault);
    assert_eq!(s.error_code, cris_sim::cia402::EMCY_HEARTBEAT);
    assert_eq!(s.nmt, NmtState::PreOperational, "0x1029: pre-operational");
    assert_eq!(s.counters.consumer_timeouts, 1);
    let silence = s.last_consumer_silence.unwrap();
    assert!(
        silence > Duration::from_millis(350) && silence <= Duration::from_millis(355),
        "timed out {silence:?} after the last heartbeat (consumer time 350 ms, steps of 5 ms)"
    );
}

#[test]
fn rejects_non_finite_commands_and_limits_speed() {
    let mut r = Rig::enabled();
    assert_eq!(
        r.drv.set_twist(Twist::new(f64::NAN, 0.0), r.t),
        Err(BaseCommandError::NonFinite)
    );
    r.run(100, Some(Twist::new(3.0, 0.0))).unwrap();
    let k = r.drv.config().metres_per_count();
    assert_eq!(r.snap(LEFT).target_velocity, (1.0 / k).round() as i32);
    assert!(r.drv.link_stats().commands_limited > 0);
    assert_eq!(r.drv.link_stats().commands_rejected, 1);
    let bus = SimBus::pair(1, 2, r.t);
    let e = Cia402Base::with_bus(
        bus,
        Cia402Config {
            wheel_base: 0.0,
            ..Cia402Config::default()
        },
        r.t,
    )
    .err()
    .unwrap()
    .to_string();
    assert_eq!(
        e,
        "sim-can: invalid configuration: wheel_base must be a positive number, got 0"
    );
}

#[test]
fn sdo_server_of_the_simulator_answers_segmented_and_aborts_by_the_book() {
    use cris::canopen::sdo::{SdoAbortCode, SdoClient, SdoError, SdoProgress};
    let t = Timestamp::from_millis(1);
    let mut bus = SimBus::pair(LEFT, RIGHT, t);
    while bus.recv().unwrap().is_some() {}
    let node = NodeId::new(LEFT).unwrap();
    let mut c = SdoClient::new(node, Duration::from_millis(100));
    fn transfer(bus: &mut SimBus, first: CanFrame, c: &mut SdoClient) -> Result<Vec<u8>, SdoError> {
        let t = Timestamp::from_millis(1);
        bus.send(&first).unwrap();
        loop {
            let f = bus.recv().unwrap().expect("an answer");
            match c.on_response(&f, t) {
                SdoProgress::Send(n) => {
                    bus.send(&n).unwrap();
                }
                SdoProgress::Done => return Ok(c.data().to_vec()),
                SdoProgress::Failed { error, .. } => return Err(error),
                SdoProgress::Ignored => {}
            }
        }
    }
    let f = c.upload(0x1008, 0, t).unwrap();
    assert_eq!(
        transfer(&mut bus, f, &mut c).unwrap(),
        b"opros simulated CiA 402 drive"
    );
    let f = c.download(0x2000, 0, b"left wheel, 20:1", t).unwrap();
    transfer(&mut bus, f, &mut c).unwrap();
    let f = c.upload(0x2000, 0, t).unwrap();
    assert_eq!(transfer(&mut bus, f, &mut c).unwrap(), b"left wheel, 20:1");
    for (index, sub, write, code) in [
        (0x5555, 0, None, SdoAbortCode::NO_OBJECT),
        (0x1018, 9, None, SdoAbortCode::NO_SUBINDEX),
        (0x6041, 0, Some(vec![0, 0]), SdoAbortCode::READ_ONLY),
        (0x6040, 0, Some(vec![6]), SdoAbortCode::LENGTH_MISMATCH),
        // An object that cannot be mapped.
        (
            0x1A00,
            1,
            Some(0x1008_0020u32.to_le_bytes().to_vec()),
            SdoAbortCode::NOT_MAPPABLE,
        ),
        // A mapping change of a valid PDO (RPDO1 enabled first).
        (0x1400, 0, Some(vec![5]), SdoAbortCode::READ_ONLY),
    ] {
        let f = match &write {
            None => c.upload(index, sub, t).unwrap(),
            Some(d) => c.download(index, sub, d, t).unwrap(),
        };
        let got = transfer(&mut bus, f, &mut c);
        assert_eq!(
            got,
            Err(SdoError::Abort { index, sub, code }),
            "0x{index:04X}:{sub}"
        );
    }
    // Mapping changes need the PDO disabled: enable TPDO1 with one entry, then try to remap.
    for (index, sub, value, size) in [
        (0x1A00u16, 0u8, 0u32, 1usize),
        (0x1A00, 1, 0x6041_0010, 4),
        (0x1A00, 0, 1, 1),
        (0x1800, 1, 0x182, 4),
    ] {
        let f = c
            .download(index, sub, &value.to_le_bytes()[..size], t)
            .unwrap();
        transfer(&mut bus, f, &mut c).unwrap();
    }
    let f = c.download(0x1A00, 0, &[0], t).unwrap();
    assert_eq!(
        transfer(&mut bus, f, &mut c),
        Err(SdoError::Abort {
            index: 0x1A00,
            sub: 0,
            code: SdoAbortCode::PARAMETER_INCOMPATIBLE
        })
    );
}

// ---------------------------------------------------------------------------------------------
// Real object dictionaries: optional objects absent, fixed mappings, SYNC, EDS files.

fn drives(cfg: impl Fn(u8) -> DriveSimConfig) -> Vec<DriveSim> {
    [LEFT, RIGHT]
        .into_iter()
        .map(|n| DriveSim::new(&cfg(n)).unwrap())
        .collect()
}

fn rig_of(cfg_of: impl Fn(u8) -> DriveSimConfig, base: Cia402Config) -> Rig {
    let t = Timestamp::from_millis(1000);
    Rig::with(SimBus::new(drives(cfg_of), t, "sim"), base, t)
}

/// A drive like many real ones: no RPDO event timer (0x1400:5), a heartbeat consumer with two
/// entries.
fn no_deadline(node: u8) -> DriveSimConfig {
    DriveSimConfig {
        node,
        rpdo_event_timer: false,
        consumer_entries: 2,
        ..DriveSimConfig::default()
    }
}

#[test]
fn a_drive_without_rpdo_deadline_watches_the_masters_heartbeat() {
    let mut r = rig_of(no_deadline, cfg());
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    for side in [Side::Left, Side::Right] {
        let caps = r.drv.drive(side).caps;
        assert!(
            caps.rpdo_deadline_absent && caps.rpdo_deadline_ms.is_none(),
            "{caps:?}"
        );
        assert_eq!(caps.consumer, Some((1, 350)));
        assert_eq!(caps.host_watchdog(), HostWatchdog::Heartbeat);
        assert!(caps.heartbeat_producer && caps.velocity_measured);
    }
    let c = r.drv.can_stats();
    assert_eq!(c.optional_absent, 2, "0x1400:05 of both drives: {c}");
    assert_eq!(c.sdo_aborts, 2, "only those: {c}");
    // Driven: the targets are exact; the consumer never times out while the master lives.
    let k = r.drv.config().metres_per_count();
    r.run(5000, Some(Twist::new(0.2, 0.5))).unwrap();
    let w = cris::WheelSpeeds::from_twist(Twist::new(0.2, 0.5), r.drv.config().wheel_base);
    assert_eq!(r.snap(LEFT).target_velocity, (w.left / k).round() as i32);
    assert_eq!(r.snap(RIGHT).target_velocity, -(w.right / k).round() as i32);
    assert_eq!(r.snap(LEFT).consumer[0], (0x7F << 16) | 350);
    for node in [LEFT, RIGHT] {
        assert_eq!(r.snap(node).counters.consumer_timeouts, 0);
    }
    assert!(r.drv.can_stats().master_heartbeats >= 50);
    // Released in order: Shutdown, the consumer entry cleared, pre-operational; the master's
    // silence afterwards is no lost host.
    r.drv.shutdown().unwrap();
    for _ in 0..400 {
        r.t += Duration::from_millis(5);
        let t = r.t;
        r.bus().advance(t);
    }
    for node in [LEFT, RIGHT] {
        let s = r.snap(node);
        assert_eq!(s.state, State::ReadyToSwitchOn, "{s:?}");
        assert_eq!(s.nmt, NmtState::PreOperational);
        assert_eq!(s.consumer[0], 0, "cleared");
        assert_eq!(s.counters.consumer_timeouts, 0);
    }

    // The host dies (the driver is gone without a shutdown): the drives stop by themselves.
    let mut r = rig_of(no_deadline, cfg());
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    r.run(200, Some(Twist::new(0.2, 0.0))).unwrap();
    // The host dies: nothing more comes from it (no update, no heartbeat); the drives run on.
    for _ in 0..200 {
        r.t += Duration::from_millis(5);
        let t = r.t;
        r.bus().advance(t);
    }
    for node in [LEFT, RIGHT] {
        let s = r.snap(node);
        assert_eq!(s.counters.consumer_timeouts, 1, "{s:?}");
        assert_eq!(s.state, State::Fault, "abort connection option 1: fault");
        assert_eq!(s.error_code, cris_sim::cia402::EMCY_HEARTBEAT);
        assert_eq!(s.velocity, 0);
        let silence = s.last_consumer_silence.unwrap();
        assert!(silence > Duration::from_millis(350) && silence <= Duration::from_millis(355));
    }
}

const FIXED_RPDO: &[u32] = &[0x60FF_0020, 0x6040_0010];
const FIXED_TPDO1: &[u32] = &[0x6041_0010, 0x606C_0020];
const FIXED_TPDO2: &[u32] = &[0x6064_0020];

fn fixed(node: u8) -> DriveSimConfig {
    DriveSimConfig {
        node,
        fixed_mappings: [Some(FIXED_RPDO), None, Some(FIXED_TPDO1), Some(FIXED_TPDO2)],
        ..DriveSimConfig::default()
    }
}

#[test]
fn fixed_mappings_are_read_back_and_used() {
    let mut r = rig_of(fixed, cfg());
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    let caps = r.drv.drive(Side::Left).caps;
    assert_eq!(caps.fixed_mapping, [true; 3]);
    assert_eq!(
        caps.mappings[0].entries()[0],
        cris::canopen::PdoEntry::new(0x60FF, 0, 32)
    );
    assert!(caps.velocity_measured);
    assert_eq!(r.drv.can_stats().fixed_mappings, 6);
    let k = r.drv.config().metres_per_count();
    let (l0, r0) = (r.snap(LEFT).position, r.snap(RIGHT).position);
    r.run(1000, Some(Twist::new(0.2, 0.0))).unwrap();
    let expect = (0.2 / k).round() as i32;
    assert_eq!(r.snap(LEFT).target_velocity, expect);
    assert_eq!(r.snap(RIGHT).target_velocity, -expect);
    r.run_until(1000, Some(Twist::ZERO), |d| {
        d.drive(Side::Left).velocity == 0 && d.drive(Side::Right).velocity == 0
    })
    .unwrap();
    r.run(100, Some(Twist::ZERO)).unwrap();
    let (tl, tr) = r.drv.wheel_travel();
    let (sl, sr) = (r.snap(LEFT), r.snap(RIGHT));
    assert!((tl - f64::from(sl.position.wrapping_sub(l0)) * k).abs() < 1e-9);
    assert!((tr + f64::from(sr.position.wrapping_sub(r0)) * k).abs() < 1e-9);
    assert!(tl > 0.15, "{tl}");
}

#[test]
fn a_fixed_mapping_lacking_an_object_is_named() {
    const NO_TARGET: &[u32] = &[0x6040_0010];
    let mut r = rig_of(
        |node| DriveSimConfig {
            node,
            fixed_mappings: [Some(NO_TARGET), None, None, None],
            ..DriveSimConfig::default()
        },
        cfg(),
    );
    let e = r.run(1000, None).unwrap_err();
    assert_eq!(
        e,
        BaseIoError::PdoMappingLacks {
            node: LEFT,
            pdo: 0x1600,
            object: 0x60FF
        }
    );
    assert_eq!(
        e.to_string(),
        "protocol fault: node 2: the fixed mapping 0x1600 does not carry 0x60FF (target velocity)"
    );
    assert_eq!(e.fault(), Fault::Protocol);
    // A TPDO mapping carrying no position: named too.
    const STATUS_ONLY: &[u32] = &[0x6041_0010];
    const EMPTY: &[u32] = &[];
    let mut r = rig_of(
        |node| DriveSimConfig {
            node,
            fixed_mappings: [None, None, Some(STATUS_ONLY), Some(EMPTY)],
            ..DriveSimConfig::default()
        },
        cfg(),
    );
    let e = r.run(1000, None).unwrap_err();
    assert_eq!(
        e,
        BaseIoError::PdoMappingLacks {
            node: LEFT,
            pdo: 0x1A00,
            object: 0x6064
        }
    );
}

#[test]
fn without_velocity_actual_the_velocity_comes_from_the_position() {
    const STATUS_POSITION: &[u32] = &[0x6041_0010, 0x6064_0020];
    const EMPTY: &[u32] = &[];
    let mut r = rig_of(
        |node| DriveSimConfig {
            node,
            fixed_mappings: [None, None, Some(STATUS_POSITION), Some(EMPTY)],
            ..DriveSimConfig::default()
        },
        cfg(),
    );
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    assert!(!r.drv.drive(Side::Left).caps.velocity_measured);
    r.run(1000, Some(Twist::new(0.2, 0.0))).unwrap();
    let v = r.drv.odometry().twist.linear;
    assert!((v - 0.2).abs() < 0.01, "derived velocity {v}");
}

#[test]
fn sync_makes_the_pdos_synchronous() {
    let sync = Cia402Config {
        sync_period: Duration::from_millis(10),
        sync_tx_every: 2,
        ..cfg()
    };
    let mut r = rig_of(
        |node| DriveSimConfig {
            node,
            ..DriveSimConfig::default()
        },
        sync,
    );
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    let before = r.snap(LEFT).counters;
    r.run(1000, Some(Twist::new(0.2, 0.0))).unwrap();
    let after = r.snap(LEFT).counters;
    let syncs = after.syncs - before.syncs;
    let tpdos = after.tpdos - before.tpdos;
    assert!((98..=102).contains(&syncs), "{syncs} SYNCs in 1 s at 10 ms");
    // Two TPDOs every second SYNC, nothing else.
    assert_eq!(tpdos, 2 * (syncs / 2), "{tpdos} TPDOs for {syncs} SYNCs");
    let k = r.drv.config().metres_per_count();
    assert_eq!(r.snap(LEFT).target_velocity, (0.2 / k).round() as i32);
    assert!(r.snap(LEFT).velocity > 0, "applied at a SYNC");
    // The drives count the SYNCs they saw while operational; the base counts every one.
    assert!(r.drv.can_stats().syncs >= r.snap(LEFT).counters.syncs);
}

#[test]
fn an_eds_file_tells_the_bring_up_what_exists_before_it_asks() {
    let eds = test_kit::python::peer_script("eds/opros-drive402-hb.eds");
    let with_eds = Cia402Config {
        eds: Some(eds.clone()),
        ..cfg()
    };
    let mut r = rig_of(no_deadline, with_eds);
    r.run_until(2000, None, |d| d.is_enabled()).unwrap();
    let c = r.drv.can_stats();
    // Known absent from the file: 0x1400:05 is not even asked for.
    assert_eq!(c.sdo_aborts, 0, "{c}");
    assert_eq!(c.optional_absent, 2, "{c}");
    assert_eq!(
        r.drv.drive(Side::Left).caps.host_watchdog(),
        HostWatchdog::Heartbeat
    );
    // An EDS of a drive that cannot do profile velocity is refused before the bus is touched.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("io.eds");
    let text = std::fs::read_to_string(&eds).unwrap();
    let cut = text.find("[60FF]").unwrap();
    std::fs::write(&bad, &text[..cut]).unwrap();
    let t = Timestamp::from_millis(1000);
    let e = Cia402Base::with_bus(
        SimBus::pair(LEFT, RIGHT, t),
        Cia402Config {
            eds: Some(bad.clone()),
            ..cfg()
        },
        t,
    )
    .err()
    .unwrap()
    .to_string();
    assert_eq!(
        e,
        format!(
            "sim-can: invalid configuration: EDS {}: the drive has no 0x60FF (target velocity), \
             which the base needs (profile velocity mode)",
            bad.display()
        )
    );
}
