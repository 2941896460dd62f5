//! Round-trip latency between two network namespaces (two network stacks on a veth pair),
//! through the Zenoh port layer and through raw Zenoh doing the same, in the same run; prints
//! p50/p99/max, the port layer's overhead as a ratio, and allocations per round trip.
//!
//! ```text
//! sudo cargo run --release -p opros-shm-ports --example remote_pingpong -- [--quick] [--samples N]
//! ```
//!
//! The parent creates the namespaces (`10.77.0.1/24`, `10.77.0.2/24`, deleted at the end;
//! `test_kit::netns`),
//! starts itself as `pong` in the second and as `ping` in the first (`ip netns exec`), and prints
//! what `ping` measured. Two real machines instead, terminal 1 / terminal 2:
//!
//! ```text
//! terminal 1 (10.0.0.2)$ remote_pingpong pong --addr 10.0.0.2
//! terminal 2           $ remote_pingpong ping --addr 10.0.0.2
//! ```
//!
//! Cases (each raw, then through the ports, with the same wait strategy on both sides):
//! * `u64, both poll`: one `u64` each way, both sides poll and yield the core between polls
//!   (raw: `try_recv` on Zenoh's FIFO channel; ports: `receive` on the input). Busy-polling
//!   without yielding starves Zenoh's own threads on a two-core machine;
//! * `u64, both woken`: both sides sleep until woken (raw: a blocking `recv` on the channel;
//!   ports: event inputs whose `Wake` the port service thread calls; pong echoes inside its
//!   `Wake`, as the engine runs `on_event` there);
//! * `call`: a service call of one `u64`, the caller blocked in the wait (raw: a querier `get`
//!   answered from the queryable's channel by pong's thread; ports: a required port's blocking
//!   call, answered inside the provider's `Wake` on the port service thread, as the engine runs
//!   `on_request`);
//! * `1M i32, both poll`: a million `i32` each way (raw: `put` of the written vector, its
//!   fragments copied into a buffer on receipt; ports: the slice written in place in the loan,
//!   copied into the input's buffer on receipt), every element written with the round's
//!   number, the first and last checked.
//!
//! Zenoh's runtime threads run under `SCHED_OTHER`, unpinned: these are figures of the network
//! path, not of a realtime one.

mod ping;
mod pong;
mod setup;

use std::io::{BufRead, BufReader};
use std::process::{ExitCode, Stdio};

use setup::{Ctx, R};
use test_kit::netns::NetPair;

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("remote_pingpong: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> R<ExitCode> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let opt = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let quick = args.iter().any(|a| a == "--quick");
    let samples = match opt("--samples") {
        None => None,
        Some(s) => Some(
            s.parse()
                .map_err(|_| anyhow::anyhow!("--samples {s}: not a number"))?,
        ),
    };
    let addr = opt("--addr").unwrap_or("10.77.0.2".into());
    match args.first().map(String::as_str) {
        Some("pong") => return pong::pong(&addr).map(|()| ExitCode::SUCCESS),
        Some("ping") => return ping::ping(&addr, quick, samples).map(|()| ExitCode::SUCCESS),
        _ => {}
    }
    let net = NetPair::create("rpp", "10.77.0.1", "10.77.0.2")
        .map_err(|e| anyhow::anyhow!("cannot create network namespaces (run as root): {e}"))?;
    let exe = std::env::current_exe().ctx("the path of this program")?;
    let mut pong = net
        .exec(false)
        .arg(&exe)
        .args(["pong", "--addr", "10.77.0.2"])
        .stdout(Stdio::piped())
        .spawn()
        .ctx("starting pong (ip netns exec)")?;
    let mut line = String::new();
    let stdout = pong
        .stdout
        .take()
        .ok_or_else(|| anyhow::anyhow!("pong has no stdout"))?;
    BufReader::new(stdout)
        .read_line(&mut line)
        .ctx("reading pong's first line")?;
    if line.trim() != "ready" {
        let _ = pong.kill();
        let _ = pong.wait();
        anyhow::bail!("pong did not start (it printed {:?})", line.trim());
    }
    let mut ping_args = vec!["ping".to_string(), "--addr".into(), "10.77.0.2".into()];
    ping_args.extend(args.iter().cloned());
    let status = net
        .exec(true)
        .arg(&exe)
        .args(&ping_args)
        .status()
        .ctx("starting ping (ip netns exec)")?;
    let _ = pong.wait();
    drop(net);
    Ok(match status.code() {
        Some(0) => ExitCode::SUCCESS,
        _ => ExitCode::FAILURE,
    })
}
