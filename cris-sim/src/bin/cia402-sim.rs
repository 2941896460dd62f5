//! `cia402-sim`: two simulated CiA 402 drives, for bring-up without hardware.
//!
//! Terminal 1: `cia402-sim --alias /tmp/cia402` serves them over slcan on a pseudo-terminal
//! (or `cia402-sim --socketcan vcan0` on a SocketCAN interface).
//! Terminal 2: `opros cris drive --base cia402 --link "cia402:slcan:/tmp/cia402#left=2,right=3"
//! --linear 0.2 --for 3s`, or `opros cris probe --link slcan:/tmp/cia402`.
//!
//! Typed commands on standard input: `fault NODE CODE` (an EMCY fault, e.g. `fault 2 0x2310`),
//! `quickstop NODE` (a local stop input), `silent NODE on|off` (the node plays dead),
//! `status`, `quit`.

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use cris::bringup::{install_interrupt_flag, interrupted};
use cris::can::SocketCanBus;
use cris_sim::cia402::{DriveSim, DriveSimConfig, DriveSimSnapshot, SimServer};

const USAGE: &str = "usage: cia402-sim [--alias PATH | --socketcan IFACE] [--left N] [--right N] \
[--positions L,R] [--quiet]";

struct Args {
    alias: Option<PathBuf>,
    socketcan: Option<String>,
    left: u8,
    right: u8,
    positions: (i32, i32),
    quiet: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        alias: None,
        socketcan: None,
        left: 2,
        right: 3,
        positions: (0, 0),
        quiet: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |name: &str| {
            it.next()
                .ok_or_else(|| format!("{name} needs a value\n{USAGE}"))
        };
        let node = |v: String| match v.parse::<u8>() {
            Ok(n) if (1..=127).contains(&n) => Ok(n),
            _ => Err(format!("`{v}` is not a node id (1 to 127)\n{USAGE}")),
        };
        match arg.as_str() {
            "--alias" => a.alias = Some(PathBuf::from(value("--alias")?)),
            "--socketcan" => a.socketcan = Some(value("--socketcan")?),
            "--left" => a.left = node(value("--left")?)?,
            "--right" => a.right = node(value("--right")?)?,
            "--positions" => {
                let v = value("--positions")?;
                a.positions = v
                    .split_once(',')
                    .and_then(|(l, r)| Some((l.trim().parse().ok()?, r.trim().parse().ok()?)))
                    .ok_or_else(|| format!("--positions: `{v}` is not L,R\n{USAGE}"))?;
            }
            "--quiet" => a.quiet = true,
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => return Err(format!("unknown argument `{other}`\n{USAGE}")),
        }
    }
    if a.left == a.right {
        return Err(format!("left and right are the same node\n{USAGE}"));
    }
    Ok(a)
}

fn line(s: &DriveSimSnapshot) -> String {
    format!(
        "node {}: NMT {}, {} (statusword 0x{:04X}, controlword 0x{:04X}), mode {}, target {} velocity {} position {}, error 0x{:04X}{}",
        s.node,
        s.nmt,
        s.state,
        s.statusword,
        s.controlword,
        s.mode,
        s.target_velocity,
        s.velocity,
        s.position,
        s.error_code,
        if s.silent { ", silent" } else { "" }
    )
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("cia402-sim: {e}");
            std::process::exit(2);
        }
    };
    let drives: Vec<DriveSim> = [
        (args.left, args.positions.0),
        (args.right, args.positions.1),
    ]
    .into_iter()
    .filter_map(|(node, p)| {
        DriveSim::new(&DriveSimConfig {
            node,
            initial_position: p,
            ..DriveSimConfig::default()
        })
    })
    .collect();
    let server = match &args.socketcan {
        Some(iface) => SocketCanBus::open_as_peer(iface)
            .map_err(|e| e.to_string())
            .and_then(|bus| SimServer::spawn(Box::new(bus), drives).map_err(|e| e.to_string())),
        None => SimServer::spawn_pty(drives, args.alias.as_deref()).map_err(|e| e.to_string()),
    };
    let server = match server {
        Ok(s) => s,
        Err(e) => {
            eprintln!("cia402-sim: {e}");
            std::process::exit(1);
        }
    };
    let place = match (&args.socketcan, server.path()) {
        (Some(i), _) => format!("socketcan:{i}"),
        (None, Some(p)) => format!("slcan:{}", p.display()),
        (None, None) => "?".into(),
    };
    println!(
        "cia402-sim: CiA 402 drives {} (left) and {} (right) on {place}",
        args.left, args.right
    );
    let _ = install_interrupt_flag();
    let (tx, rx) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        for l in std::io::stdin().lock().lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    let mut last: Vec<Option<DriveSimSnapshot>> = vec![None, None];
    loop {
        if interrupted() {
            break;
        }
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(cmd) => {
                let w: Vec<&str> = cmd.split_whitespace().collect();
                let node = |s: &str| s.parse::<u8>().ok();
                match w.as_slice() {
                    ["quit"] => break,
                    ["status"] => {
                        for n in [args.left, args.right] {
                            if let Some(s) = server.snapshot(n) {
                                println!("{}", line(&s));
                            }
                        }
                    }
                    ["fault", n, code] => {
                        let c = code
                            .strip_prefix("0x")
                            .map_or_else(|| code.parse().ok(), |h| u16::from_str_radix(h, 16).ok());
                        match (node(n), c) {
                            (Some(n), Some(c)) => server.inject_fault(n, c),
                            _ => println!("usage: fault NODE CODE (e.g. fault 2 0x2310)"),
                        }
                    }
                    ["quickstop", n] => {
                        if let Some(n) = node(n)
                            && let Some(d) = server.lock().iter_mut().find(|d| d.node().get() == n)
                        {
                            d.quick_stop_input();
                        }
                    }
                    ["silent", n, on] => {
                        let silent = *on == "on";
                        if let Some(n) = node(n)
                            && let Some(d) = server.lock().iter_mut().find(|d| d.node().get() == n)
                        {
                            d.set_silent(silent);
                        }
                    }
                    [] => {}
                    _ => println!(
                        "commands: fault NODE CODE, quickstop NODE, silent NODE on|off, status, quit"
                    ),
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                // No standard input (run in the background): serve until interrupted.
                std::thread::sleep(Duration::from_millis(200));
            }
        }
        if !args.quiet {
            for (i, n) in [args.left, args.right].into_iter().enumerate() {
                let s = server.snapshot(n);
                let changed = match (&last[i], &s) {
                    (Some(a), Some(b)) => {
                        (a.nmt, a.state, a.target_velocity, a.error_code)
                            != (b.nmt, b.state, b.target_velocity, b.error_code)
                    }
                    _ => true,
                };
                if changed && let Some(s) = &s {
                    println!("{}", line(s));
                }
                last[i] = s;
            }
        }
    }
    let stats = server.stop();
    println!("cia402-sim: stopped; bus {stats}");
}
