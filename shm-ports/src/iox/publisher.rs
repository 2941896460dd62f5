//! A data/event output: one iceoryx2 publisher (zero-copy to every connected input), then a
//! notification on the output's event service.

use std::mem::MaybeUninit;
use std::ptr::NonNull;
use std::sync::Arc;

use iceoryx2::port::LoanError;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::PortFactory;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use rt_executor::port::{PortCounters, PortSendError, RawLoan, RawPublisher};

use super::wire::{EVENT_ARRIVED, EventService, PubSubService, SampleHeader, Svc};
use crate::common::slots::Slots;
use crate::common::{LINE, Line64, Payload, counters, lines_for, new_epoch, send_failed};

type Loaned = SampleMutUninit<Svc, [MaybeUninit<Line64>], SampleHeader>;

/// Loans a port can have out at once (the typed API has one; the raw API may have two).
pub(crate) const MAX_LOANS: usize = 2;

pub(crate) struct IoxPublisher {
    publisher: Publisher<Svc, [Line64], SampleHeader>,
    notifier: Notifier<Svc>,
    loans: Slots<Loaned, MAX_LOANS>,
    counters: Arc<PortCounters>,
    epoch: u64,
    started_ns: u64,
    seq: u64,
    subscribers_seen: usize,
    join_seq: u64,
    join_ns: u64,
    payload: Payload,
    // Keep the services open for as long as the port lives.
    _data: PubSubService,
    _event: EventService,
}

// SAFETY: the only non-`Send` parts are iceoryx2 objects whose state is counted by `PoolRc`
// (single-threaded counts). Every handle to those counts is owned by this struct: the publisher,
// the notifier and the samples loaned from this publisher (kept in `loans`; what the caller gets
// is a raw pointer into shared memory). Moving the struct moves every owner together, and the
// struct is not `Sync`, so no two threads ever touch the counts at once.
unsafe impl Send for IoxPublisher {}

impl IoxPublisher {
    pub(crate) fn new(
        publisher: Publisher<Svc, [Line64], SampleHeader>,
        notifier: Notifier<Svc>,
        data: PubSubService,
        event: EventService,
        payload: Payload,
    ) -> Self {
        IoxPublisher {
            publisher,
            notifier,
            loans: Slots::default(),
            counters: counters(),
            epoch: new_epoch(),
            started_ns: rt_executor::MonoTime::now().as_nanos(),
            seq: 0,
            subscribers_seen: 0,
            join_seq: 0,
            join_ns: 0,
            payload,
            _data: data,
            _event: event,
        }
    }

    /// Whether some subscriber is connected to the service (one atomic load).
    #[inline]
    pub(crate) fn has_subscribers(&self) -> bool {
        self._data.dynamic_config().number_of_subscribers() > 0
    }

    /// Counts a sample of the sender that this publisher did not carry (nobody read it, or its
    /// loan failed), so that a reader's sequence numbers stay the sender's and a gap is a loss.
    #[inline]
    pub(crate) fn skip(&mut self) {
        self.seq += 1;
    }

    fn fail(&self, e: PortSendError) -> PortSendError {
        send_failed(&self.counters, e)
    }
}

impl RawPublisher for IoxPublisher {
    #[inline]
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError> {
        if let Err(e) = self.payload.check_len(len) {
            return Err(self.fail(e));
        }
        let Some(slot) = self.loans.free() else {
            return Err(self.fail(PortSendError::OutOfSamples));
        };
        let bytes = self.payload.bytes_for(len);
        let mut sample = match self.publisher.loan_slice_uninit(lines_for(bytes)) {
            Ok(s) => s,
            Err(LoanError::OutOfMemory | LoanError::ExceedsMaxLoans) => {
                return Err(self.fail(PortSendError::OutOfSamples));
            }
            Err(LoanError::ExceedsMaxLoanSize) => {
                return Err(self.fail(self.payload.too_large(len)));
            }
            Err(_) => return Err(self.fail(PortSendError::TransportFailure)),
        };
        let payload = sample.payload_mut();
        let available = payload.len() * LINE;
        let Some(ptr) = NonNull::new(payload.as_mut_ptr().cast::<u8>()) else {
            return Err(self.fail(PortSendError::TransportFailure));
        };
        self.loans.put(slot, sample);
        Ok(RawLoan {
            ptr,
            bytes: available,
            len,
            handle: slot as u64,
        })
    }

    #[inline]
    fn send(&mut self, loan: RawLoan, len: usize) -> Result<(), PortSendError> {
        let bytes = self.payload.bytes_for(len);
        let Some(mut sample) = self.loans.take(loan.handle) else {
            return Err(self.fail(PortSendError::TransportFailure));
        };
        if bytes > sample.payload().len() * LINE {
            return Err(self.fail(self.payload.too_large(len)));
        }
        let now = rt_executor::MonoTime::now().as_nanos();
        // One atomic load: has an input joined (or left) since the last send?
        let subscribers = self._data.dynamic_config().number_of_subscribers();
        if subscribers != self.subscribers_seen {
            self.subscribers_seen = subscribers;
            self.join_seq = self.seq;
            self.join_ns = now;
        }
        *sample.user_header_mut() = SampleHeader {
            epoch: self.epoch,
            seq: self.seq,
            stamp_ns: now,
            bytes: bytes as u64,
            started_ns: self.started_ns,
            join_seq: self.join_seq,
            join_ns: self.join_ns,
        };
        // SAFETY: the caller wrote the payload it sends (the typed API writes every byte of a
        // fixed-size value; slices may leave bytes unspecified, which `[Line64]` of plain bytes
        // tolerates: no byte pattern is invalid for `u8`).
        let sample = unsafe { sample.assume_init() };
        match sample.send() {
            Ok(_) => {
                self.seq += 1;
                PortCounters::bump(&self.counters.sent);
                // Notify only when some input listens (one atomic load otherwise). A listener
                // registered after this check is woken once when the port service thread
                // attaches it, so nothing sent before is missed. A failed notification loses
                // no data either: the sample is queued and the next notification finds it.
                if self._event.dynamic_config().number_of_listeners() > 0 {
                    let _ = self.notifier.notify_with_custom_event_id(EVENT_ARRIVED);
                }
                Ok(())
            }
            Err(_) => Err(self.fail(PortSendError::TransportFailure)),
        }
    }

    #[inline]
    fn discard(&mut self, loan: RawLoan) {
        self.loans.take(loan.handle);
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}
