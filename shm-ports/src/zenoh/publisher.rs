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
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};

use super::AlignedBuf;
use super::wire::DataHeader;

pub(crate) struct ZenohPublisher {
    publisher: Publisher<'static>,
    buf: AlignedBuf,
    loaned: bool,
    counters: Arc<PortCounters>,
    epoch: u64,
    seq: u64,
    type_hash: u64,
    element_size: usize,
    slice: bool,
    max_len: usize,
    max_bytes: usize,
    _token: LivelinessToken,
    _watch: Vec<Subscriber<()>>,
    _session: zenoh::Session,
}

impl ZenohPublisher {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        publisher: Publisher<'static>,
        type_hash: u64,
        element_size: usize,
        slice: bool,
        max_len: usize,
        token: LivelinessToken,
        watch: Vec<Subscriber<()>>,
        session: zenoh::Session,
    ) -> Self {
        let max_bytes = if slice {
            element_size * max_len
        } else {
            element_size
        };
        ZenohPublisher {
            publisher,
            buf: AlignedBuf::up_to(max_bytes),
            loaned: false,
            counters: Arc::new(PortCounters::default()),
            epoch: crate::iox::new_epoch(),
            seq: 0,
            type_hash,
            element_size,
            slice,
            max_len,
            max_bytes,
            _token: token,
            _watch: watch,
            _session: session,
        }
    }

    fn bytes_for(&self, len: usize) -> usize {
        if self.slice {
            self.element_size * len
        } else {
            self.element_size
        }
    }

    fn fail(&self, e: PortSendError) -> PortSendError {
        PortCounters::bump(&self.counters.send_failures);
        e
    }
}

impl RawPublisher for ZenohPublisher {
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError> {
        if self.slice && len > self.max_len {
            return Err(self.fail(PortSendError::TooLarge {
                requested: len,
                max: self.max_len,
            }));
        }
        if self.loaned {
            return Err(self.fail(PortSendError::OutOfSamples));
        }
        if !self.buf.reserve(self.bytes_for(len), self.max_bytes) {
            return Err(self.fail(PortSendError::TooLarge {
                requested: len,
                max: self.max_len,
            }));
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
        let bytes = self.bytes_for(len);
        if bytes > self.buf.capacity() {
            return Err(self.fail(PortSendError::TooLarge {
                requested: len,
                max: self.max_len,
            }));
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
