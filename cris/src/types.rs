//! Plain `Copy` value types exchanged with every driver.
//!
//! Units are SI throughout: metres, seconds, radians, volts, amperes, ampere-hours. Angles are
//! counter-clockwise positive (REP 103), x forward, y left.

use crate::time::Timestamp;

/// Which wheel of a differential base.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Side {
    /// The left wheel.
    Left,
    /// The right wheel.
    Right,
}

impl std::fmt::Display for Side {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Side::Left => "left",
            Side::Right => "right",
        })
    }
}

/// A velocity command or measurement of a planar base.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Twist {
    /// Forward velocity \[m/s\].
    pub linear: f64,
    /// Yaw rate, counter-clockwise positive \[rad/s\].
    pub angular: f64,
}

impl Twist {
    /// Standing still.
    pub const ZERO: Twist = Twist {
        linear: 0.0,
        angular: 0.0,
    };

    /// A twist of `linear` m/s and `angular` rad/s.
    pub const fn new(linear: f64, angular: f64) -> Self {
        Twist { linear, angular }
    }

    /// Whether both components are finite numbers.
    pub fn is_finite(&self) -> bool {
        self.linear.is_finite() && self.angular.is_finite()
    }
}

/// A planar pose.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose2D {
    /// Position along the odometry frame's x axis \[m\].
    pub x: f64,
    /// Position along the odometry frame's y axis \[m\].
    pub y: f64,
    /// Heading, normalised to (-π, π] \[rad\].
    pub theta: f64,
}

impl Pose2D {
    /// The origin, heading along x.
    pub const ORIGIN: Pose2D = Pose2D {
        x: 0.0,
        y: 0.0,
        theta: 0.0,
    };

    /// A pose at (`x`, `y`) with heading `theta` (normalised).
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose2D {
            x,
            y,
            theta: normalize_angle(theta),
        }
    }

    /// Euclidean distance between the positions of two poses \[m\].
    pub fn distance_to(&self, other: &Pose2D) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }

    /// Integrates a differential-drive step: `ds` metres along the arc, `dtheta` radians of turn,
    /// using the mid-point heading (exact for straight lines, second order for arcs).
    pub fn integrate(&mut self, ds: f64, dtheta: f64) {
        let mid = self.theta + 0.5 * dtheta;
        self.x += ds * mid.cos();
        self.y += ds * mid.sin();
        self.theta = normalize_angle(self.theta + dtheta);
    }
}

/// Normalises an angle to (-π, π].
pub fn normalize_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let tau = std::f64::consts::TAU;
    let mut r = a % tau;
    if r > std::f64::consts::PI {
        r -= tau;
    } else if r <= -std::f64::consts::PI {
        r += tau;
    }
    r
}

/// Odometry: where the base thinks it is and how fast it moves, as of `stamp`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Odometry {
    /// Pose integrated from wheel motion since the last reset.
    pub pose: Pose2D,
    /// Measured body velocity.
    pub twist: Twist,
    /// When the data this value derives from arrived (the driver's update time).
    pub stamp: Timestamp,
}

/// Left and right wheel ground speeds \[m/s\], forward positive.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WheelSpeeds {
    /// Left wheel \[m/s\].
    pub left: f64,
    /// Right wheel \[m/s\].
    pub right: f64,
}

impl WheelSpeeds {
    /// Wheel speeds that realise `twist` on a base whose wheels are `wheel_base` metres apart.
    pub fn from_twist(twist: Twist, wheel_base: f64) -> Self {
        let half = 0.5 * wheel_base * twist.angular;
        WheelSpeeds {
            left: twist.linear - half,
            right: twist.linear + half,
        }
    }

    /// The body twist these wheel speeds produce on a base with the given `wheel_base` \[m\].
    pub fn to_twist(self, wheel_base: f64) -> Twist {
        Twist {
            linear: 0.5 * (self.left + self.right),
            angular: if wheel_base > 0.0 {
                (self.right - self.left) / wheel_base
            } else {
                0.0
            },
        }
    }

    /// Scales both speeds by the same factor so that neither exceeds `max` in magnitude; the
    /// ratio (and so the path curvature) is preserved. Returns whether scaling happened.
    pub fn limit(&mut self, max: f64) -> bool {
        let peak = self.left.abs().max(self.right.abs());
        if peak > max && peak > 0.0 {
            let k = max / peak;
            self.left *= k;
            self.right *= k;
            true
        } else {
            false
        }
    }
}

/// Bumper, wheel-drop and cliff sensors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BumperState {
    /// Left bumper pressed.
    pub bump_left: bool,
    /// Right bumper pressed.
    pub bump_right: bool,
    /// Left wheel dropped (lifted off the floor).
    pub wheel_drop_left: bool,
    /// Right wheel dropped.
    pub wheel_drop_right: bool,
    /// Left cliff sensor sees no floor.
    pub cliff_left: bool,
    /// Front-left cliff sensor sees no floor.
    pub cliff_front_left: bool,
    /// Front-right cliff sensor sees no floor.
    pub cliff_front_right: bool,
    /// Right cliff sensor sees no floor.
    pub cliff_right: bool,
    /// When the sensors were last read.
    pub stamp: Timestamp,
}

impl BumperState {
    /// Either bumper pressed.
    pub fn any_bump(&self) -> bool {
        self.bump_left || self.bump_right
    }

    /// Either wheel dropped.
    pub fn any_wheel_drop(&self) -> bool {
        self.wheel_drop_left || self.wheel_drop_right
    }

    /// Any cliff sensor triggered.
    pub fn any_cliff(&self) -> bool {
        self.cliff_left || self.cliff_front_left || self.cliff_front_right || self.cliff_right
    }

    /// Whether a safety condition (wheel drop or cliff) is present.
    pub fn safety_condition(&self) -> bool {
        self.any_wheel_drop() || self.any_cliff()
    }
}

/// Battery state. Current is negative while discharging (the Create's convention).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BatteryState {
    /// Terminal voltage \[V\].
    pub voltage: f64,
    /// Current \[A\], negative while discharging.
    pub current: f64,
    /// Remaining charge \[Ah\].
    pub charge: f64,
    /// Estimated capacity when full \[Ah\].
    pub capacity: f64,
    /// When the battery was last read.
    pub stamp: Timestamp,
}

impl BatteryState {
    /// Remaining charge as a fraction of capacity in \[0, 1\] (0 when the capacity is unknown).
    pub fn fraction(&self) -> f64 {
        if self.capacity > 0.0 {
            (self.charge / self.capacity).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// The geometric and velocity limits of a base, for controllers that need to shape commands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaseLimits {
    /// Distance between the wheel contact points \[m\].
    pub wheel_base: f64,
    /// Largest wheel ground speed \[m/s\].
    pub max_wheel_speed: f64,
    /// Largest forward speed (driving straight) \[m/s\].
    pub max_linear: f64,
    /// Largest yaw rate (turning in place) \[rad/s\].
    pub max_angular: f64,
}

impl BaseLimits {
    /// Limits of a differential base with the given wheel base and wheel speed limit.
    pub fn differential(wheel_base: f64, max_wheel_speed: f64) -> Self {
        BaseLimits {
            wheel_base,
            max_wheel_speed,
            max_linear: max_wheel_speed,
            max_angular: if wheel_base > 0.0 {
                2.0 * max_wheel_speed / wheel_base
            } else {
                0.0
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn angles_normalise_into_half_open_interval() {
        assert!((normalize_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((normalize_angle(-PI) - PI).abs() < 1e-12);
        assert!((normalize_angle(-3.5 * PI) - 0.5 * PI).abs() < 1e-12);
        assert_eq!(normalize_angle(0.25), 0.25);
        assert!(normalize_angle(f64::NAN).is_nan());
    }

    #[test]
    fn wheel_speeds_round_trip_and_keep_curvature_when_limited() {
        let t = Twist::new(0.3, 1.0);
        let mut w = WheelSpeeds::from_twist(t, 0.235);
        assert!((w.left - (0.3 - 0.1175)).abs() < 1e-12);
        let back = w.to_twist(0.235);
        assert!((back.linear - 0.3).abs() < 1e-12 && (back.angular - 1.0).abs() < 1e-12);
        let ratio = w.left / w.right;
        assert!(w.limit(0.2));
        assert!((w.right - 0.2).abs() < 1e-12);
        assert!((w.left / w.right - ratio).abs() < 1e-12);
        assert!(!w.limit(0.2));
    }

    #[test]
    fn pose_integration_goes_round_a_circle() {
        let mut p = Pose2D::ORIGIN;
        let r = 0.5;
        let steps = 10_000;
        let dtheta = 2.0 * PI / steps as f64;
        for _ in 0..steps {
            p.integrate(r * dtheta, dtheta);
        }
        assert!(p.distance_to(&Pose2D::ORIGIN) < 1e-6, "{p:?}");
    }

    #[test]
    fn battery_fraction_handles_unknown_capacity() {
        let b = BatteryState {
            charge: 1.0,
            capacity: 2.0,
            ..Default::default()
        };
        assert_eq!(b.fraction(), 0.5);
        assert_eq!(BatteryState::default().fraction(), 0.0);
        let limits = BaseLimits::differential(0.235, 0.5);
        assert!((limits.max_angular - 1.0 / 0.235).abs() < 1e-12);
    }
}
