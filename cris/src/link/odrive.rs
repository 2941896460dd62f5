//! The `odrive:` device string: two ODrive axes on a CAN link and their options.

use std::fmt;

use super::base::{Invert, Link, SpecParseError, parse_link, parse_path_baud};

/// The options of an `odrive:` device string (after `#`); unset options keep the values of
/// the driver configuration ([`crate::odrive::OdriveConfig`]).
#[derive(Clone, Debug, Default)]
pub struct OdriveOptions {
    /// `left=`: CAN Simple node id (axis) of the left wheel, 0..63.
    pub left: Option<u8>,
    /// `right=`: node id of the right wheel.
    pub right: Option<u8>,
    /// `fw=`: firmware generation, `0.5` or `0.6`.
    pub firmware: Option<crate::odrive::Firmware>,
    /// `gear=`: motor turns per wheel turn.
    pub gear_ratio: Option<f64>,
    /// `wheel=`: wheel diameter \[m\].
    pub wheel_diameter: Option<f64>,
    /// `base=`: distance between the wheels \[m\].
    pub wheel_base: Option<f64>,
    /// `max_speed=`: wheel speed limit \[m/s\].
    pub max_wheel_speed: Option<f64>,
    /// `bitrate=`: CAN bitrate of an slcan adapter \[bit/s\].
    pub bitrate: Option<u32>,
    /// `invert=`: axes whose positive direction drives the robot backwards.
    pub invert: Option<Invert>,
    /// `shared=canopen`: the bus also carries CANopen (node 0 is then refused: its command 0 is
    /// CAN id 0x000, the NMT command).
    pub shared_with_canopen: Option<bool>,
    /// `ramp=`: the axes' velocity ramp \[rev/s²\] (input mode VEL_RAMP); `0`: passthrough.
    pub ramp: Option<f64>,
    /// `timeout=`: no heartbeat (or, enabled, no encoder estimate) of an axis for this long
    /// \[ms\] is a lost axis.
    pub timeout_ms: Option<u16>,
    /// `enable=`: both axes must report closed-loop control within this time \[ms\].
    pub enable_ms: Option<u16>,
}

impl OdriveOptions {
    fn key(&self) -> impl PartialEq + std::hash::Hash + '_ {
        let b = |v: Option<f64>| v.map(f64::to_bits);
        (
            self.left,
            self.right,
            self.firmware,
            b(self.gear_ratio),
            b(self.wheel_diameter),
            b(self.wheel_base),
            b(self.max_wheel_speed),
            self.bitrate,
            self.invert,
            self.shared_with_canopen,
            b(self.ramp),
            (self.timeout_ms, self.enable_ms),
        )
    }

    /// Whether no option is set.
    pub fn is_empty(&self) -> bool {
        *self == OdriveOptions::default()
    }
}

impl PartialEq for OdriveOptions {
    fn eq(&self, other: &Self) -> bool {
        self.key() == other.key()
    }
}

impl Eq for OdriveOptions {}

impl std::hash::Hash for OdriveOptions {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.key().hash(state);
    }
}

impl fmt::Display for OdriveOptions {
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
        if let Some(v) = self.firmware {
            item(f, "fw", &v)?;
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
        if self.shared_with_canopen == Some(true) {
            item(f, "shared", &"canopen")?;
        }
        if let Some(v) = self.ramp {
            item(f, "ramp", &v)?;
        }
        if let Some(v) = self.timeout_ms {
            item(f, "timeout", &v)?;
        }
        if let Some(v) = self.enable_ms {
            item(f, "enable", &v)?;
        }
        Ok(())
    }
}

/// An `odrive:` device: the CAN link and the options.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct OdriveSpec {
    /// The CAN link (`slcan:` or `socketcan:`).
    pub link: Link,
    /// The options after `#`.
    pub options: OdriveOptions,
}

impl fmt::Display for OdriveSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.link)?;
        if !self.options.is_empty() {
            write!(f, "#{}", self.options)?;
        }
        Ok(())
    }
}

/// Parses `rest` (starting at byte `at` of `whole`) as `<CAN link>[#options]` of an ODrive.
pub(super) fn parse_odrive(
    whole: &str,
    rest: &str,
    at: usize,
) -> Result<OdriveSpec, SpecParseError> {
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
                "an ODrive needs a CAN link (`slcan:<path>[@baud]` or `socketcan:<interface>`), \
                 not `{link}`"
            ),
        ));
    }
    let mut o = OdriveOptions::default();
    let opts_at = at + link_part.len() + 1;
    if let Some(opts) = opts {
        let mut pos = opts_at;
        if opts.trim().is_empty() {
            return Err(SpecParseError::new(
                whole,
                pos,
                "no options after `#` (e.g. `#left=0,right=1`)",
            ));
        }
        for item in opts.split(',') {
            parse_odrive_option(whole, item, pos, &mut o)?;
            pos += item.len() + 1;
        }
    }
    if let (Some(l), Some(r)) = (o.left, o.right)
        && l == r
    {
        return Err(SpecParseError::new(
            whole,
            opts_at,
            format!("left and right are the same axis ({l})"),
        ));
    }
    if o.shared_with_canopen == Some(true) && (o.left == Some(0) || o.right == Some(0)) {
        return Err(SpecParseError::new(
            whole,
            opts_at,
            "node 0 on a bus shared with CANopen: its command 0 is CAN id 0x000, the CANopen NMT \
             command (give the axis another node id)",
        ));
    }
    Ok(OdriveSpec { link, options: o })
}

fn parse_odrive_option(
    whole: &str,
    item: &str,
    at: usize,
    o: &mut OdriveOptions,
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
    let number = |v: &str, what: &str, zero: bool| -> Result<f64, SpecParseError> {
        match v.parse::<f64>() {
            Ok(x) if x.is_finite() && (x > 0.0 || (zero && x == 0.0)) => Ok(x),
            _ => Err(err(format!(
                "`{v}` is not a {} number ({what})",
                if zero { "non-negative" } else { "positive" }
            ))),
        }
    };
    let node = |v: &str| -> Result<u8, SpecParseError> {
        match v.parse::<u8>() {
            Ok(n) if n <= crate::odrive::MAX_NODE => Ok(n),
            _ => Err(err(format!("node id `{v}` is not in 0..63"))),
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
        "fw" => {
            dup(o.firmware.is_some())?;
            o.firmware = Some(match value {
                "0.5" | "0.5.x" | "v0.5" => crate::odrive::Firmware::V05,
                "0.6" | "0.6.x" | "v0.6" => crate::odrive::Firmware::V06,
                _ => {
                    return Err(err(format!(
                        "`{value}` is not a firmware version (0.5 or 0.6)"
                    )));
                }
            });
        }
        "gear" => {
            dup(o.gear_ratio.is_some())?;
            o.gear_ratio = Some(number(value, "motor turns per wheel turn", false)?);
        }
        "wheel" => {
            dup(o.wheel_diameter.is_some())?;
            o.wheel_diameter = Some(number(value, "wheel diameter in m", false)?);
        }
        "base" => {
            dup(o.wheel_base.is_some())?;
            o.wheel_base = Some(number(value, "wheel base in m", false)?);
        }
        "max_speed" => {
            dup(o.max_wheel_speed.is_some())?;
            o.max_wheel_speed = Some(number(value, "wheel speed limit in m/s", false)?);
        }
        "ramp" => {
            dup(o.ramp.is_some())?;
            o.ramp = Some(number(value, "velocity ramp in rev/s²", true)?);
        }
        "bitrate" => {
            dup(o.bitrate.is_some())?;
            let b = value
                .parse::<u32>()
                .ok()
                .filter(|b| crate::can::slcan::Bitrate::from_bps(*b).is_some());
            o.bitrate = Some(b.ok_or_else(|| {
                err(format!(
                    "`{value}` is not a CAN bitrate (10000, 20000, 50000, 100000, 125000, \
                     250000, 500000, 800000, 1000000)"
                ))
            })?);
        }
        "invert" => {
            dup(o.invert.is_some())?;
            o.invert = Some(match value {
                "none" => Invert::None,
                "left" => Invert::Left,
                "right" => Invert::Right,
                "both" => Invert::Both,
                _ => {
                    return Err(err(format!(
                        "`{value}` is not `left`, `right`, `both` or `none`"
                    )));
                }
            });
        }
        "timeout" | "enable" => {
            let slot = if key == "timeout" {
                &mut o.timeout_ms
            } else {
                &mut o.enable_ms
            };
            dup(slot.is_some())?;
            *slot = Some(
                match value.strip_suffix("ms").unwrap_or(value).parse::<u16>() {
                    Ok(n) if n > 0 => n,
                    _ => return Err(err(format!("`{value}` is not a time in ms (1..65535)"))),
                },
            );
        }
        "shared" => {
            dup(o.shared_with_canopen.is_some())?;
            o.shared_with_canopen = Some(match value {
                "canopen" => true,
                "none" => false,
                _ => return Err(err(format!("`{value}` is not `canopen` or `none`"))),
            });
        }
        other => {
            return Err(SpecParseError::new(
                whole,
                at,
                format!(
                    "unknown option `{other}` (expected left, right, fw, gear, wheel, base, \
                     max_speed, ramp, bitrate, invert, shared, timeout, enable)"
                ),
            ));
        }
    }
    Ok(())
}
