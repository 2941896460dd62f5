//! `socketcan-selftest`: the CiA 402 base over real SocketCAN against the drive simulator, run
//! inside the PREEMPT_RT guest of `scripts/rt-guest.sh` (see the cris-sim README). It needs a
//! kernel with CAN and vcan, and root. A test binary, not a tool: it changes the network
//! configuration of the machine it runs on.
//!
//! 1. Reports `uname -v` and `/sys/kernel/realtime` (the guest's kernel must be PREEMPT_RT).
//! 2. Creates `vcan0` (`ip link add dev vcan0 type vcan`, up).
//! 3. Serves two simulated CiA 402 drives (nodes 2 and 3) on one CAN socket and drives them
//!    with the CiA 402 base on another: bring-up to Operation enabled, a twist, odometry against
//!    the drives' positions, a deadman stop, an EMCY fault and its reset, a lost heartbeat and
//!    the recovery, shutdown.
//! 4. Runs `cyclictest -m -p 80 -i 1000 -l 2000` (SCHED_FIFO works; its figures measure the
//!    emulator when the guest runs under TCG, not the platform).
//!
//! Prints one `SELFTEST <name>: ok|FAILED ...` line per check and exits 0 when all pass.

use std::process::{Command, ExitCode};
use std::time::{Duration, Instant};

use cris::can::SocketCanBus;
use cris::cia402::{Cia402Base, Cia402Config, Side};
use cris::{BaseIoError, DeviceError, DeviceSpec, Driver, Fault, MobileBase, Timestamp, Twist};
use cris_sim::cia402::{DriveSim, DriveSimConfig, SimServer};

type Check = Result<String, String>;

/// A named check.
type NamedCheck = (&'static str, fn() -> Check);

fn sh(cmd: &str, args: &[&str]) -> Result<String, String> {
    let out = Command::new(cmd)
        .args(args)
        .output()
        .map_err(|e| format!("cannot run {cmd}: {e}"))?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if out.status.success() {
        Ok(text)
    } else {
        Err(format!("{cmd} {}: {} {text}", args.join(" "), out.status))
    }
}

fn kernel() -> Check {
    let v = sh("uname", &["-v"])?;
    let rt = std::fs::read_to_string("/sys/kernel/realtime").unwrap_or_default();
    let line = format!("uname -v: {} realtime={}", v.trim(), rt.trim());
    if v.contains("PREEMPT_RT") && rt.trim() == "1" {
        Ok(line)
    } else {
        Err(format!("not a PREEMPT_RT kernel: {line}"))
    }
}

fn vcan() -> Check {
    if std::path::Path::new("/sys/class/net/vcan0").exists() {
        return Ok("vcan0 exists".into());
    }
    sh("ip", &["link", "add", "dev", "vcan0", "type", "vcan"])?;
    sh("ip", &["link", "set", "up", "vcan0"])?;
    Ok("vcan0 created and up".into())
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

fn run(drv: &mut Cia402Base, d: Duration, twist: Option<Twist>) -> Result<(), String> {
    let end = Instant::now() + d;
    while Instant::now() < end {
        step(drv, twist).map_err(|e| report(drv, e))?;
    }
    Ok(())
}

fn report(drv: &Cia402Base, e: BaseIoError) -> String {
    drv.fault_report()
        .map_or_else(|| e.to_string(), |r| r.to_string())
}

fn until(
    drv: &mut Cia402Base,
    limit: Duration,
    twist: Option<Twist>,
    what: &str,
    mut pred: impl FnMut(&Cia402Base) -> bool,
) -> Result<Duration, String> {
    let start = Instant::now();
    while start.elapsed() < limit {
        step(drv, twist).map_err(|e| format!("{what}: {}", report(drv, e)))?;
        if pred(drv) {
            return Ok(start.elapsed());
        }
    }
    Err(format!("{what}: not within {limit:?}"))
}

fn until_fault(drv: &mut Cia402Base, limit: Duration) -> Result<BaseIoError, String> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Err(e) = step(drv, None) {
            return Ok(e);
        }
    }
    Err(format!("no fault within {limit:?}"))
}

fn recover(drv: &mut Cia402Base, limit: Duration) -> Result<(), String> {
    let start = Instant::now();
    while start.elapsed() < limit {
        drv.reconnect(Timestamp::now()).map_err(|e| e.to_string())?;
        let round = Instant::now();
        while round.elapsed() < Duration::from_secs(10) {
            match step(drv, None) {
                Err(_) => break,
                Ok(()) if drv.is_enabled() => return Ok(()),
                Ok(()) => {}
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Err(format!("not enabled again within {limit:?}"))
}

fn cia402_over_socketcan() -> Check {
    let drives = [2u8, 3]
        .into_iter()
        .map(|node| {
            DriveSim::new(&DriveSimConfig {
                node,
                ..DriveSimConfig::default()
            })
            .ok_or("bad node id")
        })
        .collect::<Result<Vec<_>, _>>()?;
    let sim_bus = SocketCanBus::open_as_peer("vcan0").map_err(|e| e.to_string())?;
    let server = SimServer::spawn(Box::new(sim_bus), drives).map_err(|e| e.to_string())?;
    let DeviceSpec::Cia402(spec) =
        DeviceSpec::parse("cia402:socketcan:vcan0#left=2,right=3,invert=right")
            .map_err(|e| e.to_string())?
    else {
        return Err("not a cia402 device".into());
    };
    // Generous timeouts: the guest may run on an emulated CPU.
    let cfg = Cia402Config {
        heartbeat_timeout: Duration::from_millis(1000),
        sdo_timeout: Duration::from_secs(2),
        enable_timeout: Duration::from_secs(10),
        pdo_timeout: Duration::from_secs(2),
        rpdo_deadline: Duration::from_secs(2),
        deadman_timeout: Duration::from_millis(500),
        ..Cia402Config::default()
    };
    let k = cfg.metres_per_count();
    let mut drv = Cia402Base::open(&spec, cfg, Timestamp::now()).map_err(|e| e.to_string())?;
    let t = until(&mut drv, Duration::from_secs(30), None, "enable", |d| {
        d.is_enabled()
    })?;
    let mut notes = vec![format!("enabled in {t:?}")];
    // One owner per interface: a second master is refused, naming the first one.
    match SocketCanBus::open("vcan0") {
        Err(DeviceError::InUse { .. }) => notes.push("second owner refused".into()),
        Err(e) => return Err(format!("a second owner of vcan0: {e}, expected in use")),
        Ok(_) => return Err("a second owner of vcan0 was let in".into()),
    }
    run(
        &mut drv,
        Duration::from_millis(1000),
        Some(Twist::new(0.2, 0.0)),
    )?;
    until(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::ZERO),
        "stop",
        |d| d.drive(Side::Left).velocity == 0 && d.drive(Side::Right).velocity == 0,
    )?;
    run(&mut drv, Duration::from_millis(300), Some(Twist::ZERO))?;
    let (l, r) = (
        server.snapshot(2).ok_or("no node 2")?,
        server.snapshot(3).ok_or("no node 3")?,
    );
    let (tl, tr) = drv.wheel_travel();
    if (tl - f64::from(l.position) * k).abs() > 1e-9
        || (tr + f64::from(r.position) * k).abs() > 1e-9
    {
        return Err(format!(
            "odometry: travel ({tl}, {tr}) m, drive positions ({}, {})",
            l.position, r.position
        ));
    }
    if tl < 0.1 {
        return Err(format!("the base did not move: {tl} m"));
    }
    notes.push(format!(
        "odometry x={:.3} m matches positions {} / {}",
        drv.odometry().pose.x,
        l.position,
        r.position
    ));
    // Deadman.
    run(
        &mut drv,
        Duration::from_millis(200),
        Some(Twist::new(0.1, 0.0)),
    )?;
    until(&mut drv, Duration::from_secs(5), None, "deadman", |_| {
        server.snapshot(2).is_some_and(|s| s.target_velocity == 0)
    })?;
    if drv.link_stats().deadman_stops != 1 {
        return Err(format!("deadman stops: {}", drv.link_stats()));
    }
    notes.push("deadman stop".into());
    // EMCY fault and reset.
    server.inject_fault(3, 0x2310);
    let e = until_fault(&mut drv, Duration::from_secs(10))?;
    if e != (BaseIoError::DriveFault {
        node: 3,
        code: 0x2310,
    }) {
        return Err(format!("expected the EMCY fault, got {e}"));
    }
    recover(&mut drv, Duration::from_secs(30))?;
    notes.push("EMCY 0x2310 fault reset".into());
    // Lost heartbeat.
    if let Some(d) = server.lock().iter_mut().find(|d| d.node().get() == 2) {
        d.set_silent(true);
    }
    let e = until_fault(&mut drv, Duration::from_secs(10))?;
    if e.fault() != Fault::LinkLost {
        return Err(format!("expected a lost link, got {e}"));
    }
    if let Some(d) = server.lock().iter_mut().find(|d| d.node().get() == 2) {
        d.set_silent(false);
    }
    recover(&mut drv, Duration::from_secs(30))?;
    notes.push(format!("{e}; recovered"));
    drv.shutdown().map_err(|e| e.to_string())?;
    let s = drv.link_stats();
    if s.malformed != 0 {
        return Err(format!("malformed frames: {s}"));
    }
    notes.push(format!("{} frames, {}", s.frames_ok, drv.can_stats()));
    let sim = server.stop();
    notes.push(format!("simulator side: {sim}"));
    Ok(notes.join("; "))
}

fn cyclictest() -> Check {
    let out = sh(
        "cyclictest",
        &["-m", "-p", "80", "-i", "1000", "-l", "2000", "-q"],
    )?;
    let summary: Vec<&str> = out.lines().filter(|l| l.contains("Max:")).collect();
    if summary.is_empty() {
        return Err(format!("no summary from cyclictest: {out}"));
    }
    Ok(format!(
        "SCHED_FIFO 80, 2000 loops (figures measure the emulator under TCG): {}",
        summary.join(" | ")
    ))
}

fn main() -> ExitCode {
    let mut failed = 0;
    let checks: [NamedCheck; 4] = [
        ("kernel", kernel),
        ("vcan", vcan),
        ("cia402-socketcan", cia402_over_socketcan),
        ("cyclictest", cyclictest),
    ];
    for (name, check) in checks {
        match check() {
            Ok(note) => println!("SELFTEST {name}: ok: {note}"),
            Err(e) => {
                failed += 1;
                println!("SELFTEST {name}: FAILED: {e}");
            }
        }
    }
    println!("SELFTEST done: {failed} failed");
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
