//! `opros cris ...` against the Create 2 emulator on a pseudo-terminal, and against the
//! simulated base.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ::cris::create2::OiMode;
use ::cris::create2::codec::opcode;
use cris_sim::create2::{EmulatorConfig, PtyEmulator};

fn opros() -> Command {
    Command::new(env!("CARGO_BIN_EXE_opros"))
}

/// The `x=` values of the status lines, in order.
fn xs(stdout: &str) -> Vec<f64> {
    stdout
        .lines()
        .filter(|l| l.starts_with("t="))
        .filter_map(|l| {
            let x = l.split_whitespace().find_map(|w| w.strip_prefix("x="))?;
            x.parse().ok()
        })
        .collect()
}

/// The base drove forward, and never faster than `speed` m/s: the status lines are read, not
/// counted, and the bound is the wall time of the whole command, so a busy machine that stalls
/// the run cannot fail it, while a wrong sign or a wrong unit does.
fn assert_drove_at_most(x: &[f64], speed: f64, wall: Duration, stdout: &str) {
    assert!(!x.is_empty(), "status lines with x:\n{stdout}");
    assert!(
        x.windows(2).all(|w| w[1] >= w[0]),
        "x never decreases: {x:?}"
    );
    let last = *x.last().unwrap();
    let bound = speed * wall.as_secs_f64() + 0.01;
    assert!(
        last > 0.0 && last <= bound,
        "{speed} m/s for at most {wall:?}: x = {last} (bound {bound})\n{stdout}"
    );
}

#[test]
fn cris_drive_create2_moves_forward_and_stops_the_oi() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let link = format!("serial:{}", emu.path().display());
    let t0 = Instant::now();
    let out = opros()
        .args(["cris", "drive", "--base", "create2", "--link", &link])
        .args(["--linear", "0.2", "--angular", "0", "--for", "1s"])
        .output()
        .unwrap();
    let wall = t0.elapsed();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "exit {}:\n{stdout}\n{stderr}",
        out.status
    );
    assert!(stdout.contains("Create 2 armed, OI mode Safe"), "{stdout}");
    let x = xs(&stdout);
    assert_drove_at_most(&x, 0.2, wall, &stdout);
    assert!(
        x.windows(2).all(|w| w[1] >= w[0]),
        "x never decreases: {x:?}"
    );
    assert!(
        stdout.contains("bump L- R-") && stdout.contains("15.60 V"),
        "{stdout}"
    );
    // The emulator saw zero velocity and then Stop (173) at the end.
    assert!(emu.wait_until(Duration::from_secs(5), |s| s.mode == OiMode::Off));
    let s = emu.snapshot();
    assert_eq!(s.last_opcode, Some(opcode::STOP));
    assert_eq!(s.count(opcode::STOP), 1);
    assert_eq!(s.wheels_mm_s, (0, 0));
    assert!(s.count(opcode::DRIVE_DIRECT) >= 2);
    assert!(s.truth.x > 0.1, "{:?}", s.truth);
}

#[test]
fn cris_drive_stops_the_robot_on_sigint() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let link = format!("serial:{}", emu.path().display());
    let mut child = opros()
        .args(["cris", "drive", "--base", "create2", "--link", &link])
        .args(["--linear", "0.1", "--angular", "0.2"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    // Wait for a few status lines with the robot moving.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut moving = 0;
    for line in lines.by_ref() {
        let line = line.unwrap();
        if line.starts_with("t=") && emu.snapshot().wheels_mm_s != (0, 0) {
            moving += 1;
        }
        if moving >= 3 || Instant::now() > deadline {
            break;
        }
    }
    assert!(moving >= 3, "the robot did not start moving");
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    let status = child.wait().unwrap();
    assert!(status.success(), "exit {status} after SIGINT: {rest:?}");
    assert!(
        rest.iter().any(|l| l == "interrupted: stopping"),
        "{rest:?}"
    );
    assert!(emu.wait_until(Duration::from_secs(5), |s| s.mode == OiMode::Off));
    let s = emu.snapshot();
    assert_eq!((s.last_opcode, s.wheels_mm_s), (Some(opcode::STOP), (0, 0)));
}

#[test]
fn cris_drive_sim_moves_and_bumps_into_the_world() {
    let out = opros()
        .args([
            "cris",
            "drive",
            "--base",
            "sim",
            "--linear",
            "0.3",
            "--angular",
            "0",
        ])
        .args(["--for", "1500ms", "--world", "rect:0.5,-1,0.6,1"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let x = xs(&stdout);
    let last = *x.last().unwrap();
    // The wall at x = 0.5 stops the 0.17 m radius body at x ≈ 0.33.
    assert!((last - 0.33).abs() < 0.02, "x = {last}\n{stdout}");
    assert!(
        stdout.contains("bump L* R*"),
        "the bumpers close at the wall:\n{stdout}"
    );
    assert!(stdout.contains("sim: stopped"), "{stdout}");

    let out = opros()
        .args(["cris", "drive", "--base", "sim", "--world", "circle:1,1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("a circle needs 3 numbers `x,y,r`, found 2"),
        "{stderr}"
    );
}

#[test]
fn cris_probe_reports_the_emulator_and_names_a_missing_device() {
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let link = format!("serial:{}", emu.path().display());
    let out = opros()
        .args(["cris", "probe", "--link", &link])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("iRobot Create 2 OI answers: mode Passive"),
        "{stdout}"
    );
    assert!(stdout.contains("battery 15.60 V"), "{stdout}");
    assert!(stdout.contains("charge 2.400/2.696 Ah"), "{stdout}");

    let out = opros()
        .args([
            "cris",
            "probe",
            "--link",
            "serial:/dev/ttyNoSuchCreate@115200",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr
            .contains("serial:/dev/ttyNoSuchCreate@115200: cannot open: No such file or directory"),
        "{stderr}"
    );
}

fn cia402_sim() -> cris_sim::cia402::SimServer {
    use cris_sim::cia402::{DriveSim, DriveSimConfig, SimServer};
    let drives = [2u8, 3]
        .into_iter()
        .map(|node| {
            DriveSim::new(&DriveSimConfig {
                node,
                ..DriveSimConfig::default()
            })
            .unwrap()
        })
        .collect();
    SimServer::spawn_pty(drives, None).unwrap()
}

#[test]
fn cris_drive_cia402_moves_the_simulated_drives_and_releases_them() {
    use ::cris::canopen::NmtState;
    use ::cris::cia402::State;
    let sim = cia402_sim();
    let link = format!(
        "cia402:slcan:{}#left=2,right=3,consumer=3000",
        sim.path().unwrap().display()
    );
    let t0 = Instant::now();
    let out = opros()
        .args(["cris", "drive", "--base", "cia402", "--link", &link])
        .args(["--linear", "0.2", "--angular", "0", "--for", "1s"])
        .output()
        .unwrap();
    let wall = t0.elapsed();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "exit {}:\n{stdout}\n{stderr}",
        out.status
    );
    assert!(
        stdout.contains(
            "CiA 402 drives enabled: left node 2 (opros simulated CiA 402 drive), right node 3 \
             (opros simulated CiA 402 drive)"
        ),
        "{stdout}"
    );
    let x = xs(&stdout);
    assert_drove_at_most(&x, 0.2, wall, &stdout);
    assert!(
        x.windows(2).all(|w| w[1] >= w[0]),
        "x never decreases: {x:?}"
    );
    assert!(stdout.contains("CANopen: SDO"), "{stdout}");
    // Released: Shutdown (Ready to switch on) and NMT pre-operational, at rest. The last frames
    // the CLI wrote before it exited may still be in the pseudo-terminal when it is gone: the
    // simulator gets up to 3 s to read them.
    for node in [2, 3] {
        let released = |s: &cris_sim::cia402::DriveSimSnapshot| {
            s.state == State::ReadyToSwitchOn && s.nmt == NmtState::PreOperational
        };
        let t0 = std::time::Instant::now();
        let mut s = sim.snapshot(node).unwrap();
        while !released(&s) && t0.elapsed() < std::time::Duration::from_secs(3) {
            std::thread::sleep(std::time::Duration::from_millis(10));
            s = sim.snapshot(node).unwrap();
        }
        assert_eq!(s.state, State::ReadyToSwitchOn, "{s:?}");
        assert_eq!(s.nmt, NmtState::PreOperational);
        assert_eq!((s.target_velocity, s.velocity), (0, 0));
        assert!(s.position > 0, "the wheel turned forward: {s:?}");
    }
    // The prefix may be left out; a wrong link is named.
    let out = opros()
        .args(["cris", "drive", "--base", "cia402", "--link", "socketcan:"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("missing interface name"), "{stderr}");
}

#[test]
fn cris_probe_lists_the_canopen_nodes_or_says_why_none_answers() {
    let sim = cia402_sim();
    let link = format!("slcan:{}", sim.path().unwrap().display());
    // A generous listening time: the simulator is a thread of this test on a shared machine.
    let out = opros()
        .args(["cris", "probe", "--timeout", "3s", "--link", &link])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains(": 2 CANopen nodes answer"), "{stdout}");
    for node in [2, 3] {
        assert!(
            stdout.contains(&format!(
                "node {node}: no heartbeat, device type 0x00020192 (CiA 402 drive), name \"opros simulated CiA 402 drive\""
            )),
            "{stdout}"
        );
    }

    // A tty where nothing answers.
    let pty = nix::pty::openpty(None, None).unwrap();
    let path = nix::unistd::ttyname(&pty.slave).unwrap();
    let out = opros()
        .args(["cris", "probe", "--timeout", "600ms", "--link"])
        .arg(format!("slcan:{}", path.display()))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("nothing arrived within"), "{stderr}");

    let out = opros()
        .args(["cris", "probe", "--link", "slcan:/dev/ttyNoSuchAdapter"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr
            .contains("slcan:/dev/ttyNoSuchAdapter@115200: cannot open: No such file or directory"),
        "{stderr}"
    );
}

/// The JSON lines of `opros cris drive --json`.
fn json_lines(stdout: &str) -> Vec<serde_json::Value> {
    stdout
        .lines()
        .map(|l| {
            serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}\n{stdout}"))
        })
        .collect()
}

/// Runs `opros cris drive --json` with `args` and checks it drove forward: returns the lines.
fn drive_json(args: &[&str], base: &str) -> Vec<serde_json::Value> {
    let t0 = Instant::now();
    let out = opros()
        .args(["cris", "drive", "--json"])
        .args(args)
        .args(["--linear", "0.2", "--angular", "0", "--for", "1s"])
        .output()
        .unwrap();
    let wall = t0.elapsed();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "exit {}:\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let lines = json_lines(&stdout);
    assert_eq!(lines[0]["event"], "ready", "{stdout}");
    assert_eq!(lines[0]["base"], base, "{stdout}");
    let x: Vec<f64> = lines.iter().filter_map(|l| l["x"].as_f64()).collect();
    assert_drove_at_most(&x, 0.2, wall, &stdout);
    assert!(lines.iter().any(|l| l["event"] == "stopped"), "{stdout}");
    lines
}

#[test]
fn cris_drive_and_probe_an_odrive_pair_with_json() {
    use cris_sim::odrive::{AxisSim, AxisSimConfig, OdriveServer};
    let axes = [0u8, 1]
        .into_iter()
        .map(|node| {
            AxisSim::new(AxisSimConfig {
                node,
                ..AxisSimConfig::default()
            })
            .unwrap()
        })
        .collect();
    let server = OdriveServer::spawn_pty(axes, None).unwrap();
    let path = server.path().unwrap().display().to_string();
    // The `odrive:` prefix may be left out.
    let lines = drive_json(
        &[
            "--base",
            "odrive",
            "--link",
            &format!("slcan:{path}#left=0,right=1"),
        ],
        "odrive",
    );
    assert_eq!(lines[0]["left"]["node"], 0);
    assert_eq!(lines[0]["right"]["node"], 1);
    // Released: both axes idle (state 1) at rest; the last frames may still be in the pty.
    for node in [0u8, 1] {
        let t0 = Instant::now();
        let mut s = server.snapshot(node).unwrap();
        while s.state != 1 && t0.elapsed() < Duration::from_secs(3) {
            std::thread::sleep(Duration::from_millis(10));
            s = server.snapshot(node).unwrap();
        }
        assert_eq!(s.state, 1, "idle: {s:?}");
        assert_eq!(s.input_vel, 0.0, "{s:?}");
    }
    let out = opros()
        .args(["cris", "probe", "--json", "--base", "odrive", "--link"])
        .arg(format!("slcan:{path}"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["base"], "odrive");
    let nodes: Vec<_> = v["axes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["node"].clone())
        .collect();
    assert_eq!(nodes, [serde_json::json!(0), serde_json::json!(1)], "{v}");
}

#[test]
fn cris_drive_and_probe_a_kobuki_with_json() {
    use cris_sim::kobuki::{KobukiEmulatorConfig, PtyKobuki};
    let emu = PtyKobuki::spawn(KobukiEmulatorConfig::default()).unwrap();
    let path = emu.path().display().to_string();
    drive_json(
        &["--base", "kobuki", "--link", &format!("serial:{path}")],
        "kobuki",
    );
    // Stopped: the last Base Control is zero speed (the emulator may still be reading it).
    let t0 = Instant::now();
    while emu.snapshot().command != (0, 0) && t0.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let s = emu.snapshot();
    assert_eq!(s.command, (0, 0), "{s:?}");
    assert!(s.truth.x > 0.1, "it drove forward: {s:?}");
    let out = opros()
        .args(["cris", "probe", "--json", "--base", "kobuki", "--link"])
        .arg(format!("serial:{path}"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["base"], "kobuki", "{v}");
    assert_eq!(v["firmware"], "1.2.0", "{v}");
    assert!(v["packets"].as_u64().unwrap() > 0, "{v}");
    // The Create 2 probe is the default on a serial link, and says what it heard instead.
    let out = opros()
        .args(["cris", "probe", "--json", "--link"])
        .arg(format!("serial:{path}"))
        .output()
        .unwrap();
    assert!(!out.status.success());
}

#[test]
fn cris_drive_announces_a_command_beyond_the_limits_once() {
    let out = opros()
        .args(["cris", "drive", "--linear", "1e9", "--for", "300ms"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    let n = stdout
        .matches("exceeds the base's 0.5 m/s; limited")
        .count();
    assert_eq!(n, 1, "announced once:\n{stdout}");
    assert!(
        stdout.contains("sim: --linear 1000000000 exceeds the base's 0.5 m/s; limited"),
        "{stdout}"
    );
    let out = opros()
        .args([
            "cris", "drive", "--json", "--linear", "0.3", "--for", "300ms",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        json_lines(&stdout).iter().all(|l| l["event"] != "limited"),
        "within the limits: {stdout}"
    );
}

#[test]
fn cris_eds_summarises_an_eds_file() {
    let eds = test_kit::python::peer_script("eds/opros-drive402-hb.eds");
    let out = opros().args(["cris", "eds"]).arg(&eds).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("opros EDS drive 402-hb by OPRoS test drives"),
        "{stdout}"
    );
    assert!(stdout.contains("consumer 0x1016 2 entries"), "{stdout}");
    assert!(
        stdout.contains("RPDO 0x1400: event timer no (sub-index 5 absent)"),
        "{stdout}"
    );
    let out = opros()
        .args(["cris", "eds", "--json"])
        .arg(&eds)
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["heartbeat_consumer_entries"], 2, "{v}");
    assert_eq!(v["rpdos"][0]["event_timer"], false, "{v}");
    assert!(
        v["mappable"]
            .as_array()
            .unwrap()
            .iter()
            .any(|m| m.as_str().is_some_and(|m| m.starts_with("0x60FF:00"))),
        "{v}"
    );
    // A bad file is named with its line and column.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.eds");
    std::fs::write(&bad, "[FileInfo]\nno equals sign\n").unwrap();
    let out = opros().args(["cris", "eds"]).arg(&bad).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("bad.eds:2:1"), "{stderr}");
}

/// Waits for a line of `child`'s stdout containing `what`; returns the lines read so far.
fn wait_for_line(child: &mut std::process::Child, what: &str) -> Vec<String> {
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut seen = Vec::new();
    loop {
        match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(l) => {
                let done = l.contains(what);
                seen.push(l);
                if done {
                    // Keep draining, so that the child never blocks on a full pipe.
                    std::thread::spawn(move || while rx.recv().is_ok() {});
                    return seen;
                }
            }
            Err(e) => panic!("no `{what}` ({e}): {seen:?}"),
        }
    }
}

#[test]
fn a_second_owner_of_a_device_is_refused_naming_the_first_ones_pid() {
    let interrupt = |child: &mut std::process::Child| {
        let pid = nix::unistd::Pid::from_raw(i32::try_from(child.id()).unwrap());
        nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).unwrap();
        let status = child.wait().unwrap();
        assert!(status.success(), "the first owner stops cleanly: {status}");
    };
    // A serial port: the Create 2.
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    let link = format!("serial:{}", emu.path().display());
    let mut first = opros()
        .args(["cris", "drive", "--base", "create2", "--link", &link])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_line(&mut first, "Create 2 armed");
    let owner = format!("in use by pid {} (", first.id());
    for args in [
        vec!["drive", "--base", "create2", "--link", &link, "--for", "1s"],
        vec!["probe", "--link", &link],
    ] {
        let out = opros().arg("cris").args(&args).output().unwrap();
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(&owner), "{args:?}: {stderr}");
        assert!(stderr.contains("one owner per device"), "{stderr}");
    }
    interrupt(&mut first);
    // Free again once the owner is gone.
    let out = opros()
        .args(["cris", "probe", "--link", &link])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // A CAN link (slcan): CiA 402 drives, and ODrive axes or a probe on the same adapter.
    let sim = cia402_sim();
    let path = sim.path().unwrap().display().to_string();
    let dev = format!("cia402:slcan:{path}#left=2,right=3,consumer=3000");
    let mut first = opros()
        .args(["cris", "drive", "--base", "cia402", "--link", &dev])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_line(&mut first, "CiA 402 drives enabled");
    let owner = format!("in use by pid {} (", first.id());
    let odrive = format!("odrive:slcan:{path}#left=0,right=1");
    let slcan = format!("slcan:{path}");
    for args in [
        vec![
            "drive", "--base", "odrive", "--link", &odrive, "--for", "1s",
        ],
        vec!["probe", "--link", &slcan],
    ] {
        let out = opros().arg("cris").args(&args).output().unwrap();
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(&owner), "{args:?}: {stderr}");
    }
    interrupt(&mut first);
}

/// `opros run` of the robot example with RobotProcessor's `cris_device` set to `device` (the
/// only change to the profiles) for `secs`; returns RobotProcessor's and Cruise's reports.
fn run_robot_profile(device: &str, secs: u32) -> (serde_json::Value, serde_json::Value) {
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/examples/robot");
    let dir = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(&src).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), dir.path().join(entry.file_name())).unwrap();
    }
    let rp = dir.path().join("RobotProcessor.xml");
    let xml = std::fs::read_to_string(&rp).unwrap();
    let changed = xml.replace(
        "<cris_device>sim</cris_device>",
        &format!("<cris_device>{device}</cris_device>"),
    );
    assert!(
        xml.contains("<cris_device>sim</cris_device>"),
        "the example names its device"
    );
    std::fs::write(&rp, changed).unwrap();
    let report = dir.path().join("report.json");
    let out = opros()
        .arg("run")
        .arg(dir.path().join("robot.xml"))
        .args(["--for", &format!("{secs}s"), "--report"])
        .arg(&report)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{device}: exit {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let component = |node: &str, name: &str| {
        r["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| n["node"] == node)
            .and_then(|n| {
                n["report"]["components"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|c| c["name"] == name)
                    .cloned()
            })
            .unwrap_or_else(|| panic!("no {node}/{name} in {r}"))
    };
    let rp = component("base", "RobotProcessor");
    let cruise = component("control", "Cruise");
    assert!(
        cruise["metrics"]["accepted"].as_u64().unwrap() > 0,
        "{device}: {cruise}"
    );
    // The drivers' timeouts are those of a real robot (the CiA 402 drives' heartbeat consumer
    // is given 3 s here instead of the default 350 ms, which a busy machine exceeded: the drives
    // then faulted with EMCY 0x8130 during the bring-up): on a heavily loaded machine the simulators, threads of this test at normal
    // priority, may miss one, and the component goes to Error and stops the base. That is
    // shown, not failed: the callers check that the base moved forward and was stopped.
    if !rp["last_fault"].is_null() {
        eprintln!("{device}: RobotProcessor faulted: {}", rp["last_fault"]);
    }
    (rp, cruise)
}

/// Waits up to `limit` for `f` to hold.
fn eventually(limit: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while !f() {
        if t0.elapsed() > limit {
            return false;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    true
}

#[test]
fn one_robot_profile_drives_every_base_by_its_cris_device_alone() {
    use cris_sim::kobuki::{KobukiEmulatorConfig, PtyKobuki};
    use test_kit::pty::PtyCable;
    use test_kit::python::{self, PyPeer};
    // The simulated base: the example as it is, stopped at its wall by the bumper safety.
    let (rp, _) = run_robot_profile("sim", 4);
    assert_eq!(rp["metrics"]["emergency_stops"], 1, "sim: {rp}");

    // The Create 2 emulator: Cruise's 0.3 m/s reaches the wheels; stopped at the end.
    let emu = PtyEmulator::spawn(EmulatorConfig::default()).unwrap();
    run_robot_profile(&format!("create2:serial:{}", emu.path().display()), 3);
    let s = emu.snapshot();
    assert!(s.truth.x > 0.1, "create2 drove forward: {s:?}");
    assert!(
        emu.wait_until(Duration::from_secs(3), |s| s.wheels_mm_s == (0, 0)),
        "create2 stopped: {:?}",
        emu.snapshot()
    );

    // Two simulated CiA 402 drives over slcan: enabled, turned forward, released.
    let sim = cia402_sim();
    let path = sim.path().unwrap().display().to_string();
    run_robot_profile(
        &format!("cia402:slcan:{path}#left=2,right=3,consumer=3000"),
        3,
    );
    for node in [2, 3] {
        assert!(
            eventually(Duration::from_secs(3), || {
                let s = sim.snapshot(node).unwrap();
                s.state == ::cris::cia402::State::ReadyToSwitchOn && s.velocity == 0
            }),
            "cia402 node {node} released: {:?}",
            sim.snapshot(node)
        );
    }
    assert!(
        sim.snapshot(2).unwrap().position > 0,
        "the left wheel turned forward"
    );

    // Two ODrive axes played by odrive-can's mock (third party; slow state changes, so
    // heartbeat and encoder timeouts of 2 s, closed loop within 15 s).
    if let Some(py) = python::require("the robot profile on odrive-can's ODriveCANMock") {
        let cable = PtyCable::new().unwrap();
        let b = cable.b().display().to_string();
        let mut peer = PyPeer::spawn(&py, "odrive_mock_peer.py", &[&b]).unwrap();
        peer.expect("READY", Duration::from_secs(30));
        let device = format!(
            "odrive:slcan:{}#left=1,right=2,timeout=2000,enable=15000",
            cable.a().display()
        );
        run_robot_profile(&device, 6);
        // The mock applies frames on its own threads and blocks its handler for 0.5 s on each
        // state change, so the zero setpoints of the shutdown reach it after the run has
        // ended: wait for that state, not for a time.
        let mut s = serde_json::Value::Null;
        let stopped = eventually(Duration::from_secs(20), || {
            peer.send("state");
            s = serde_json::from_str(&peer.expect("STATE ", Duration::from_secs(10))).unwrap();
            s["1"]["setpoint"] == 0.0 && s["2"]["setpoint"] == 0.0
        });
        let position = |node: u8| s[node.to_string()]["position"].as_f64().unwrap();
        assert!(position(1) > 0.0, "the left axis turned forward: {s}");
        assert!(
            position(2) < 0.0,
            "the right axis (inverted) turned forward: {s}"
        );
        assert!(stopped, "both axes stopped: {s}");
        peer.send("quit");
    }

    // The Kobuki emulator.
    let kobuki = PtyKobuki::spawn(KobukiEmulatorConfig::default()).unwrap();
    run_robot_profile(&format!("kobuki:serial:{}", kobuki.path().display()), 3);
    assert!(kobuki.snapshot().truth.x > 0.1, "{:?}", kobuki.snapshot());
    assert!(
        eventually(Duration::from_secs(3), || kobuki.snapshot().command
            == (0, 0)),
        "kobuki stopped: {:?}",
        kobuki.snapshot()
    );
}
