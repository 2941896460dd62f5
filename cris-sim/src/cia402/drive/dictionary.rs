//! The object dictionary of a simulated drive: what SDOs and PDOs read and write.

use cris::Timestamp;
use cris::canopen::PdoEntry;
use cris::canopen::sdo::SdoAbortCode;
use cris::cia402::object;

use super::{DriveSim, Out, Pdo, STRING_MAX, Str};

impl DriveSim {
    /// The value of a mappable object (little endian) and its length.
    pub(super) fn mappable(&self, index: u16, sub: u8) -> Option<([u8; 4], usize)> {
        if sub != 0 {
            return None;
        }
        let v = |b: &[u8]| {
            let mut a = [0u8; 4];
            a[..b.len()].copy_from_slice(b);
            Some((a, b.len()))
        };
        match index {
            object::CONTROLWORD => v(&self.controlword.to_le_bytes()),
            object::STATUSWORD => v(&self.statusword().to_le_bytes()),
            object::ERROR_CODE => v(&self.error_code.to_le_bytes()),
            object::MODES_OF_OPERATION => v(&self.mode.to_le_bytes()),
            object::MODES_DISPLAY => v(&self.mode.to_le_bytes()),
            object::POSITION_ACTUAL => v(&self.position.to_le_bytes()),
            object::VELOCITY_ACTUAL => v(&self.velocity.to_le_bytes()),
            object::TARGET_VELOCITY => v(&self.target_velocity.to_le_bytes()),
            _ => None,
        }
    }

    pub(super) fn read(&self, index: u16, sub: u8) -> Result<Str, SdoAbortCode> {
        let n = |b: &[u8]| Ok(Str::new(b));
        let timer = transmit_or(self.rpdo_event_timer);
        let pdo = |p: &Pdo, transmit: bool| -> Result<Str, SdoAbortCode> {
            match sub {
                0 if transmit || timer(false) => n(&[5]),
                0 => n(&[2]),
                1 => n(&p.comm.cob_id.to_le_bytes()),
                2 => n(&[p.comm.transmission_type]),
                3 if transmit => n(&p.comm.inhibit_time.to_le_bytes()),
                5 if timer(transmit) => n(&p.comm.event_timer.to_le_bytes()),
                _ => Err(SdoAbortCode::NO_SUBINDEX),
            }
        };
        let map = |p: &Pdo| -> Result<Str, SdoAbortCode> {
            match sub {
                0 => n(&[p.map.count]),
                1..=8 => n(&p.map.entries[usize::from(sub) - 1].to_le_bytes()),
                _ => Err(SdoAbortCode::NO_SUBINDEX),
            }
        };
        match index {
            0x1000 if sub == 0 => n(&self.device_type.to_le_bytes()),
            0x1001 if sub == 0 => n(&[self.error_register]),
            0x1008 if sub == 0 => Ok(self.cfg_name),
            0x1017 if sub == 0 => n(&self.heartbeat_ms.to_le_bytes()),
            0x1016 if self.consumer_entries > 0 => match sub {
                0 => n(&[self.consumer_entries]),
                k if k <= self.consumer_entries => {
                    n(&self.consumer[usize::from(k) - 1].to_le_bytes())
                }
                _ => Err(SdoAbortCode::NO_SUBINDEX),
            },
            object::ABORT_CONNECTION_OPTION if sub == 0 => n(&self.abort_connection.to_le_bytes()),
            0x1018 => match sub {
                0 => n(&[4]),
                1 => n(&0x0000_0F0Fu32.to_le_bytes()),
                2 => n(&0x0000_0402u32.to_le_bytes()),
                3 => n(&1u32.to_le_bytes()),
                4 => n(&u32::from(self.node.get()).to_le_bytes()),
                _ => Err(SdoAbortCode::NO_SUBINDEX),
            },
            0x1400 | 0x1401 => pdo(&self.rpdo[usize::from(index - 0x1400)], false),
            0x1600 | 0x1601 => map(&self.rpdo[usize::from(index - 0x1600)]),
            0x1800 | 0x1801 => pdo(&self.tpdo[usize::from(index - 0x1800)], true),
            0x1A00 | 0x1A01 => map(&self.tpdo[usize::from(index - 0x1A00)]),
            0x2000 if sub == 0 => Ok(self.label),
            object::QUICK_STOP_OPTION if sub == 0 => n(&self.quick_stop_option.to_le_bytes()),
            0x1000
            | 0x1001
            | 0x1008
            | 0x1017
            | 0x2000
            | object::QUICK_STOP_OPTION
            | object::ABORT_CONNECTION_OPTION => Err(SdoAbortCode::NO_SUBINDEX),
            _ => match self.mappable(index, sub) {
                Some((v, len)) => n(&v[..len]),
                None if self.mappable(index, 0).is_some() => Err(SdoAbortCode::NO_SUBINDEX),
                None => Err(SdoAbortCode::NO_OBJECT),
            },
        }
    }

    /// Writes `data` to `index:sub` (an SDO download, expedited or segmented).
    pub(super) fn write(
        &mut self,
        index: u16,
        sub: u8,
        data: &[u8],
        now: Timestamp,
        out: Out<'_>,
    ) -> Result<(), SdoAbortCode> {
        match (index, sub) {
            (0x1000 | 0x1001 | 0x1008 | 0x1018, _)
            | (object::STATUSWORD | object::MODES_DISPLAY | object::POSITION_ACTUAL, 0)
            | (object::VELOCITY_ACTUAL | object::ERROR_CODE, 0) => match self.read(index, sub) {
                Err(e) => Err(e),
                Ok(_) => Err(SdoAbortCode::READ_ONLY),
            },
            (0x1017, 0) => {
                self.heartbeat_ms = u16_of(data)?;
                self.next_heartbeat = now;
                Ok(())
            }
            (0x1016, 0) if self.consumer_entries > 0 => Err(SdoAbortCode::READ_ONLY),
            (0x1016, k) if self.consumer_entries > 0 && k <= self.consumer_entries => {
                let v = u32_of(data)?;
                let i = usize::from(k) - 1;
                self.consumer[i] = v;
                // Timing starts again at the producer's next heartbeat.
                self.consumer_last[i] = None;
                Ok(())
            }
            (object::ABORT_CONNECTION_OPTION, 0) => {
                self.abort_connection = u16_of(data)? as i16;
                Ok(())
            }
            (0x1400 | 0x1401 | 0x1800 | 0x1801, _) => self.write_pdo_comm(index, sub, data),
            (0x1600 | 0x1601 | 0x1A00 | 0x1A01, _) => self.write_pdo_mapping(index, sub, data),
            (0x2000, 0) => {
                if data.len() > STRING_MAX {
                    return Err(SdoAbortCode(0x0607_0012));
                }
                self.label = Str::new(data);
                Ok(())
            }
            (object::CONTROLWORD, 0) => {
                let cw = u16_of(data)?;
                self.apply_controlword(cw, out);
                Ok(())
            }
            (object::TARGET_VELOCITY, 0) => {
                self.target_velocity = u32_of(data)? as i32;
                self.update_velocity();
                Ok(())
            }
            (object::MODES_OF_OPERATION, 0) => {
                check_len(data, 1)?;
                self.mode = data[0] as i8;
                self.update_velocity();
                Ok(())
            }
            (object::QUICK_STOP_OPTION, 0) => {
                self.quick_stop_option = u16_of(data)? as i16;
                Ok(())
            }
            (
                0x2000 | object::CONTROLWORD | object::TARGET_VELOCITY | object::MODES_OF_OPERATION,
                _,
            )
            | (object::QUICK_STOP_OPTION | 0x1017, _) => Err(SdoAbortCode::NO_SUBINDEX),
            _ => match self.read(index, sub) {
                Err(e) => Err(e),
                Ok(_) => Err(SdoAbortCode::READ_ONLY),
            },
        }
    }

    /// 0x1400/0x1401 (RPDO) and 0x1800/0x1801 (TPDO) communication parameters.
    fn write_pdo_comm(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbortCode> {
        let transmit = index >= 0x1800;
        let p = if transmit {
            &mut self.tpdo[usize::from(index - 0x1800)]
        } else {
            &mut self.rpdo[usize::from(index - 0x1400)]
        };
        match sub {
            0 => Err(SdoAbortCode::READ_ONLY),
            1 => {
                let v = u32_of(data)?;
                let enabling = v & 0x8000_0000 == 0;
                let valid_now = p.comm.cob_id & 0x8000_0000 == 0;
                // CiA 301: the COB-ID of a valid PDO cannot change.
                if enabling && valid_now && (v & 0x7FF) != (p.comm.cob_id & 0x7FF) {
                    return Err(SdoAbortCode::INVALID_VALUE);
                }
                if v & 0x2000_0000 != 0 || (v & 0x7FF) == 0 {
                    return Err(SdoAbortCode::INVALID_VALUE);
                }
                p.comm.cob_id = v;
                Ok(())
            }
            2 => {
                check_len(data, 1)?;
                p.comm.transmission_type = data[0];
                Ok(())
            }
            3 if transmit => {
                let v = u16_of(data)?;
                if p.comm.cob_id & 0x8000_0000 == 0 {
                    return Err(SdoAbortCode::INVALID_VALUE);
                }
                p.comm.inhibit_time = v;
                Ok(())
            }
            5 if transmit || self.rpdo_event_timer => {
                p.comm.event_timer = u16_of(data)?;
                Ok(())
            }
            _ => Err(SdoAbortCode::NO_SUBINDEX),
        }
    }

    /// 0x1600/0x1601 (RPDO) and 0x1A00/0x1A01 (TPDO) mappings, with the CiA 301 rules: the
    /// PDO must be disabled, entries change only while sub 0 is zero, only mappable objects.
    fn write_pdo_mapping(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbortCode> {
        let transmit = index >= 0x1A00;
        let i = usize::from(index & 0xFF);
        let cur = if transmit { self.tpdo[i] } else { self.rpdo[i] };
        if sub > 8 {
            return Err(SdoAbortCode::NO_SUBINDEX);
        }
        if self.fixed_mappings[usize::from(transmit) * 2 + i].is_some() {
            return Err(SdoAbortCode::READ_ONLY);
        }
        if cur.comm.cob_id & 0x8000_0000 == 0 {
            // Mapping changes need the PDO disabled first.
            return Err(SdoAbortCode::PARAMETER_INCOMPATIBLE);
        }
        let mut map = cur.map;
        if sub == 0 {
            check_len(data, 1)?;
            let count = data[0];
            if count > 8 {
                return Err(SdoAbortCode::PDO_TOO_LONG);
            }
            let mut bytes = 0usize;
            for &e in &map.entries[..usize::from(count)] {
                let entry = PdoEntry::decode(e);
                match self.mappable(entry.index, entry.sub) {
                    Some((_, l)) if l * 8 == usize::from(entry.bits) => bytes += l,
                    _ => return Err(SdoAbortCode::NOT_MAPPABLE),
                }
            }
            if bytes > 8 {
                return Err(SdoAbortCode::PDO_TOO_LONG);
            }
            map.count = count;
        } else {
            let v = u32_of(data)?;
            if map.count != 0 {
                return Err(SdoAbortCode::PARAMETER_INCOMPATIBLE);
            }
            let entry = PdoEntry::decode(v);
            let writable_rx = matches!(
                entry.index,
                object::CONTROLWORD | object::TARGET_VELOCITY | object::MODES_OF_OPERATION
            );
            match self.mappable(entry.index, entry.sub) {
                Some((_, l)) if l * 8 == usize::from(entry.bits) && (transmit || writable_rx) => {}
                _ => return Err(SdoAbortCode::NOT_MAPPABLE),
            }
            map.entries[usize::from(sub) - 1] = v;
        }
        let pdo: &mut Pdo = if transmit {
            &mut self.tpdo[i]
        } else {
            &mut self.rpdo[i]
        };
        pdo.map = map;
        Ok(())
    }
}

/// Whether sub-index 5 exists: always for a TPDO, for an RPDO when the drive has it.
fn transmit_or(rpdo_has_it: bool) -> impl Fn(bool) -> bool {
    move |transmit| transmit || rpdo_has_it
}

fn check_len(data: &[u8], want: usize) -> Result<(), SdoAbortCode> {
    if data.len() == want {
        Ok(())
    } else {
        Err(SdoAbortCode::LENGTH_MISMATCH)
    }
}

fn u16_of(data: &[u8]) -> Result<u16, SdoAbortCode> {
    check_len(data, 2)?;
    Ok(u16::from_le_bytes([data[0], data[1]]))
}

fn u32_of(data: &[u8]) -> Result<u32, SdoAbortCode> {
    check_len(data, 4)?;
    Ok(u32::from_le_bytes([data[0], data[1], data[2], data[3]]))
}
