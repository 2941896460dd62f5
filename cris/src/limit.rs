//! The velocity-command check every base applies: [`check_twist`].

use crate::error::{BaseCommandError, BaseIoError};
use crate::stats::LinkStats;
use crate::types::{BaseLimits, Twist, WheelSpeeds};

/// The check of a velocity command, the same for every base (the simulated base, the Create 2,
/// the CiA 402 base), called by their `set_twist`:
///
/// 1. a faulted driver (`fault` is its latched error) refuses the command with
///    [`BaseCommandError::Faulted`];
/// 2. a twist with a NaN or infinite component is refused with [`BaseCommandError::NonFinite`];
/// 3. the twist becomes wheel speeds on `limits.wheel_base`, and both are scaled down by the same
///    factor so that neither exceeds `limits.max_wheel_speed`: the path's curvature is kept.
///
/// Refused commands count in [`LinkStats::commands_rejected`], limited ones in
/// [`LinkStats::commands_limited`]. Hot path: no allocation.
pub fn check_twist(
    twist: Twist,
    limits: &BaseLimits,
    fault: Option<BaseIoError>,
    stats: &mut LinkStats,
) -> Result<WheelSpeeds, BaseCommandError> {
    if let Some(e) = fault {
        stats.commands_rejected += 1;
        return Err(BaseCommandError::Faulted(e.fault()));
    }
    if !twist.is_finite() {
        stats.commands_rejected += 1;
        return Err(BaseCommandError::NonFinite);
    }
    let mut wheels = WheelSpeeds::from_twist(twist, limits.wheel_base);
    if wheels.limit(limits.max_wheel_speed) {
        stats.commands_limited += 1;
    }
    Ok(wheels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Fault;

    #[test]
    fn refuses_faulted_and_non_finite_and_limits_keeping_the_curvature() {
        let limits = BaseLimits::differential(0.4, 1.0);
        let mut stats = LinkStats::default();
        let w = check_twist(Twist::new(0.5, 1.0), &limits, None, &mut stats).unwrap();
        assert_eq!(
            w,
            WheelSpeeds {
                left: 0.3,
                right: 0.7
            }
        );
        assert_eq!((stats.commands_rejected, stats.commands_limited), (0, 0));
        // 2 m/s straight on a 1 m/s base: both wheels at 1 m/s.
        let w = check_twist(Twist::new(2.0, 0.0), &limits, None, &mut stats).unwrap();
        assert_eq!(
            w,
            WheelSpeeds {
                left: 1.0,
                right: 1.0
            }
        );
        // An arc: the faster wheel at the limit, the ratio kept.
        let w = check_twist(Twist::new(1.0, 2.0), &limits, None, &mut stats).unwrap();
        assert!((w.right - 1.0).abs() < 1e-12 && (w.left / w.right - 0.6 / 1.4).abs() < 1e-12);
        assert_eq!(stats.commands_limited, 2);
        assert_eq!(
            check_twist(Twist::new(f64::NAN, 0.0), &limits, None, &mut stats),
            Err(BaseCommandError::NonFinite)
        );
        assert_eq!(
            check_twist(Twist::new(0.0, f64::INFINITY), &limits, None, &mut stats),
            Err(BaseCommandError::NonFinite)
        );
        assert_eq!(
            check_twist(Twist::ZERO, &limits, Some(BaseIoError::Cliff), &mut stats),
            Err(BaseCommandError::Faulted(Fault::SafetyStop))
        );
        assert_eq!((stats.commands_rejected, stats.commands_limited), (3, 2));
    }
}
