//! The bring-up plan of one drive: the NMT commands and SDO transfers that configure it, in
//! order, and the PDO mappings they set up.

use std::time::Duration;

use crate::canopen::cob::{NodeId, rpdo_cob_id, tpdo_cob_id};
use crate::canopen::nmt::NmtCommand;
use crate::canopen::pdo::{PdoConfig, PdoDirection, PdoEntry, PdoMapping, SdoWrite};
use crate::cia402::config::Cia402Config;
use crate::cia402::state::{MODE_PROFILE_VELOCITY, object};

pub(super) const PLAN_MAX: usize = 48;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Step {
    Nmt(NmtCommand),
    ReadDeviceType,
    ReadName,
    Write(SdoWrite),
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

fn ms16(d: Duration) -> u16 {
    u16::try_from(d.as_millis()).unwrap_or(u16::MAX)
}

/// The bring-up of one node: NMT pre-operational, device type, name, heartbeat producer, the
/// three PDOs, profile velocity mode with target 0, NMT start.
pub(super) fn build_plan(cfg: &Cia402Config, node: NodeId) -> Plan {
    let mut p = Plan {
        steps: [Step::ReadDeviceType; PLAN_MAX],
        len: 0,
    };
    p.push(Step::Nmt(NmtCommand::EnterPreOperational));
    p.push(Step::ReadDeviceType);
    if cfg.read_device_name {
        p.push(Step::ReadName);
    }
    p.push(Step::Write(SdoWrite::new(
        0x1017,
        0,
        u32::from(ms16(cfg.heartbeat_period)),
        2,
    )));
    let pdos = [
        PdoConfig {
            direction: PdoDirection::Receive,
            number: 1,
            cob_id: rpdo_cob_id(1, node),
            transmission_type: 255,
            inhibit_time: 0,
            event_timer_ms: ms16(cfg.rpdo_deadline),
            mapping: mapping(&RPDO1),
        },
        PdoConfig {
            direction: PdoDirection::Transmit,
            number: 1,
            cob_id: tpdo_cob_id(1, node),
            transmission_type: 255,
            inhibit_time: 0,
            event_timer_ms: ms16(cfg.tpdo_period),
            mapping: mapping(&TPDO1),
        },
        PdoConfig {
            direction: PdoDirection::Transmit,
            number: 2,
            cob_id: tpdo_cob_id(2, node),
            transmission_type: 255,
            inhibit_time: 0,
            event_timer_ms: ms16(cfg.tpdo_period),
            mapping: mapping(&TPDO2),
        },
    ];
    for pdo in &pdos {
        for w in pdo.sdo_writes().as_slice() {
            p.push(Step::Write(*w));
        }
    }
    p.push(Step::Write(SdoWrite::new(
        object::MODES_OF_OPERATION,
        0,
        MODE_PROFILE_VELOCITY as u8 as u32,
        1,
    )));
    p.push(Step::Write(SdoWrite::new(object::TARGET_VELOCITY, 0, 0, 4)));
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
    }

    #[test]
    fn the_plan_of_a_node() {
        let cfg = Cia402Config::default();
        let p = build_plan(&cfg, NodeId::new(2).unwrap());
        let steps = &p.steps[..p.len];
        assert_eq!(steps[0], Step::Nmt(NmtCommand::EnterPreOperational));
        assert_eq!(steps[1], Step::ReadDeviceType);
        assert_eq!(steps[2], Step::ReadName);
        assert_eq!(steps[3], Step::Write(SdoWrite::new(0x1017, 0, 100, 2)));
        assert!(steps.contains(&Step::Write(SdoWrite::new(0x1400, 5, 500, 2))));
        assert!(steps.contains(&Step::Write(SdoWrite::new(0x1600, 2, 0x60FF_0020, 4))));
        assert!(steps.contains(&Step::Write(SdoWrite::new(0x1A00, 2, 0x6064_0020, 4))));
        assert!(steps.contains(&Step::Write(SdoWrite::new(0x1A01, 1, 0x606C_0020, 4))));
        assert_eq!(
            steps[p.len - 3],
            Step::Write(SdoWrite::new(0x6060, 0, 3, 1))
        );
        assert_eq!(steps[p.len - 1], Step::Nmt(NmtCommand::Start));
        assert!(p.len < PLAN_MAX);
    }
}
