//! Link strings (`sim`, `serial:...`, `slcan:...`, `socketcan:...`), their parse errors with
//! the column, and the option values the device strings share.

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
    pub(super) fn new(input: &str, byte_offset: usize, message: impl Into<String>) -> Self {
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
    /// CAN over an slcan (Lawicel) serial adapter ([`crate::can::SlcanBus`]).
    Slcan {
        /// Device path of the adapter.
        path: PathBuf,
        /// Serial baud rate of the adapter.
        baud: u32,
    },
    /// A SocketCAN interface ([`crate::can::SocketCanBus`]).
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

    /// Whether a driver can open this link kind (all kinds have a byte link or a bus).
    pub fn is_supported(&self) -> bool {
        true
    }

    /// Whether this is a CAN link (`slcan:` or `socketcan:`).
    pub fn is_can(&self) -> bool {
        matches!(self, Link::Slcan { .. } | Link::SocketCan { .. })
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
pub(super) fn parse_link(whole: &str, s: &str, at: usize) -> Result<Link, SpecParseError> {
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

pub(super) fn parse_path_baud(
    whole: &str,
    rest: &str,
    at: usize,
) -> Result<(PathBuf, u32), SpecParseError> {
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

/// Which wheels' drives count backwards (their positive direction drives the robot back).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Invert {
    /// Neither.
    #[default]
    None,
    /// The left drive.
    Left,
    /// The right drive (the usual case for mirrored motors).
    Right,
    /// Both drives.
    Both,
}

impl Invert {
    /// (left inverted, right inverted).
    pub fn sides(self) -> (bool, bool) {
        match self {
            Invert::None => (false, false),
            Invert::Left => (true, false),
            Invert::Right => (false, true),
            Invert::Both => (true, true),
        }
    }

    pub(super) fn name(self) -> &'static str {
        match self {
            Invert::None => "none",
            Invert::Left => "left",
            Invert::Right => "right",
            Invert::Both => "both",
        }
    }
}

/// `bitrate=`: a CAN bitrate an slcan adapter can set.
pub(super) fn can_bitrate(value: &str) -> Result<u32, String> {
    value
        .parse::<u32>()
        .ok()
        .filter(|b| crate::can::slcan::Bitrate::from_bps(*b).is_some())
        .ok_or_else(|| {
            format!(
                "`{value}` is not a CAN bitrate (10000, 20000, 50000, 100000, 125000, 250000, \
                 500000, 800000, 1000000)"
            )
        })
}

/// `invert=`: which drives count backwards.
pub(super) fn invert_of(value: &str) -> Result<Invert, String> {
    match value {
        "none" => Ok(Invert::None),
        "left" => Ok(Invert::Left),
        "right" => Ok(Invert::Right),
        "both" => Ok(Invert::Both),
        _ => Err(format!(
            "`{value}` is not `left`, `right`, `both` or `none`"
        )),
    }
}
