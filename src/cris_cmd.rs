//! `opros cris`: bring-up of robot bases through the common robot interface set.
//!
//! `opros cris drive` drives a base with a constant twist and prints odometry, bumpers and
//! battery at about 10 Hz; at the end (or on Ctrl-C) it commands zero velocity, stops the
//! Create's Open Interface (Stop, 173) or releases the CiA 402 drives (Shutdown, NMT
//! pre-operational) and exits 0. `opros cris probe` says what answers on a link (the Create's
//! OI, or the CANopen nodes of a CAN link), or exactly why nothing does.

use std::time::{Duration, Instant};

use clap::{Subcommand, ValueEnum};
use cris::bringup::{install_interrupt_flag, interrupted, status_line};
use cris::cia402::{Cia402Base, Cia402Config, Side};
use cris::create2::{Create2, Create2Config};
use cris::sim::{SimBase, SimConfig, World};
use cris::{DeviceSpec, Driver, Link, Robot, Timestamp, Twist};

/// The kind of base to drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BaseKind {
    /// The simulated differential base (link `sim`).
    Sim,
    /// An iRobot Create 2 on a serial link.
    Create2,
    /// Two CiA 402 drives (left and right wheel) on a CAN link.
    Cia402,
}

/// `opros cris ...`
#[derive(Debug, Subcommand)]
pub enum CrisCommand {
    /// Drive a base with a constant twist; print odometry, bumpers and battery at about 10 Hz.
    Drive {
        /// Which driver.
        #[arg(long, value_enum, default_value_t = BaseKind::Sim)]
        base: BaseKind,
        /// The link: `sim`, `serial:/dev/ttyUSB0@115200` for the Create 2, or for CiA 402 drives
        /// a device string `cia402:slcan:/dev/ttyACM0@1000000#left=2,right=3` (or
        /// `cia402:socketcan:can0#left=2,right=3`; the `cia402:` prefix may be left out).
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
    /// The `--world` obstacles do not parse.
    #[error(transparent)]
    World(#[from] cris::sim::WorldParseError),
    /// The device could not be opened or released.
    #[error(transparent)]
    Device(#[from] cris::DeviceError),
    /// Ctrl-C before the robot was ready.
    #[error("interrupted while {doing} {device}")]
    Interrupted {
        /// `arming` or `enabling`.
        doing: &'static str,
        /// The device.
        device: String,
    },
    /// The robot did not come up; its fault report.
    #[error("cannot {what}: {report}")]
    BringUp {
        /// `arm the robot` or `enable the drives`.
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
        } => drive(
            base,
            &link,
            Twist::new(linear, angular),
            for_,
            world.as_deref(),
        ),
        CrisCommand::Probe {
            link,
            timeout,
            bitrate,
        } => probe(&link, timeout, bitrate),
    }
}

const CYCLE: Duration = Duration::from_millis(20);
const PRINT_EVERY: Duration = Duration::from_millis(100);

fn drive(
    base: BaseKind,
    link: &str,
    twist: Twist,
    duration: Option<Duration>,
    world: Option<&str>,
) -> Result<(), CrisError> {
    if !twist.is_finite() {
        return Err(usage("--linear and --angular must be finite numbers"));
    }
    let sim_only = || usage("--world applies to --base sim only");
    match base {
        BaseKind::Cia402 => {
            if world.is_some() {
                return Err(sim_only());
            }
            install_interrupt_flag().map_err(CrisError::Interrupt)?;
            drive_cia402(link, twist, duration)
        }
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
            println!("sim: simulated differential base ready");
            drive_loop(&mut sim, twist, duration)
        }
        BaseKind::Create2 => {
            let link = Link::parse(link)?;
            install_interrupt_flag().map_err(CrisError::Interrupt)?;
            match &link {
                Link::Serial { .. } if world.is_some() => Err(sim_only()),
                Link::Serial { .. } => drive_create2(&link, twist, duration),
                Link::Sim => Err(usage(
                    "--base create2 needs a serial link: --link serial:/dev/ttyUSB0@115200",
                )),
                other => Err(CrisError::Device(cris::DeviceError::Unsupported {
                    device: other.to_string(),
                    what: "the Create 2 over a CAN link",
                })),
            }
        }
    }
}

/// `--base create2` on a serial link.
fn drive_create2(link: &Link, twist: Twist, duration: Option<Duration>) -> Result<(), CrisError> {
    let mut robot = Create2::open(link, Create2Config::default(), Timestamp::now())?;
    arm(&mut robot)?;
    println!(
        "{}: Create 2 armed, OI mode {}",
        robot.device(),
        robot
            .oi_mode()
            .map_or_else(|| "?".to_owned(), |m| m.to_string())
    );
    drive_loop(&mut robot, twist, duration)
}

/// `--base cia402`: `link` is a `cia402:` device string, with or without the prefix.
fn drive_cia402(link: &str, twist: Twist, duration: Option<Duration>) -> Result<(), CrisError> {
    let device = if link.trim_start().starts_with("cia402:") {
        link.to_owned()
    } else {
        format!("cia402:{}", link.trim())
    };
    let DeviceSpec::Cia402(spec) = DeviceSpec::parse(&device)? else {
        return Err(usage(
            "--base cia402 needs a CAN link such as `cia402:slcan:/dev/ttyACM0#left=2,right=3`",
        ));
    };
    let mut robot = Cia402Base::open(&spec, Cia402Config::default(), Timestamp::now())?;
    enable(&mut robot)?;
    let name = |side| {
        let d = robot.drive(side);
        format!("{side} node {} ({})", d.node, d.name().unwrap_or("no name"))
    };
    println!(
        "{}: CiA 402 drives enabled: {}, {}",
        robot.device(),
        name(Side::Left),
        name(Side::Right)
    );
    let result = drive_loop(&mut robot, twist, duration);
    println!("{}: CANopen: {}", robot.device(), robot.can_stats());
    result
}

/// Updates the CiA 402 base until both drives are in Operation enabled (or it faults).
fn enable(robot: &mut Cia402Base) -> Result<(), CrisError> {
    loop {
        if interrupted() {
            let _ = robot.shutdown();
            return Err(CrisError::Interrupted {
                doing: "enabling",
                device: robot.device().to_string(),
            });
        }
        if let Err(e) = robot.update(Timestamp::now()) {
            let report = robot
                .fault_report()
                .map_or_else(|| e.to_string(), |r| r.to_string());
            let _ = robot.shutdown();
            return Err(CrisError::BringUp {
                what: "enable the drives",
                report,
            });
        }
        if robot.is_enabled() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Updates the Create until it confirms the commanded mode (or faults).
fn arm(robot: &mut Create2) -> Result<(), CrisError> {
    loop {
        if interrupted() {
            let _ = robot.shutdown();
            return Err(CrisError::Interrupted {
                doing: "arming",
                device: robot.device().to_string(),
            });
        }
        if let Err(e) = robot.update(Timestamp::now()) {
            let report = robot
                .fault_report()
                .map_or_else(|| e.to_string(), |r| r.to_string());
            let _ = robot.shutdown();
            return Err(CrisError::BringUp {
                what: "arm the robot",
                report,
            });
        }
        if robot.is_armed() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn drive_loop<R: Robot>(
    robot: &mut R,
    twist: Twist,
    duration: Option<Duration>,
) -> Result<(), CrisError> {
    let start = Instant::now();
    let mut next_print = start;
    let mut failure = None;
    loop {
        let now = Timestamp::now();
        if interrupted() {
            println!("interrupted: stopping");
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
            println!("{}", status_line(start.elapsed().as_secs_f64(), &*robot));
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
    println!("{}", status_line(start.elapsed().as_secs_f64(), &*robot));
    println!("{}: stopped; {}", robot.device(), robot.link_stats());
    if let Some(e) = failure {
        return Err(e);
    }
    shutdown?;
    Ok(())
}

fn probe(link: &str, timeout: Duration, bitrate: u32) -> Result<(), CrisError> {
    match Link::parse(link)? {
        Link::Sim => {
            println!("sim: the simulated base answers (it always does)");
            Ok(())
        }
        l @ Link::Serial { .. } => {
            let report =
                cris::create2::probe(&l, timeout).map_err(|e| CrisError::Probe(Box::new(e)))?;
            println!("{report}");
            Ok(())
        }
        l @ (Link::Slcan { .. } | Link::SocketCan { .. }) => {
            let report = cris::canopen::probe(&l, bitrate, timeout)
                .map_err(|e| CrisError::Probe(Box::new(e)))?;
            println!("{report}");
            Ok(())
        }
    }
}
