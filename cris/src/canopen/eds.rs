//! EDS and DCF files (CiA 306): the description of a node's object dictionary, so that a
//! bring-up knows what exists, what is writable and what is mappable before it asks.
//!
//! An EDS is an INI file: `[FileInfo]`, `[DeviceInfo]` (vendor, product, PDO counts, bit rates),
//! `[DeviceComissioning]` (a DCF's node id and bit rate), the object lists, and one section per
//! object (`[1017]`) and sub-object (`[1400sub5]`, hex sub-index, any case) with the keys
//! `ParameterName`, `ObjectType` (0x7 VAR, 0x8 ARRAY, 0x9 RECORD, 0x2 DOMAIN; VAR when missing),
//! `SubNumber`, `CompactSubObj` (an ARRAY whose sub-objects 1..n share the array's
//! description), `DataType`, `AccessType` (`ro`, `wo`, `rw`, `rwr`, `rww`, `const`), `DefaultValue`
//! (possibly `$NODEID+0x200`), `ParameterValue` (a DCF's configured value), `PDOMapping`,
//! `LowLimit`, `HighLimit`. Lines end in LF or CRLF; `;` starts a comment line; numbers are
//! decimal, `0x` hexadecimal or `0` octal, as CiA 306 writes them.
//!
//! [`Eds::parse`] reads a file (cold path); errors name `file:line:column`. Unknown sections and
//! keys are kept out of the way (vendors add their own), but what the bring-up relies on must
//! be well formed: a malformed `DataType` or `AccessType` is an error, not a guess.
//!
//! Written by hand: it is small, and the crates that read EDS files are either
//! whole CANopen stacks or do not report positions.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// A parse error: file, 1-based line and column, message.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{}:{line}:{column}: {message}", .file.display())]
pub struct EdsError {
    /// The file.
    pub file: PathBuf,
    /// 1-based line.
    pub line: usize,
    /// 1-based column (characters).
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

/// How an entry may be accessed over SDO.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Access {
    /// `ro`: read only (may change: a measured value).
    ReadOnly,
    /// `wo`: write only.
    WriteOnly,
    /// `rw`, `rwr`, `rww`: read and write.
    ReadWrite,
    /// `const`: read only, never changes.
    Const,
}

impl Access {
    fn parse(s: &str) -> Option<Access> {
        Some(match s.trim().to_ascii_lowercase().as_str() {
            "ro" => Access::ReadOnly,
            "wo" => Access::WriteOnly,
            "rw" | "rwr" | "rww" => Access::ReadWrite,
            "const" => Access::Const,
            _ => return None,
        })
    }

    /// Whether an SDO download may write it.
    pub fn writable(self) -> bool {
        matches!(self, Access::WriteOnly | Access::ReadWrite)
    }

    /// Whether an SDO upload may read it.
    pub fn readable(self) -> bool {
        !matches!(self, Access::WriteOnly)
    }

    /// The EDS spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Access::ReadOnly => "ro",
            Access::WriteOnly => "wo",
            Access::ReadWrite => "rw",
            Access::Const => "const",
        }
    }
}

/// The name of a CiA 301 data type number (`0x0007` → `UNSIGNED32`).
pub fn data_type_name(t: u16) -> &'static str {
    match t {
        0x0001 => "BOOLEAN",
        0x0002 => "INTEGER8",
        0x0003 => "INTEGER16",
        0x0004 => "INTEGER32",
        0x0005 => "UNSIGNED8",
        0x0006 => "UNSIGNED16",
        0x0007 => "UNSIGNED32",
        0x0008 => "REAL32",
        0x0009 => "VISIBLE_STRING",
        0x000A => "OCTET_STRING",
        0x000B => "UNICODE_STRING",
        0x000C => "TIME_OF_DAY",
        0x000D => "TIME_DIFFERENCE",
        0x000F => "DOMAIN",
        0x0010 => "INTEGER24",
        0x0011 => "REAL64",
        0x0012 => "INTEGER40",
        0x0013 => "INTEGER48",
        0x0014 => "INTEGER56",
        0x0015 => "INTEGER64",
        0x0016 => "UNSIGNED24",
        0x0018 => "UNSIGNED40",
        0x0019 => "UNSIGNED48",
        0x001A => "UNSIGNED56",
        0x001B => "UNSIGNED64",
        _ => "(other)",
    }
}

/// The size in bits of a fixed-size data type (`None` for strings, domains and unknown types).
pub fn data_type_bits(t: u16) -> Option<u8> {
    Some(match t {
        0x0001 | 0x0002 | 0x0005 => 8,
        0x0003 | 0x0006 => 16,
        0x0010 | 0x0016 => 24,
        0x0004 | 0x0007 | 0x0008 => 32,
        0x0012 | 0x0018 => 40,
        0x0013 | 0x0019 => 48,
        0x0014 | 0x001A => 56,
        0x0011 | 0x0015 | 0x001B => 64,
        _ => return None,
    })
}

/// A value as written in the file, with where it was written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EdsValue {
    /// The text after `=`.
    pub text: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column of the text.
    pub column: usize,
}

/// One sub-object (or the single entry of a VAR, sub-index 0).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EdsEntry {
    /// `ParameterName`.
    pub name: String,
    /// `DataType`.
    pub data_type: u16,
    /// `AccessType`.
    pub access: Access,
    /// `PDOMapping`: whether a PDO may map it.
    pub pdo_mapping: bool,
    /// `DefaultValue`, if given and not empty.
    pub default: Option<EdsValue>,
    /// `ParameterValue` (a DCF's value), if given and not empty.
    pub parameter_value: Option<EdsValue>,
    /// 1-based line of its section header.
    pub line: usize,
}

/// One object.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EdsObject {
    /// The index.
    pub index: u16,
    /// `ParameterName`.
    pub name: String,
    /// `ObjectType` (0x7 VAR, 0x8 ARRAY, 0x9 RECORD, 0x2 DOMAIN...).
    pub object_type: u8,
    /// The entries by sub-index (a VAR has only sub-index 0).
    pub subs: BTreeMap<u8, EdsEntry>,
    /// 1-based line of its section header.
    pub line: usize,
}

/// `[DeviceInfo]` and `[DeviceComissioning]`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DeviceInfo {
    /// `VendorName`.
    pub vendor_name: Option<String>,
    /// `VendorNumber`.
    pub vendor_number: Option<u32>,
    /// `ProductName`.
    pub product_name: Option<String>,
    /// `ProductNumber`.
    pub product_number: Option<u32>,
    /// `RevisionNumber`.
    pub revision_number: Option<u32>,
    /// `NrOfRXPDO`.
    pub nr_rx_pdo: Option<u16>,
    /// `NrOfTXPDO`.
    pub nr_tx_pdo: Option<u16>,
    /// The supported bit rates \[kbit/s\] (`BaudRate_1000=1`...).
    pub baud_rates: Vec<u32>,
    /// `[DeviceComissioning] NodeID` (a DCF).
    pub node_id: Option<u8>,
    /// `[FileInfo] EDSVersion`.
    pub eds_version: Option<String>,
    /// `[FileInfo] Description`.
    pub description: Option<String>,
}

/// A parsed EDS or DCF file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Eds {
    /// The file (for messages).
    pub file: PathBuf,
    /// The device description.
    pub device: DeviceInfo,
    /// The objects by index.
    pub objects: BTreeMap<u16, EdsObject>,
}

fn parse_number(s: &str) -> Option<u64> {
    let s = s.trim();
    if let Some(h) = s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        u64::from_str_radix(h, 16).ok()
    } else if s.len() > 1 && s.starts_with('0') && s.bytes().all(|b| b.is_ascii_digit()) {
        u64::from_str_radix(&s[1..], 8).ok()
    } else {
        s.parse().ok()
    }
}

/// A section's keys (lower case) with their values and positions.
#[derive(Debug, Default)]
struct Section {
    name: String,
    line: usize,
    keys: BTreeMap<String, EdsValue>,
}

impl Section {
    fn get(&self, key: &str) -> Option<&EdsValue> {
        self.keys.get(key).filter(|v| !v.text.trim().is_empty())
    }
}

fn split_sections(text: &str, file: &Path) -> Result<Vec<Section>, EdsError> {
    let err = |line: usize, column: usize, message: String| EdsError {
        file: file.to_owned(),
        line,
        column,
        message,
    };
    let mut sections: Vec<Section> = Vec::new();
    for (i, raw) in text.split('\n').enumerate() {
        let line = i + 1;
        let l = raw.strip_suffix('\r').unwrap_or(raw);
        let t = l.trim();
        if t.is_empty() || t.starts_with(';') || t.starts_with('#') {
            continue;
        }
        let lead = l.len() - l.trim_start().len();
        let col = |byte: usize| l[..byte.min(l.len())].chars().count() + 1;
        if t.starts_with('[') {
            let Some(end) = t.find(']') else {
                return Err(err(line, col(lead), "section header without `]`".into()));
            };
            let name = t[1..end].trim().to_owned();
            if name.is_empty() {
                return Err(err(line, col(lead), "empty section name".into()));
            }
            sections.push(Section {
                name,
                line,
                keys: BTreeMap::new(),
            });
            continue;
        }
        let Some(eq) = l.find('=') else {
            return Err(err(
                line,
                col(lead),
                format!("`{t}` is neither a `[section]` nor a `key=value` line"),
            ));
        };
        let Some(section) = sections.last_mut() else {
            return Err(err(
                line,
                col(lead),
                "a `key=value` line before the first `[section]`".into(),
            ));
        };
        let key = l[..eq].trim().to_ascii_lowercase();
        let value = &l[eq + 1..];
        let vlead = value.len() - value.trim_start().len();
        section.keys.insert(
            key,
            EdsValue {
                text: value.trim().to_owned(),
                line,
                column: col(eq + 1 + vlead),
            },
        );
    }
    Ok(sections)
}

/// `1400` → 0x1400; `1400sub5` / `1400Sub05` → (0x1400, 5).
fn section_object(name: &str) -> Option<(u16, Option<u8>)> {
    if name.len() == 4 && name.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Some((u16::from_str_radix(name, 16).ok()?, None));
    }
    if name.len() > 7 && name.is_char_boundary(4) && name[4..7].eq_ignore_ascii_case("sub") {
        let index = &name[..4];
        let sub = &name[7..];
        if index.bytes().all(|b| b.is_ascii_hexdigit())
            && !sub.is_empty()
            && sub.bytes().all(|b| b.is_ascii_hexdigit())
        {
            return Some((
                u16::from_str_radix(index, 16).ok()?,
                Some(u8::from_str_radix(sub, 16).ok()?),
            ));
        }
    }
    None
}

impl Eds {
    /// Reads and parses the EDS or DCF file at `path`. Cold path.
    pub fn parse(path: &Path) -> Result<Eds, EdsError> {
        let bytes = std::fs::read(path).map_err(|e| EdsError {
            file: path.to_owned(),
            line: 0,
            column: 0,
            message: format!("cannot read: {e}"),
        })?;
        // EDS files are ASCII by the standard; vendors write Latin-1 names: keep them readable.
        let text = match String::from_utf8(bytes) {
            Ok(s) => s,
            Err(e) => e.into_bytes().iter().map(|&b| b as char).collect(),
        };
        Eds::parse_str(&text, path)
    }

    /// Parses EDS text; `file` names it in errors.
    pub fn parse_str(text: &str, file: &Path) -> Result<Eds, EdsError> {
        let sections = split_sections(text, file)?;
        let err = |v: &EdsValue, message: String| EdsError {
            file: file.to_owned(),
            line: v.line,
            column: v.column,
            message,
        };
        let number = |v: &EdsValue, what: &str| -> Result<u64, EdsError> {
            parse_number(&v.text)
                .ok_or_else(|| err(v, format!("`{}` is not a number ({what})", v.text)))
        };
        let mut device = DeviceInfo::default();
        let mut objects: BTreeMap<u16, EdsObject> = BTreeMap::new();
        // Sub-object sections may come before or after their object: two passes.
        let mut pending_subs: Vec<(u16, u8, &Section)> = Vec::new();
        for s in &sections {
            let lname = s.name.to_ascii_lowercase();
            match lname.as_str() {
                "fileinfo" => {
                    device.eds_version = s.get("edsversion").map(|v| v.text.clone());
                    device.description = s.get("description").map(|v| v.text.clone());
                    continue;
                }
                "deviceinfo" => {
                    let num = |k: &str| -> Result<Option<u64>, EdsError> {
                        s.get(k).map(|v| number(v, k)).transpose()
                    };
                    device.vendor_name = s.get("vendorname").map(|v| v.text.clone());
                    device.product_name = s.get("productname").map(|v| v.text.clone());
                    device.vendor_number = num("vendornumber")?.map(|n| n as u32);
                    device.product_number = num("productnumber")?.map(|n| n as u32);
                    device.revision_number = num("revisionnumber")?.map(|n| n as u32);
                    device.nr_rx_pdo = num("nrofrxpdo")?.map(|n| n as u16);
                    device.nr_tx_pdo = num("nroftxpdo")?.map(|n| n as u16);
                    for rate in [10, 20, 50, 125, 250, 500, 800, 1000] {
                        if num(&format!("baudrate_{rate}"))? == Some(1) {
                            device.baud_rates.push(rate);
                        }
                    }
                    continue;
                }
                "devicecomissioning" | "devicecommissioning" => {
                    if let Some(v) = s.get("nodeid") {
                        let n = number(v, "node id")?;
                        device.node_id = u8::try_from(n).ok().filter(|n| (1..=127).contains(n));
                        if device.node_id.is_none() {
                            return Err(err(v, format!("node id {n} is not in 1..127")));
                        }
                    }
                    continue;
                }
                _ => {}
            }
            match section_object(&s.name) {
                Some((index, None)) => {
                    let object = Eds::object(s, index, &err, &number)?;
                    objects.insert(index, object);
                }
                Some((index, Some(sub))) => pending_subs.push((index, sub, s)),
                None => {}
            }
        }
        for (index, sub, s) in pending_subs {
            let Some(obj) = objects.get_mut(&index) else {
                return Err(EdsError {
                    file: file.to_owned(),
                    line: s.line,
                    column: 2,
                    message: format!(
                        "sub-object [{}] of object 0x{index:04X}, which has no [{index:04X}] section",
                        s.name
                    ),
                });
            };
            let entry = Eds::entry(s, &err, &number)?;
            obj.subs.insert(sub, entry);
        }
        Ok(Eds {
            file: file.to_owned(),
            device,
            objects,
        })
    }

    fn entry(
        s: &Section,
        err: &dyn Fn(&EdsValue, String) -> EdsError,
        number: &dyn Fn(&EdsValue, &str) -> Result<u64, EdsError>,
    ) -> Result<EdsEntry, EdsError> {
        let at = EdsValue {
            text: String::new(),
            line: s.line,
            column: 1,
        };
        let missing = |key: &str| err(&at, format!("[{}] has no {key}", s.name));
        let data_type = match s.get("datatype") {
            Some(v) => u16::try_from(number(v, "DataType")?)
                .map_err(|_| err(v, format!("DataType `{}` is out of range", v.text)))?,
            None => return Err(missing("DataType")),
        };
        let access = match s.get("accesstype") {
            Some(v) => Access::parse(&v.text).ok_or_else(|| {
                err(
                    v,
                    format!(
                        "AccessType `{}` is not ro, wo, rw, rwr, rww or const",
                        v.text
                    ),
                )
            })?,
            None => return Err(missing("AccessType")),
        };
        let pdo_mapping = match s.get("pdomapping") {
            Some(v) => number(v, "PDOMapping")? != 0,
            None => false,
        };
        Ok(EdsEntry {
            name: s
                .get("parametername")
                .map_or_else(String::new, |v| v.text.clone()),
            data_type,
            access,
            pdo_mapping,
            default: s.get("defaultvalue").cloned(),
            parameter_value: s.get("parametervalue").cloned(),
            line: s.line,
        })
    }

    fn object(
        s: &Section,
        index: u16,
        err: &dyn Fn(&EdsValue, String) -> EdsError,
        number: &dyn Fn(&EdsValue, &str) -> Result<u64, EdsError>,
    ) -> Result<EdsObject, EdsError> {
        let object_type = match s.get("objecttype") {
            Some(v) => u8::try_from(number(v, "ObjectType")?)
                .map_err(|_| err(v, format!("ObjectType `{}` is out of range", v.text)))?,
            // CiA 306: no ObjectType is a VAR.
            None => 0x7,
        };
        let mut subs = BTreeMap::new();
        match object_type {
            0x7 | 0x2 => {
                let mut e = Eds::entry(s, err, number).map_err(|mut e| {
                    e.message = format!("object 0x{index:04X}: {}", e.message);
                    e
                })?;
                if object_type == 0x2 && s.get("datatype").is_none() {
                    e.data_type = 0x000F;
                }
                subs.insert(0, e);
            }
            0x8 => {
                if let Some(v) = s.get("compactsubobj") {
                    let n = u8::try_from(number(v, "CompactSubObj")?).map_err(|_| {
                        err(v, format!("CompactSubObj `{}` is more than 254", v.text))
                    })?;
                    let proto = Eds::entry(s, err, number)?;
                    subs.insert(
                        0,
                        EdsEntry {
                            name: "Number of entries".into(),
                            data_type: 0x0005,
                            access: Access::ReadOnly,
                            pdo_mapping: false,
                            default: Some(EdsValue {
                                text: n.to_string(),
                                line: v.line,
                                column: v.column,
                            }),
                            parameter_value: None,
                            line: s.line,
                        },
                    );
                    for sub in 1..=n {
                        let mut e = proto.clone();
                        e.name = format!("{} {sub}", proto.name);
                        subs.insert(sub, e);
                    }
                }
            }
            _ => {}
        }
        Ok(EdsObject {
            index,
            name: s
                .get("parametername")
                .map_or_else(String::new, |v| v.text.clone()),
            object_type,
            subs,
            line: s.line,
        })
    }

    /// The entry `index:sub`, if the file describes it.
    pub fn entry_of(&self, index: u16, sub: u8) -> Option<&EdsEntry> {
        self.objects.get(&index)?.subs.get(&sub)
    }

    /// Whether the file describes the object `index` at all.
    pub fn has_object(&self, index: u16) -> bool {
        self.objects.contains_key(&index)
    }

    /// Whether the file describes `index:sub`.
    pub fn has(&self, index: u16, sub: u8) -> bool {
        self.entry_of(index, sub).is_some()
    }

    /// Whether a PDO may map `index:sub` (it exists and has `PDOMapping=1`).
    pub fn is_mappable(&self, index: u16, sub: u8) -> bool {
        self.entry_of(index, sub).is_some_and(|e| e.pdo_mapping)
    }

    /// Whether `index:sub` exists and an SDO download may write it.
    pub fn is_writable(&self, index: u16, sub: u8) -> bool {
        self.entry_of(index, sub)
            .is_some_and(|e| e.access.writable())
    }

    /// The configured value of `index:sub` as an integer (the `ParameterValue`, else the
    /// `DefaultValue`), with `$NODEID` replaced by `node`. `None` when there is none;
    /// an error naming the line when it is not an integer.
    pub fn value(&self, index: u16, sub: u8, node: u8) -> Option<Result<u64, EdsError>> {
        let e = self.entry_of(index, sub)?;
        let v = e.parameter_value.as_ref().or(e.default.as_ref())?;
        Some(self.evaluate(v, node))
    }

    fn evaluate(&self, v: &EdsValue, node: u8) -> Result<u64, EdsError> {
        let bad = || EdsError {
            file: self.file.clone(),
            line: v.line,
            column: v.column,
            message: format!("`{}` is not an integer", v.text),
        };
        let t = v.text.trim();
        let upper = t.to_ascii_uppercase();
        if let Some(rest) = upper.strip_prefix("$NODEID") {
            let rest = rest.trim();
            if rest.is_empty() {
                return Ok(u64::from(node));
            }
            let add = rest.strip_prefix('+').ok_or_else(bad)?;
            return parse_number(&add.to_ascii_lowercase())
                .map(|n| n + u64::from(node))
                .ok_or_else(bad);
        }
        if let Some(at) = upper.find("+$NODEID") {
            return parse_number(&t[..at].to_ascii_lowercase())
                .map(|n| n + u64::from(node))
                .ok_or_else(bad);
        }
        // Signed defaults (`-1`) are kept as their two's complement.
        if let Some(neg) = t.strip_prefix('-') {
            return parse_number(neg).map(|n| n.wrapping_neg()).ok_or_else(bad);
        }
        parse_number(t).ok_or_else(bad)
    }

    /// The number of entries of the heartbeat consumer 0x1016 (sub-indices 1..n that exist),
    /// or `None` without 0x1016.
    pub fn consumer_entries(&self) -> Option<u8> {
        let o = self.objects.get(&0x1016)?;
        Some(o.subs.keys().filter(|&&s| s > 0).count() as u8)
    }
}

impl fmt::Display for Access {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DRIVE: &str = "[FileInfo]\r\nEDSVersion=4.0\r\nDescription=test drive\r\n\r\n\
        [DeviceInfo]\r\nVendorName=Opros\r\nVendorNumber=0x0F0F\r\nProductName=Drive\r\n\
        NrOfRXPDO=2\r\nNrOfTXPDO=2\r\nBaudRate_500=1\r\nBaudRate_1000=1\r\n\r\n\
        ; a comment\r\n[1017]\r\nParameterName=Producer heartbeat time\r\nDataType=0x0006\r\n\
        AccessType=rw\r\nDefaultValue=0\r\nPDOMapping=0\r\n\r\n\
        [1400]\r\nSubNumber=3\r\nParameterName=RPDO1\r\nObjectType=0x9\r\n\
        [1400sub0]\r\nParameterName=largest\r\nDataType=0x0005\r\nAccessType=const\r\nDefaultValue=2\r\n\
        [1400Sub1]\r\nParameterName=COB-ID\r\nDataType=0x0007\r\nAccessType=rw\r\nDefaultValue=$NODEID+0x200\r\n\
        [1400sub2]\r\nParameterName=type\r\nDataType=0x0005\r\nAccessType=rw\r\nDefaultValue=255\r\n\
        [1016]\r\nParameterName=Consumer heartbeat time\r\nObjectType=0x8\r\nCompactSubObj=2\r\n\
        DataType=0x0007\r\nAccessType=rw\r\nDefaultValue=0\r\n\
        [60FF]\r\nParameterName=Target velocity\r\nDataType=0x0004\r\nAccessType=rww\r\nPDOMapping=1\r\n\
        ParameterValue=-5\r\n";

    #[test]
    fn parses_crlf_compact_arrays_node_ids_and_case() {
        let e = Eds::parse_str(DRIVE, Path::new("drive.eds")).unwrap();
        assert_eq!(e.device.vendor_name.as_deref(), Some("Opros"));
        assert_eq!(e.device.vendor_number, Some(0x0F0F));
        assert_eq!((e.device.nr_rx_pdo, e.device.nr_tx_pdo), (Some(2), Some(2)));
        assert_eq!(e.device.baud_rates, vec![500, 1000]);
        assert!(e.has(0x1400, 1) && e.has(0x1400, 2) && !e.has(0x1400, 5));
        assert_eq!(e.value(0x1400, 1, 0x20).unwrap().unwrap(), 0x220);
        assert_eq!(e.value(0x60FF, 0, 1).unwrap().unwrap() as i32, -5);
        assert!(e.is_mappable(0x60FF, 0) && !e.is_mappable(0x1017, 0));
        assert!(e.is_writable(0x60FF, 0) && !e.is_writable(0x1400, 0));
        assert_eq!(e.consumer_entries(), Some(2));
        assert_eq!(e.entry_of(0x1016, 2).unwrap().access, Access::ReadWrite);
        assert_eq!(e.value(0x1016, 0, 1).unwrap().unwrap(), 2);
        assert!(e.value(0x1017, 1, 1).is_none());
    }

    #[test]
    fn errors_name_the_line_and_column() {
        let bad = "[1000]\nParameterName=x\nDataType=0x0007\nAccessType=rx\n";
        let e = Eds::parse_str(bad, Path::new("d.eds")).unwrap_err();
        assert_eq!((e.line, e.column), (4, 12), "{e}");
        assert_eq!(
            e.to_string(),
            "d.eds:4:12: object 0x1000: AccessType `rx` is not ro, wo, rw, rwr, rww or const"
        );
        let e = Eds::parse_str("[1000]\nDataType=0xZZ\n", Path::new("d.eds")).unwrap_err();
        assert_eq!((e.line, e.column), (2, 10), "{e}");
        let e = Eds::parse_str("[1000]\njunk\n", Path::new("d.eds")).unwrap_err();
        assert_eq!((e.line, e.column), (2, 1), "{e}");
        assert!(e.message.contains("neither"), "{e}");
        let e = Eds::parse_str("x=1\n", Path::new("d.eds")).unwrap_err();
        assert!(e.message.contains("before the first"), "{e}");
        let e = Eds::parse_str(
            "[1400sub1]\nDataType=7\nAccessType=rw\n",
            Path::new("d.eds"),
        )
        .unwrap_err();
        assert!(e.message.contains("no [1400] section"), "{e}");
        let e = Eds::parse_str(
            "[1000]\nParameterName=x\nAccessType=ro\n",
            Path::new("d.eds"),
        )
        .unwrap_err();
        assert!(e.message.contains("has no DataType"), "{e}");
        let e = Eds::parse(Path::new("/nonexistent.eds")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("/nonexistent.eds:0:0: cannot read"),
            "{e}"
        );
    }

    #[test]
    fn numbers_in_every_notation() {
        assert_eq!(parse_number("0x1A"), Some(26));
        assert_eq!(parse_number("012"), Some(10));
        assert_eq!(parse_number("12"), Some(12));
        assert_eq!(parse_number("0"), Some(0));
        assert_eq!(parse_number("x"), None);
        assert_eq!(section_object("1a00"), Some((0x1A00, None)));
        assert_eq!(section_object("1A00sub1A"), Some((0x1A00, Some(0x1A))));
        assert_eq!(section_object("1A00Name"), None);
        assert_eq!(section_object("DeviceInfo"), None);
        assert_eq!(data_type_bits(0x0004), Some(32));
        assert_eq!(data_type_name(0x0006), "UNSIGNED16");
    }
}
