//! Typed handles: what a component holds of its data and event ports ([`OutputPort`],
//! [`InputPort`]), the loans and samples they hand out ([`Loan`], [`SliceLoan`], [`Sample`]),
//! views of raw payload bytes ([`ViewPayload`]), and the [`Event`] that `on_event` receives.
//!
//! Types are checked once, when the port is opened; then a send or a receive only moves pointers.

use std::marker::PhantomData;
use std::sync::Arc;

use super::error::{PortReceiveError, PortSendError};
use super::payload::{PayloadType, PortData, PortPayload};
use super::raw::{PortCounters, RawLoan, RawPublisher, RawSample, RawSubscriber};

/// A data or event output of payload `T` (`T`, `[T]` or `str`).
pub struct OutputPort<T: ?Sized + PortPayload> {
    raw: Box<dyn RawPublisher>,
    max_len: usize,
    _t: PhantomData<fn(&T)>,
}

impl<T: ?Sized + PortPayload> OutputPort<T> {
    pub(crate) fn new(raw: Box<dyn RawPublisher>, max_len: usize) -> Self {
        OutputPort {
            raw,
            max_len,
            _t: PhantomData,
        }
    }

    /// This port's counters.
    pub fn counters(&self) -> &Arc<PortCounters> {
        self.raw.counters()
    }

    /// Largest slice length this port accepts (1 for fixed-size payloads).
    pub fn max_len(&self) -> usize {
        self.max_len
    }
}

impl<T: PortData> OutputPort<T> {
    /// Loans a sample, writes `value` into it in place and returns it for further changes;
    /// call [`Loan::send`] to publish it.
    #[inline]
    pub fn loan(&mut self, value: T) -> Result<Loan<'_, T>, PortSendError> {
        let raw = self.raw.loan(1)?;
        debug_assert!(raw.bytes >= std::mem::size_of::<T>());
        // SAFETY: the transport loaned at least size_of::<T>() bytes aligned for T; the buffer is
        // exclusively ours until sent or discarded.
        unsafe { raw.ptr.cast::<T>().as_ptr().write(value) };
        Ok(Loan {
            port: &mut *self.raw,
            raw: Some(raw),
            _t: PhantomData,
        })
    }

    /// Copies `value` into a loaned sample and sends it.
    #[inline]
    pub fn send(&mut self, value: T) -> Result<(), PortSendError> {
        self.loan(value)?.send()
    }
}

impl<T: PortData> OutputPort<[T]> {
    /// Loans an uninitialised slice of `len` elements to be written in place (zero-copy).
    #[inline]
    pub fn loan_slice_uninit(&mut self, len: usize) -> Result<SliceLoan<'_, T>, PortSendError> {
        if len > self.max_len {
            PortCounters::bump(&self.raw.counters().send_failures);
            return Err(PortSendError::TooLarge {
                requested: len,
                max: self.max_len,
            });
        }
        let raw = self.raw.loan(len)?;
        debug_assert!(raw.bytes >= len * std::mem::size_of::<T>());
        Ok(SliceLoan {
            port: &mut *self.raw,
            raw: Some(raw),
            len,
            _t: PhantomData,
        })
    }

    /// Copies `data` into a loaned slice and sends it (copy-in convenience).
    #[inline]
    pub fn send_copy(&mut self, data: &[T]) -> Result<(), PortSendError> {
        let mut loan = self.loan_slice_uninit(data.len())?;
        loan.copy_from_slice(data);
        loan.send()
    }
}

impl OutputPort<str> {
    /// Copies `s` into a loaned buffer and sends it.
    #[inline]
    pub fn send_str(&mut self, s: &str) -> Result<(), PortSendError> {
        let len = s.len();
        if len > self.max_len {
            PortCounters::bump(&self.raw.counters().send_failures);
            return Err(PortSendError::TooLarge {
                requested: len,
                max: self.max_len,
            });
        }
        let raw = self.raw.loan(len)?;
        // SAFETY: the loan has at least `len` writable bytes, and `s` does not overlap it.
        unsafe { std::ptr::copy_nonoverlapping(s.as_ptr(), raw.ptr.as_ptr(), len) };
        self.raw.send(raw, len)
    }
}

/// A loaned, initialised sample of a fixed-size payload.
pub struct Loan<'a, T: PortData> {
    port: &'a mut dyn RawPublisher,
    raw: Option<RawLoan>,
    _t: PhantomData<T>,
}

impl<T: PortData> Loan<'_, T> {
    /// Publishes the sample.
    #[inline]
    pub fn send(mut self) -> Result<(), PortSendError> {
        match self.raw.take() {
            Some(raw) => self.port.send(raw, 1),
            None => Err(PortSendError::TransportFailure),
        }
    }
}

impl<T: PortData> std::ops::Deref for Loan<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        match &self.raw {
            // SAFETY: the loan holds an initialised T (written in `OutputPort::loan`).
            Some(raw) => unsafe { raw.ptr.cast::<T>().as_ref() },
            None => unreachable!("a loan is only empty after send"),
        }
    }
}

impl<T: PortData> std::ops::DerefMut for Loan<'_, T> {
    fn deref_mut(&mut self) -> &mut T {
        match &mut self.raw {
            // SAFETY: as in `deref`, and the loan is exclusively ours.
            Some(raw) => unsafe { raw.ptr.cast::<T>().as_mut() },
            None => unreachable!("a loan is only empty after send"),
        }
    }
}

impl<T: PortData> Drop for Loan<'_, T> {
    fn drop(&mut self) {
        if let Some(raw) = self.raw.take() {
            self.port.discard(raw);
        }
    }
}

/// A loaned slice of `len` elements, possibly uninitialised, written in place.
pub struct SliceLoan<'a, T: PortData> {
    port: &'a mut dyn RawPublisher,
    raw: Option<RawLoan>,
    len: usize,
    _t: PhantomData<T>,
}

impl<T: PortData> SliceLoan<'_, T> {
    fn raw(&self) -> &RawLoan {
        match &self.raw {
            Some(r) => r,
            None => unreachable!("a loan is only empty after send"),
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the slice has no elements.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Pointer to the first element, for writing in place.
    pub fn as_mut_ptr(&mut self) -> *mut T {
        self.raw().ptr.cast::<T>().as_ptr()
    }

    /// The slice as uninitialised memory.
    pub fn as_uninit_mut(&mut self) -> &mut [std::mem::MaybeUninit<T>] {
        let len = self.len;
        // SAFETY: the loan holds `len` elements of writable memory aligned for T, exclusively ours;
        // MaybeUninit<T> has the layout of T and needs no initialisation.
        unsafe { std::slice::from_raw_parts_mut(self.as_mut_ptr().cast(), len) }
    }

    /// Writes every element with `f(index)`.
    #[inline]
    pub fn fill_with(&mut self, mut f: impl FnMut(usize) -> T) {
        for (i, e) in self.as_uninit_mut().iter_mut().enumerate() {
            e.write(f(i));
        }
    }

    /// Copies `src` (which must have exactly `len` elements) into the slice.
    #[inline]
    pub fn copy_from_slice(&mut self, src: &[T]) {
        assert_eq!(
            src.len(),
            self.len,
            "copy_from_slice: length differs from the loan"
        );
        // SAFETY: the destination holds `len` writable elements and does not overlap `src`.
        unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), self.as_mut_ptr(), self.len) };
    }

    /// The slice, once every element has been written.
    ///
    /// # Safety
    ///
    /// Every element must have been initialised (by [`SliceLoan::fill_with`],
    /// [`SliceLoan::copy_from_slice`], or writes through [`SliceLoan::as_mut_ptr`]).
    pub unsafe fn assume_init_mut(&mut self) -> &mut [T] {
        let len = self.len;
        // SAFETY: the caller guarantees initialisation; memory is valid and exclusive.
        unsafe { std::slice::from_raw_parts_mut(self.as_mut_ptr(), len) }
    }

    /// Publishes the slice. Elements not written hold unspecified bytes.
    #[inline]
    pub fn send(mut self) -> Result<(), PortSendError> {
        let len = self.len;
        match self.raw.take() {
            Some(raw) => self.port.send(raw, len),
            None => Err(PortSendError::TransportFailure),
        }
    }
}

impl<T: PortData> Drop for SliceLoan<'_, T> {
    fn drop(&mut self) {
        if let Some(raw) = self.raw.take() {
            self.port.discard(raw);
        }
    }
}

/// A data input of payload `T`, read by the component when it wants (usually in `on_execute`).
pub struct InputPort<T: ?Sized + PortPayload> {
    raw: Box<dyn RawSubscriber>,
    _t: PhantomData<fn() -> Box<T>>,
}

impl<T: ?Sized + PortPayload> InputPort<T> {
    pub(crate) fn new(raw: Box<dyn RawSubscriber>) -> Self {
        InputPort {
            raw,
            _t: PhantomData,
        }
    }

    /// This port's counters.
    pub fn counters(&self) -> &Arc<PortCounters> {
        self.raw.counters()
    }

    /// The next sample according to the port's policy, as a read-only view into the transport's
    /// memory (zero-copy). Released when the view is dropped.
    #[inline]
    pub fn receive(&mut self) -> Result<Option<Sample<'_, T>>, PortReceiveError> {
        match self.raw.receive()? {
            None => Ok(None),
            Some(raw) => {
                if !payload_fits::<T>(&raw) {
                    PortCounters::bump(&self.raw.counters().malformed);
                    self.raw.release(raw);
                    return Err(PortReceiveError::Malformed);
                }
                Ok(Some(Sample {
                    port: &mut *self.raw,
                    raw: Some(raw),
                    _t: PhantomData,
                }))
            }
        }
    }
}

fn payload_fits<T: ?Sized + PortPayload>(raw: &RawSample) -> bool {
    let size = std::mem::size_of::<T::Element>();
    let align = std::mem::align_of::<T::Element>();
    let aligned = (raw.ptr.as_ptr() as usize).is_multiple_of(align);
    let size_ok = if T::SLICE {
        size == 0 || raw.bytes.is_multiple_of(size)
    } else {
        raw.bytes >= size
    };
    aligned && size_ok
}

/// A received sample: a read-only view into the transport's memory.
pub struct Sample<'a, T: ?Sized + PortPayload> {
    port: &'a mut dyn RawSubscriber,
    raw: Option<RawSample>,
    _t: PhantomData<fn() -> Box<T>>,
}

impl<T: ?Sized + PortPayload> Sample<'_, T> {
    fn raw(&self) -> &RawSample {
        match &self.raw {
            Some(r) => r,
            None => unreachable!("a sample is only empty after drop"),
        }
    }

    /// The payload bytes.
    pub fn bytes(&self) -> &[u8] {
        let r = self.raw();
        // SAFETY: the transport guarantees `bytes` readable bytes at `ptr` until release.
        unsafe { std::slice::from_raw_parts(r.ptr.as_ptr(), r.bytes) }
    }
}

impl<T: PortData> std::ops::Deref for Sample<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        // SAFETY: checked by `payload_fits` (size and alignment); `PortData` guarantees every
        // byte pattern a writer produces is valid.
        unsafe { self.raw().ptr.cast::<T>().as_ref() }
    }
}

impl<T: PortData> std::ops::Deref for Sample<'_, [T]> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        let r = self.raw();
        let n = r.bytes.checked_div(std::mem::size_of::<T>()).unwrap_or(0);
        // SAFETY: checked by `payload_fits` (alignment, whole elements); valid until release.
        unsafe { std::slice::from_raw_parts(r.ptr.cast::<T>().as_ptr(), n) }
    }
}

impl Sample<'_, str> {
    /// The text, if it is valid UTF-8.
    pub fn as_str(&self) -> Result<&str, PortReceiveError> {
        std::str::from_utf8(self.bytes()).map_err(|_| PortReceiveError::Malformed)
    }
}

impl<T: ?Sized + PortPayload> Drop for Sample<'_, T> {
    fn drop(&mut self) {
        if let Some(raw) = self.raw.take() {
            self.port.release(raw);
        }
    }
}

/// Interprets raw payload bytes as `T` (used for events and service requests).
pub fn view_payload<T: ?Sized + PortPayload + ViewPayload>(
    bytes: &[u8],
) -> Result<&T, PortReceiveError> {
    T::view(bytes)
}

/// Payloads that can be viewed in place from bytes.
pub trait ViewPayload: PortPayload {
    /// Views `bytes` as `Self` (checking size, alignment and, for `str`, UTF-8).
    fn view(bytes: &[u8]) -> Result<&Self, PortReceiveError>;
}

impl<T: PortData> ViewPayload for T {
    fn view(bytes: &[u8]) -> Result<&T, PortReceiveError> {
        if bytes.len() < std::mem::size_of::<T>()
            || !(bytes.as_ptr() as usize).is_multiple_of(std::mem::align_of::<T>())
        {
            return Err(PortReceiveError::Malformed);
        }
        // SAFETY: size and alignment checked; `PortData` makes every written pattern valid.
        Ok(unsafe { &*bytes.as_ptr().cast::<T>() })
    }
}

impl<T: PortData> ViewPayload for [T] {
    fn view(bytes: &[u8]) -> Result<&[T], PortReceiveError> {
        let size = std::mem::size_of::<T>();
        if size == 0 {
            return Ok(&[]);
        }
        if !bytes.len().is_multiple_of(size)
            || !(bytes.as_ptr() as usize).is_multiple_of(std::mem::align_of::<T>())
        {
            return Err(PortReceiveError::Malformed);
        }
        // SAFETY: whole elements, aligned, valid for the lifetime of `bytes`.
        Ok(unsafe { std::slice::from_raw_parts(bytes.as_ptr().cast::<T>(), bytes.len() / size) })
    }
}

impl ViewPayload for str {
    fn view(bytes: &[u8]) -> Result<&str, PortReceiveError> {
        std::str::from_utf8(bytes).map_err(|_| PortReceiveError::Malformed)
    }
}

/// Identifies one of a component's event inputs or provided service ports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PortId(pub u16);

/// One event handed to `on_event`.
pub struct Event<'a> {
    pub(crate) id: PortId,
    pub(crate) port: &'a str,
    pub(crate) payload_type: &'a PayloadType,
    pub(crate) bytes: &'a [u8],
}

impl<'a> Event<'a> {
    /// Creates an event (the engine does this; also useful in tests of a component).
    pub fn new(id: PortId, port: &'a str, payload_type: &'a PayloadType, bytes: &'a [u8]) -> Self {
        Event {
            id,
            port,
            payload_type,
            bytes,
        }
    }

    /// The event input it arrived on.
    pub fn port_id(&self) -> PortId {
        self.id
    }

    /// The name of that event input.
    pub fn port(&self) -> &str {
        self.port
    }

    /// Its payload type.
    pub fn payload_type(&self) -> &PayloadType {
        self.payload_type
    }

    /// The raw payload bytes.
    pub fn bytes(&self) -> &[u8] {
        self.bytes
    }

    /// The payload as `T`; an error if the port carries another type or the bytes are malformed.
    pub fn get<T: ?Sized + ViewPayload>(&self) -> Result<&T, PortReceiveError> {
        if T::NAME != self.payload_type.name {
            return Err(PortReceiveError::Malformed);
        }
        T::view(self.bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::super::payload::payload_bytes;
    use super::*;

    #[test]
    fn views_check_size_alignment_and_utf8() {
        let v: u64 = 7;
        let bytes = v.to_ne_bytes();
        // An 8-byte array on the stack may be misaligned for u64; copy into an aligned value.
        let aligned = [v];
        let b = payload_bytes(&aligned[..]);
        assert_eq!(*<u64 as ViewPayload>::view(b).unwrap(), 7);
        assert!(<u64 as ViewPayload>::view(&bytes[..4]).is_err());
        assert_eq!(<str as ViewPayload>::view(b"hello").unwrap(), "hello");
        assert!(<str as ViewPayload>::view(&[0xff, 0xfe]).is_err());
        let ints = [1i32, 2, 3];
        let b = payload_bytes(&ints[..]);
        assert_eq!(<[i32] as ViewPayload>::view(b).unwrap(), &[1, 2, 3]);
        assert!(<[i32] as ViewPayload>::view(&b[..5]).is_err());
    }

    #[test]
    fn event_get_checks_the_type_name() {
        let t = <u32 as PortPayload>::payload_type();
        let data = [5u32];
        let ev = Event::new(PortId(0), "in", &t, payload_bytes(&data[..]));
        assert_eq!(*ev.get::<u32>().unwrap(), 5);
        assert_eq!(ev.get::<i32>().unwrap_err(), PortReceiveError::Malformed);
    }
}
