//! The simulated differential base: the embedded default for every demo.
//!
//! Kinematics of a two-wheeled base with a wheel speed limit and a wheel acceleration limit,
//! multiplicative gaussian wheel slip from a seeded generator, a command latency modelled as a
//! delay line of fixed capacity, bumpers from a [`World`] of obstacles, and a battery that
//! drains with time and wheel speed. Everything advances in [`Driver::update`] from the time
//! passed in, in sub-steps of at most [`SimConfig::max_step`], so a test that passes the same
//! times gets the same trajectory.
//!
//! Odometry integrates the wheel speeds the encoders would see; the robot's true pose
//! ([`SimBase::ground_truth`]) integrates the slipping wheel speeds, so with noise the two drift
//! apart as on a real robot. Against an obstacle the base stalls: it moves up to contact and no
//! further, and the bumper on the side of the contact closes.

pub use crate::world::{Contact, Shape, World, WorldParseError};

use std::time::Duration;

use crate::error::{BaseCommandError, BaseIoError, DeviceError, Fault};
use crate::limit::check_twist;
use crate::rng::SmallRng;
use crate::stats::LinkStats;
use crate::time::Timestamp;
use crate::traits::{Battery, Bumpers, Driver, MobileBase};
use crate::types::{
    BaseLimits, BatteryState, BumperState, Odometry, Pose2D, Twist, WheelSpeeds, normalize_angle,
};

/// Capacity of the command delay line.
pub const DELAY_LINE_CAPACITY: usize = 64;

/// Battery model of the simulated base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimBatteryConfig {
    /// Capacity \[Ah\].
    pub capacity: f64,
    /// Charge at start \[Ah\].
    pub initial_charge: f64,
    /// Voltage when full \[V\].
    pub voltage_full: f64,
    /// Voltage when empty \[V\].
    pub voltage_empty: f64,
    /// Current drawn standing still \[A\].
    pub idle_current: f64,
    /// Extra current drawn with both wheels at full speed \[A\].
    pub drive_current: f64,
}

impl Default for SimBatteryConfig {
    fn default() -> Self {
        // A Create 2's NiMH pack.
        SimBatteryConfig {
            capacity: 2.696,
            initial_charge: 2.5,
            voltage_full: 16.8,
            voltage_empty: 13.2,
            idle_current: 0.3,
            drive_current: 1.2,
        }
    }
}

/// Configuration of the simulated base. The defaults are a Create 2's geometry.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Distance between the wheels \[m\].
    pub wheel_base: f64,
    /// Radius of the round body used for collisions \[m\].
    pub robot_radius: f64,
    /// Wheel speed limit \[m/s\].
    pub max_wheel_speed: f64,
    /// Wheel acceleration limit \[m/s²\].
    pub max_wheel_accel: f64,
    /// Standard deviation of the multiplicative wheel slip (0.01 = 1 %).
    pub slip_noise: f64,
    /// Delay between a command and its effect on the wheels.
    pub latency: Duration,
    /// Seed of the noise generator.
    pub seed: u64,
    /// Obstacles.
    pub world: World,
    /// Pose at start (also the initial odometry pose).
    pub initial_pose: Pose2D,
    /// Battery model.
    pub battery: SimBatteryConfig,
    /// Deadman: the base stops when no command arrives within this time.
    pub deadman_timeout: Duration,
    /// Largest integration step.
    pub max_step: Duration,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            wheel_base: 0.235,
            robot_radius: 0.17,
            max_wheel_speed: 0.5,
            max_wheel_accel: 1.0,
            slip_noise: 0.01,
            latency: Duration::from_millis(20),
            seed: 1,
            world: World::empty(),
            initial_pose: Pose2D::ORIGIN,
            battery: SimBatteryConfig::default(),
            deadman_timeout: Duration::from_millis(500),
            max_step: Duration::from_millis(5),
        }
    }
}

/// A delay line of fixed capacity: commands become effective `latency` after they were given.
#[derive(Clone, Debug)]
struct DelayLine {
    due: [Timestamp; DELAY_LINE_CAPACITY],
    cmd: [WheelSpeeds; DELAY_LINE_CAPACITY],
    head: usize,
    len: usize,
}

impl DelayLine {
    fn new() -> Self {
        DelayLine {
            due: [Timestamp::ZERO; DELAY_LINE_CAPACITY],
            cmd: [WheelSpeeds::default(); DELAY_LINE_CAPACITY],
            head: 0,
            len: 0,
        }
    }

    /// Appends; returns `true` when the oldest entry had to be dropped.
    fn push(&mut self, due: Timestamp, cmd: WheelSpeeds) -> bool {
        let mut dropped = false;
        if self.len == DELAY_LINE_CAPACITY {
            self.head = (self.head + 1) % DELAY_LINE_CAPACITY;
            self.len -= 1;
            dropped = true;
        }
        let i = (self.head + self.len) % DELAY_LINE_CAPACITY;
        self.due[i] = due;
        self.cmd[i] = cmd;
        self.len += 1;
        dropped
    }

    /// Removes every entry due at `now` and returns the newest of them.
    fn pop_due(&mut self, now: Timestamp) -> Option<WheelSpeeds> {
        let mut out = None;
        while self.len > 0 && self.due[self.head] <= now {
            out = Some(self.cmd[self.head]);
            self.head = (self.head + 1) % DELAY_LINE_CAPACITY;
            self.len -= 1;
        }
        out
    }

    fn clear(&mut self) {
        self.len = 0;
    }
}

/// The simulated differential base (device string `sim`).
#[derive(Debug)]
pub struct SimBase {
    cfg: SimConfig,
    device: String,
    rng: SmallRng,
    delay: DelayLine,
    target: WheelSpeeds,
    wheels: WheelSpeeds,
    truth: Pose2D,
    odometry: Odometry,
    bumpers: BumperState,
    battery: BatteryState,
    charge: f64,
    last_update: Option<Timestamp>,
    last_command: Timestamp,
    deadman_tripped: bool,
    injected_drop: (bool, bool),
    injected_cliff: bool,
    fault: Option<BaseIoError>,
    stats: LinkStats,
}

impl SimBase {
    /// Creates the simulated base at `now`. Fails when the configuration is out of range or the
    /// initial pose is inside an obstacle.
    pub fn open(cfg: SimConfig, now: Timestamp) -> Result<Self, DeviceError> {
        let device = "sim".to_owned();
        let bad = |reason: String| DeviceError::Config {
            device: device.clone(),
            reason,
        };
        let positive = [
            ("wheel_base", cfg.wheel_base),
            ("robot_radius", cfg.robot_radius),
            ("max_wheel_speed", cfg.max_wheel_speed),
            ("max_wheel_accel", cfg.max_wheel_accel),
            ("battery.capacity", cfg.battery.capacity),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(format!("{name} must be a positive number, got {v}")));
            }
        }
        if !(cfg.slip_noise.is_finite() && cfg.slip_noise >= 0.0 && cfg.slip_noise < 0.5) {
            return Err(bad(format!(
                "slip_noise must be in [0, 0.5), got {}",
                cfg.slip_noise
            )));
        }
        if cfg.max_step.is_zero() {
            return Err(bad("max_step must be positive".into()));
        }
        let p = cfg.initial_pose;
        if cfg.world.collides(p.x, p.y, cfg.robot_radius) {
            return Err(bad(format!(
                "the initial pose ({}, {}) puts the robot (radius {} m) inside an obstacle of the world `{}`",
                p.x, p.y, cfg.robot_radius, cfg.world
            )));
        }
        let charge = cfg.battery.initial_charge.clamp(0.0, cfg.battery.capacity);
        let mut sim = SimBase {
            rng: SmallRng::new(cfg.seed),
            delay: DelayLine::new(),
            target: WheelSpeeds::default(),
            wheels: WheelSpeeds::default(),
            truth: cfg.initial_pose,
            odometry: Odometry {
                pose: cfg.initial_pose,
                twist: Twist::ZERO,
                stamp: now,
            },
            bumpers: BumperState {
                stamp: now,
                ..Default::default()
            },
            battery: BatteryState::default(),
            charge,
            last_update: Some(now),
            last_command: now,
            deadman_tripped: true,
            injected_drop: (false, false),
            injected_cliff: false,
            fault: None,
            stats: LinkStats::default(),
            device,
            cfg,
        };
        sim.refresh_battery(0.0, now);
        sim.refresh_bumpers(now);
        Ok(sim)
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The robot's true pose (differs from odometry by the integrated wheel slip).
    pub fn ground_truth(&self) -> Pose2D {
        self.truth
    }

    /// Simulates lifting the robot: wheel-drop sensors on the given sides.
    pub fn set_wheel_drop(&mut self, left: bool, right: bool) {
        self.injected_drop = (left, right);
    }

    /// Simulates the robot at a stair edge: the front cliff sensors fire.
    pub fn set_cliff(&mut self, cliff: bool) {
        self.injected_cliff = cliff;
    }

    fn refresh_battery(&mut self, current: f64, now: Timestamp) {
        let b = &self.cfg.battery;
        let soc = (self.charge / b.capacity).clamp(0.0, 1.0);
        self.battery = BatteryState {
            voltage: b.voltage_empty + (b.voltage_full - b.voltage_empty) * soc,
            current,
            charge: self.charge,
            capacity: b.capacity,
            stamp: now,
        };
    }

    fn refresh_bumpers(&mut self, now: Timestamp) {
        const CONTACT: f64 = 0.002;
        const CENTRE: f64 = 0.2;
        let (mut left, mut right) = (false, false);
        if let Some(c) = self
            .cfg
            .world
            .nearest(self.truth.x, self.truth.y, self.cfg.robot_radius)
            && c.clearance <= CONTACT
        {
            let bearing =
                normalize_angle((c.y - self.truth.y).atan2(c.x - self.truth.x) - self.truth.theta);
            let half_pi = std::f64::consts::FRAC_PI_2;
            if bearing.abs() <= CENTRE {
                left = true;
                right = true;
            } else if bearing > 0.0 && bearing <= half_pi {
                left = true;
            } else if bearing < 0.0 && bearing >= -half_pi {
                right = true;
            }
        }
        self.bumpers = BumperState {
            bump_left: left,
            bump_right: right,
            wheel_drop_left: self.injected_drop.0,
            wheel_drop_right: self.injected_drop.1,
            cliff_left: false,
            cliff_front_left: self.injected_cliff,
            cliff_front_right: self.injected_cliff,
            cliff_right: false,
            stamp: now,
        };
    }

    fn hold_zero(&mut self) {
        self.delay.clear();
        self.target = WheelSpeeds::default();
        self.wheels = WheelSpeeds::default();
        self.odometry.twist = Twist::ZERO;
    }

    fn raise(&mut self, e: BaseIoError) -> BaseIoError {
        self.hold_zero();
        if matches!(e.fault(), Fault::SafetyStop) {
            self.stats.safety_stops += 1;
        }
        self.fault = Some(e);
        e
    }

    /// One integration sub-step of `h` seconds ending at `t`.
    fn step(&mut self, h: f64, t: Timestamp) -> (f64, f64) {
        if let Some(cmd) = self.delay.pop_due(t) {
            self.target = cmd;
        }
        let dv = self.cfg.max_wheel_accel * h;
        self.wheels.left += (self.target.left - self.wheels.left).clamp(-dv, dv);
        self.wheels.right += (self.target.right - self.wheels.right).clamp(-dv, dv);
        let b = self.cfg.wheel_base;
        let (slip_l, slip_r) = if self.cfg.slip_noise > 0.0 {
            (
                1.0 + self.cfg.slip_noise * self.rng.gaussian(),
                1.0 + self.cfg.slip_noise * self.rng.gaussian(),
            )
        } else {
            (1.0, 1.0)
        };
        let (al, ar) = (self.wheels.left * slip_l, self.wheels.right * slip_r);
        let ds_true = 0.5 * (al + ar) * h;
        let dth_true = (ar - al) / b * h;
        let ds_meas = 0.5 * (self.wheels.left + self.wheels.right) * h;
        let dth_meas = (self.wheels.right - self.wheels.left) / b * h;

        let r = self.cfg.robot_radius;
        let mut next = self.truth;
        next.integrate(ds_true, dth_true);
        let mut fraction = 1.0;
        if self.cfg.world.collides(next.x, next.y, r) {
            // Move up to contact: bisect the fraction of the translation that stays clear.
            let (mut lo, mut hi) = (0.0f64, 1.0f64);
            for _ in 0..20 {
                let mid = 0.5 * (lo + hi);
                let mut p = self.truth;
                p.integrate(ds_true * mid, dth_true);
                if self.cfg.world.collides(p.x, p.y, r) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            fraction = lo;
            next = self.truth;
            next.integrate(ds_true * fraction, dth_true);
            if self.cfg.world.collides(next.x, next.y, r) {
                // Even turning in place would overlap (numerical corner case): stay put.
                next = self.truth;
                fraction = 0.0;
            }
        }
        self.truth = next;
        let ds_odo = ds_meas * fraction;
        self.odometry.pose.integrate(ds_odo, dth_meas);

        let b_cfg = self.cfg.battery;
        let load =
            (self.wheels.left.abs() + self.wheels.right.abs()) / (2.0 * self.cfg.max_wheel_speed);
        let current = -(b_cfg.idle_current + b_cfg.drive_current * load.min(1.0));
        self.charge = (self.charge + current * h / 3600.0).max(0.0);
        self.battery.current = current;
        (ds_odo, dth_meas)
    }
}

impl Driver for SimBase {
    fn device(&self) -> &str {
        &self.device
    }

    fn update(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        let last = self.last_update.unwrap_or(now);
        if now > last {
            if self.fault.is_none()
                && !self.deadman_tripped
                && now.saturating_since(self.last_command) > self.cfg.deadman_timeout
            {
                self.deadman_tripped = true;
                self.delay.clear();
                self.target = WheelSpeeds::default();
                self.stats.deadman_stops += 1;
            }
            let total = now.saturating_since(last);
            let max_step = self.cfg.max_step.as_nanos().max(1);
            let n = total.as_nanos().div_ceil(max_step).max(1) as u64;
            let h_ns = total.as_nanos() as u64 / n;
            let mut t = last;
            let (mut ds, mut dth) = (0.0, 0.0);
            for k in 0..n {
                let step_ns = if k + 1 == n {
                    now.as_nanos() - t.as_nanos()
                } else {
                    h_ns
                };
                t = Timestamp::from_nanos(t.as_nanos() + step_ns);
                let (a, b) = self.step(step_ns as f64 * 1e-9, t);
                ds += a;
                dth += b;
            }
            let dt = total.as_secs_f64();
            self.odometry.twist = Twist::new(ds / dt, dth / dt);
            self.odometry.stamp = now;
            self.last_update = Some(now);
            let current = self.battery.current;
            self.refresh_battery(current, now);
        }
        self.refresh_bumpers(now);
        if let Some(e) = self.fault {
            return Err(e);
        }
        if self.bumpers.any_wheel_drop() {
            return Err(self.raise(BaseIoError::WheelDrop));
        }
        if self.bumpers.any_cliff() {
            return Err(self.raise(BaseIoError::Cliff));
        }
        Ok(())
    }

    fn latched_error(&self) -> Option<BaseIoError> {
        self.fault
    }

    fn reconnect(&mut self, now: Timestamp) -> Result<(), DeviceError> {
        self.hold_zero();
        self.fault = None;
        self.last_update = Some(now);
        self.last_command = now;
        self.deadman_tripped = true;
        self.stats.reconnects += 1;
        Ok(())
    }

    fn shutdown(&mut self) -> Result<(), DeviceError> {
        self.hold_zero();
        self.deadman_tripped = true;
        Ok(())
    }

    fn link_stats(&self) -> LinkStats {
        self.stats
    }

    fn fault_report(&self) -> Option<DeviceError> {
        self.fault.map(|error| DeviceError::Fault {
            device: self.device.clone(),
            error,
            last_rejected: None,
        })
    }
}

impl MobileBase for SimBase {
    fn set_twist(&mut self, twist: Twist, now: Timestamp) -> Result<(), BaseCommandError> {
        let w = check_twist(twist, &self.limits(), self.fault, &mut self.stats)?;
        if self.delay.push(now + self.cfg.latency, w) {
            self.stats.commands_dropped += 1;
        }
        self.last_command = now;
        self.deadman_tripped = false;
        Ok(())
    }

    fn stop(&mut self, now: Timestamp) {
        if self
            .delay
            .push(now + self.cfg.latency, WheelSpeeds::default())
        {
            self.stats.commands_dropped += 1;
        }
        self.last_command = now;
    }

    fn odometry(&self) -> Odometry {
        self.odometry
    }

    fn reset_odometry(&mut self, pose: Pose2D) {
        self.odometry.pose = pose;
    }

    fn wheel_speeds(&self) -> WheelSpeeds {
        self.wheels
    }

    fn limits(&self) -> BaseLimits {
        BaseLimits::differential(self.cfg.wheel_base, self.cfg.max_wheel_speed)
    }
}

impl Bumpers for SimBase {
    fn bumpers(&self) -> BumperState {
        self.bumpers
    }
}

impl Battery for SimBase {
    fn battery(&self) -> BatteryState {
        self.battery
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet() -> SimConfig {
        SimConfig {
            slip_noise: 0.0,
            latency: Duration::ZERO,
            max_wheel_accel: 1000.0,
            ..SimConfig::default()
        }
    }

    /// Drives `twist` for `secs` at 100 Hz, commanding every cycle; returns the end time.
    fn drive(sim: &mut SimBase, start: Timestamp, twist: Twist, secs: f64) -> Timestamp {
        let mut t = start;
        let steps = (secs * 100.0).round() as u64;
        for _ in 0..steps {
            sim.set_twist(twist, t).unwrap();
            t += Duration::from_millis(10);
            sim.update(t).unwrap();
        }
        t
    }

    #[test]
    fn straight_line_and_circle_without_noise_match_kinematics() {
        let mut sim = SimBase::open(quiet(), Timestamp::ZERO).unwrap();
        let t = drive(&mut sim, Timestamp::ZERO, Twist::new(0.2, 0.0), 2.0);
        let p = sim.odometry().pose;
        assert!((p.x - 0.4).abs() < 0.003, "{p:?}");
        assert!(p.y.abs() < 1e-9 && p.theta.abs() < 1e-9);
        assert_eq!(sim.ground_truth(), p, "no noise: odometry is the truth");
        assert!((sim.odometry().twist.linear - 0.2).abs() < 1e-9);
        // A full circle of radius 0.5 m at 0.25 m/s takes 2π·0.5/0.25 s.
        let secs = std::f64::consts::TAU * 0.5 / 0.25;
        let start = sim.odometry().pose;
        drive(&mut sim, t, Twist::new(0.25, 0.5), secs);
        let end = sim.odometry().pose;
        assert!(end.distance_to(&start) < 0.01, "{start:?} -> {end:?}");
    }

    #[test]
    fn limits_acceleration_and_latency() {
        let cfg = SimConfig {
            slip_noise: 0.0,
            latency: Duration::from_millis(100),
            max_wheel_accel: 0.5,
            ..SimConfig::default()
        };
        let mut sim = SimBase::open(cfg, Timestamp::ZERO).unwrap();
        // Asking for 1 m/s on a 0.5 m/s base: both wheels capped, ratio kept.
        sim.set_twist(Twist::new(1.0, 0.0), Timestamp::ZERO)
            .unwrap();
        assert_eq!(sim.link_stats().commands_limited, 1);
        sim.update(Timestamp::from_millis(90)).unwrap();
        assert_eq!(
            sim.wheel_speeds(),
            WheelSpeeds::default(),
            "still in the delay line"
        );
        let mut t = Timestamp::from_millis(90);
        for _ in 0..40 {
            sim.set_twist(Twist::new(1.0, 0.0), t).unwrap();
            t += Duration::from_millis(10);
            sim.update(t).unwrap();
        }
        // 0.5 s after the first command: 0.4 s of ramp at 0.5 m/s² = 0.2 m/s.
        let w = sim.wheel_speeds();
        assert!((w.left - 0.2).abs() < 0.006, "{w:?}");
        let mut t2 = t;
        for _ in 0..200 {
            sim.set_twist(Twist::new(1.0, 0.0), t2).unwrap();
            t2 += Duration::from_millis(10);
            sim.update(t2).unwrap();
        }
        assert!((sim.wheel_speeds().right - 0.5).abs() < 1e-9);
        assert!((sim.limits().max_linear - 0.5).abs() < 1e-12);
    }

    #[test]
    fn delay_line_overflow_is_counted() {
        let cfg = SimConfig {
            latency: Duration::from_secs(10),
            ..quiet()
        };
        let mut sim = SimBase::open(cfg, Timestamp::ZERO).unwrap();
        for i in 0..(DELAY_LINE_CAPACITY as u64 + 5) {
            sim.set_twist(Twist::new(0.1, 0.0), Timestamp::from_millis(i))
                .unwrap();
        }
        assert_eq!(sim.link_stats().commands_dropped, 5);
    }

    #[test]
    fn noise_is_seeded_and_makes_truth_drift_from_odometry() {
        let run = |seed| {
            let cfg = SimConfig {
                slip_noise: 0.05,
                seed,
                ..SimConfig::default()
            };
            let mut sim = SimBase::open(cfg, Timestamp::ZERO).unwrap();
            drive(&mut sim, Timestamp::ZERO, Twist::new(0.3, 0.2), 3.0);
            (sim.ground_truth(), sim.odometry().pose)
        };
        let (truth_a, odo_a) = run(3);
        let (truth_b, odo_b) = run(3);
        assert_eq!(truth_a, truth_b);
        assert_eq!(odo_a, odo_b);
        assert!(truth_a.distance_to(&odo_a) > 1e-4, "slip makes them differ");
        let (truth_c, _) = run(4);
        assert_ne!(truth_a, truth_c);
    }

    #[test]
    fn deadman_stops_the_base() {
        let mut sim = SimBase::open(quiet(), Timestamp::ZERO).unwrap();
        sim.set_twist(Twist::new(0.3, 0.0), Timestamp::ZERO)
            .unwrap();
        let mut t = Timestamp::ZERO;
        for _ in 0..40 {
            t += Duration::from_millis(10);
            sim.update(t).unwrap();
        }
        assert!(
            sim.wheel_speeds().left > 0.29,
            "running within the deadman timeout"
        );
        for _ in 0..20 {
            t += Duration::from_millis(10);
            sim.update(t).unwrap();
        }
        assert_eq!(sim.wheel_speeds(), WheelSpeeds::default());
        assert_eq!(sim.link_stats().deadman_stops, 1);
        let x = sim.odometry().pose.x;
        assert!((x - 0.15).abs() < 0.01, "moved for 0.5 s: {x}");
    }

    #[test]
    fn wall_stops_the_robot_and_closes_the_bumper() {
        let cfg = SimConfig {
            world: World::parse("rect:1.0,-1,1.1,1").unwrap(),
            ..quiet()
        };
        let mut sim = SimBase::open(cfg, Timestamp::ZERO).unwrap();
        let t = drive(&mut sim, Timestamp::ZERO, Twist::new(0.3, 0.0), 5.0);
        let p = sim.ground_truth();
        assert!(
            (p.x - (1.0 - 0.17)).abs() < 0.002,
            "stopped at contact: {p:?}"
        );
        let b = sim.bumpers();
        assert!(b.bump_left && b.bump_right, "head-on: both bumpers {b:?}");
        assert!(
            (sim.odometry().pose.x - p.x).abs() < 0.002,
            "wheels stall, odometry stops"
        );
        // Back off: the bumper opens.
        drive(&mut sim, t, Twist::new(-0.2, 0.0), 0.5);
        assert!(!sim.bumpers().any_bump());
    }

    #[test]
    fn bump_side_follows_the_contact_bearing() {
        let cfg = SimConfig {
            world: World::parse("circle:0.6,0.2,0.1").unwrap(),
            ..quiet()
        };
        let mut sim = SimBase::open(cfg, Timestamp::ZERO).unwrap();
        drive(&mut sim, Timestamp::ZERO, Twist::new(0.3, 0.0), 4.0);
        let b = sim.bumpers();
        assert!(b.bump_left && !b.bump_right, "obstacle on the left: {b:?}");
    }

    #[test]
    fn wheel_drop_is_a_safety_stop_until_reconnected() {
        let mut sim = SimBase::open(quiet(), Timestamp::ZERO).unwrap();
        let t = drive(&mut sim, Timestamp::ZERO, Twist::new(0.2, 0.0), 0.5);
        sim.set_wheel_drop(true, false);
        let t1 = t + Duration::from_millis(10);
        assert_eq!(sim.update(t1), Err(BaseIoError::WheelDrop));
        assert_eq!(sim.fault(), Some(Fault::SafetyStop));
        assert_eq!(sim.wheel_speeds(), WheelSpeeds::default());
        assert_eq!(
            sim.set_twist(Twist::new(0.1, 0.0), t1),
            Err(BaseCommandError::Faulted(Fault::SafetyStop))
        );
        assert_eq!(
            sim.update(t1 + Duration::from_millis(10)),
            Err(BaseIoError::WheelDrop)
        );
        let report = sim.fault_report().unwrap().to_string();
        assert_eq!(report, "sim: safety stop: wheel drop");
        // Still lifted: re-arming succeeds but the next step faults again.
        sim.reconnect(t1).unwrap();
        assert_eq!(
            sim.update(t1 + Duration::from_millis(20)),
            Err(BaseIoError::WheelDrop)
        );
        sim.set_wheel_drop(false, false);
        sim.reconnect(t1).unwrap();
        sim.update(t1 + Duration::from_millis(30)).unwrap();
        sim.set_twist(Twist::new(0.1, 0.0), t1).unwrap();
        let s = sim.link_stats();
        assert_eq!(
            (s.safety_stops, s.reconnects, s.commands_rejected),
            (2, 2, 1)
        );
        sim.set_cliff(true);
        assert_eq!(
            sim.update(t1 + Duration::from_millis(40)),
            Err(BaseIoError::Cliff)
        );
    }

    #[test]
    fn battery_drains_faster_when_driving() {
        let mut idle = SimBase::open(quiet(), Timestamp::ZERO).unwrap();
        let mut moving = SimBase::open(quiet(), Timestamp::ZERO).unwrap();
        let mut t = Timestamp::ZERO;
        for _ in 0..1000 {
            t += Duration::from_millis(10);
            idle.update(t).unwrap();
        }
        drive(&mut moving, Timestamp::ZERO, Twist::new(0.5, 0.0), 10.0);
        let (a, b) = (idle.battery(), moving.battery());
        assert!(a.charge < 2.5 && b.charge < a.charge, "{a:?} {b:?}");
        assert!(b.current < a.current && a.current < 0.0);
        assert!(a.voltage > 13.2 && a.voltage < 16.8);
        assert!((a.capacity - 2.696).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_input() {
        let mut sim = SimBase::open(quiet(), Timestamp::ZERO).unwrap();
        assert_eq!(
            sim.set_twist(Twist::new(f64::NAN, 0.0), Timestamp::ZERO),
            Err(BaseCommandError::NonFinite)
        );
        // Time going backwards is ignored, not a panic.
        sim.update(Timestamp::from_millis(100)).unwrap();
        sim.update(Timestamp::from_millis(50)).unwrap();
        let cfg = SimConfig {
            world: World::parse("circle:0,0,1").unwrap(),
            ..quiet()
        };
        let e = SimBase::open(cfg, Timestamp::ZERO).unwrap_err().to_string();
        assert!(e.contains("inside an obstacle"), "{e}");
        let cfg = SimConfig {
            wheel_base: -1.0,
            ..quiet()
        };
        let e = SimBase::open(cfg, Timestamp::ZERO).unwrap_err().to_string();
        assert_eq!(
            e,
            "sim: invalid configuration: wheel_base must be a positive number, got -1"
        );
    }
}
