//! The common robot interface set: what a component sees of any base.

use crate::error::{BaseCommandError, BaseIoError, DeviceError, Fault};
use crate::stats::LinkStats;
use crate::time::Timestamp;
use crate::types::{BaseLimits, BatteryState, BumperState, Odometry, Pose2D, Twist, WheelSpeeds};

/// What every driver has: a periodic update step, fault state, recovery and counters.
///
/// # The update step
///
/// [`Driver::update`] is called from the owning component's periodic `on_execute`, with the
/// current monotonic time. It reads and parses whatever arrived on the link, refreshes the sensor
/// values, runs the deadman and stale-stream checks, and writes pending commands. It never
/// blocks and allocates nothing in steady state.
///
/// # Faults
///
/// When `update` returns an error the driver is *faulted*: it has commanded zero wheel speed,
/// holds the error (returned again by every `update`, see [`Driver::fault`]) and rejects motion
/// commands. The component moves to Error; its `on_recover` calls [`Driver::reconnect`].
pub trait Driver {
    /// The device's link string (e.g. `serial:/dev/ttyUSB0@115200`, `sim`).
    fn device(&self) -> &str;

    /// One step: read and parse, check, apply pending commands. Non-blocking, allocation-free.
    fn update(&mut self, now: Timestamp) -> Result<(), BaseIoError>;

    /// The latched fault class, if the driver is faulted.
    fn fault(&self) -> Option<Fault> {
        self.latched_error().map(BaseIoError::fault)
    }

    /// The latched error, if the driver is faulted.
    fn latched_error(&self) -> Option<BaseIoError>;

    /// Recovers from a fault: reopens the link if it was lost, re-arms the robot, clears the
    /// latched error and restarts the deadman and stale timers from `now`. Cold path (may
    /// allocate, may fail with a descriptive error; the driver then stays faulted).
    fn reconnect(&mut self, now: Timestamp) -> Result<(), DeviceError>;

    /// Commands zero speed and releases the robot (the Create's OI goes to Off with Stop, 173).
    /// Cold path; the driver must be reconnected before further use.
    fn shutdown(&mut self) -> Result<(), DeviceError>;

    /// Cumulative counters.
    fn link_stats(&self) -> LinkStats;

    /// A cold-path description of the latched fault, naming the device and the last dropped
    /// frame; `None` when not faulted.
    fn fault_report(&self) -> Option<DeviceError>;
}

/// A differential mobile base: velocity command, odometry, wheel speeds.
pub trait MobileBase: Driver {
    /// Sets the velocity command, applied at the next [`Driver::update`]. Every base checks it
    /// with [`crate::limit::check_twist`]: refused while faulted or not finite, limited to the
    /// wheel speed limit preserving curvature. It also feeds the deadman: when no command
    /// arrives for the deadman timeout the driver stops the base itself.
    fn set_twist(&mut self, twist: Twist, now: Timestamp) -> Result<(), BaseCommandError>;

    /// Commands zero velocity (applied at the next update). Always accepted.
    fn stop(&mut self, now: Timestamp);

    /// The latest odometry.
    fn odometry(&self) -> Odometry;

    /// Resets the odometry pose to `pose`.
    fn reset_odometry(&mut self, pose: Pose2D);

    /// The latest measured wheel speeds.
    fn wheel_speeds(&self) -> WheelSpeeds;

    /// The base's limits.
    fn limits(&self) -> BaseLimits;
}

/// Bumpers, wheel drops and cliff sensors.
pub trait Bumpers {
    /// The latest bumper state.
    fn bumpers(&self) -> BumperState;
}

/// A battery monitor.
pub trait Battery {
    /// The latest battery state.
    fn battery(&self) -> BatteryState;
}

/// A complete robot base as the components use it: a mobile base with bumpers and a battery.
/// Implemented for every type that implements the three interfaces.
pub trait Robot: MobileBase + Bumpers + Battery + Send {}

impl<T: MobileBase + Bumpers + Battery + Send> Robot for T {}
