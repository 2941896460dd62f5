//! The byte link: what a serial-protocol driver reads from and writes to.
//!
//! A [`ByteLink`] is a non-blocking stream of bytes: a serial tty ([`crate::serial::SerialPort`]),
//! the master side of a pseudo-terminal, or an in-memory link to an emulated robot. The Create 2
//! driver and the slcan bus are generic over it.

use crate::error::{DeviceError, LinkIoError};

/// A non-blocking byte link.
pub trait ByteLink: Send {
    /// Reads what is available now into `buf`; `Ok(0)` when nothing is.
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, LinkIoError>;

    /// Writes as much of `bytes` as the link takes now; may be fewer bytes (or zero).
    fn write(&mut self, bytes: &[u8]) -> Result<usize, LinkIoError>;

    /// Closes and opens the link again (after it was lost). Cold path.
    fn reopen(&mut self) -> Result<(), DeviceError>;

    /// The link string, for errors.
    fn name(&self) -> &str;
}
