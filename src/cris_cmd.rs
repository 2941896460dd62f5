//! `opros cris`: bring-up of robot bases through the common robot interface set.
//!
//! `opros cris drive` drives a base with a constant twist and prints odometry, bumpers and
//! battery at about 10 Hz; at the end (or on Ctrl-C) it commands zero velocity, stops the
//! Create's Open Interface (Stop, 173), releases the CiA 402 drives (Shutdown, NMT
//! pre-operational), sets the ODrive axes idle or stops the Kobuki, and exits 0. A command beyond
//! the base's limits is announced once at the start. `opros cris probe` says what answers on a
//! link (the Create's OI or a Kobuki on a serial link; the CANopen nodes or ODrive axes of a CAN
//! link), or exactly why nothing does. `opros cris eds FILE` summarises an EDS/DCF file. With
//! `--json` each prints JSON (`drive`: one object per line) instead of text.

use std::time::{Duration, Instant};

use clap::{Subcommand, ValueEnum};
use cris::bringup::{install_interrupt_flag, interrupted, status_line};
use cris::cia402::{Cia402Base, Cia402Config, Side};
use cris::create2::{Create2, Create2Config};
use cris::kobuki::{Kobuki, KobukiConfig};
use cris::odrive::{OdriveBase, OdriveConfig};
use cris::sim::{SimBase, SimConfig, World};
use cris::{DeviceSpec, Driver, Link, Robot, Timestamp, Twist};
use serde_json::json;

/// The kind of base to drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BaseKind {
    /// The simulated differential base (link `sim`).
    Sim,
    /// An iRobot Create 2 on a serial link.
    Create2,
    /// Two CiA 402 drives (left and right wheel) on a CAN link.
    Cia402,
    /// Two ODrive axes (CAN Simple, left and right wheel) on a CAN link.
    Odrive,
    /// A Kobuki (TurtleBot 2) base on a serial link.
    Kobuki,
}

impl BaseKind {
    /// The device string prefix of the base.
    fn prefix(self) -> &'static str {
        match self {
            BaseKind::Sim => "sim",
            BaseKind::Create2 => "create2",
            BaseKind::Cia402 => "cia402",
            BaseKind::Odrive => "odrive",
            BaseKind::Kobuki => "kobuki",
        }
    }
}

/// What answers on a link, for `opros cris probe --base`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ProbeKind {
    /// An iRobot Create 2 (serial link; the default there).
    Create2,
    /// A Kobuki (serial link).
    Kobuki,
    /// CANopen nodes (CAN link; the default there).
    Canopen,
    /// ODrive axes speaking CAN Simple, firmware 0.6 (CAN link).
    Odrive,
}

/// `opros cris ...`
#[derive(Debug, Subcommand)]
pub enum CrisCommand {
    /// Drive a base with a constant twist; print odometry, bumpers and battery at about 10 Hz.
    Drive {
        /// Which driver.
        #[arg(long, value_enum, default_value_t = BaseKind::Sim)]
        base: BaseKind,
        /// The link: `sim`, `serial:/dev/ttyUSB0@115200` for the Create 2 or the Kobuki, or for
        /// CiA 402 drives or ODrive axes a device string
        /// `cia402:slcan:/dev/ttyACM0@1000000#left=2,right=3` (or
        /// `odrive:socketcan:can0#left=0,right=1`; the `cia402:`/`odrive:` prefix may be left
        /// out).
        #[arg(long, default_value = "sim")]
        link: String,
        /// Forward velocity (m/s).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        linear: f64,
        /// Yaw rate, counter-clockwise positive (rad/s).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        angular: f64,
        /// Drive for this long (`3s`, `500ms`); without it, until Ctrl-C.
        #[arg(long = "for", value_parser = humantime::parse_duration)]
        for_: Option<Duration>,
        /// Obstacles for the simulated base: `rect:x0,y0,x1,y1;circle:x,y,r` (m).
        #[arg(long)]
        world: Option<String>,
        /// Print JSON lines (`{"event": "ready"...}`, `{"t": ...}` status, `{"event":
        /// "stopped"...}`) instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Say what answers on a link (OI mode, battery; or the CANopen nodes), or exactly why
    /// nothing does.
    Probe {
        /// The link: `serial:/dev/ttyUSB0@115200`, `slcan:/dev/ttyACM0`, `socketcan:can0` (or
        /// `sim`).
        #[arg(long)]
        link: String,
        /// How long to wait for an answer.
        #[arg(long, default_value = "1s", value_parser = humantime::parse_duration)]
        timeout: Duration,
        /// CAN bitrate of an slcan adapter (bit/s).
        #[arg(long, default_value_t = cris::can::DEFAULT_BITRATE)]
        bitrate: u32,
        /// What to look for: `create2` or `kobuki` on a serial link, `canopen` or `odrive` on a
        /// CAN link (default: `create2`, `canopen`).
        #[arg(long, value_enum)]
        base: Option<ProbeKind>,
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Summarise an EDS or DCF file: the device, its PDOs, what the CiA 402 bring-up uses of it.
    Eds {
        /// The file.
        file: std::path::PathBuf,
        /// Print the summary as one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// Why an `opros cris` command failed.
#[derive(Debug, thiserror::Error)]
pub enum CrisError {
    /// The options do not fit together.
    #[error("{0}")]
    Usage(String),
    /// The SIGINT handler could not be installed.
    #[error("cannot install the SIGINT handler")]
    Interrupt(#[source] std::io::Error),
    /// The link or device string does not parse.
    #[error(transparent)]
    Spec(#[from] cris::SpecParseError),
    /// The EDS/DCF file does not parse.
    #[error(transparent)]
    Eds(#[from] cris::canopen::eds::EdsError),
    /// The `--world` obstacles do not parse.
    #[error(transparent)]
    World(#[from] cris::sim::WorldParseError),
    /// The device could not be opened or released.
    #[error(transparent)]
    Device(#[from] cris::DeviceError),
    /// Ctrl-C before the robot was ready.
    #[error("interrupted while {doing} {device}")]
    Interrupted {
        /// `arming`, `enabling` or `waiting for`.
        doing: &'static str,
        /// The device.
        device: String,
    },
    /// The robot did not come up; its fault report.
    #[error("cannot {what}: {report}")]
    BringUp {
        /// `arm the robot`, `enable the drives` or `hear the robot`.
        what: &'static str,
        /// The fault report.
        report: String,
    },
    /// The robot refused the command.
    #[error("{device}: command rejected: {reason}")]
    Rejected {
        /// The device.
        device: String,
        /// Why.
        reason: cris::BaseCommandError,
    },
    /// The robot failed while driving; its fault report.
    #[error("{0}")]
    Fault(String),
    /// Nothing (or not what was expected) answers on the link.
    #[error(transparent)]
    Probe(Box<dyn std::error::Error + Send + Sync>),
}

fn usage(message: &str) -> CrisError {
    CrisError::Usage(message.to_string())
}

/// Runs an `opros cris` command.
pub fn run(cmd: CrisCommand) -> Result<(), CrisError> {
    match cmd {
        CrisCommand::Drive {
            base,
            link,
            linear,
            angular,
            for_,
            world,
            json,
        } => drive(
            base,
            &link,
            Twist::new(linear, angular),
            for_,
            world.as_deref(),
            Out { json },
        ),
        CrisCommand::Probe {
            link,
            timeout,
            bitrate,
            base,
            json,
        } => probe(&link, timeout, bitrate, base, Out { json }),
        CrisCommand::Eds { file, json } => eds(&file, Out { json }),
    }
}

/// Text or JSON output.
#[derive(Clone, Copy, Debug)]
struct Out {
    json: bool,
}

impl Out {
    /// An event: `{"event": name, "device": device, ...fields}` or `device: text`.
    fn event(self, name: &str, device: &str, text: &str, mut fields: serde_json::Value) {
        if self.json {
            if let Some(o) = fields.as_object_mut() {
                o.insert("event".into(), json!(name));
                o.insert("device".into(), json!(device));
            }
            println!("{fields}");
        } else {
            println!("{device}: {text}");
        }
    }

    fn status(self, t: f64, robot: &dyn Robot) {
        if self.json {
            println!("{}", status_json(t, robot));
        } else {
            println!("{}", status_line(t, robot));
        }
    }
}

/// The state of a robot as JSON: `{"t", "x", "y", "theta", "v", "omega", "bumpers",
/// "battery", "link"}`.
fn status_json(t: f64, robot: &dyn Robot) -> serde_json::Value {
    let o = robot.odometry();
    let b = robot.bumpers();
    let bat = robot.battery();
    let s = robot.link_stats();
    json!({
        "t": t,
        "x": o.pose.x, "y": o.pose.y, "theta": o.pose.theta,
        "v": o.twist.linear, "omega": o.twist.angular,
        "bumpers": {
            "bump_left": b.bump_left, "bump_right": b.bump_right,
            "wheel_drop_left": b.wheel_drop_left, "wheel_drop_right": b.wheel_drop_right,
            "cliff": b.any_cliff(),
        },
        "battery": {
            "voltage": bat.voltage, "current": bat.current,
            "charge": bat.charge, "capacity": bat.capacity,
        },
        "link": {
            "frames": s.frames_ok, "dropped": s.frames_dropped(),
            "garbage_bytes": s.garbage_bytes, "bytes_received": s.bytes_received,
            "bytes_sent": s.bytes_sent,
        },
    })
}

const CYCLE: Duration = Duration::from_millis(20);
const PRINT_EVERY: Duration = Duration::from_millis(100);

/// `link` as a device string of `base`: the prefix is added when it is left out.
fn device_string(base: BaseKind, link: &str) -> String {
    let link = link.trim();
    let prefix = base.prefix();
    if link
        .strip_prefix(prefix)
        .is_some_and(|r| r.starts_with(':'))
    {
        link.to_owned()
    } else {
        format!("{prefix}:{link}")
    }
}

fn drive(
    base: BaseKind,
    link: &str,
    twist: Twist,
    duration: Option<Duration>,
    world: Option<&str>,
    out: Out,
) -> Result<(), CrisError> {
    if !twist.is_finite() {
        return Err(usage("--linear and --angular must be finite numbers"));
    }
    if world.is_some() && base != BaseKind::Sim {
        return Err(usage("--world applies to --base sim only"));
    }
    match base {
        BaseKind::Sim => {
            let link = Link::parse(link)?;
            install_interrupt_flag().map_err(CrisError::Interrupt)?;
            if link != Link::Sim {
                return Err(CrisError::Usage(format!(
                    "--base sim drives the simulation: use --link sim, not `{link}`"
                )));
            }
            let mut cfg = SimConfig::default();
            if let Some(w) = world {
                cfg.world = World::parse(w)?;
            }
            let mut sim = SimBase::open(cfg, Timestamp::now())?;
            out.event(
                "ready",
                "sim",
                "simulated differential base ready",
                json!({}),
            );
            drive_loop(&mut sim, twist, duration, out)
        }
        BaseKind::Create2 => {
            let link = Link::parse(link)?;
            install_interrupt_flag().map_err(CrisError::Interrupt)?;
            match &link {
                Link::Serial { .. } => drive_create2(&link, twist, duration, out),
                Link::Sim => Err(usage(
                    "--base create2 needs a serial link: --link serial:/dev/ttyUSB0@115200",
                )),
                other => Err(CrisError::Device(cris::DeviceError::Unsupported {
                    device: other.to_string(),
                    what: "the Create 2 over a CAN link",
                })),
            }
        }
        BaseKind::Cia402 | BaseKind::Odrive | BaseKind::Kobuki => {
            let spec = DeviceSpec::parse(&device_string(base, link))?;
            install_interrupt_flag().map_err(CrisError::Interrupt)?;
            match spec {
                DeviceSpec::Cia402(spec) => drive_cia402(&spec, twist, duration, out),
                DeviceSpec::ODrive(spec) => drive_odrive(&spec, twist, duration, out),
                DeviceSpec::Kobuki(link) => drive_kobuki(&link, twist, duration, out),
                other => Err(CrisError::Usage(format!(
                    "--base {} cannot drive `{other}`",
                    base.prefix()
                ))),
            }
        }
    }
}

/// `--base create2` on a serial link.
fn drive_create2(
    link: &Link,
    twist: Twist,
    duration: Option<Duration>,
    out: Out,
) -> Result<(), CrisError> {
    let mut robot = Create2::open(link, Create2Config::default(), Timestamp::now())?;
    wait_ready(&mut robot, Create2::is_armed, "arming", "arm the robot")?;
    let mode = robot
        .oi_mode()
        .map_or_else(|| "?".to_owned(), |m| m.to_string());
    out.event(
        "ready",
        robot.device(),
        &format!("Create 2 armed, OI mode {mode}"),
        json!({"base": "create2", "oi_mode": mode}),
    );
    drive_loop(&mut robot, twist, duration, out)
}

/// `--base cia402`.
fn drive_cia402(
    spec: &cris::link::Cia402Spec,
    twist: Twist,
    duration: Option<Duration>,
    out: Out,
) -> Result<(), CrisError> {
    let mut robot = Cia402Base::open(spec, Cia402Config::default(), Timestamp::now())?;
    wait_ready(
        &mut robot,
        Cia402Base::is_enabled,
        "enabling",
        "enable the drives",
    )?;
    let name = |side| {
        let d = robot.drive(side);
        format!("{side} node {} ({})", d.node, d.name().unwrap_or("no name"))
    };
    let drive_json = |side| {
        let d = robot.drive(side);
        json!({"node": d.node.get(), "name": d.name(), "watchdog": format!("{:?}", d.caps.host_watchdog())})
    };
    out.event(
        "ready",
        robot.device(),
        &format!(
            "CiA 402 drives enabled: {}, {}",
            name(Side::Left),
            name(Side::Right)
        ),
        json!({"base": "cia402", "left": drive_json(Side::Left), "right": drive_json(Side::Right)}),
    );
    let result = drive_loop(&mut robot, twist, duration, out);
    let c = robot.can_stats();
    out.event(
        "can",
        robot.device(),
        &format!("CANopen: {c}"),
        json!({"stats": c.to_string()}),
    );
    result
}

/// `--base odrive`.
fn drive_odrive(
    spec: &cris::link::OdriveSpec,
    twist: Twist,
    duration: Option<Duration>,
    out: Out,
) -> Result<(), CrisError> {
    let mut robot = OdriveBase::open(spec, OdriveConfig::default(), Timestamp::now())?;
    wait_ready(
        &mut robot,
        OdriveBase::is_enabled,
        "enabling",
        "enable the axes",
    )?;
    let (l, r) = (robot.axis(Side::Left), robot.axis(Side::Right));
    out.event(
        "ready",
        robot.device(),
        &format!(
            "ODrive axes in closed-loop control: left node {}, right node {}",
            l.node, r.node
        ),
        json!({"base": "odrive", "left": {"node": l.node}, "right": {"node": r.node}}),
    );
    let result = drive_loop(&mut robot, twist, duration, out);
    let c = robot.bus_stats();
    out.event(
        "can",
        robot.device(),
        &format!("CAN: {c}"),
        json!({"stats": c.to_string()}),
    );
    result
}

/// `--base kobuki`.
fn drive_kobuki(
    link: &Link,
    twist: Twist,
    duration: Option<Duration>,
    out: Out,
) -> Result<(), CrisError> {
    let mut robot = Kobuki::open(link, KobukiConfig::default(), Timestamp::now())?;
    wait_ready(
        &mut robot,
        Kobuki::is_ready,
        "waiting for",
        "hear the robot",
    )?;
    out.event(
        "ready",
        robot.device(),
        "Kobuki streams its sensor data",
        json!({"base": "kobuki"}),
    );
    drive_loop(&mut robot, twist, duration, out)
}

/// Updates `robot` until `ready` (or it faults, or Ctrl-C).
fn wait_ready<R: Robot>(
    robot: &mut R,
    ready: fn(&R) -> bool,
    doing: &'static str,
    what: &'static str,
) -> Result<(), CrisError> {
    loop {
        if interrupted() {
            let _ = robot.shutdown();
            return Err(CrisError::Interrupted {
                doing,
                device: robot.device().to_string(),
            });
        }
        if let Err(e) = robot.update(Timestamp::now()) {
            let report = robot
                .fault_report()
                .map_or_else(|| e.to_string(), |r| r.to_string());
            let _ = robot.shutdown();
            return Err(CrisError::BringUp { what, report });
        }
        if ready(robot) {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Announces once, before driving, what of `twist` the base cannot do.
fn announce_limits(robot: &dyn Robot, twist: Twist, out: Out) {
    let l = robot.limits();
    let wheels = cris::WheelSpeeds::from_twist(twist, l.wheel_base);
    let fastest = wheels.left.abs().max(wheels.right.abs());
    if fastest <= l.max_wheel_speed {
        return;
    }
    let mut parts = Vec::new();
    if twist.linear.abs() > l.max_linear {
        parts.push(format!(
            "--linear {} exceeds the base's {} m/s",
            twist.linear, l.max_linear
        ));
    }
    if twist.angular.abs() > l.max_angular {
        parts.push(format!(
            "--angular {} exceeds the base's {} rad/s",
            twist.angular, l.max_angular
        ));
    }
    if parts.is_empty() {
        parts.push(format!(
            "--linear {} --angular {} needs a wheel at {fastest:.3} m/s, beyond the base's {} m/s",
            twist.linear, twist.angular, l.max_wheel_speed
        ));
    }
    let scale = l.max_wheel_speed / fastest;
    let text = format!(
        "{}; limited (both scaled by {scale:.3}, keeping the curvature)",
        parts.join(", ")
    );
    out.event(
        "limited",
        robot.device(),
        &text,
        json!({
            "message": text,
            "linear": twist.linear * scale, "angular": twist.angular * scale,
            "max_linear": l.max_linear, "max_angular": l.max_angular,
            "max_wheel_speed": l.max_wheel_speed,
        }),
    );
}

fn drive_loop<R: Robot>(
    robot: &mut R,
    twist: Twist,
    duration: Option<Duration>,
    out: Out,
) -> Result<(), CrisError> {
    announce_limits(&*robot, twist, out);
    let start = Instant::now();
    let mut next_print = start;
    let mut failure = None;
    loop {
        let now = Timestamp::now();
        if interrupted() {
            if !out.json {
                println!("interrupted: stopping");
            }
            break;
        }
        if duration.is_some_and(|d| start.elapsed() >= d) {
            break;
        }
        if let Err(e) = robot.set_twist(twist, now) {
            failure = Some(CrisError::Rejected {
                device: robot.device().to_string(),
                reason: e,
            });
            break;
        }
        if let Err(e) = robot.update(now) {
            failure = Some(CrisError::Fault(
                robot
                    .fault_report()
                    .map_or_else(|| format!("{}: {e}", robot.device()), |r| r.to_string()),
            ));
            break;
        }
        if Instant::now() >= next_print {
            out.status(start.elapsed().as_secs_f64(), &*robot);
            next_print += PRINT_EVERY;
        }
        std::thread::sleep(CYCLE);
    }
    // Zero velocity for a few cycles (so the command goes out), then release the robot.
    for _ in 0..5 {
        let now = Timestamp::now();
        robot.stop(now);
        if robot.update(now).is_err() {
            break;
        }
        std::thread::sleep(CYCLE);
    }
    let shutdown = robot.shutdown();
    out.status(start.elapsed().as_secs_f64(), &*robot);
    let stats = robot.link_stats();
    out.event(
        "stopped",
        robot.device(),
        &format!("stopped; {stats}"),
        json!({"interrupted": interrupted(), "stats": stats.to_string()}),
    );
    if let Some(e) = failure {
        return Err(e);
    }
    shutdown?;
    Ok(())
}

fn probe_err(e: impl std::error::Error + Send + Sync + 'static) -> CrisError {
    CrisError::Probe(Box::new(e))
}

fn probe(
    link: &str,
    timeout: Duration,
    bitrate: u32,
    kind: Option<ProbeKind>,
    out: Out,
) -> Result<(), CrisError> {
    let l = Link::parse(link)?;
    let (text, value) = match (&l, kind) {
        (Link::Sim, _) => (
            "sim: the simulated base answers (it always does)".to_owned(),
            json!({"device": "sim", "base": "sim"}),
        ),
        (Link::Serial { .. }, None | Some(ProbeKind::Create2)) => {
            let r = cris::create2::probe(&l, timeout).map_err(probe_err)?;
            let v = json!({
                "device": r.device, "base": "create2", "oi_mode": r.mode.to_string(),
                "woken_with_start": r.woken_with_start,
                "battery": {"voltage": r.voltage, "current": r.current,
                            "charge": r.charge, "capacity": r.capacity},
                "frames": r.frames,
            });
            (r.to_string(), v)
        }
        (Link::Serial { .. }, Some(ProbeKind::Kobuki)) => {
            let r = cris::kobuki::probe(&l, timeout).map_err(probe_err)?;
            let b = &r.basic;
            let v = json!({
                "device": r.device, "base": "kobuki",
                "hardware": r.hardware.map(|(a, b, c)| format!("{a}.{b}.{c}")),
                "firmware": r.firmware.map(|(a, b, c)| format!("{a}.{b}.{c}")),
                "packets": r.packets,
                "basic": {"timestamp": b.timestamp, "bumper": b.bumper, "wheel_drop": b.wheel_drop,
                          "cliff": b.cliff, "left_encoder": b.left_encoder,
                          "right_encoder": b.right_encoder, "battery": b.battery,
                          "charger": b.charger},
            });
            (r.to_string(), v)
        }
        (Link::Slcan { .. } | Link::SocketCan { .. }, None | Some(ProbeKind::Canopen)) => {
            let r = cris::canopen::probe(&l, bitrate, timeout).map_err(probe_err)?;
            let nodes: Vec<_> = r
                .nodes
                .iter()
                .map(|n| {
                    json!({
                        "node": n.node.get(), "state": n.state.map(|s| s.to_string()),
                        "heartbeats": n.heartbeats, "device_type": n.device_type,
                        "name": n.name, "emcy": n.emcy.map(|e| e.to_string()),
                    })
                })
                .collect();
            let v = json!({"device": r.device, "base": "canopen", "nodes": nodes,
                           "stats": r.stats.to_string()});
            (r.to_string(), v)
        }
        (Link::Slcan { .. } | Link::SocketCan { .. }, Some(ProbeKind::Odrive)) => {
            let r = cris::odrive::probe(&l, bitrate, timeout, cris::odrive::Firmware::V06)
                .map_err(probe_err)?;
            let axes: Vec<_> = r
                .axes
                .iter()
                .map(|a| {
                    json!({
                        "node": a.node, "heartbeats": a.heartbeats, "state": a.heartbeat.state,
                        "axis_error": a.heartbeat.axis_error,
                        "encoder": a.encoder.map(|(p, v)| json!({"position": p, "velocity": v})),
                    })
                })
                .collect();
            let v = json!({"device": r.device, "base": "odrive", "axes": axes,
                           "stats": r.stats.to_string()});
            (r.to_string(), v)
        }
        (other, Some(k)) => {
            return Err(CrisError::Usage(format!(
                "--base {} does not apply to `{other}`",
                match k {
                    ProbeKind::Create2 => "create2",
                    ProbeKind::Kobuki => "kobuki",
                    ProbeKind::Canopen => "canopen",
                    ProbeKind::Odrive => "odrive",
                }
            )));
        }
    };
    if out.json {
        println!("{value}");
    } else {
        println!("{text}");
    }
    Ok(())
}

/// `opros cris eds FILE`.
fn eds(file: &std::path::Path, out: Out) -> Result<(), CrisError> {
    use cris::canopen::eds::Eds;
    let e = Eds::parse(file)?;
    let d = &e.device;
    let pdos = |comm: u16| -> Vec<serde_json::Value> {
        (0..512u16)
            .map(|n| comm + n)
            .filter(|&i| e.has_object(i))
            .map(|i| {
                let map = i + 0x200;
                json!({
                    "index": format!("0x{i:04X}"),
                    "event_timer": e.has(i, 5),
                    "mapping": format!("0x{map:04X}"),
                    "mapping_writable": e.has_object(map) && e.is_writable(map, 0),
                })
            })
            .collect()
    };
    let rpdos = pdos(0x1400);
    let tpdos = pdos(0x1800);
    let mappable: Vec<String> = e
        .objects
        .values()
        .flat_map(|o| {
            o.subs
                .iter()
                .filter(|(_, s)| s.pdo_mapping)
                .map(move |(sub, s)| format!("0x{:04X}:{sub:02X} {}", o.index, s.name))
        })
        .collect();
    let value = json!({
        "file": e.file.display().to_string(),
        "vendor": d.vendor_name, "vendor_number": d.vendor_number,
        "product": d.product_name, "product_number": d.product_number,
        "revision": d.revision_number, "baud_rates_kbit": d.baud_rates,
        "objects": e.objects.len(),
        "heartbeat_producer": e.has(0x1017, 0),
        "heartbeat_consumer_entries": e.consumer_entries(),
        "rpdos": rpdos, "tpdos": tpdos,
        "mappable": mappable,
    });
    if out.json {
        println!("{value}");
        return Ok(());
    }
    let or_q = |s: &Option<String>| s.clone().unwrap_or_else(|| "?".into());
    println!(
        "{}: {} by {} (product 0x{:08X}, revision 0x{:08X}), {} objects",
        e.file.display(),
        or_q(&d.product_name),
        or_q(&d.vendor_name),
        d.product_number.unwrap_or(0),
        d.revision_number.unwrap_or(0),
        e.objects.len()
    );
    println!(
        "heartbeat: producer 0x1017 {}, consumer 0x1016 {}",
        if e.has(0x1017, 0) { "yes" } else { "no" },
        e.consumer_entries()
            .map_or_else(|| "no".to_owned(), |n| format!("{n} entries"))
    );
    for (kind, list) in [("RPDO", &rpdos), ("TPDO", &tpdos)] {
        for p in list.iter() {
            println!(
                "{kind} {}: event timer {}, mapping {} {}",
                p["index"].as_str().unwrap_or("?"),
                if p["event_timer"] == true {
                    "yes"
                } else {
                    "no (sub-index 5 absent)"
                },
                p["mapping"].as_str().unwrap_or("?"),
                if p["mapping_writable"] == true {
                    "writable"
                } else {
                    "fixed"
                },
            );
        }
    }
    println!("{} mappable entries:", mappable.len());
    for m in &mappable {
        println!("  {m}");
    }
    Ok(())
}
