//! A data/event output over Zenoh: one Zenoh publisher on the output's key expression.
//!
//! The writer loans a 64-byte-aligned staging buffer of the port (64 KiB at first, grown once
//! per doubling up to `max_len` elements when a larger loan first asks) and writes in place; `send` hands a copy of the written bytes to Zenoh
//! with a [`DataHeader`] attachment (epoch, sequence number, length, type hash). Zenoh
//! allocates for every message (the payload and attachment buffers, its routing and
//! serialisation): see the crate README for the measured counts.

use std::sync::Arc;

use rt_executor::port::{PortCounters, PortSendError, RawLoan, RawPublisher};
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::pubsub::Publisher;

use super::parts::{AlignedBuf, Keep};
use super::wire::DataHeader;
use crate::common::{Payload, counters, new_epoch, send_failed};

pub(crate) struct ZenohPublisher {
    publisher: Publisher<'static>,
    buf: AlignedBuf,
    loaned: bool,
    counters: Arc<PortCounters>,
    epoch: u64,
    seq: u64,
    type_hash: u64,
    payload: Payload,
    _keep: Keep,
}

impl ZenohPublisher {
    pub(crate) fn new(
        publisher: Publisher<'static>,
        type_hash: u64,
        payload: Payload,
        keep: Keep,
    ) -> Self {
        ZenohPublisher {
            publisher,
            buf: AlignedBuf::up_to(payload.max_bytes()),
            loaned: false,
            counters: counters(),
            epoch: new_epoch(),
            seq: 0,
            type_hash,
            payload,
            _keep: keep,
        }
    }

    fn fail(&self, e: PortSendError) -> PortSendError {
        send_failed(&self.counters, e)
    }
}

impl RawPublisher for ZenohPublisher {
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError> {
        if let Err(e) = self.payload.check_len(len) {
            return Err(self.fail(e));
        }
        if self.loaned {
            return Err(self.fail(PortSendError::OutOfSamples));
        }
        if !self
            .buf
            .reserve(self.payload.bytes_for(len), self.payload.max_bytes())
        {
            return Err(self.fail(self.payload.too_large(len)));
        }
        self.loaned = true;
        Ok(RawLoan {
            ptr: self.buf.ptr(),
            bytes: self.buf.capacity(),
            len,
            handle: 0,
        })
    }

    fn send(&mut self, _loan: RawLoan, len: usize) -> Result<(), PortSendError> {
        if !self.loaned {
            return Err(self.fail(PortSendError::TransportFailure));
        }
        self.loaned = false;
        let bytes = self.payload.bytes_for(len);
        if bytes > self.buf.capacity() {
            return Err(self.fail(self.payload.too_large(len)));
        }
        let header = DataHeader {
            epoch: self.epoch,
            seq: self.seq,
            bytes: bytes as u64,
            type_hash: self.type_hash,
        };
        let payload = ZBytes::from(&self.buf.bytes()[..bytes]);
        match self
            .publisher
            .put(payload)
            .attachment(ZBytes::from(header.encode()))
            .wait()
        {
            Ok(()) => {
                // Counted even if Zenoh later drops it under congestion: the receiver then sees
                // the gap in the sequence and counts the loss.
                self.seq += 1;
                PortCounters::bump(&self.counters.sent);
                Ok(())
            }
            Err(_) => Err(self.fail(PortSendError::TransportFailure)),
        }
    }

    fn discard(&mut self, _loan: RawLoan) {
        self.loaned = false;
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}
