//! Helpers for bring-up tools (the `opros cris` command): a SIGINT flag and a status line.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};

use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};

use crate::traits::Robot;

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: nix::libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Installs handlers for SIGINT and SIGTERM that only set a flag (see [`interrupted`]), so a
/// tool can stop the robot and exit cleanly.
pub fn install_interrupt_flag() -> std::io::Result<()> {
    let action = SigAction::new(
        SigHandler::Handler(on_signal),
        SaFlags::SA_RESTART,
        SigSet::empty(),
    );
    for sig in [Signal::SIGINT, Signal::SIGTERM] {
        // SAFETY: the handler only stores to a static atomic, which is async-signal-safe, and
        // does not replace a handler that the process relies on (bring-up tools only).
        unsafe { sigaction(sig, &action) }
            .map_err(|e| std::io::Error::from_raw_os_error(e as i32))?;
    }
    Ok(())
}

/// Whether SIGINT or SIGTERM arrived since [`install_interrupt_flag`].
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// One line of state: `t=1.20s x=+0.240 y=+0.000 m θ=+0.000 rad v=+0.200 m/s ω=+0.000 rad/s |
/// bump L- R- drop L- R- cliff - | 15.60 V -0.25 A 2.40/2.70 Ah | frames 80 dropped 0`.
pub fn status_line(t_secs: f64, robot: &dyn Robot) -> String {
    let o = robot.odometry();
    let b = robot.bumpers();
    let bat = robot.battery();
    let s = robot.link_stats();
    let flag = |on: bool| if on { '*' } else { '-' };
    let mut line = String::with_capacity(200);
    let _ = write!(
        line,
        "t={t_secs:.2}s x={:+.3} y={:+.3} m θ={:+.3} rad v={:+.3} m/s ω={:+.3} rad/s | bump L{} R{} drop L{} R{} cliff {} | {:.2} V {:+.2} A {:.2}/{:.2} Ah",
        o.pose.x,
        o.pose.y,
        o.pose.theta,
        o.twist.linear,
        o.twist.angular,
        flag(b.bump_left),
        flag(b.bump_right),
        flag(b.wheel_drop_left),
        flag(b.wheel_drop_right),
        flag(b.any_cliff()),
        bat.voltage,
        bat.current,
        bat.charge,
        bat.capacity,
    );
    if s.frames_ok > 0 || s.bytes_received > 0 {
        let _ = write!(
            line,
            " | frames {} dropped {} garbage {} B",
            s.frames_ok,
            s.frames_dropped(),
            s.garbage_bytes
        );
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{SimBase, SimConfig};
    use crate::time::Timestamp;

    #[test]
    fn status_line_shows_pose_and_sensors() {
        let sim = SimBase::open(SimConfig::default(), Timestamp::ZERO).unwrap();
        let line = status_line(0.5, &sim);
        assert!(
            line.starts_with("t=0.50s x=+0.000 y=+0.000 m θ=+0.000 rad v=+0.000 m/s"),
            "{line}"
        );
        assert!(line.contains("bump L- R- drop L- R- cliff -"), "{line}");
        assert!(line.contains("2.50/2.70 Ah"), "{line}");
        assert!(!interrupted());
    }
}
