//! Link strings and device strings.
//!
//! A *link* says how bytes reach a device:
//!
//! | link string                  | meaning                                                    |
//! |------------------------------|------------------------------------------------------------|
//! | `sim`                        | no link: the simulated base                                |
//! | `serial:/dev/ttyUSB0@115200` | a tty, raw 8N1 at the given baud (default 115200)          |
//! | `slcan:/dev/ttyACM0@115200`  | CAN over a Lawicel/slcan serial adapter (serial baud)      |
//! | `socketcan:can0`             | a Linux SocketCAN interface                                |
//!
//! A *device string* (the profile's `cris_device` element) names the driver and its link:
//! `sim`, `create2:serial:/dev/ttyUSB0@115200`, or the shorthand `create2:/dev/ttyUSB0`
//! (serial at 115200). A pair of CiA 402 drives: `cia402:<CAN link>[#options]`, e.g.
//! `cia402:slcan:/dev/ttyACM0@1000000#left=2,right=3` or `cia402:socketcan:can0#left=2,right=3`
//! (`cia402:/dev/ttyACM0` is short for an slcan adapter). The options, comma-separated
//! `key=value` ([`Cia402Options`]): `left`, `right` (node ids 1..127), `cpr` (encoder counts
//! per motor revolution), `gear` (motor revolutions per wheel revolution), `wheel` (wheel
//! diameter, m), `base` (wheel base, m), `max_speed` (wheel speed limit, m/s), `bitrate` (CAN
//! bitrate of an slcan adapter, bit/s), `invert` (`left`, `right`, `both`, `none`: drives whose
//! positive direction drives the wheel backwards), `master`, `heartbeat`, `consumer` (the
//! master's node id, its heartbeat period and the drives' consumer time, ms), `sync`, `sync_tx`
//! (SYNC period, ms, and the TPDOs' transmission type), `eds` (the drives' EDS file). Two ODrive
//! axes: `odrive:<CAN link>#left=0,right=1` ([`OdriveOptions`]: `left`, `right` (node ids
//! 0..63), `fw` (`0.5` or `0.6`), `gear`, `wheel`, `base`, `max_speed`, `ramp`, `bitrate`,
//! `invert`, `shared=canopen`, `timeout` (ms), `enable` (ms)). A Kobuki:
//! `kobuki:serial:/dev/ttyUSB0@115200` or `kobuki:/dev/ttyUSB0`. A path cannot contain `#`.

mod base;
mod odrive;

pub use base::{DEFAULT_BAUD, Invert, Link, STANDARD_BAUDS, SpecParseError};
use base::{can_bitrate, invert_of, parse_link, parse_path_baud};

use odrive::parse_odrive;
pub use odrive::{OdriveOptions, OdriveSpec};

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// The options of a `cia402:` device string (after `#`); unset options keep the values of
/// the driver configuration ([`crate::cia402::Cia402Config`]).
#[derive(Clone, Debug, Default)]
pub struct Cia402Options {
    /// `left=`: node id of the left wheel's drive.
    pub left: Option<u8>,
    /// `right=`: node id of the right wheel's drive.
    pub right: Option<u8>,
    /// `cpr=`: encoder increments per motor revolution.
    pub counts_per_rev: Option<u32>,
    /// `gear=`: motor revolutions per wheel revolution.
    pub gear_ratio: Option<f64>,
    /// `wheel=`: wheel diameter \[m\].
    pub wheel_diameter: Option<f64>,
    /// `base=`: distance between the wheels \[m\].
    pub wheel_base: Option<f64>,
    /// `max_speed=`: wheel speed limit \[m/s\].
    pub max_wheel_speed: Option<f64>,
    /// `bitrate=`: CAN bitrate of an slcan adapter \[bit/s\].
    pub bitrate: Option<u32>,
    /// `invert=`: drives that count backwards.
    pub invert: Option<Invert>,
    /// `master=`: the master's node id (its heartbeat's COB-ID is 0x700 + it).
    pub master: Option<u8>,
    /// `heartbeat=`: the master's heartbeat period \[ms\] (0: none).
    pub heartbeat_ms: Option<u16>,
    /// `consumer=`: the consumer time written to the drives' 0x1016 \[ms\].
    pub consumer_ms: Option<u16>,
    /// `sync=`: the SYNC period \[ms\] (0: no SYNC; otherwise the PDOs are synchronous).
    pub sync_ms: Option<u16>,
    /// `sync_tx=`: the TPDOs' transmission type with SYNC (every n-th SYNC, 1..240).
    pub sync_tx: Option<u8>,
    /// `eds=`: the drives' EDS or DCF file.
    pub eds: Option<PathBuf>,
}

impl Cia402Options {
    fn key(&self) -> impl PartialEq + std::hash::Hash + '_ {
        let b = |v: Option<f64>| v.map(f64::to_bits);
        (
            (
                self.left,
                self.right,
                self.counts_per_rev,
                b(self.gear_ratio),
                b(self.wheel_diameter),
                b(self.wheel_base),
                b(self.max_wheel_speed),
                self.bitrate,
                self.invert,
            ),
            (
                self.master,
                self.heartbeat_ms,
                self.consumer_ms,
                self.sync_ms,
                self.sync_tx,
                self.eds.as_deref(),
            ),
        )
    }

    /// Whether no option is set.
    pub fn is_empty(&self) -> bool {
        *self == Cia402Options::default()
    }
}

impl PartialEq for Cia402Options {
    fn eq(&self, other: &Self) -> bool {
        self.key() == other.key()
    }
}

impl Eq for Cia402Options {}

impl std::hash::Hash for Cia402Options {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.key().hash(state);
    }
}

impl fmt::Display for Cia402Options {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut sep = "";
        let mut item = |f: &mut fmt::Formatter<'_>, k: &str, v: &dyn fmt::Display| {
            let r = write!(f, "{sep}{k}={v}");
            sep = ",";
            r
        };
        if let Some(v) = self.left {
            item(f, "left", &v)?;
        }
        if let Some(v) = self.right {
            item(f, "right", &v)?;
        }
        if let Some(v) = self.counts_per_rev {
            item(f, "cpr", &v)?;
        }
        if let Some(v) = self.gear_ratio {
            item(f, "gear", &v)?;
        }
        if let Some(v) = self.wheel_diameter {
            item(f, "wheel", &v)?;
        }
        if let Some(v) = self.wheel_base {
            item(f, "base", &v)?;
        }
        if let Some(v) = self.max_wheel_speed {
            item(f, "max_speed", &v)?;
        }
        if let Some(v) = self.bitrate {
            item(f, "bitrate", &v)?;
        }
        if let Some(v) = self.invert {
            item(f, "invert", &v.name())?;
        }
        if let Some(v) = self.master {
            item(f, "master", &v)?;
        }
        if let Some(v) = self.heartbeat_ms {
            item(f, "heartbeat", &v)?;
        }
        if let Some(v) = self.consumer_ms {
            item(f, "consumer", &v)?;
        }
        if let Some(v) = self.sync_ms {
            item(f, "sync", &v)?;
        }
        if let Some(v) = self.sync_tx {
            item(f, "sync_tx", &v)?;
        }
        if let Some(v) = &self.eds {
            item(f, "eds", &v.display())?;
        }
        Ok(())
    }
}

/// A `cia402:` device: the CAN link and the options.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Cia402Spec {
    /// The CAN link (`slcan:` or `socketcan:`).
    pub link: Link,
    /// The options after `#`.
    pub options: Cia402Options,
}

impl fmt::Display for Cia402Spec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.link)?;
        if !self.options.is_empty() {
            write!(f, "#{}", self.options)?;
        }
        Ok(())
    }
}

/// Parses `rest` (starting at byte `at` of `whole`) as `<CAN link>[#options]`.
fn parse_cia402(whole: &str, rest: &str, at: usize) -> Result<Cia402Spec, SpecParseError> {
    let (link_part, opts) = match rest.split_once('#') {
        Some((l, o)) => (l, Some(o)),
        None => (rest, None),
    };
    let link = if link_part.starts_with('/') {
        let (path, baud) = parse_path_baud(whole, link_part, at)?;
        Link::Slcan { path, baud }
    } else {
        parse_link(whole, link_part, at)?
    };
    if !link.is_can() {
        return Err(SpecParseError::new(
            whole,
            at,
            format!(
                "CiA 402 drives need a CAN link (`slcan:<path>[@baud]` or \
                 `socketcan:<interface>`), not `{link}`"
            ),
        ));
    }
    let mut options = Cia402Options::default();
    if let Some(opts) = opts {
        let mut pos = at + link_part.len() + 1;
        if opts.trim().is_empty() {
            return Err(SpecParseError::new(
                whole,
                pos,
                "no options after `#` (e.g. `#left=2,right=3`)",
            ));
        }
        for item in opts.split(',') {
            parse_option(whole, item, pos, &mut options)?;
            pos += item.len() + 1;
        }
        if let (Some(l), Some(r)) = (options.left, options.right)
            && l == r
        {
            return Err(SpecParseError::new(
                whole,
                at + link_part.len() + 1,
                format!("left and right are the same node ({l})"),
            ));
        }
    }
    Ok(Cia402Spec { link, options })
}

fn parse_option(
    whole: &str,
    item: &str,
    at: usize,
    o: &mut Cia402Options,
) -> Result<(), SpecParseError> {
    let Some((key, value)) = item.split_once('=') else {
        return Err(SpecParseError::new(
            whole,
            at,
            format!("`{item}` is not `key=value`"),
        ));
    };
    let v_at = at + key.len() + 1;
    let err = |msg: String| SpecParseError::new(whole, v_at, msg);
    let positive = |v: &str, what: &str| -> Result<f64, SpecParseError> {
        match v.parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
            _ => Err(err(format!("`{v}` is not a positive number ({what})"))),
        }
    };
    let node = |v: &str| -> Result<u8, SpecParseError> {
        match v.parse::<u8>() {
            Ok(n) if (1..=127).contains(&n) => Ok(n),
            _ => Err(err(format!("node id `{v}` is not in 1..127"))),
        }
    };
    let millis = |v: &str, zero: bool| -> Result<u16, SpecParseError> {
        match v.strip_suffix("ms").unwrap_or(v).parse::<u16>() {
            Ok(n) if zero || n > 0 => Ok(n),
            _ => Err(err(format!(
                "`{v}` is not a time in ms ({}..65535)",
                if zero { 0 } else { 1 }
            ))),
        }
    };
    let dup = |set: bool| {
        if set {
            Err(SpecParseError::new(
                whole,
                at,
                format!("option `{key}` given twice"),
            ))
        } else {
            Ok(())
        }
    };
    match key {
        "left" => {
            dup(o.left.is_some())?;
            o.left = Some(node(value)?);
        }
        "right" => {
            dup(o.right.is_some())?;
            o.right = Some(node(value)?);
        }
        "cpr" => {
            dup(o.counts_per_rev.is_some())?;
            o.counts_per_rev = Some(match value.parse::<u32>() {
                Ok(n) if n > 0 => n,
                _ => {
                    return Err(err(format!(
                        "`{value}` is not a positive whole number (encoder counts per revolution)"
                    )));
                }
            });
        }
        "gear" => {
            dup(o.gear_ratio.is_some())?;
            o.gear_ratio = Some(positive(value, "gear ratio")?);
        }
        "wheel" => {
            dup(o.wheel_diameter.is_some())?;
            o.wheel_diameter = Some(positive(value, "wheel diameter in m")?);
        }
        "base" => {
            dup(o.wheel_base.is_some())?;
            o.wheel_base = Some(positive(value, "wheel base in m")?);
        }
        "max_speed" => {
            dup(o.max_wheel_speed.is_some())?;
            o.max_wheel_speed = Some(positive(value, "wheel speed limit in m/s")?);
        }
        "bitrate" => {
            dup(o.bitrate.is_some())?;
            o.bitrate = Some(can_bitrate(value).map_err(err)?);
        }
        "invert" => {
            dup(o.invert.is_some())?;
            o.invert = Some(invert_of(value).map_err(err)?);
        }
        "master" => {
            dup(o.master.is_some())?;
            o.master = Some(node(value)?);
        }
        "heartbeat" => {
            dup(o.heartbeat_ms.is_some())?;
            o.heartbeat_ms = Some(millis(value, true)?);
        }
        "consumer" => {
            dup(o.consumer_ms.is_some())?;
            o.consumer_ms = Some(millis(value, false)?);
        }
        "sync" => {
            dup(o.sync_ms.is_some())?;
            o.sync_ms = Some(millis(value, true)?);
        }
        "sync_tx" => {
            dup(o.sync_tx.is_some())?;
            o.sync_tx = Some(match value.parse::<u8>() {
                Ok(n) if (1..=240).contains(&n) => n,
                _ => {
                    return Err(err(format!(
                        "`{value}` is not a synchronous transmission type (1..240: every n-th SYNC)"
                    )));
                }
            });
        }
        "eds" => {
            dup(o.eds.is_some())?;
            if value.is_empty() {
                return Err(err("missing EDS file name after `eds=`".into()));
            }
            o.eds = Some(PathBuf::from(value));
        }
        other => {
            return Err(SpecParseError::new(
                whole,
                at,
                format!(
                    "unknown option `{other}` (expected left, right, cpr, gear, wheel, base, \
                     max_speed, bitrate, invert, master, heartbeat, consumer, sync, sync_tx, eds)"
                ),
            ));
        }
    }
    Ok(())
}

/// Which driver a device string names, and over which link.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum DeviceSpec {
    /// The simulated differential base.
    Sim,
    /// An iRobot Create 2 over a serial link.
    Create2(Link),
    /// A pair of CiA 402 drives (left and right wheel) over a CAN link.
    Cia402(Cia402Spec),
    /// Two ODrive axes (left and right wheel) over CAN Simple.
    ODrive(OdriveSpec),
    /// A Kobuki (TurtleBot 2) base over a serial link.
    Kobuki(Link),
}

impl DeviceSpec {
    /// Parses a device string (`sim`, `create2:serial:/dev/ttyUSB0@115200`, `create2:/dev/ttyUSB0`).
    pub fn parse(s: &str) -> Result<DeviceSpec, SpecParseError> {
        let t = s.trim();
        let lead = s.len() - s.trim_start().len();
        if t.is_empty() {
            return Err(SpecParseError::new(
                s,
                0,
                "empty device string (expected `sim` or `create2:serial:<path>[@baud]`)",
            ));
        }
        if t == "sim" {
            return Ok(DeviceSpec::Sim);
        }
        let Some((kind, rest)) = t.split_once(':') else {
            return Err(SpecParseError::new(
                s,
                lead,
                format!(
                    "unknown device `{t}` (expected `sim`, `create2:<link>`, `kobuki:<link>`, \
                     `cia402:<link>` or `odrive:<link>`)"
                ),
            ));
        };
        let rest_at = lead + kind.len() + 1;
        if kind == "cia402" {
            return parse_cia402(s, rest, rest_at).map(DeviceSpec::Cia402);
        }
        if kind == "odrive" {
            return parse_odrive(s, rest, rest_at).map(DeviceSpec::ODrive);
        }
        let link = if rest.starts_with('/') {
            let (path, baud) = parse_path_baud(s, rest, rest_at)?;
            Link::Serial { path, baud }
        } else {
            parse_link(s, rest, rest_at)?
        };
        match kind {
            "create2" => match link {
                Link::Serial { .. } => Ok(DeviceSpec::Create2(link)),
                other => Err(SpecParseError::new(
                    s,
                    rest_at,
                    format!("the Create 2 needs a serial link, not `{other}`"),
                )),
            },
            "kobuki" => match link {
                Link::Serial { .. } => Ok(DeviceSpec::Kobuki(link)),
                other => Err(SpecParseError::new(
                    s,
                    rest_at,
                    format!("the Kobuki needs a serial link, not `{other}`"),
                )),
            },
            other => Err(SpecParseError::new(
                s,
                lead,
                format!(
                    "unknown device kind `{other}` (expected `sim`, `create2`, `kobuki`, \
                     `cia402` or `odrive`)"
                ),
            )),
        }
    }

    /// The link of this device (`Link::Sim` for the simulation).
    pub fn link(&self) -> &Link {
        match self {
            DeviceSpec::Sim => &Link::Sim,
            DeviceSpec::Create2(l) | DeviceSpec::Kobuki(l) => l,
            DeviceSpec::Cia402(c) => &c.link,
            DeviceSpec::ODrive(o) => &o.link,
        }
    }
}

impl FromStr for DeviceSpec {
    type Err = SpecParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        DeviceSpec::parse(s)
    }
}

impl fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceSpec::Sim => f.write_str("sim"),
            DeviceSpec::Create2(l) => write!(f, "create2:{l}"),
            DeviceSpec::Cia402(c) => write!(f, "cia402:{c}"),
            DeviceSpec::ODrive(o) => write!(f, "odrive:{o}"),
            DeviceSpec::Kobuki(l) => write!(f, "kobuki:{l}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_link_kind_and_round_trips() {
        assert_eq!(Link::parse("sim").unwrap(), Link::Sim);
        let l = Link::parse("serial:/dev/ttyUSB0@115200").unwrap();
        assert_eq!(
            l,
            Link::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: 115_200
            }
        );
        assert_eq!(l.to_string(), "serial:/dev/ttyUSB0@115200");
        assert_eq!(
            Link::parse("serial:/dev/pts/3").unwrap(),
            Link::Serial {
                path: "/dev/pts/3".into(),
                baud: DEFAULT_BAUD
            }
        );
        assert_eq!(
            Link::parse("slcan:/dev/ttyACM0@921600").unwrap(),
            Link::Slcan {
                path: "/dev/ttyACM0".into(),
                baud: 921_600
            }
        );
        assert_eq!(
            Link::parse("socketcan:can0").unwrap(),
            Link::SocketCan {
                interface: "can0".into()
            }
        );
        assert!(Link::parse("socketcan:vcan0").unwrap().is_supported());
        assert!(Link::parse("socketcan:vcan0").unwrap().is_can());
        assert!(Link::parse("serial:/dev/x").unwrap().is_supported());
    }

    #[test]
    fn link_errors_point_at_the_column() {
        let e = Link::parse("serial:/dev/ttyUSB0@11520x").unwrap_err();
        assert_eq!(e.column, 21, "{e}");
        assert!(e.message.contains("not a baud rate"), "{e}");
        let e = Link::parse("serial:/dev/ttyUSB0@12345").unwrap_err();
        assert!(e.message.contains("unsupported baud rate 12345"), "{e}");
        let e = Link::parse("usb:/dev/x").unwrap_err();
        assert_eq!(e.column, 1);
        assert!(e.message.contains("unknown link scheme `usb`"), "{e}");
        let e = Link::parse("/dev/ttyUSB0").unwrap_err();
        assert!(e.message.contains("write `serial:/dev/ttyUSB0`"), "{e}");
        let e = Link::parse("serial:dev/tty").unwrap_err();
        assert_eq!(e.column, 8);
        assert!(e.message.contains("not absolute"), "{e}");
        let e = Link::parse("serial:@115200").unwrap_err();
        assert!(e.message.contains("missing device path"), "{e}");
        let e = Link::parse("socketcan:").unwrap_err();
        assert!(e.message.contains("missing interface"), "{e}");
        let e = Link::parse("").unwrap_err();
        assert!(e.message.contains("empty link"), "{e}");
        assert_eq!(
            e.to_string(),
            "``, column 1: empty link string (expected `sim`, `serial:<path>[@baud]`, \
             `slcan:<path>[@baud]` or `socketcan:<interface>`)"
        );
    }

    #[test]
    fn device_strings() {
        assert_eq!(DeviceSpec::parse("sim").unwrap(), DeviceSpec::Sim);
        let d = DeviceSpec::parse("create2:serial:/dev/ttyUSB0@115200").unwrap();
        assert_eq!(d.to_string(), "create2:serial:/dev/ttyUSB0@115200");
        assert_eq!(
            DeviceSpec::parse("create2:/dev/ttyUSB1").unwrap(),
            DeviceSpec::Create2(Link::Serial {
                path: "/dev/ttyUSB1".into(),
                baud: 115_200
            })
        );
        assert!(matches!(
            DeviceSpec::parse("cia402:socketcan:can0").unwrap(),
            DeviceSpec::Cia402(Cia402Spec {
                link: Link::SocketCan { .. },
                ..
            })
        ));
        let e = DeviceSpec::parse("create2:socketcan:can0").unwrap_err();
        assert_eq!(e.column, 9);
        assert!(e.message.contains("needs a serial link"), "{e}");
        let e = DeviceSpec::parse("roomba:serial:/dev/x").unwrap_err();
        assert!(e.message.contains("unknown device kind `roomba`"), "{e}");
        let e = DeviceSpec::parse("create2:serial:/dev/x@9").unwrap_err();
        assert_eq!(e.column, 23, "{e}");
        let e = DeviceSpec::parse("create2").unwrap_err();
        assert!(e.message.contains("unknown device `create2`"), "{e}");
    }

    #[test]
    fn cia402_device_strings_with_options() {
        let d = DeviceSpec::parse("cia402:slcan:/dev/ttyACM0@1000000#left=2,right=3").unwrap();
        let DeviceSpec::Cia402(c) = &d else {
            panic!("{d:?}")
        };
        assert_eq!(
            c.link,
            Link::Slcan {
                path: "/dev/ttyACM0".into(),
                baud: 1_000_000
            }
        );
        assert_eq!((c.options.left, c.options.right), (Some(2), Some(3)));
        assert_eq!(
            d.to_string(),
            "cia402:slcan:/dev/ttyACM0@1000000#left=2,right=3"
        );
        let d = DeviceSpec::parse("cia402:socketcan:can0#left=2,right=3").unwrap();
        assert_eq!(
            d.link(),
            &Link::SocketCan {
                interface: "can0".into()
            }
        );
        assert_eq!(d.to_string(), "cia402:socketcan:can0#left=2,right=3");
        let all = "cia402:socketcan:vcan0#left=5,right=6,cpr=4096,gear=20,wheel=0.15,base=0.42,\
                   max_speed=1.2,bitrate=500000,invert=right";
        let d = DeviceSpec::parse(all).unwrap();
        let DeviceSpec::Cia402(c) = &d else { panic!() };
        assert_eq!(c.options.counts_per_rev, Some(4096));
        assert_eq!(c.options.gear_ratio, Some(20.0));
        assert_eq!(c.options.wheel_diameter, Some(0.15));
        assert_eq!(c.options.wheel_base, Some(0.42));
        assert_eq!(c.options.max_wheel_speed, Some(1.2));
        assert_eq!(c.options.bitrate, Some(500_000));
        assert_eq!(c.options.invert, Some(Invert::Right));
        assert_eq!(d.to_string(), all, "round trip");
        assert_eq!(DeviceSpec::parse(&d.to_string()).unwrap(), d);
        // No options; the path shorthand is an slcan adapter.
        let d = DeviceSpec::parse("cia402:/dev/ttyACM1").unwrap();
        assert_eq!(
            d.link(),
            &Link::Slcan {
                path: "/dev/ttyACM1".into(),
                baud: DEFAULT_BAUD
            }
        );
        assert_eq!(d.to_string(), "cia402:slcan:/dev/ttyACM1@115200");
    }

    #[test]
    fn cia402_option_errors_point_at_the_column() {
        let e = DeviceSpec::parse("cia402:socketcan:can0#left=0,right=3").unwrap_err();
        assert_eq!(e.column, 28, "{e}");
        assert!(e.message.contains("node id `0` is not in 1..127"), "{e}");
        let e = DeviceSpec::parse("cia402:socketcan:can0#left=2,rigth=3").unwrap_err();
        assert_eq!(e.column, 30, "{e}");
        assert!(e.message.contains("unknown option `rigth`"), "{e}");
        let e = DeviceSpec::parse("cia402:socketcan:can0#left=2,right=2").unwrap_err();
        assert!(e.message.contains("same node (2)"), "{e}");
        let e = DeviceSpec::parse("cia402:socketcan:can0#left=2,left=3").unwrap_err();
        assert!(e.message.contains("`left` given twice"), "{e}");
        let e = DeviceSpec::parse("cia402:socketcan:can0#wheel=-1").unwrap_err();
        assert!(e.message.contains("not a positive number"), "{e}");
        let e = DeviceSpec::parse("cia402:socketcan:can0#bitrate=12345").unwrap_err();
        assert!(e.message.contains("not a CAN bitrate"), "{e}");
        let e = DeviceSpec::parse("cia402:socketcan:can0#invert=up").unwrap_err();
        assert!(e.message.contains("not `left`, `right`"), "{e}");
        let e = DeviceSpec::parse("cia402:socketcan:can0#").unwrap_err();
        assert!(e.message.contains("no options after `#`"), "{e}");
        let e = DeviceSpec::parse("cia402:socketcan:can0#left").unwrap_err();
        assert!(e.message.contains("not `key=value`"), "{e}");
        let e = DeviceSpec::parse("cia402:serial:/dev/ttyUSB0").unwrap_err();
        assert_eq!(e.column, 8);
        assert!(e.message.contains("need a CAN link"), "{e}");
        let e = DeviceSpec::parse("cia402:socketcan:can#0").unwrap_err();
        assert!(e.message.contains("not `key=value`"), "{e}");
    }

    #[test]
    fn odrive_kobuki_and_cia402_master_options() {
        let all = "odrive:socketcan:can0#left=3,right=4,fw=0.5,gear=9.5,wheel=0.2,base=0.5,\
                   max_speed=2,bitrate=500000,invert=left,shared=canopen,ramp=20,timeout=800,enable=9000";
        let d = DeviceSpec::parse(all).unwrap();
        let DeviceSpec::ODrive(o) = &d else { panic!() };
        assert_eq!((o.options.left, o.options.right), (Some(3), Some(4)));
        assert_eq!(o.options.firmware, Some(crate::odrive::Firmware::V05));
        assert_eq!(o.options.shared_with_canopen, Some(true));
        assert_eq!(o.options.timeout_ms, Some(800));
        assert_eq!(o.options.enable_ms, Some(9000));
        assert_eq!(d.to_string(), all, "round trip");
        let d = DeviceSpec::parse("odrive:/dev/ttyACM0#left=0,right=1").unwrap();
        assert_eq!(
            d.to_string(),
            "odrive:slcan:/dev/ttyACM0@115200#left=0,right=1"
        );
        let e = DeviceSpec::parse("odrive:socketcan:can0#left=64").unwrap_err();
        assert!(e.message.contains("not in 0..63"), "{e}");
        let e = DeviceSpec::parse("odrive:socketcan:can0#fw=0.4").unwrap_err();
        assert!(e.message.contains("not a firmware version"), "{e}");
        let e = DeviceSpec::parse("odrive:serial:/dev/x").unwrap_err();
        assert!(e.message.contains("needs a CAN link"), "{e}");
        let e = DeviceSpec::parse("odrive:socketcan:can0#left=1,right=1").unwrap_err();
        assert!(e.message.contains("same axis (1)"), "{e}");
        assert_eq!(
            DeviceSpec::parse("kobuki:/dev/ttyUSB0")
                .unwrap()
                .to_string(),
            "kobuki:serial:/dev/ttyUSB0@115200"
        );
        let e = DeviceSpec::parse("kobuki:socketcan:can0").unwrap_err();
        assert!(e.message.contains("the Kobuki needs a serial link"), "{e}");
        let c = "cia402:socketcan:can0#left=2,right=3,master=100,heartbeat=50,consumer=200,sync=10,\
                 sync_tx=2,eds=/etc/opros/drive.eds";
        let d = DeviceSpec::parse(c).unwrap();
        assert_eq!(d.to_string(), c, "round trip");
        let DeviceSpec::Cia402(s) = &d else { panic!() };
        let cfg = crate::cia402::Cia402Config::default().with_options(&s.options);
        assert_eq!(cfg.master_node, 100);
        assert_eq!(cfg.master_heartbeat, std::time::Duration::from_millis(50));
        assert_eq!(cfg.consumer_time, std::time::Duration::from_millis(200));
        assert_eq!(cfg.sync_period, std::time::Duration::from_millis(10));
        assert_eq!(cfg.sync_tx_every, 2);
        assert_eq!(
            cfg.eds.as_deref(),
            Some(std::path::Path::new("/etc/opros/drive.eds"))
        );
        let e = DeviceSpec::parse("cia402:socketcan:can0#sync_tx=241").unwrap_err();
        assert!(e.message.contains("1..240"), "{e}");
        let e = DeviceSpec::parse("cia402:socketcan:can0#consumer=0").unwrap_err();
        assert!(e.message.contains("not a time in ms (1..65535)"), "{e}");
    }
}
