//! The bring-up and supervision of the drives: SDO progress through each drive's plan (with the
//! fallbacks for what real object dictionaries lack), the enable sequence, and the per-drive
//! checks (heartbeat, process data, state) of every step.
//!
//! # Optional objects and fixed mappings
//!
//! An abort "object does not exist" (0x06020000) or "sub-index does not exist" (0x06090011) on
//! an optional object is a capability the drive lacks, recorded in its
//! [`DriveCapabilities`](crate::cia402::DriveCapabilities) and counted
//! (`optional_absent`), not a failure:
//!
//! | object                  | without it                                                     |
//! |-------------------------|----------------------------------------------------------------|
//! | 0x1008 name             | no name                                                        |
//! | 0x1017 producer heartbeat | the drive is watched by its PDO timeout only                 |
//! | 0x1016 consumer         | the drive does not watch the master's heartbeat                 |
//! | 0x1400:05 RPDO deadline | the drive relies on the heartbeat consumer to notice a dead host |
//! | 0x1800:03 inhibit time  | none                                                           |
//! | 0x1800:05 event timer   | with SYNC: synchronous TPDOs; without: an error naming it       |
//! | 0x606C in TPDO2         | (not mappable) the velocity is derived from the position        |
//!
//! A mapping write refused as read-only (0x06010002, 0x06010000, 0x0800002x) is a fixed
//! mapping: the bring-up reads it back and uses it when it carries what is needed (RPDO:
//! controlword and target velocity, in any order, possibly with the mode of operation; TPDOs
//! together: statusword and position actual), otherwise an error names the object it lacks.

use crate::can::CanBus;
use crate::canopen::cob::{PROFILE_402, encode_nmt};
use crate::canopen::pdo::{COB_ID_INVALID, PdoEntry, PdoMapping};
use crate::canopen::sdo::{SDO_BUFFER, SdoAbortCode, SdoError, SdoProgress};
use crate::cia402::drive::{ConsumerMissing, HostWatchdog, NAME_MAX, Phase, Stage};
use crate::cia402::plan::{Slot, Step};
use crate::cia402::state::{MODE_PROFILE_VELOCITY, State, command, enable_controlword, object};
use crate::error::BaseIoError;
use crate::time::Timestamp;

use super::Cia402Base;

/// What the current step asks for next.
enum Req {
    Upload(u16, u8),
    Download(u16, u8, u32, u8),
    Nmt(crate::canopen::nmt::NmtCommand),
    /// The step is complete without (further) transfers.
    Next,
}

/// An abort meaning the object or sub-index does not exist.
fn absent(code: SdoAbortCode) -> bool {
    code == SdoAbortCode::NO_OBJECT || code == SdoAbortCode::NO_SUBINDEX
}

/// An abort meaning the object cannot be written (a fixed PDO).
fn refused(code: SdoAbortCode) -> bool {
    code == SdoAbortCode::READ_ONLY
        || code == SdoAbortCode::UNSUPPORTED_ACCESS
        || (0x0800_0020..=0x0800_0022).contains(&code.0)
}

fn le_u32(data: &[u8]) -> u32 {
    let mut b = [0u8; 4];
    let n = data.len().min(4);
    b[..n].copy_from_slice(&data[..n]);
    u32::from_le_bytes(b)
}

fn ms16(d: std::time::Duration) -> u32 {
    u32::from(u16::try_from(d.as_millis()).unwrap_or(u16::MAX))
}

impl<B: CanBus> Cia402Base<B> {
    pub(super) fn on_sdo(
        &mut self,
        i: usize,
        p: SdoProgress,
        now: Timestamp,
    ) -> Result<(), BaseIoError> {
        match p {
            SdoProgress::Ignored => {
                self.can.frames_ignored += 1;
                Ok(())
            }
            SdoProgress::Send(f) => {
                self.send(&f)?;
                Ok(())
            }
            SdoProgress::Done => {
                self.can.sdo_transfers += 1;
                let mut data = [0u8; SDO_BUFFER];
                let d = self.drives[i].sdo.data();
                let n = d.len();
                data[..n].copy_from_slice(d);
                let (index, sub) = self.drives[i].sdo.object();
                let node = self.drives[i].id.get();
                self.complete(i, Ok(&data[..n])).map_err(|e| {
                    e.unwrap_or(BaseIoError::Sdo {
                        node,
                        error: SdoError::Protocol {
                            index,
                            sub,
                            command: 0,
                        },
                    })
                })?;
                self.advance_plan(i, now)
            }
            SdoProgress::Failed { error, abort } => {
                if let Some(a) = abort {
                    self.send(&a)?;
                }
                match error {
                    SdoError::Abort { code, .. } => {
                        self.can.sdo_aborts += 1;
                        match self.complete(i, Err(code)) {
                            Ok(()) => self.advance_plan(i, now),
                            Err(None) => Err(BaseIoError::Sdo {
                                node: self.drives[i].id.get(),
                                error,
                            }),
                            Err(Some(e)) => Err(e),
                        }
                    }
                    SdoError::Timeout { .. } => {
                        self.can.sdo_timeouts += 1;
                        Err(BaseIoError::Sdo {
                            node: self.drives[i].id.get(),
                            error,
                        })
                    }
                    _ => Err(BaseIoError::Sdo {
                        node: self.drives[i].id.get(),
                        error,
                    }),
                }
            }
        }
    }

    fn next_step(&mut self, i: usize) {
        let d = &mut self.drives[i];
        d.step += 1;
        d.phase = Phase::Start;
        d.scratch_len = 0;
        d.pdo_disabled = false;
    }

    fn note_absent(&mut self, i: usize, what: &str) {
        self.can.optional_absent += 1;
        let node = self.drives[i].id;
        tracing::info!(device = %self.device, %node, "optional {what} absent");
    }

    /// The phase after the transmission type (TPDOs: inhibit time; then the event timer).
    fn after_tx_type(&self, i: usize, slot: Slot) -> Phase {
        let d = &self.drives[i];
        if !slot.is_receive() && d.hints.inhibit[slot as usize] != Some(false) {
            Phase::Inhibit
        } else {
            Phase::Timer
        }
    }

    /// The mapping phase: read back a fixed one, or write ours.
    fn mapping_phase(&self, i: usize, slot: Slot) -> Phase {
        if self.drives[i].hints.fixed_mapping[slot as usize] {
            Phase::ReadCount
        } else {
            Phase::MapClear
        }
    }

    /// The event timer this slot asks for (0: none).
    fn timer_value(&self, slot: Slot) -> u32 {
        if slot.is_receive() {
            ms16(self.cfg.rpdo_deadline)
        } else if self.cfg.sync_enabled() {
            0
        } else {
            ms16(self.cfg.tpdo_period)
        }
    }

    /// What the step of drive `i` asks for now (and the phase it moves to).
    fn request(&mut self, i: usize) -> Result<Req, BaseIoError> {
        let master = u32::from(self.cfg.master_node);
        let d = &self.drives[i];
        let node = d.id.get();
        let step = d.plan.steps[d.step];
        let phase = d.phase;
        let req = match (step, phase) {
            (Step::Nmt(cmd), _) => return Ok(Req::Nmt(cmd)),
            (Step::DeviceType, _) => Req::Upload(0x1000, 0),
            (Step::Name, _) => Req::Upload(0x1008, 0),
            (Step::ProducerHeartbeat, _) => {
                Req::Download(0x1017, 0, ms16(self.cfg.heartbeat_period), 2)
            }
            (Step::Consumer, Phase::Start | Phase::ConsumerCount) => {
                self.drives[i].phase = Phase::ConsumerCount;
                return Ok(Req::Upload(0x1016, 0));
            }
            (Step::Consumer, Phase::ConsumerEntry(k)) => Req::Upload(0x1016, k),
            (Step::Consumer, Phase::ConsumerWrite(k)) => {
                Req::Download(0x1016, k, (master << 16) | ms16(self.cfg.consumer_time), 4)
            }
            (Step::Pdo(slot), Phase::Start) => {
                let next = if d.hints.fixed_cob[slot as usize] {
                    Phase::ReadCob
                } else {
                    Phase::Disable
                };
                self.drives[i].phase = next;
                return self.request(i);
            }
            (Step::Pdo(slot), Phase::Disable) => Req::Download(
                slot.comm(),
                1,
                COB_ID_INVALID | u32::from(d.cobs[slot as usize]),
                4,
            ),
            (Step::Pdo(slot), Phase::TxType) => {
                let tt = match (slot.is_receive(), self.cfg.sync_enabled()) {
                    (_, false) => 255,
                    (true, true) => 1,
                    (false, true) => self.cfg.sync_tx_every,
                };
                Req::Download(slot.comm(), 2, u32::from(tt), 1)
            }
            (Step::Pdo(slot), Phase::Inhibit) => Req::Download(slot.comm(), 3, 0, 2),
            (Step::Pdo(slot), Phase::Timer) => {
                let v = self.timer_value(slot);
                if v == 0 {
                    self.drives[i].phase = self.mapping_phase(i, slot);
                    return self.request(i);
                }
                if d.hints.event_timer[slot as usize] == Some(false) {
                    // Known from the EDS: act on the absence without asking.
                    self.timer_absent(i, slot)?;
                    self.drives[i].phase = self.mapping_phase(i, slot);
                    return self.request(i);
                }
                Req::Download(slot.comm(), 5, v, 2)
            }
            (Step::Pdo(slot), Phase::MapClear) => Req::Download(slot.map(), 0, 0, 1),
            (Step::Pdo(slot), Phase::MapEntry(k)) => {
                let e = slot.wanted()[usize::from(k) - 1];
                Req::Download(slot.map(), k, e.encode(), 4)
            }
            (Step::Pdo(slot), Phase::MapCount) => {
                Req::Download(slot.map(), 0, slot.wanted().len() as u32, 1)
            }
            (Step::Pdo(slot), Phase::Enable) => {
                Req::Download(slot.comm(), 1, u32::from(d.cobs[slot as usize]), 4)
            }
            (Step::Pdo(slot), Phase::ReadCob) => Req::Upload(slot.comm(), 1),
            (Step::Pdo(slot), Phase::ReadCount) => Req::Upload(slot.map(), 0),
            (Step::Pdo(slot), Phase::ReadEntry(k)) => Req::Upload(slot.map(), k),
            (Step::CheckMappings, _) => {
                self.check_mappings(i)?;
                return Ok(Req::Next);
            }
            (Step::Mode, _) => Req::Download(
                object::MODES_OF_OPERATION,
                0,
                u32::from(MODE_PROFILE_VELOCITY as u8),
                1,
            ),
            (Step::TargetZero, _) => Req::Download(object::TARGET_VELOCITY, 0, 0, 4),
            (step, phase) => {
                // Each step sets only its own phases: this cannot happen.
                tracing::error!(node, ?step, ?phase, "bring-up step in a foreign phase");
                return Err(BaseIoError::EnableTimeout {
                    node,
                    statusword: 0,
                });
            }
        };
        if self.drives[i].phase == Phase::Start {
            self.drives[i].phase = Phase::Single;
        }
        Ok(req)
    }

    /// A TPDO (or the RPDO deadline) without event timer.
    fn timer_absent(&mut self, i: usize, slot: Slot) -> Result<(), BaseIoError> {
        let node = self.drives[i].id.get();
        if slot.is_receive() {
            self.drives[i].caps.rpdo_deadline_absent = true;
            self.note_absent(i, "RPDO deadline (0x1400:05)");
            Ok(())
        } else if self.cfg.sync_enabled() {
            self.drives[i].caps.tpdo_timer_absent = true;
            self.note_absent(i, "TPDO event timer");
            Ok(())
        } else {
            Err(BaseIoError::PdoNoEventTimer {
                node,
                pdo: slot.comm(),
            })
        }
    }

    /// Uses the mapping read back into the scratch for `slot`, or says why it cannot.
    fn use_read_mapping(&mut self, i: usize, slot: Slot) -> Result<(), BaseIoError> {
        let d = &self.drives[i];
        let node = d.id.get();
        let pdo = slot.map();
        let raw = &d.scratch[..usize::from(d.scratch_len)];
        let mut entries = [PdoEntry::default(); 8];
        for (k, &v) in raw.iter().enumerate() {
            let e = PdoEntry::decode(v);
            let known_rx = matches!(
                e.index,
                object::CONTROLWORD | object::TARGET_VELOCITY | object::MODES_OF_OPERATION
            );
            if slot.is_receive() && !known_rx {
                return Err(BaseIoError::PdoMappingUnusable {
                    node,
                    pdo,
                    entry: v,
                });
            }
            entries[k] = e;
        }
        let m = PdoMapping::new(&entries[..raw.len()]).map_err(|_| {
            let bad = raw
                .iter()
                .copied()
                .find(|&v| {
                    let b = v & 0xFF;
                    b == 0 || b > 32 || b % 8 != 0
                })
                .unwrap_or_else(|| raw.last().copied().unwrap_or(0));
            BaseIoError::PdoMappingUnusable {
                node,
                pdo,
                entry: bad,
            }
        })?;
        if slot.is_receive() {
            for needed in [object::CONTROLWORD, object::TARGET_VELOCITY] {
                if !m.entries().iter().any(|e| e.index == needed) {
                    return Err(BaseIoError::PdoMappingLacks {
                        node,
                        pdo,
                        object: needed,
                    });
                }
            }
        }
        self.can.fixed_mappings += 1;
        let d = &mut self.drives[i];
        d.caps.mappings[slot as usize] = m;
        d.caps.fixed_mapping[slot as usize] = true;
        tracing::info!(device = %self.device, node, "{}: fixed mapping 0x{pdo:04X} read back and used", slot.name());
        Ok(())
    }

    fn check_mappings(&mut self, i: usize) -> Result<(), BaseIoError> {
        let d = &self.drives[i];
        let node = d.id.get();
        let carried = |index: u16| {
            [Slot::Tpdo1, Slot::Tpdo2].iter().any(|&s| {
                d.caps.mappings[s as usize]
                    .entries()
                    .iter()
                    .any(|e| e.index == index)
            })
        };
        for needed in [object::STATUSWORD, object::POSITION_ACTUAL] {
            if !carried(needed) {
                return Err(BaseIoError::PdoMappingLacks {
                    node,
                    pdo: Slot::Tpdo1.map(),
                    object: needed,
                });
            }
        }
        let measured = carried(object::VELOCITY_ACTUAL);
        let watchdog = d.caps.host_watchdog();
        self.drives[i].caps.velocity_measured = measured;
        if watchdog == HostWatchdog::None {
            tracing::warn!(
                device = %self.device,
                node,
                "the drive cannot notice a dead host: it has no RPDO deadline (0x1400:05) and no \
                 heartbeat consumer (0x1016) watching the master"
            );
        }
        Ok(())
    }

    /// The SDO of the current step finished (`Ok(data)`) or was aborted (`Err(code)`). Moves
    /// the step on. `Err(None)`: the abort is a failure of the transfer itself; `Err(Some(e))`:
    /// another failure.
    fn complete(
        &mut self,
        i: usize,
        r: Result<&[u8], SdoAbortCode>,
    ) -> Result<(), Option<BaseIoError>> {
        let d = &self.drives[i];
        let node = d.id.get();
        let step = d.plan.steps[d.step];
        let phase = d.phase;
        match (step, phase, r) {
            (Step::DeviceType, _, Ok(data)) => {
                let t = le_u32(data);
                self.drives[i].device_type = Some(t);
                if t & 0xFFFF != u32::from(PROFILE_402) {
                    return Err(Some(BaseIoError::WrongDevice {
                        node,
                        device_type: t,
                    }));
                }
                self.next_step(i);
            }
            (Step::Name, _, Ok(data)) => {
                let d = &mut self.drives[i];
                let end = data.iter().position(|&b| b == 0).unwrap_or(data.len());
                let n = end.min(NAME_MAX);
                d.name[..n].copy_from_slice(&data[..n]);
                d.name_len = n as u8;
                self.next_step(i);
            }
            // A drive without a name (0x1008 absent, or an abort of its own) is fine.
            (Step::Name, _, Err(code)) => {
                if absent(code) {
                    self.note_absent(i, "device name (0x1008)");
                }
                self.next_step(i);
            }
            (Step::ProducerHeartbeat, _, Ok(_)) => {
                self.drives[i].caps.heartbeat_producer = true;
                self.next_step(i);
            }
            (Step::ProducerHeartbeat, _, Err(code)) if absent(code) => {
                self.note_absent(i, "producer heartbeat (0x1017)");
                self.next_step(i);
            }
            (Step::Consumer, Phase::ConsumerCount, Ok(data)) => {
                let n = data.first().copied().unwrap_or(0);
                if n == 0 {
                    self.drives[i].caps.consumer_missing = Some(ConsumerMissing::NoObject);
                    self.note_absent(i, "heartbeat consumer (0x1016 has no entry)");
                    self.next_step(i);
                } else {
                    let d = &mut self.drives[i];
                    d.scratch_len = n;
                    d.phase = Phase::ConsumerEntry(1);
                }
            }
            (Step::Consumer, Phase::ConsumerCount, Err(code)) if absent(code) => {
                self.drives[i].caps.consumer_missing = Some(ConsumerMissing::NoObject);
                self.note_absent(i, "heartbeat consumer (0x1016)");
                self.next_step(i);
            }
            (Step::Consumer, Phase::ConsumerEntry(k), Ok(data)) => {
                let v = le_u32(data);
                let (producer, ms) = ((v >> 16) & 0xFF, v & 0xFFFF);
                let d = &mut self.drives[i];
                if producer == u32::from(self.cfg.master_node) || producer == 0 || ms == 0 {
                    d.phase = Phase::ConsumerWrite(k);
                } else if k < d.scratch_len {
                    d.phase = Phase::ConsumerEntry(k + 1);
                } else {
                    d.caps.consumer_missing = Some(ConsumerMissing::AllUsed { entries: k });
                    tracing::warn!(device = %self.device, node, "every entry of 0x1016 watches another producer: the master's heartbeat is not watched");
                    self.next_step(i);
                }
            }
            (Step::Consumer, Phase::ConsumerEntry(k), Err(code)) if absent(code) => {
                // Fewer entries than sub-index 0 says: the ones there are all in use.
                self.drives[i].caps.consumer_missing =
                    Some(ConsumerMissing::AllUsed { entries: k - 1 });
                self.next_step(i);
            }
            (Step::Consumer, Phase::ConsumerWrite(k), Ok(_)) => {
                let ms = ms16(self.cfg.consumer_time) as u16;
                let d = &mut self.drives[i];
                d.caps.consumer = Some((k, ms));
                d.caps.consumer_missing = None;
                self.next_step(i);
            }
            (Step::Consumer, Phase::ConsumerWrite(_), Err(code)) => {
                self.drives[i].caps.consumer_missing =
                    Some(ConsumerMissing::Refused { code: code.0 });
                tracing::warn!(device = %self.device, node, "the drive refused to watch the master's heartbeat ({code})");
                self.next_step(i);
            }
            (Step::Pdo(slot), phase, r) => return self.complete_pdo(i, node, slot, phase, r),
            (Step::Mode | Step::TargetZero, _, Ok(_)) => self.next_step(i),
            _ => return Err(None),
        }
        Ok(())
    }

    /// [`Self::complete`] of a PDO configuration or read-back step.
    fn complete_pdo(
        &mut self,
        i: usize,
        node: u8,
        slot: Slot,
        phase: Phase,
        r: Result<&[u8], SdoAbortCode>,
    ) -> Result<(), Option<BaseIoError>> {
        match (phase, r) {
            (Phase::Disable, Ok(_)) => {
                let d = &mut self.drives[i];
                d.pdo_disabled = true;
                d.phase = Phase::TxType;
            }
            (Phase::Disable, Err(code)) if refused(code) => {
                self.drives[i].phase = Phase::ReadCob;
            }
            (Phase::TxType, Ok(_)) => {
                self.drives[i].phase = self.after_tx_type(i, slot);
            }
            (Phase::Inhibit, r) => {
                if let Err(code) = r {
                    if !absent(code) {
                        return Err(None);
                    }
                    self.note_absent(i, "TPDO inhibit time");
                }
                self.drives[i].phase = Phase::Timer;
            }
            (Phase::Timer, r) => {
                match r {
                    Ok(_) if slot.is_receive() => {
                        self.drives[i].caps.rpdo_deadline_ms =
                            Some(ms16(self.cfg.rpdo_deadline) as u16);
                    }
                    Ok(_) => {}
                    Err(code) if absent(code) => self.timer_absent(i, slot).map_err(Some)?,
                    Err(_) => return Err(None),
                }
                self.drives[i].phase = self.mapping_phase(i, slot);
            }
            (Phase::MapClear, Ok(_)) => {
                self.drives[i].phase = Phase::MapEntry(1);
            }
            (Phase::MapClear, Err(code)) if refused(code) => {
                self.drives[i].phase = Phase::ReadCount;
            }
            (Phase::MapEntry(k), Ok(_)) => {
                self.drives[i].phase = if usize::from(k) < slot.wanted().len() {
                    Phase::MapEntry(k + 1)
                } else {
                    Phase::MapCount
                };
            }
            (Phase::MapEntry(_), Err(SdoAbortCode::NOT_MAPPABLE)) if slot == Slot::Tpdo2 => {
                // The velocity actual cannot be mapped: TPDO2 stays disabled, the velocity is
                // derived from the position.
                let d = &mut self.drives[i];
                d.caps.mappings[Slot::Tpdo2 as usize] = PdoMapping::default();
                self.note_absent(i, "mappable velocity actual (0x606C)");
                self.next_step(i);
            }
            (Phase::MapCount, Ok(_)) => {
                self.drives[i].phase = Phase::Enable;
            }
            (Phase::Enable, Ok(_)) => self.next_step(i),
            (Phase::ReadCob, Ok(data)) => {
                let v = le_u32(data);
                let d = &mut self.drives[i];
                d.cobs[slot as usize] = (v & 0x7FF) as u16;
                if v & COB_ID_INVALID != 0 {
                    // A fixed and disabled PDO: TPDO2 is not needed, the others are.
                    if slot == Slot::Tpdo2 {
                        d.caps.mappings[slot as usize] = PdoMapping::default();
                        self.next_step(i);
                    } else {
                        return Err(Some(BaseIoError::PdoMappingLacks {
                            node,
                            pdo: slot.map(),
                            object: slot.wanted()[0].index,
                        }));
                    }
                } else {
                    d.phase = Phase::ReadCount;
                }
            }
            (Phase::ReadCount, Ok(data)) => {
                let n = data.first().copied().unwrap_or(0);
                if n > 8 {
                    return Err(Some(BaseIoError::PdoMappingUnusable {
                        node,
                        pdo: slot.map(),
                        entry: u32::from(n),
                    }));
                }
                let d = &mut self.drives[i];
                d.scratch_len = n;
                if n == 0 {
                    self.finish_read_mapping(i, slot).map_err(Some)?;
                } else {
                    d.phase = Phase::ReadEntry(1);
                }
            }
            (Phase::ReadEntry(k), Ok(data)) => {
                let d = &mut self.drives[i];
                d.scratch[usize::from(k) - 1] = le_u32(data);
                if k < d.scratch_len {
                    d.phase = Phase::ReadEntry(k + 1);
                } else {
                    self.finish_read_mapping(i, slot).map_err(Some)?;
                }
            }
            _ => return Err(None),
        }
        Ok(())
    }

    fn finish_read_mapping(&mut self, i: usize, slot: Slot) -> Result<(), BaseIoError> {
        if self.drives[i].scratch_len == 0 && slot == Slot::Tpdo2 {
            self.drives[i].caps.mappings[slot as usize] = PdoMapping::default();
        } else {
            self.use_read_mapping(i, slot)?;
        }
        let d = &mut self.drives[i];
        if d.pdo_disabled {
            d.phase = Phase::Enable;
        } else {
            self.next_step(i);
        }
        Ok(())
    }

    /// Sends the next steps of drive `i`'s plan (NMT commands need no answer; an SDO step
    /// waits for its response).
    pub(super) fn advance_plan(&mut self, i: usize, now: Timestamp) -> Result<(), BaseIoError> {
        loop {
            let d = &mut self.drives[i];
            if d.stage != Stage::Configuring || !d.sdo.is_idle() {
                return Ok(());
            }
            if d.step >= d.plan.len {
                d.stage = Stage::Enabling { since: now };
                d.started_at = now;
                d.tpdo_at = now;
                d.sent = None;
                return Ok(());
            }
            let id = d.id;
            let frame = match self.request(i)? {
                Req::Nmt(cmd) => {
                    self.next_step(i);
                    self.can.nmt_sent += 1;
                    let f = encode_nmt(cmd, Some(id));
                    self.send(&f)?;
                    continue;
                }
                Req::Next => {
                    self.next_step(i);
                    continue;
                }
                Req::Upload(index, sub) => self.drives[i].sdo.upload(index, sub, now),
                Req::Download(index, sub, value, size) => {
                    let b = value.to_le_bytes();
                    self.drives[i].sdo.download(
                        index,
                        sub,
                        &b[..usize::from(size.clamp(1, 4))],
                        now,
                    )
                }
            };
            match frame {
                Ok(f) => {
                    self.send(&f)?;
                    return Ok(());
                }
                Err(error) => {
                    return Err(BaseIoError::Sdo {
                        node: id.get(),
                        error,
                    });
                }
            }
        }
    }

    pub(super) fn check_drive(&mut self, i: usize, now: Timestamp) -> Result<(), BaseIoError> {
        let node = self.drives[i].id.get();
        if self.drives[i].hb.check(now) {
            self.can.heartbeat_lost += 1;
            self.stats.stale += 1;
            return Err(BaseIoError::HeartbeatLost { node });
        }
        if let Some(p) = self.drives[i].sdo.poll(now) {
            self.on_sdo(i, p, now)?;
        }
        let d = &mut self.drives[i];
        match d.stage {
            Stage::Configuring => self.advance_plan(i, now)?,
            Stage::Enabling { since } => {
                if let Some(sw) = d.statusword {
                    match State::from_statusword(sw) {
                        Some(State::OperationEnabled) => d.stage = Stage::Enabled,
                        Some(s) => {
                            let cw = enable_controlword(s, d.cw);
                            if cw == command::FAULT_RESET && d.cw != cw {
                                self.can.fault_resets += 1;
                            }
                            d.cw = cw;
                        }
                        None => {}
                    }
                }
                let d = &self.drives[i];
                if d.stage != Stage::Enabled {
                    if now.saturating_since(since) > self.cfg.enable_timeout {
                        let sw = d.statusword.unwrap_or(0);
                        if matches!(
                            State::from_statusword(sw),
                            Some(State::Fault | State::FaultReactionActive)
                        ) {
                            return Err(BaseIoError::DriveFault {
                                node,
                                code: d.last_emcy.map_or(0, |e| e.code),
                            });
                        }
                        return Err(BaseIoError::EnableTimeout {
                            node,
                            statusword: d.statusword.unwrap_or(0),
                        });
                    }
                    if now.saturating_since(d.tpdo_at) > self.cfg.pdo_timeout {
                        self.stats.stale += 1;
                        return Err(BaseIoError::PdoTimeout { node });
                    }
                }
            }
            Stage::Enabled => {
                if let Some(state) = d.nmt_lost {
                    return Err(BaseIoError::NmtStateLost { node, state });
                }
                let sw = d.statusword.unwrap_or(0);
                match State::from_statusword(sw) {
                    Some(State::OperationEnabled) => {}
                    Some(State::Fault | State::FaultReactionActive) => {
                        return Err(BaseIoError::DriveFault {
                            node,
                            code: d.last_emcy.map_or(0, |e| e.code),
                        });
                    }
                    _ => {
                        return Err(BaseIoError::DriveStateLost {
                            node,
                            statusword: sw,
                        });
                    }
                }
                if now.saturating_since(d.tpdo_at) > self.cfg.pdo_timeout {
                    self.stats.stale += 1;
                    return Err(BaseIoError::PdoTimeout { node });
                }
            }
            Stage::Released => {}
        }
        Ok(())
    }
}
