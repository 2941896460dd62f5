//! Link strings and device strings.
//!
//! A *link* says how bytes reach a device:
//!
//! | link string                  | meaning                                                    |
//! |------------------------------|------------------------------------------------------------|
//! | `sim`                        | no link: the simulated base                                |
//! | `serial:/dev/ttyUSB0@115200` | a tty, raw 8N1 at the given baud (default 115200)          |
//! | `slcan:/dev/ttyACM0@115200`  | CAN over a Lawicel/slcan serial adapter (not supported yet) |
//! | `socketcan:can0`             | a Linux SocketCAN interface (not supported yet)            |
//!
//! A *device string* (the profile's `cris_device` element) names the driver and its link:
//! `sim`, `create2:serial:/dev/ttyUSB0@115200`, or the shorthand `create2:/dev/ttyUSB0`
//! (serial at 115200). `cia402:...` and `odrive:...` parse but are not supported yet.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// The default serial baud rate (the Create 2's).
pub const DEFAULT_BAUD: u32 = 115_200;

/// Baud rates a serial link accepts.
pub const STANDARD_BAUDS: [u32; 17] = [
    1200, 2400, 4800, 9600, 19_200, 38_400, 57_600, 115_200, 230_400, 460_800, 500_000, 576_000,
    921_600, 1_000_000, 1_500_000, 2_000_000, 3_000_000,
];

/// A parse error in a link or device string, with the 1-based column of the offending part.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{input}`, column {column}: {message}")]
pub struct SpecParseError {
    /// The whole string.
    pub input: String,
    /// 1-based column (in characters) where the problem starts.
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

impl SpecParseError {
    fn new(input: &str, byte_offset: usize, message: impl Into<String>) -> Self {
        let column = input
            .char_indices()
            .take_while(|(i, _)| *i < byte_offset)
            .count()
            + 1;
        SpecParseError {
            input: input.to_owned(),
            column,
            message: message.into(),
        }
    }
}

/// How bytes reach a device.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Link {
    /// No link: the simulated base.
    Sim,
    /// A serial tty, raw 8N1.
    Serial {
        /// Device path, e.g. `/dev/ttyUSB0`.
        path: PathBuf,
        /// Baud rate.
        baud: u32,
    },
    /// CAN over an slcan (Lawicel) serial adapter. Parsed; no transport yet.
    Slcan {
        /// Device path of the adapter.
        path: PathBuf,
        /// Serial baud rate of the adapter.
        baud: u32,
    },
    /// A SocketCAN interface. Parsed; no transport yet.
    SocketCan {
        /// Interface name, e.g. `can0`.
        interface: String,
    },
}

impl Link {
    /// Parses a link string.
    pub fn parse(s: &str) -> Result<Link, SpecParseError> {
        parse_link(s, s, 0)
    }

    /// Whether a transport exists for this link kind.
    pub fn is_supported(&self) -> bool {
        matches!(self, Link::Sim | Link::Serial { .. })
    }
}

impl FromStr for Link {
    type Err = SpecParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Link::parse(s)
    }
}

impl fmt::Display for Link {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Link::Sim => f.write_str("sim"),
            Link::Serial { path, baud } => write!(f, "serial:{}@{baud}", path.display()),
            Link::Slcan { path, baud } => write!(f, "slcan:{}@{baud}", path.display()),
            Link::SocketCan { interface } => write!(f, "socketcan:{interface}"),
        }
    }
}

/// Parses the part of `whole` starting at byte `at` as a link string.
fn parse_link(whole: &str, s: &str, at: usize) -> Result<Link, SpecParseError> {
    let s_trim = s.trim_end();
    if s_trim.trim_start().is_empty() {
        return Err(SpecParseError::new(
            whole,
            at,
            "empty link string (expected `sim`, `serial:<path>[@baud]`, `slcan:<path>[@baud]` \
             or `socketcan:<interface>`)",
        ));
    }
    let lead = s_trim.len() - s_trim.trim_start().len();
    let s = s_trim.trim_start();
    let at = at + lead;
    if s == "sim" {
        return Ok(Link::Sim);
    }
    let Some((scheme, rest)) = s.split_once(':') else {
        if s.starts_with('/') {
            return Err(SpecParseError::new(
                whole,
                at,
                format!("missing link scheme; write `serial:{s}`"),
            ));
        }
        return Err(SpecParseError::new(
            whole,
            at,
            format!(
                "unknown link `{s}` (expected `sim`, `serial:<path>[@baud]`, \
                 `slcan:<path>[@baud]` or `socketcan:<interface>`)"
            ),
        ));
    };
    let rest_at = at + scheme.len() + 1;
    match scheme {
        "serial" | "slcan" => {
            let (path, baud) = parse_path_baud(whole, rest, rest_at)?;
            Ok(if scheme == "serial" {
                Link::Serial { path, baud }
            } else {
                Link::Slcan { path, baud }
            })
        }
        "socketcan" => {
            if rest.is_empty() {
                return Err(SpecParseError::new(
                    whole,
                    rest_at,
                    "missing interface name after `socketcan:` (e.g. `socketcan:can0`)",
                ));
            }
            if rest.len() > 15
                || !rest
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
            {
                return Err(SpecParseError::new(
                    whole,
                    rest_at,
                    format!(
                        "`{rest}` is not a network interface name (at most 15 characters: letters, digits, `_-.`)"
                    ),
                ));
            }
            Ok(Link::SocketCan {
                interface: rest.to_owned(),
            })
        }
        other => Err(SpecParseError::new(
            whole,
            at,
            format!(
                "unknown link scheme `{other}` (expected `serial`, `slcan`, `socketcan` or `sim`)"
            ),
        )),
    }
}

fn parse_path_baud(whole: &str, rest: &str, at: usize) -> Result<(PathBuf, u32), SpecParseError> {
    let (path, baud) = match rest.rsplit_once('@') {
        Some((p, b)) => {
            let b_at = at + p.len() + 1;
            let baud: u32 = b.parse().map_err(|_| {
                SpecParseError::new(
                    whole,
                    b_at,
                    format!("`{b}` is not a baud rate (a whole number such as 115200)"),
                )
            })?;
            if !STANDARD_BAUDS.contains(&baud) {
                return Err(SpecParseError::new(
                    whole,
                    b_at,
                    format!("unsupported baud rate {baud} (supported: {STANDARD_BAUDS:?})"),
                ));
            }
            (p, baud)
        }
        None => (rest, DEFAULT_BAUD),
    };
    if path.is_empty() {
        return Err(SpecParseError::new(
            whole,
            at,
            "missing device path (e.g. `/dev/ttyUSB0`)",
        ));
    }
    if !path.starts_with('/') {
        return Err(SpecParseError::new(
            whole,
            at,
            format!("device path `{path}` is not absolute (e.g. `/dev/ttyUSB0`)"),
        ));
    }
    Ok((PathBuf::from(path), baud))
}

/// Which driver a device string names, and over which link.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum DeviceSpec {
    /// The simulated differential base.
    Sim,
    /// An iRobot Create 2 over a serial link.
    Create2(Link),
    /// A CiA 402 drive pair over CAN. Parsed; no driver yet.
    Cia402(Link),
    /// An ODrive over CAN. Parsed; no driver yet.
    ODrive(Link),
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
                    "unknown device `{t}` (expected `sim`, `create2:<link>`, `cia402:<link>` or `odrive:<link>`)"
                ),
            ));
        };
        let rest_at = lead + kind.len() + 1;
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
            "cia402" => Ok(DeviceSpec::Cia402(link)),
            "odrive" => Ok(DeviceSpec::ODrive(link)),
            other => Err(SpecParseError::new(
                s,
                lead,
                format!(
                    "unknown device kind `{other}` (expected `sim`, `create2`, `cia402` or `odrive`)"
                ),
            )),
        }
    }

    /// The link of this device (`Link::Sim` for the simulation).
    pub fn link(&self) -> &Link {
        match self {
            DeviceSpec::Sim => &Link::Sim,
            DeviceSpec::Create2(l) | DeviceSpec::Cia402(l) | DeviceSpec::ODrive(l) => l,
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
            DeviceSpec::Cia402(l) => write!(f, "cia402:{l}"),
            DeviceSpec::ODrive(l) => write!(f, "odrive:{l}"),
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
        assert!(!Link::parse("socketcan:vcan0").unwrap().is_supported());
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
            DeviceSpec::Cia402(Link::SocketCan { .. })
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
}
