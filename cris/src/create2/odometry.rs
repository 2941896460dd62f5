//! Odometry from the Create 2's wheel encoder counts (packets 43 and 44).

use crate::types::{Pose2D, Twist, WheelSpeeds};

/// Wheel and encoder geometry. Defaults: the Create 2 (508.8 counts per wheel revolution,
/// 72 mm wheels, 235 mm wheel base).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EncoderGeometry {
    /// Encoder counts per wheel revolution.
    pub counts_per_rev: f64,
    /// Wheel diameter \[m\].
    pub wheel_diameter: f64,
    /// Distance between the wheels \[m\].
    pub wheel_base: f64,
}

impl Default for EncoderGeometry {
    fn default() -> Self {
        EncoderGeometry {
            counts_per_rev: 508.8,
            wheel_diameter: 0.072,
            wheel_base: 0.235,
        }
    }
}

impl EncoderGeometry {
    /// Wheel travel per encoder count \[m\] (0.4446 mm on a Create 2).
    pub fn metres_per_count(&self) -> f64 {
        std::f64::consts::PI * self.wheel_diameter / self.counts_per_rev
    }

    /// Whether every value is a positive finite number.
    pub fn is_valid(&self) -> bool {
        [self.counts_per_rev, self.wheel_diameter, self.wheel_base]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
    }
}

/// Frames in the velocity window (8 frames = 105 ms at the Create's 15 ms period).
const WINDOW: usize = 8;

/// Integrates encoder readings into a pose and estimates velocities.
///
/// Counts are 16-bit and wrap; the difference between two readings is taken modulo 2¹⁶ as a
/// signed value, so wraparound in either direction is seamless (a wheel cannot turn 32768
/// counts, 14.6 m, between two frames). Velocities are the travel over the last few frames
/// divided by the robot's own stream time (frame count × stream period), which does not
/// jitter with the arrival of bytes on the host.
#[derive(Clone, Debug)]
pub struct EncoderOdometry {
    geom: EncoderGeometry,
    last: Option<(u16, u16)>,
    pose: Pose2D,
    travel: (f64, f64),
    robot_time: f64,
    window: [(f64, f64, f64); WINDOW],
    filled: usize,
    head: usize,
    wheels: WheelSpeeds,
}

impl EncoderOdometry {
    /// Odometry at the origin with the given geometry.
    pub fn new(geom: EncoderGeometry) -> Self {
        EncoderOdometry {
            geom,
            last: None,
            pose: Pose2D::ORIGIN,
            travel: (0.0, 0.0),
            robot_time: 0.0,
            window: [(0.0, 0.0, 0.0); WINDOW],
            filled: 0,
            head: 0,
            wheels: WheelSpeeds::default(),
        }
    }

    /// The geometry.
    pub fn geometry(&self) -> EncoderGeometry {
        self.geom
    }

    /// Feeds one frame's readings; `frame_dt` is the robot time since the previous frame \[s\].
    pub fn update(&mut self, left: u16, right: u16, frame_dt: f64) {
        let Some((l0, r0)) = self.last else {
            self.last = Some((left, right));
            self.push_sample();
            return;
        };
        let k = self.geom.metres_per_count();
        let dl = f64::from(left.wrapping_sub(l0) as i16) * k;
        let dr = f64::from(right.wrapping_sub(r0) as i16) * k;
        self.last = Some((left, right));
        self.pose
            .integrate(0.5 * (dl + dr), (dr - dl) / self.geom.wheel_base);
        self.travel.0 += dl;
        self.travel.1 += dr;
        self.robot_time += frame_dt.max(0.0);
        self.push_sample();
        let newest = self.window[(self.head + WINDOW - 1) % WINDOW];
        let oldest = self.window[(self.head + WINDOW - self.filled) % WINDOW];
        let dt = newest.0 - oldest.0;
        if dt > 0.0 {
            self.wheels = WheelSpeeds {
                left: (newest.1 - oldest.1) / dt,
                right: (newest.2 - oldest.2) / dt,
            };
        }
    }

    fn push_sample(&mut self) {
        self.window[self.head] = (self.robot_time, self.travel.0, self.travel.1);
        self.head = (self.head + 1) % WINDOW;
        self.filled = (self.filled + 1).min(WINDOW);
    }

    /// Forgets the last reading: the next one becomes the new baseline (after a reconnect, the
    /// counts that passed while the link was down are not integrated).
    pub fn rebaseline(&mut self) {
        self.last = None;
        self.filled = 0;
        self.wheels = WheelSpeeds::default();
    }

    /// Whether a baseline reading exists.
    pub fn has_baseline(&self) -> bool {
        self.last.is_some()
    }

    /// The integrated pose.
    pub fn pose(&self) -> Pose2D {
        self.pose
    }

    /// Sets the pose.
    pub fn set_pose(&mut self, pose: Pose2D) {
        self.pose = pose;
    }

    /// Estimated wheel speeds.
    pub fn wheel_speeds(&self) -> WheelSpeeds {
        self.wheels
    }

    /// Estimated body velocity.
    pub fn twist(&self) -> Twist {
        self.wheels.to_twist(self.geom.wheel_base)
    }

    /// Total wheel travel (left, right) since creation \[m\].
    pub fn travel(&self) -> (f64, f64) {
        self.travel
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_through_wraparound() {
        let g = EncoderGeometry::default();
        let k = g.metres_per_count();
        assert!((k * 1000.0 - 0.444_565).abs() < 1e-5, "{k}");
        let mut o = EncoderOdometry::new(g);
        let mut c: u16 = 65_000;
        o.update(c, c, 0.015);
        // 30 counts per frame forward, crossing 65535 -> 0.
        for _ in 0..100 {
            c = c.wrapping_add(30);
            o.update(c, c, 0.015);
        }
        let p = o.pose();
        assert!((p.x - 3000.0 * k).abs() < 1e-9, "{p:?}");
        assert_eq!(p.y, 0.0);
        assert!((o.twist().linear - 30.0 * k / 0.015).abs() < 1e-9);
        // And backwards through the wrap again.
        for _ in 0..100 {
            c = c.wrapping_sub(30);
            o.update(c, c, 0.015);
        }
        assert!(o.pose().x.abs() < 1e-9);
        assert!(o.twist().linear < 0.0);
    }

    #[test]
    fn turning_in_place() {
        let g = EncoderGeometry::default();
        let mut o = EncoderOdometry::new(g);
        let (mut l, mut r) = (0u16, 0u16);
        o.update(l, r, 0.015);
        // Counts for a quarter turn: (π/2 · B/2) per wheel.
        let per_wheel = (std::f64::consts::FRAC_PI_2 * g.wheel_base / 2.0) / g.metres_per_count();
        let steps = 83;
        let per_step = (per_wheel / f64::from(steps)).round() as u16;
        for _ in 0..steps {
            l = l.wrapping_sub(per_step);
            r = r.wrapping_add(per_step);
            o.update(l, r, 0.015);
        }
        let theta = o.pose().theta;
        let expected =
            2.0 * f64::from(per_step) * f64::from(steps) * g.metres_per_count() / g.wheel_base;
        assert!((theta - expected).abs() < 1e-9);
        assert!((theta - std::f64::consts::FRAC_PI_2).abs() < 0.01);
        assert!(o.pose().x.abs() < 1e-12);
        assert!(o.twist().angular > 0.0);
    }

    #[test]
    fn rebaseline_skips_the_gap() {
        let mut o = EncoderOdometry::new(EncoderGeometry::default());
        o.update(100, 100, 0.015);
        o.update(200, 200, 0.015);
        let x = o.pose().x;
        o.rebaseline();
        assert!(!o.has_baseline());
        o.update(9000, 9000, 0.015);
        assert_eq!(
            o.pose().x,
            x,
            "the jump while disconnected is not integrated"
        );
        o.update(9100, 9100, 0.015);
        assert!(o.pose().x > x);
    }
}
