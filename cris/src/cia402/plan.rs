//! The bring-up plan of one drive: the steps that configure it, in order, the PDOs they set up,
//! and what is known of the drive's object dictionary before asking (from an EDS file).
//!
//! Each step is one or more SDO transfers; the bring-up (`base/bring_up.rs`) walks them and
//! treats an abort "object/sub-index does not exist" on an optional object as a capability the
//! drive lacks, not as a failure.

use std::path::Path;

use crate::canopen::cob::{NodeId, rpdo_cob_id, tpdo_cob_id};
use crate::canopen::eds::Eds;
use crate::canopen::nmt::NmtCommand;
use crate::canopen::pdo::{PdoEntry, PdoMapping};
use crate::cia402::config::Cia402Config;
use crate::cia402::state::{object, object_name};
use crate::error::DeviceError;

/// At most this many steps.
pub(super) const PLAN_MAX: usize = 16;

/// A PDO the base configures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Slot {
    /// RPDO1: controlword and target velocity.
    Rpdo1 = 0,
    /// TPDO1: statusword and position actual.
    Tpdo1 = 1,
    /// TPDO2: velocity actual.
    Tpdo2 = 2,
}

impl Slot {
    /// The three slots.
    pub const ALL: [Slot; 3] = [Slot::Rpdo1, Slot::Tpdo1, Slot::Tpdo2];

    /// Its communication parameter object (0x1400, 0x1800, 0x1801).
    pub const fn comm(self) -> u16 {
        match self {
            Slot::Rpdo1 => 0x1400,
            Slot::Tpdo1 => 0x1800,
            Slot::Tpdo2 => 0x1801,
        }
    }

    /// Its mapping object (0x1600, 0x1A00, 0x1A01).
    pub const fn map(self) -> u16 {
        self.comm() + 0x200
    }

    /// Whether the drive receives it.
    pub const fn is_receive(self) -> bool {
        matches!(self, Slot::Rpdo1)
    }

    /// The default COB-ID of the predefined connection set.
    pub const fn default_cob(self, node: NodeId) -> u16 {
        match self {
            Slot::Rpdo1 => rpdo_cob_id(1, node),
            Slot::Tpdo1 => tpdo_cob_id(1, node),
            Slot::Tpdo2 => tpdo_cob_id(2, node),
        }
    }

    /// The mapping the base asks for.
    pub fn wanted(self) -> &'static [PdoEntry] {
        match self {
            Slot::Rpdo1 => &RPDO1,
            Slot::Tpdo1 => &TPDO1,
            Slot::Tpdo2 => &TPDO2,
        }
    }

    /// `RPDO1`, `TPDO1`, `TPDO2`.
    pub const fn name(self) -> &'static str {
        match self {
            Slot::Rpdo1 => "RPDO1",
            Slot::Tpdo1 => "TPDO1",
            Slot::Tpdo2 => "TPDO2",
        }
    }
}

/// RPDO1: controlword and target velocity.
pub(super) const RPDO1: [PdoEntry; 2] = [
    PdoEntry::new(object::CONTROLWORD, 0, 16),
    PdoEntry::new(object::TARGET_VELOCITY, 0, 32),
];
/// TPDO1: statusword and position actual.
pub(super) const TPDO1: [PdoEntry; 2] = [
    PdoEntry::new(object::STATUSWORD, 0, 16),
    PdoEntry::new(object::POSITION_ACTUAL, 0, 32),
];
/// TPDO2: velocity actual.
pub(super) const TPDO2: [PdoEntry; 1] = [PdoEntry::new(object::VELOCITY_ACTUAL, 0, 32)];

pub(super) fn mapping(entries: &[PdoEntry]) -> PdoMapping {
    // The three mappings above are valid by construction (checked by a unit test).
    PdoMapping::new(entries).unwrap_or_default()
}

/// What is known of a drive's object dictionary before the bring-up asks: from an EDS file,
/// or nothing (every `None`: the bring-up finds out by asking).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct OdHints {
    /// Whether the hints come from an EDS file.
    pub from_eds: bool,
    /// 0x1008 (name) exists.
    pub name: Option<bool>,
    /// 0x1017 (producer heartbeat time) exists.
    pub producer_heartbeat: Option<bool>,
    /// 0x1016 (consumer heartbeat time) exists, with this many entries.
    pub consumer_entries: Option<u8>,
    /// Per slot: the inhibit time (comm. sub 3) exists.
    pub inhibit: [Option<bool>; 3],
    /// Per slot: the event timer (comm. sub 5) exists.
    pub event_timer: [Option<bool>; 3],
    /// Per slot: the PDO exists at all.
    pub exists: [Option<bool>; 3],
    /// Per slot: the COB-ID cannot be written (the PDO's validity is fixed).
    pub fixed_cob: [bool; 3],
    /// Per slot: the mapping cannot be written (read it back and use it).
    pub fixed_mapping: [bool; 3],
    /// 0x606C (velocity actual) may be mapped.
    pub velocity_mappable: Option<bool>,
}

impl OdHints {
    /// The hints of an EDS file, after checking that it describes a drive the base can use:
    /// the objects of profile velocity mode exist, and what the base maps into writable
    /// mappings is mappable. Cold path; errors name the file and the object.
    pub fn from_eds(eds: &Eds, device: &str) -> Result<OdHints, DeviceError> {
        let bad = |reason: String| DeviceError::Config {
            device: device.to_owned(),
            reason: format!("EDS {}: {reason}", eds.file.display()),
        };
        for index in [
            0x1000,
            object::CONTROLWORD,
            object::STATUSWORD,
            object::MODES_OF_OPERATION,
            object::POSITION_ACTUAL,
            object::TARGET_VELOCITY,
        ] {
            if !eds.has(index, 0) {
                return Err(bad(format!(
                    "the drive has no 0x{index:04X} ({}), which the base needs (profile velocity mode)",
                    object_name(index)
                )));
            }
        }
        let mut h = OdHints {
            from_eds: true,
            name: Some(eds.has(0x1008, 0)),
            producer_heartbeat: Some(eds.has(0x1017, 0)),
            consumer_entries: eds.consumer_entries().filter(|&n| n > 0),
            velocity_mappable: Some(eds.is_mappable(object::VELOCITY_ACTUAL, 0)),
            ..OdHints::default()
        };
        if h.consumer_entries.is_none() {
            h.consumer_entries = Some(0);
        }
        for slot in Slot::ALL {
            let i = slot as usize;
            let (c, m) = (slot.comm(), slot.map());
            let exists = eds.has(c, 1) && eds.has(m, 0);
            h.exists[i] = Some(exists);
            if !exists {
                if slot != Slot::Tpdo2 {
                    return Err(bad(format!(
                        "the drive has no {} (0x{c:04X}:01 and 0x{m:04X}:00)",
                        slot.name()
                    )));
                }
                continue;
            }
            h.inhibit[i] = Some(eds.has(c, 3));
            h.event_timer[i] = Some(eds.has(c, 5));
            h.fixed_cob[i] = !eds.is_writable(c, 1);
            h.fixed_mapping[i] = !eds.is_writable(m, 0);
            if !h.fixed_mapping[i] {
                for e in slot.wanted() {
                    let optional = e.index == object::VELOCITY_ACTUAL;
                    if !eds.is_mappable(e.index, e.sub) && !optional {
                        return Err(bad(format!(
                            "0x{:04X} ({}) is not mappable (PDOMapping=0), but {} needs it",
                            e.index,
                            object_name(e.index),
                            slot.name()
                        )));
                    }
                }
            }
        }
        Ok(h)
    }

    /// Reads the EDS file at `path` and returns its hints. Cold path.
    pub fn from_eds_file(path: &Path, device: &str) -> Result<OdHints, DeviceError> {
        let eds = Eds::parse(path).map_err(|e| DeviceError::Config {
            device: device.to_owned(),
            reason: e.to_string(),
        })?;
        OdHints::from_eds(&eds, device)
    }
}

/// One step of the bring-up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Step {
    /// An NMT command (no answer).
    Nmt(NmtCommand),
    /// Read 0x1000: must be the CiA 402 profile.
    DeviceType,
    /// Read 0x1008 (optional).
    Name,
    /// Write 0x1017, the drive's heartbeat (optional: without it the PDO timeout still
    /// catches a silent drive).
    ProducerHeartbeat,
    /// Find a free (or our own) entry of 0x1016 and make it watch the master (optional).
    Consumer,
    /// Configure a PDO, or read back and use its fixed mapping.
    Pdo(Slot),
    /// Check that the TPDOs carry the statusword and the position (no SDO).
    CheckMappings,
    /// Write 0x6060 = 3 (profile velocity mode).
    Mode,
    /// Write 0x60FF = 0.
    TargetZero,
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Plan {
    pub(super) steps: [Step; PLAN_MAX],
    pub(super) len: usize,
}

impl Plan {
    fn push(&mut self, s: Step) {
        if self.len < PLAN_MAX {
            self.steps[self.len] = s;
            self.len += 1;
        }
    }

    /// The steps in order.
    #[cfg(test)]
    pub(super) fn as_slice(&self) -> &[Step] {
        &self.steps[..self.len]
    }
}

/// The bring-up of one node: NMT pre-operational, device type, name, heartbeat producer, the
/// heartbeat consumer of the master, the three PDOs, profile velocity mode with target 0, NMT
/// start. Steps the hints rule out are left out.
pub(super) fn build_plan(cfg: &Cia402Config, hints: &OdHints) -> Plan {
    let mut p = Plan {
        steps: [Step::DeviceType; PLAN_MAX],
        len: 0,
    };
    p.push(Step::Nmt(NmtCommand::EnterPreOperational));
    p.push(Step::DeviceType);
    if cfg.read_device_name && hints.name != Some(false) {
        p.push(Step::Name);
    }
    if hints.producer_heartbeat != Some(false) {
        p.push(Step::ProducerHeartbeat);
    }
    if !cfg.master_heartbeat.is_zero() && hints.consumer_entries != Some(0) {
        p.push(Step::Consumer);
    }
    for slot in Slot::ALL {
        if hints.exists[slot as usize] != Some(false) {
            p.push(Step::Pdo(slot));
        }
    }
    p.push(Step::CheckMappings);
    p.push(Step::Mode);
    p.push(Step::TargetZero);
    p.push(Step::Nmt(NmtCommand::Start));
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pdo_mappings_are_valid() {
        assert!(PdoMapping::new(&RPDO1).is_ok());
        assert!(PdoMapping::new(&TPDO1).is_ok());
        assert!(PdoMapping::new(&TPDO2).is_ok());
        assert_eq!(mapping(&RPDO1).byte_len(), 6);
        assert_eq!((Slot::Tpdo2.comm(), Slot::Tpdo2.map()), (0x1801, 0x1A01));
        assert_eq!(Slot::Rpdo1.default_cob(NodeId::new(2).unwrap()), 0x202);
    }

    #[test]
    fn the_plan_of_a_node() {
        let cfg = Cia402Config::default();
        let p = build_plan(&cfg, &OdHints::default());
        assert_eq!(
            p.as_slice(),
            &[
                Step::Nmt(NmtCommand::EnterPreOperational),
                Step::DeviceType,
                Step::Name,
                Step::ProducerHeartbeat,
                Step::Consumer,
                Step::Pdo(Slot::Rpdo1),
                Step::Pdo(Slot::Tpdo1),
                Step::Pdo(Slot::Tpdo2),
                Step::CheckMappings,
                Step::Mode,
                Step::TargetZero,
                Step::Nmt(NmtCommand::Start),
            ]
        );
        // Without a master heartbeat there is nothing to consume; an EDS without 0x1016 and
        // without TPDO2 leaves those out.
        let quiet = Cia402Config {
            master_heartbeat: std::time::Duration::ZERO,
            read_device_name: false,
            ..Cia402Config::default()
        };
        let hints = OdHints {
            exists: [Some(true), Some(true), Some(false)],
            ..OdHints::default()
        };
        let p = build_plan(&quiet, &hints);
        assert!(!p.as_slice().contains(&Step::Consumer));
        assert!(!p.as_slice().contains(&Step::Name));
        assert!(!p.as_slice().contains(&Step::Pdo(Slot::Tpdo2)));
    }
}
