//! `create2-emu`: an iRobot Create 2 emulator on a pseudo-terminal, for bring-up without a robot.
//!
//! Terminal 1: `create2-emu` prints the serial device it serves.
//! Terminal 2: `opros cris drive --base create2 --link serial:<that path> --linear 0.2 --for 3s`.
//!
//! Typed commands on standard input change the robot: `bump left|right|both|none`,
//! `drop left|right|both|none`, `cliff on|off`, `silent on|off`, `garbage-only on|off`,
//! `corrupt N`, `truncate N`, `garbage N` (every Nth frame, 0 = off), `status`, `quit`.

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use cris::bringup::{install_interrupt_flag, interrupted};
use cris_sim::create2::{Emulator, EmulatorConfig, EmulatorSnapshot, Injection, PtyEmulator};

const USAGE: &str = "usage: create2-emu [--alias PATH] [--period MS] [--encoders LEFT,RIGHT] \
[--corrupt-every N] [--truncate-every N] [--garbage-every N] [--garbage-only] [--silent] [--quiet]";

struct Args {
    alias: Option<PathBuf>,
    cfg: EmulatorConfig,
    injection: Injection,
    quiet: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        alias: None,
        cfg: EmulatorConfig::default(),
        injection: Injection::default(),
        quiet: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |name: &str| {
            it.next()
                .ok_or_else(|| format!("{name} needs a value\n{USAGE}"))
        };
        let num = |name: &str, v: String| {
            v.parse::<u32>()
                .map_err(|_| format!("{name}: `{v}` is not a whole number\n{USAGE}"))
        };
        match arg.as_str() {
            "--alias" => a.alias = Some(PathBuf::from(value("--alias")?)),
            "--period" => {
                let ms = num("--period", value("--period")?)?;
                if ms == 0 {
                    return Err(format!("--period must be at least 1 ms\n{USAGE}"));
                }
                a.cfg.stream_period = Duration::from_millis(u64::from(ms));
            }
            "--encoders" => {
                let v = value("--encoders")?;
                let (l, r) = v
                    .split_once(',')
                    .and_then(|(l, r)| Some((l.trim().parse().ok()?, r.trim().parse().ok()?)))
                    .ok_or_else(|| {
                        format!("--encoders: `{v}` is not LEFT,RIGHT (0-65535)\n{USAGE}")
                    })?;
                a.cfg.initial_encoders = (l, r);
            }
            "--corrupt-every" => a.injection.corrupt_every = num(&arg, value(&arg)?)?,
            "--truncate-every" => a.injection.truncate_every = num(&arg, value(&arg)?)?,
            "--garbage-every" => a.injection.garbage_every = num(&arg, value(&arg)?)?,
            "--garbage-only" => a.injection.garbage_only = true,
            "--silent" => a.injection.silent = true,
            "--quiet" => a.quiet = true,
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => return Err(format!("unknown argument `{other}`\n{USAGE}")),
        }
    }
    Ok(a)
}

fn on_off(v: Option<&str>) -> Result<bool, String> {
    match v {
        Some("on") => Ok(true),
        Some("off") => Ok(false),
        _ => Err("expected `on` or `off`".into()),
    }
}

fn sides(v: Option<&str>) -> Result<(bool, bool), String> {
    match v {
        Some("left") => Ok((true, false)),
        Some("right") => Ok((false, true)),
        Some("both") => Ok((true, true)),
        Some("none") => Ok((false, false)),
        _ => Err("expected left, right, both or none".into()),
    }
}

fn apply(line: &str, e: &mut Emulator) -> Result<Option<String>, String> {
    let mut w = line.split_whitespace();
    let Some(cmd) = w.next() else { return Ok(None) };
    let arg = w.next();
    let mut inj = e.injection();
    let every = |v: Option<&str>| {
        v.and_then(|s| s.parse::<u32>().ok())
            .ok_or_else(|| "expected a whole number (0 = off)".to_string())
    };
    match cmd {
        "bump" => {
            let (l, r) = sides(arg)?;
            e.set_bumps(l, r);
        }
        "drop" => {
            let (l, r) = sides(arg)?;
            e.set_wheel_drop(l, r);
        }
        "cliff" => {
            let on = on_off(arg)?;
            e.set_cliffs([false, on, on, false]);
        }
        "silent" => inj.silent = on_off(arg)?,
        "garbage-only" => inj.garbage_only = on_off(arg)?,
        "corrupt" => inj.corrupt_every = every(arg)?,
        "truncate" => inj.truncate_every = every(arg)?,
        "garbage" => inj.garbage_every = every(arg)?,
        "status" => return Ok(Some(describe(&e.snapshot()))),
        other => return Err(format!("unknown command `{other}`")),
    }
    e.inject(inj);
    Ok(Some("ok".into()))
}

fn describe(s: &EmulatorSnapshot) -> String {
    let c = &s.counters;
    format!(
        "mode {} wheels R{:+} L{:+} mm/s pose x={:.3} y={:.3} θ={:.3} encoders L{} R{} | rx {} B, {} commands, {} ignored, {} unknown bytes | frames {} (corrupted {}, truncated {}), garbage {} B, unsent {} B",
        s.mode,
        s.wheels_mm_s.0,
        s.wheels_mm_s.1,
        s.truth.x,
        s.truth.y,
        s.truth.theta,
        s.encoders.0,
        s.encoders.1,
        c.bytes_received,
        c.commands,
        c.ignored_commands,
        c.unknown_bytes,
        c.frames_sent,
        c.frames_corrupted,
        c.frames_truncated,
        c.garbage_bytes_sent,
        c.bytes_unsent
    )
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("create2-emu: {e}");
            std::process::exit(2);
        }
    };
    if let Err(e) = install_interrupt_flag() {
        eprintln!("create2-emu: cannot install the SIGINT handler: {e}");
    }
    let mut emu = Emulator::new(args.cfg);
    emu.inject(args.injection);
    let pty = match PtyEmulator::spawn_emulator(emu, args.alias.clone()) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("create2-emu: cannot open a pseudo-terminal: {e}");
            std::process::exit(1);
        }
    };
    println!(
        "create2-emu: iRobot Create 2 emulator on {}",
        pty.path().display()
    );
    println!(
        "terminal 2:  opros cris drive --base create2 --link serial:{} --linear 0.2 --angular 0 --for 3s",
        pty.path().display()
    );
    println!(
        "commands: bump|drop left|right|both|none, cliff|silent|garbage-only on|off, corrupt|truncate|garbage N, status, quit"
    );

    let (tx, rx) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        let stdin = std::io::stdin();
        for line in stdin.lock().lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });

    let mut last = pty.snapshot();
    while !interrupted() {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(line) if line.trim() == "quit" => break,
            Ok(line) => match pty.with(|e| apply(&line, e)) {
                Ok(Some(msg)) => println!("{msg}"),
                Ok(None) => {}
                Err(e) => println!("error: {e}"),
            },
            Err(_) => {}
        }
        let now = pty.snapshot();
        if !args.quiet {
            if now.mode != last.mode {
                println!("mode {} -> {}", last.mode, now.mode);
            }
            if now.wheels_mm_s != last.wheels_mm_s {
                println!(
                    "wheels R{:+} L{:+} mm/s (x={:.3} y={:.3} θ={:.3})",
                    now.wheels_mm_s.0, now.wheels_mm_s.1, now.truth.x, now.truth.y, now.truth.theta
                );
            }
            if now.streaming != last.streaming {
                println!("stream {}", if now.streaming { "on" } else { "off" });
            }
        }
        last = now;
    }
    println!("create2-emu: {}", describe(&pty.snapshot()));
}
