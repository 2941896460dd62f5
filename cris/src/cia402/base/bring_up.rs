//! The bring-up and supervision of the drives: SDO progress through each drive's plan, the
//! enable sequence, and the per-drive checks (heartbeat, process data, state) of every step.

use crate::can::CanBus;
use crate::canopen::cob::{PROFILE_402, encode_nmt};
use crate::canopen::sdo::{SdoError, SdoProgress};
use crate::cia402::drive::{NAME_MAX, Stage};
use crate::cia402::plan::Step;
use crate::cia402::state::{State, command, enable_controlword};
use crate::error::BaseIoError;
use crate::time::Timestamp;

use super::Cia402Base;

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
                let d = &mut self.drives[i];
                let node = d.id.get();
                match d.plan.steps.get(d.step) {
                    Some(Step::ReadDeviceType) => {
                        let data = d.sdo.data();
                        let mut b = [0u8; 4];
                        let n = data.len().min(4);
                        b[..n].copy_from_slice(&data[..n]);
                        let t = u32::from_le_bytes(b);
                        d.device_type = Some(t);
                        if t & 0xFFFF != u32::from(PROFILE_402) {
                            return Err(BaseIoError::WrongDevice {
                                node,
                                device_type: t,
                            });
                        }
                    }
                    Some(Step::ReadName) => {
                        let data = d.sdo.data();
                        let end = data.iter().position(|&b| b == 0).unwrap_or(data.len());
                        let n = end.min(NAME_MAX);
                        d.name[..n].copy_from_slice(&data[..n]);
                        d.name_len = n as u8;
                    }
                    _ => {}
                }
                d.step += 1;
                self.advance_plan(i, now)
            }
            SdoProgress::Failed { error, abort } => {
                if let Some(a) = abort {
                    self.send(&a)?;
                }
                match error {
                    SdoError::Abort { .. } => self.can.sdo_aborts += 1,
                    SdoError::Timeout { .. } => self.can.sdo_timeouts += 1,
                    _ => {}
                }
                let d = &mut self.drives[i];
                // A drive without a name (0x1008 absent) is fine.
                if d.plan.steps.get(d.step) == Some(&Step::ReadName)
                    && matches!(error, SdoError::Abort { .. })
                {
                    d.step += 1;
                    return self.advance_plan(i, now);
                }
                Err(BaseIoError::Sdo {
                    node: d.id.get(),
                    error,
                })
            }
        }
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
            let frame = match d.plan.steps[d.step] {
                Step::Nmt(cmd) => {
                    d.step += 1;
                    self.can.nmt_sent += 1;
                    let f = encode_nmt(cmd, Some(id));
                    self.send(&f)?;
                    continue;
                }
                Step::ReadDeviceType => d.sdo.upload(0x1000, 0, now),
                Step::ReadName => d.sdo.upload(0x1008, 0, now),
                Step::Write(w) => {
                    let (b, n) = w.bytes();
                    d.sdo.download(w.index, w.sub, &b[..n], now)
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
