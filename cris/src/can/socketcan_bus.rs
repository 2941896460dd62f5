//! CAN over a Linux SocketCAN interface (`can0`, `vcan0`), through the `socketcan` crate.

use std::io;

use socketcan::{CanSocket, EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions, StandardId};

use crate::can::bus::{CanBus, CanStats};
use crate::can::frame::{CanFrame, CanId};
use crate::error::{DeviceError, LinkIoError};
use crate::lock::{LockFile, lock_can_interface};

/// The size of a `struct can_frame` on the socket, counted as bytes received and sent.
const WIRE_FRAME: u64 = 16;

/// Reads per [`CanBus::recv`] call at most this many error frames before reporting "nothing
/// now" (so that an error storm cannot hold the caller).
const MAX_ERROR_FRAMES_PER_RECV: usize = 16;

/// A raw CAN socket bound to one interface, non-blocking, receiving error frames (counted:
/// `error_frames`, `bus_off`). The interface's bitrate is the system's business
/// (`ip link set can0 type can bitrate 1000000 && ip link set can0 up`). One driver owns an
/// interface (a lock file in the runtime directory, see [`crate::lock`]); a second one is
/// refused with [`DeviceError::InUse`] naming the first one's pid (listeners such as `candump`
/// are not affected).
#[derive(Debug)]
pub struct SocketCanBus {
    socket: Option<CanSocket>,
    /// The owner's lock; `None` for a peer opened with [`SocketCanBus::open_as_peer`].
    _lock: Option<LockFile>,
    interface: String,
    name: String,
    stats: CanStats,
}

fn open_socket(interface: &str) -> io::Result<CanSocket> {
    let s = CanSocket::open(interface)?;
    s.set_nonblocking(true)?;
    s.set_error_filter_accept_all()?;
    Ok(s)
}

fn map_io(e: &io::Error) -> Result<bool, LinkIoError> {
    match e.raw_os_error() {
        Some(nix::libc::EAGAIN) | Some(nix::libc::EINTR) => Ok(false),
        Some(nix::libc::ENETDOWN)
        | Some(nix::libc::ENODEV)
        | Some(nix::libc::ENXIO)
        | Some(nix::libc::EBADF) => Err(LinkIoError::Closed),
        Some(errno) => Err(LinkIoError::Os(errno)),
        None if e.kind() == io::ErrorKind::WouldBlock => Ok(false),
        None => Err(LinkIoError::Os(nix::libc::EIO)),
    }
}

impl SocketCanBus {
    /// Opens `interface` (it must exist and be up) as its one owner (the master of the bus).
    /// Cold path.
    pub fn open(interface: &str) -> Result<Self, DeviceError> {
        let name = format!("socketcan:{interface}");
        let lock = lock_can_interface(interface, &name)?;
        Self::open_socket_of(interface, name, Some(lock))
    }

    /// Opens `interface` as one more node on the bus, not its owner: a simulated drive or a
    /// listener beside the master (the drive simulators of `opros-cris-sim` on a vcan). Takes
    /// no lock, so it is neither refused by the owner nor refuses it. Cold path.
    pub fn open_as_peer(interface: &str) -> Result<Self, DeviceError> {
        Self::open_socket_of(interface, format!("socketcan:{interface}"), None)
    }

    fn open_socket_of(
        interface: &str,
        name: String,
        lock: Option<LockFile>,
    ) -> Result<Self, DeviceError> {
        let socket = open_socket(interface).map_err(|cause| DeviceError::Open {
            device: name.clone(),
            cause,
        })?;
        tracing::debug!(device = %name, "CAN socket open");
        Ok(SocketCanBus {
            socket: Some(socket),
            _lock: lock,
            interface: interface.to_owned(),
            name,
            stats: CanStats::default(),
        })
    }

    /// The interface name.
    pub fn interface(&self) -> &str {
        &self.interface
    }
}

fn to_socketcan(frame: &CanFrame) -> Option<socketcan::CanFrame> {
    let id: Id = match frame.id() {
        CanId::Standard(v) => Id::Standard(StandardId::new(v)?),
        CanId::Extended(v) => Id::Extended(ExtendedId::new(v)?),
    };
    if frame.is_remote() {
        socketcan::CanFrame::new_remote(id, usize::from(frame.dlc()))
    } else {
        socketcan::CanFrame::new(id, frame.data())
    }
}

fn from_socketcan(frame: &impl EmbeddedFrame) -> Option<CanFrame> {
    let id = match frame.id() {
        Id::Standard(s) => CanId::Standard(s.as_raw()),
        Id::Extended(e) => CanId::Extended(e.as_raw()),
    };
    if frame.is_remote_frame() {
        CanFrame::remote(id, frame.dlc().min(8) as u8).ok()
    } else {
        CanFrame::new(id, frame.data()).ok()
    }
}

impl CanBus for SocketCanBus {
    fn recv(&mut self) -> Result<Option<CanFrame>, LinkIoError> {
        let Some(socket) = &self.socket else {
            return Err(LinkIoError::Closed);
        };
        for _ in 0..MAX_ERROR_FRAMES_PER_RECV {
            match socket.read_frame() {
                Ok(socketcan::CanFrame::Error(e)) => {
                    self.stats.bytes_received += WIRE_FRAME;
                    self.stats.error_frames += 1;
                    // An error frame's causes (socketcan keeps a few inline; the cold path of
                    // a bus in trouble, not the steady state).
                    let bus_off = e
                        .into_error()
                        .causes()
                        .any(|c| matches!(c, socketcan::ErrorCause::BusOff));
                    if bus_off {
                        self.stats.bus_off += 1;
                    }
                }
                Ok(f) => {
                    self.stats.bytes_received += WIRE_FRAME;
                    self.stats.frames_received += 1;
                    return Ok(from_socketcan(&f));
                }
                Err(e) => {
                    map_io(&e)?;
                    return Ok(None);
                }
            }
        }
        Ok(None)
    }

    fn send(&mut self, frame: &CanFrame) -> Result<bool, LinkIoError> {
        let Some(socket) = &self.socket else {
            return Err(LinkIoError::Closed);
        };
        let Some(f) = to_socketcan(frame) else {
            self.stats.tx_dropped += 1;
            return Ok(false);
        };
        match socket.write_frame(&f) {
            Ok(()) => {
                self.stats.frames_sent += 1;
                self.stats.bytes_sent += WIRE_FRAME;
                Ok(true)
            }
            // ENOBUFS: the interface's transmit queue is full.
            Err(e) if e.raw_os_error() == Some(nix::libc::ENOBUFS) => {
                self.stats.tx_dropped += 1;
                Ok(false)
            }
            Err(e) => match map_io(&e) {
                Ok(_) => {
                    self.stats.tx_dropped += 1;
                    Ok(false)
                }
                Err(err) => Err(err),
            },
        }
    }

    fn reopen(&mut self) -> Result<(), DeviceError> {
        self.socket = None;
        let socket = open_socket(&self.interface).map_err(|cause| DeviceError::Open {
            device: self.name.clone(),
            cause,
        })?;
        self.socket = Some(socket);
        tracing::info!(device = %self.name, "CAN socket reopened");
        Ok(())
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn stats(&self) -> CanStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_both_ways() {
        for f in [
            CanFrame::standard(0x123, &[1, 2, 3]).unwrap(),
            CanFrame::new(CanId::Extended(0x1ABC_DEF0), &[0xFF; 8]).unwrap(),
            CanFrame::remote(CanId::Standard(0x701), 1).unwrap(),
            CanFrame::standard(0, &[]).unwrap(),
        ] {
            let s = to_socketcan(&f).unwrap();
            assert_eq!(from_socketcan(&s), Some(f));
        }
    }

    #[test]
    fn a_missing_interface_is_named() {
        // This host may have no CAN support at all: either way the error names the link.
        let e = SocketCanBus::open("nosuchcan0").unwrap_err().to_string();
        assert!(e.starts_with("socketcan:nosuchcan0: cannot open:"), "{e}");
    }
}
