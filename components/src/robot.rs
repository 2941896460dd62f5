//! Robot components over CRIS: the paper's `RobotProcessor`, which drives any mobile base, and
//! `BumperSensor`, a safety component that stops the base on a bump.
//!
//! `RobotProcessor` opens the base named by its profile's `cris_device` element (`sim`,
//! `create2:serial:/dev/ttyUSB0@115200`, `cia402:slcan:/dev/ttyACM0#left=2,right=3`,
//! `odrive:socketcan:can0#left=0,right=1`, `kobuki:/dev/ttyUSB0`; default `sim`) and, every
//! period:
//! updates the driver (reads and parses what the robot sent, applies commands), publishes
//! `odometry` ([`OdometryMsg`]) and `sensors` ([`SensorMsg`]) on its data outputs, and sends a
//! `bumper` event ([`BumperEvent`]) on every change of the bumpers or wheel drops. Its provided
//! `WheelControl` service port takes [`SetTwist`], [`Stop`], [`EmergencyStop`] (latched: velocity
//! commands are refused until [`Release`]) and [`GetOdometry`].
//!
//! A driver fault maps to the lifecycle: a lost link or a safety event (wheel drop, cliff) makes
//! `on_execute` fail, so the component goes to Error; `on_error` commands zero velocity;
//! `on_recover` reconnects and re-arms the driver.
//!
//! Properties of `RobotProcessor`: `world` (obstacles of the simulated base,
//! `rect:x0,y0,x1,y1;circle:x,y,r` in m), `deadman_ms` (stop when no command arrives for so
//! long; default 500).

use std::time::Duration;

use cris::{Robot, RobotConfig, Timestamp, Twist};
use rt_executor::port::{
    Event, MethodId, OutputPort, PortId, RequiredPort, ServiceDecl, ServiceMethod,
};
use rt_executor::stats::Counter;
use rt_executor::{Component, ComponentError, ComponentResult, Context, Fault, ServiceRequest};

/// A velocity command: forward (m/s) and yaw rate (rad/s).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TwistCmd {
    /// Forward velocity (m/s).
    pub linear: f64,
    /// Yaw rate, counter-clockwise positive (rad/s).
    pub angular: f64,
}
rt_executor::port_data!(TwistCmd);

/// Odometry: pose (m, rad), velocity, time of the measurement (CLOCK_MONOTONIC ns).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct OdometryMsg {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub theta: f64,
    /// Forward velocity (m/s).
    pub linear: f64,
    /// Yaw rate (rad/s).
    pub angular: f64,
    /// Measurement time (ns).
    pub stamp_ns: u64,
}
rt_executor::port_data!(OdometryMsg);

/// Bumpers, wheel drops, cliffs and battery.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SensorMsg {
    /// Battery voltage (V).
    pub voltage: f64,
    /// Battery current (A) (negative: discharging).
    pub current: f64,
    /// Charge (Ah).
    pub charge: f64,
    /// Capacity (Ah).
    pub capacity: f64,
    /// Measurement time (ns).
    pub stamp_ns: u64,
    /// Left and right bumpers (1: pressed).
    pub bump: [u8; 2],
    /// Left and right wheel drops (1: dropped).
    pub wheel_drop: [u8; 2],
    /// Cliff sensors left, front left, front right, right (1: cliff).
    pub cliff: [u8; 4],
}
rt_executor::port_data!(SensorMsg);

/// A change of the bumpers or wheel drops.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BumperEvent {
    /// When it was seen (ns).
    pub stamp_ns: u64,
    /// Left and right bumpers (1: pressed).
    pub bump: [u8; 2],
    /// Left and right wheel drops (1: dropped).
    pub wheel_drop: [u8; 2],
    /// Padding, zero.
    pub reserved: [u8; 4],
}
rt_executor::port_data!(BumperEvent);

impl BumperEvent {
    /// Whether a bumper is pressed or a wheel dropped.
    pub fn any(&self) -> bool {
        self.bump.iter().chain(&self.wheel_drop).any(|&b| b != 0)
    }
}

/// `WheelControl` command results.
pub mod status {
    /// Accepted.
    pub const OK: i32 = 0;
    /// Refused: an emergency stop is latched (call `release`).
    pub const LATCHED: i32 = 1;
    /// Refused: not a finite number, or the driver is faulted.
    pub const REJECTED: i32 = 2;
}

/// `WheelControl.set_twist(TwistCmd) -> i32` (see [`status`]).
pub struct SetTwist;
impl ServiceMethod for SetTwist {
    const NAME: &'static str = "set_twist";
    type Request = TwistCmd;
    type Response = i32;
}

/// `WheelControl.stop() -> void`: zero velocity, not latched.
pub struct Stop;
impl ServiceMethod for Stop {
    const NAME: &'static str = "stop";
    type Request = ();
    type Response = ();
}

/// `WheelControl.emergency_stop() -> void`: zero velocity, latched until `release`.
pub struct EmergencyStop;
impl ServiceMethod for EmergencyStop {
    const NAME: &'static str = "emergency_stop";
    type Request = ();
    type Response = ();
}

/// `WheelControl.release() -> void`: clears a latched emergency stop.
pub struct Release;
impl ServiceMethod for Release {
    const NAME: &'static str = "release";
    type Request = ();
    type Response = ();
}

/// `WheelControl.get_odometry() -> OdometryMsg`.
pub struct GetOdometry;
impl ServiceMethod for GetOdometry {
    const NAME: &'static str = "get_odometry";
    type Request = ();
    type Response = OdometryMsg;
}

/// The `WheelControl` service port type.
pub fn wheel_control(port: &str) -> ServiceDecl {
    ServiceDecl::new(port, "WheelControl")
        .method::<SetTwist>()
        .method::<Stop>()
        .method::<EmergencyStop>()
        .method::<Release>()
        .method::<GetOdometry>()
}

fn stamp(ctx: &Context) -> Timestamp {
    Timestamp::from_nanos(ctx.now().as_nanos())
}

fn flag(b: bool) -> u8 {
    u8::from(b)
}

/// Drives any CRIS base (see the module docs).
pub struct RobotProcessor {
    device: String,
    config: RobotConfig,
    robot: Option<Box<dyn Robot>>,
    odometry: Option<OutputPort<OdometryMsg>>,
    sensors: Option<OutputPort<SensorMsg>>,
    bumper: Option<OutputPort<BumperEvent>>,
    control: Option<PortId>,
    last_bumper: Option<([u8; 2], [u8; 2])>,
    latched: bool,
    last_odometry: OdometryMsg,
    /// Emergency stops received (counter `emergency_stops`).
    emergency_stops: Counter,
    /// Velocity commands refused, latched or rejected (counter `refused`).
    refused: Counter,
}

impl RobotProcessor {
    /// A processor for the base `device` (`sim`, `create2:serial:...`).
    pub fn new(device: &str, config: RobotConfig) -> Self {
        RobotProcessor {
            device: device.to_string(),
            config,
            robot: None,
            odometry: None,
            sensors: None,
            bumper: None,
            control: None,
            last_bumper: None,
            latched: false,
            last_odometry: OdometryMsg::default(),
            emergency_stops: Counter::default(),
            refused: Counter::default(),
        }
    }

    /// Builds the driver configuration from properties: `world`, `deadman_ms`.
    pub fn config_from(props: &rt_executor::Properties) -> Result<RobotConfig, ComponentError> {
        let mut cfg = RobotConfig::default();
        if let Some(w) = props.get("world") {
            cfg.sim.world = cris::sim::World::parse(w)
                .map_err(|e| ComponentError::from(format!("property 'world': {e}")))?;
        }
        if let Some(ms) = props.parse::<u64>("deadman_ms")? {
            cfg.sim.deadman_timeout = Duration::from_millis(ms);
            cfg.create2.deadman_timeout = Duration::from_millis(ms);
            cfg.cia402.deadman_timeout = Duration::from_millis(ms);
            cfg.odrive.deadman_timeout = Duration::from_millis(ms);
            cfg.kobuki.deadman_timeout = Duration::from_millis(ms);
        }
        Ok(cfg)
    }

    fn open(&mut self, ctx: &Context) -> ComponentResult {
        let robot = cris::open_device(&self.device, &self.config, stamp(ctx))
            .map_err(ComponentError::other)?;
        self.robot = Some(robot);
        Ok(())
    }

    fn robot(&mut self) -> Result<&mut Box<dyn Robot>, ComponentError> {
        self.robot
            .as_mut()
            .ok_or(ComponentError::Failed("the base is not open"))
    }
}

impl Component for RobotProcessor {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.odometry = Some(ctx.data_output::<OdometryMsg>("odometry").open()?);
        self.sensors = Some(ctx.data_output::<SensorMsg>("sensors").open()?);
        self.bumper = Some(ctx.event_output::<BumperEvent>("bumper").open()?);
        self.control = Some(
            ctx.service_provided(&wheel_control("WheelControl"))
                .open()?,
        );
        self.emergency_stops = ctx.counter("emergency_stops");
        self.refused = ctx.counter("refused");
        self.open(ctx)
    }

    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        let now = stamp(ctx);
        let robot = self.robot()?;
        // A lost link or a safety event fails the cycle: the component goes to Error.
        robot.update(now).map_err(|_| {
            ComponentError::Failed("the base reported a fault (see the driver's fault report)")
        })?;
        let odo = robot.odometry();
        let b = robot.bumpers();
        let bat = robot.battery();
        let msg = OdometryMsg {
            x: odo.pose.x,
            y: odo.pose.y,
            theta: odo.pose.theta,
            linear: odo.twist.linear,
            angular: odo.twist.angular,
            stamp_ns: now.as_nanos(),
        };
        self.last_odometry = msg;
        let bump = [flag(b.bump_left), flag(b.bump_right)];
        let drop = [flag(b.wheel_drop_left), flag(b.wheel_drop_right)];
        if let Some(p) = &mut self.odometry {
            p.send(msg)?;
        }
        if let Some(p) = &mut self.sensors {
            p.send(SensorMsg {
                voltage: bat.voltage,
                current: bat.current,
                charge: bat.charge,
                capacity: bat.capacity,
                stamp_ns: now.as_nanos(),
                bump,
                wheel_drop: drop,
                cliff: [
                    flag(b.cliff_left),
                    flag(b.cliff_front_left),
                    flag(b.cliff_front_right),
                    flag(b.cliff_right),
                ],
            })?;
        }
        if self.last_bumper != Some((bump, drop)) {
            self.last_bumper = Some((bump, drop));
            if let Some(p) = &mut self.bumper {
                p.send(BumperEvent {
                    stamp_ns: now.as_nanos(),
                    bump,
                    wheel_drop: drop,
                    reserved: [0; 4],
                })?;
            }
        }
        Ok(())
    }

    fn on_request(
        &mut self,
        ctx: &mut Context,
        request: &mut ServiceRequest<'_>,
    ) -> ComponentResult {
        let now = stamp(ctx);
        if let Some(cmd) = request.decode::<SetTwist>()? {
            let cmd = *cmd;
            let result = if self.latched {
                self.refused.incr();
                status::LATCHED
            } else {
                match self
                    .robot()?
                    .set_twist(Twist::new(cmd.linear, cmd.angular), now)
                {
                    Ok(()) => status::OK,
                    Err(_) => {
                        self.refused.incr();
                        status::REJECTED
                    }
                }
            };
            request.respond::<SetTwist>(&result)?;
        } else if request.decode::<Stop>()?.is_some() {
            self.robot()?.stop(now);
            request.respond::<Stop>(&())?;
        } else if request.decode::<EmergencyStop>()?.is_some() {
            self.latched = true;
            self.emergency_stops.incr();
            self.robot()?.stop(now);
            request.respond::<EmergencyStop>(&())?;
        } else if request.decode::<Release>()?.is_some() {
            self.latched = false;
            request.respond::<Release>(&())?;
        } else if request.decode::<GetOdometry>()?.is_some() {
            let o = self.last_odometry;
            request.respond::<GetOdometry>(&o)?;
        }
        Ok(())
    }

    fn on_stop(&mut self, ctx: &mut Context) -> ComponentResult {
        let now = stamp(ctx);
        if let Some(r) = &mut self.robot {
            r.stop(now);
            let _ = r.update(now);
        }
        Ok(())
    }

    fn on_error(&mut self, ctx: &mut Context, _fault: &Fault) -> ComponentResult {
        let now = stamp(ctx);
        if let Some(r) = &mut self.robot {
            r.stop(now);
        }
        Ok(())
    }

    fn on_recover(&mut self, ctx: &mut Context) -> ComponentResult {
        let now = stamp(ctx);
        match &mut self.robot {
            Some(r) => r.reconnect(now).map_err(ComponentError::other)?,
            None => self.open(ctx)?,
        }
        self.last_bumper = None;
        Ok(())
    }

    fn on_destroy(&mut self, _ctx: &mut Context) -> ComponentResult {
        if let Some(mut r) = self.robot.take() {
            r.shutdown().map_err(ComponentError::other)?;
        }
        Ok(())
    }
}

/// Stops the base on a bump: an event input `bumper` ([`BumperEvent`]) and a required
/// `WheelControl` port. On a press, `on_event` sends `emergency_stop` at once as a non-blocking
/// call (`on_event` runs on the port service thread, which also serves providers of the same
/// process: a blocking call from there to a provider in the same engine would wait for itself);
/// `on_execute` collects the result. When every bumper is released and the property
/// `auto_release` is true (default false), it sends `release`.
pub struct BumperSensor {
    bumper: Option<PortId>,
    control: Option<(RequiredPort, MethodId<EmergencyStop>, MethodId<Release>)>,
    pending_stop: Option<rt_executor::port::PendingCall<EmergencyStop>>,
    pending_release: Option<rt_executor::port::PendingCall<Release>>,
    auto_release: bool,
    /// Emergency stops confirmed by the base (counter `stops`).
    stops: Counter,
    /// Calls that failed (counter `failed_calls`).
    failed_calls: Counter,
}

impl BumperSensor {
    /// A bumper safety component.
    pub fn new(auto_release: bool) -> Self {
        BumperSensor {
            bumper: None,
            control: None,
            pending_stop: None,
            pending_release: None,
            auto_release,
            stops: Counter::default(),
            failed_calls: Counter::default(),
        }
    }
}

impl Component for BumperSensor {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.bumper = Some(ctx.event_input::<BumperEvent>("bumper").open()?);
        let port = ctx
            .service_required(&wheel_control("WheelControl"))
            .open()?;
        let stop = port.method::<EmergencyStop>()?;
        let release = port.method::<Release>()?;
        self.control = Some((port, stop, release));
        self.stops = ctx.counter("stops");
        self.failed_calls = ctx.counter("failed_calls");
        if let Some(v) = ctx.properties().parse::<bool>("auto_release")? {
            self.auto_release = v;
        }
        Ok(())
    }

    fn on_execute(&mut self, _ctx: &mut Context) -> ComponentResult {
        let Some((port, _, _)) = &mut self.control else {
            return Ok(());
        };
        if let Some(p) = &self.pending_stop {
            match port.poll(p) {
                Ok(Some(())) => {
                    self.stops.incr();
                    self.pending_stop = None;
                }
                Ok(None) => {}
                Err(_) => {
                    self.failed_calls.incr();
                    self.pending_stop = None;
                }
            }
        }
        if let Some(p) = &self.pending_release {
            match port.poll(p) {
                Ok(Some(())) => self.pending_release = None,
                Ok(None) => {}
                Err(_) => {
                    self.failed_calls.incr();
                    self.pending_release = None;
                }
            }
        }
        Ok(())
    }

    fn on_event(&mut self, _ctx: &mut Context, event: &Event<'_>) -> ComponentResult {
        let e = *event.get::<BumperEvent>()?;
        let Some((port, stop, release)) = &mut self.control else {
            return Ok(());
        };
        if e.any() {
            if self.pending_stop.is_none() {
                match port.call_nonblocking(*stop, &()) {
                    Ok(p) => self.pending_stop = Some(p),
                    Err(_) => self.failed_calls.incr(),
                }
            }
        } else if self.auto_release && self.pending_release.is_none() {
            match port.call_nonblocking(*release, &()) {
                Ok(p) => self.pending_release = Some(p),
                Err(_) => self.failed_calls.incr(),
            }
        }
        Ok(())
    }
}

/// Drives forward: calls `WheelControl.set_twist` every period with the properties `linear`
/// (m/s) and `angular` (rad/s) (a stand-in for a planner in demos).
pub struct Cruise {
    twist: TwistCmd,
    control: Option<(RequiredPort, MethodId<SetTwist>)>,
    /// Commands accepted (counter `accepted`).
    accepted: Counter,
    /// Commands refused (latched stop, rejected) or failed (counter `refused`).
    refused: Counter,
}

impl Cruise {
    /// A cruise at `linear` m/s and `angular` rad/s.
    pub fn new(linear: f64, angular: f64) -> Self {
        Cruise {
            twist: TwistCmd { linear, angular },
            control: None,
            accepted: Counter::default(),
            refused: Counter::default(),
        }
    }
}

impl Component for Cruise {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.twist.linear = ctx.properties().parse_or("linear", self.twist.linear)?;
        self.twist.angular = ctx.properties().parse_or("angular", self.twist.angular)?;
        let port = ctx
            .service_required(&wheel_control("WheelControl"))
            .open()?;
        let m = port.method::<SetTwist>()?;
        self.control = Some((port, m));
        self.accepted = ctx.counter("accepted");
        self.refused = ctx.counter("refused");
        Ok(())
    }

    fn on_execute(&mut self, _ctx: &mut Context) -> ComponentResult {
        if let Some((port, m)) = &mut self.control {
            match port.call(*m, &self.twist, Duration::from_millis(50)) {
                Ok(status::OK) => self.accepted.incr(),
                _ => self.refused.incr(),
            }
        }
        Ok(())
    }
}

/// Registers the robot components and their payload types.
pub fn register(r: &mut rt_executor::registry::Registry) {
    use rt_executor::registry::PortSignature;
    r.port_type::<TwistCmd>()
        .port_type::<OdometryMsg>()
        .port_type::<SensorMsg>()
        .port_type::<BumperEvent>();
    r.component(
        "RobotProcessor",
        "drives any CRIS base (cris_device: sim, create2:, cia402:, odrive:, kobuki:...): WheelControl service, odometry/sensors data, bumper events",
        |i| {
            let cfg = RobotProcessor::config_from(i.properties)?;
            Ok(Box::new(RobotProcessor::new(i.device.unwrap_or("sim"), cfg)))
        },
    )
    .ports(
        PortSignature::new()
            .data_output::<OdometryMsg>("odometry")
            .data_output::<SensorMsg>("sensors")
            .event_output::<BumperEvent>("bumper")
            .service_provided(wheel_control("WheelControl")),
    )
    .check(|i| {
        RobotProcessor::config_from(i.properties).map_err(|e| e.to_string())?;
        let device = i.device.unwrap_or("sim");
        cris::DeviceSpec::parse(device)
            .map(|_| ())
            .map_err(|e| format!("cris_device '{device}': {e}"))
    });
    r.component(
        "BumperSensor",
        "safety: emergency-stops the base through WheelControl when a bumper event shows a press",
        |_| Ok(Box::new(BumperSensor::new(false))),
    )
    .ports(
        PortSignature::new()
            .event_input::<BumperEvent>("bumper")
            .service_required(wheel_control("WheelControl")),
    );
    r.component(
        "Cruise",
        "commands a constant twist through WheelControl every period (properties linear, angular)",
        |_| Ok(Box::new(Cruise::new(0.2, 0.0))),
    )
    .ports(PortSignature::new().service_required(wheel_control("WheelControl")))
    .check(|i| {
        for p in ["linear", "angular"] {
            i.properties.parse::<f64>(p).map_err(|e| e.to_string())?;
        }
        Ok(())
    });
}
