//! Taps: reading the samples of a running output from another process (`opros echo`, `hz`,
//! `record`) without disturbing its sender.
//!
//! # The choice
//!
//! A tap is one more iceoryx2 subscriber on the output's publish-subscribe service
//! (`opros/p/<component>/<port>`, see [`crate::iox`]), opened by the reading process with
//! [`Tap::open`]. Every output has that service:
//!
//! * an output with inputs over iceoryx2 publishes on it already (zero-copy to its inputs);
//! * an output without connections goes to iceoryx2 too ([`crate::routed`]);
//! * an output whose inputs are all in-process (or all over Zenoh) has no iceoryx2 service of
//!   its own, so the routed ports wrap its publisher in a `TappedPublisher`: the wrapper opens
//!   the iceoryx2 publisher of the port at creation (cold path) and, on each `send`, does one
//!   atomic load (`number_of_subscribers`); only when a tap is connected does it loan a sample
//!   from iceoryx2's pool, copy the payload into it and publish it. Without a tap the send costs
//!   that load and an increment.
//!
//! The service is sized for the connected inputs plus [`TAP_READERS`] subscriber (and node), so
//! a tap never takes an input's slot. It is created with safe overflow and the publishers with
//! `BackpressureStrategy::DiscardData`: a tap whose queue is full has its oldest sample replaced,
//! the publisher never waits. A tap registers no listener either, so the sender makes no
//! notification (no syscall) for it: the reader polls its queue (it is a command-line tool, not
//! a realtime thread) and reads the sender's send time from the sample header, so its polling
//! period does not show in the timestamps.
//!
//! The tap's queue is as long as the output's longest input queue (the service's
//! `subscriber_max_buffer_size`; 1 for an output without inputs on iceoryx2): a longer one would
//! enlarge every output's shared memory for a reader that is rarely there. A reader that polls
//! every millisecond so misses nothing of an output sending below about 1 kHz.
//!
//! Samples the tap missed (its queue overflowed between two polls, or the in-process wrapper
//! could not loan) are counted from the sequence numbers of the header: the in-process wrapper
//! advances its publisher's sequence number on every send of the port, tapped or not, so in both
//! cases a sample's `seq` is the sender's own count of sends on that port since it started
//! (its epoch), and a gap of `k` is `k` samples this tap did not see.
//!
//! # Realtime cost
//!
//! * Nobody taps: an iceoryx2 output costs no time (its service has one more free slot); an
//!   in-process output costs one atomic load per send. The slot costs shared memory: one more
//!   subscriber's queue and held samples in the output's segment (a 4 MiB output with one
//!   FIFO(1) input: 6 samples, 24 MiB, instead of 4, 16 MiB).
//!   An output with no input over iceoryx2 had a slot free already, or gets its publisher only
//!   for the tap (queue 1: 4 samples).
//! * A tap connected: an iceoryx2 output pushes one more sample offset into the tap's queue (no
//!   copy: zero-copy); an in-process output copies its payload once into iceoryx2's pool. No
//!   allocation and no lock either way (the port layer's allocation test checks it).
//! * Once per tap that connects, the sender's next send sets up its connection to the tap's
//!   queue (iceoryx2 does it on the publisher's thread: it maps the tap's queue). That is a
//!   one-time cost on the cycle that follows a tap's arrival, not a steady-state one.
//!
//! Written here rather than with iceoryx2's own tools because the samples are in this crate's
//! service variant ([`crate::iox::PooledIpc`]) and layout ([`SampleHeader`], `Line64` lines),
//! which no generic iceoryx2 reader decodes.

use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{PortFactory, SignalHandlingMode};
use rt_executor::port::{PortCounters, PortSendError, RawLoan, RawPublisher};
use std::sync::Arc;

use crate::common::{LINE, Line64, Payload};
use crate::iox::publisher::IoxPublisher;
use crate::iox::wire::{PubSubService, SampleHeader, Svc, output_service};
use crate::table::Endpoint;

pub use crate::table::TAP_READERS;

/// An output whose inputs are not on iceoryx2, with its iceoryx2 publisher kept for taps.
pub(crate) struct TappedPublisher {
    inner: Box<dyn RawPublisher>,
    tap: IoxPublisher,
    payload: Payload,
}

impl TappedPublisher {
    pub(crate) fn new(inner: Box<dyn RawPublisher>, tap: IoxPublisher, payload: Payload) -> Self {
        TappedPublisher {
            inner,
            tap,
            payload,
        }
    }

    /// Copies the written payload to the tap, if one is connected.
    #[inline]
    fn copy_to_tap(&mut self, loan: &RawLoan, len: usize) {
        if !self.tap.has_subscribers() {
            self.tap.skip();
            return;
        }
        let bytes = self.payload.bytes_for(len);
        match self.tap.loan(len) {
            Ok(t) => {
                let n = bytes.min(t.bytes).min(loan.bytes);
                // SAFETY: both loans hold at least `n` bytes and are exclusively ours until
                // sent; they belong to different backends, so they do not overlap.
                unsafe { std::ptr::copy_nonoverlapping(loan.ptr.as_ptr(), t.ptr.as_ptr(), n) };
                if self.tap.send(t, len).is_err() {
                    self.tap.skip();
                }
            }
            Err(_) => self.tap.skip(),
        }
    }
}

impl RawPublisher for TappedPublisher {
    #[inline]
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError> {
        self.inner.loan(len)
    }

    #[inline]
    fn send(&mut self, loan: RawLoan, len: usize) -> Result<(), PortSendError> {
        // The copy first: sending the loan hands its memory to the readers.
        self.copy_to_tap(&loan, len);
        self.inner.send(loan, len)
    }

    #[inline]
    fn discard(&mut self, loan: RawLoan) {
        self.inner.discard(loan);
    }

    fn counters(&self) -> &Arc<PortCounters> {
        self.inner.counters()
    }
}

/// Opening or reading a tap failed.
#[derive(Debug, thiserror::Error)]
pub enum TapError {
    /// The namespace or the iceoryx2 node cannot be set up.
    #[error("cannot set up iceoryx2 for namespace '{namespace}': {message}")]
    Setup {
        /// The run's namespace.
        namespace: String,
        /// What failed.
        message: String,
    },
    /// No running output of that name.
    #[error(
        "no output {port} is open in namespace '{namespace}' (is the application running, and \
         is {port} an output data or event port?)"
    )]
    NotFound {
        /// The run's namespace.
        namespace: String,
        /// `component.port`.
        port: String,
    },
    /// The output's tap slots are taken.
    #[error(
        "{port} is already tapped by another reader (an output serves {TAP_READERS} tap at a time)"
    )]
    Busy {
        /// `component.port`.
        port: String,
    },
    /// iceoryx2 refused something else.
    #[error("cannot tap {port}: {message}")]
    Failed {
        /// `component.port`.
        port: String,
        /// What failed.
        message: String,
    },
}

/// One sample read by a tap.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TapSample {
    /// The sender's incarnation (a restarted engine has a new one).
    pub epoch: u64,
    /// The sender's sequence number of this sample within its epoch (from 0, every send of the
    /// port counted, tapped or not).
    pub seq: u64,
    /// `CLOCK_MONOTONIC` at the sender's send, ns.
    pub stamp_ns: u64,
    /// The payload bytes.
    pub bytes: Vec<u8>,
}

/// A lossy reader of one output of a running application (see the module docs).
pub struct Tap {
    subscriber: Subscriber<Svc, [Line64], SampleHeader>,
    service: PubSubService,
    _node: Node<Svc>,
    port: String,
    type_name: String,
    layout: String,
    last: Option<(u64, u64)>,
    missed: u64,
    received: u64,
}

impl std::fmt::Debug for Tap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tap")
            .field("port", &self.port)
            .field("type_name", &self.type_name)
            .field("missed", &self.missed)
            .finish()
    }
}

impl Tap {
    /// Connects to the output `component.port` of the run in `namespace`. The output must be
    /// open (its engine running); the tap sees the samples sent from now on.
    pub fn open(namespace: &str, component: &str, port: &str) -> Result<Tap, TapError> {
        let at = Endpoint::new(component, port);
        let name = at.to_string();
        let setup = |message: String| TapError::Setup {
            namespace: namespace.to_string(),
            message,
        };
        let config =
            crate::iox::ports::namespace_config(namespace).map_err(|e| setup(e.to_string()))?;
        let node_name = format!("opros-tap-{}", std::process::id());
        let node = NodeBuilder::new()
            .config(&config)
            .name(
                &node_name
                    .as_str()
                    .try_into()
                    .map_err(|e| setup(format!("node name: {e:?}")))?,
            )
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| setup(format!("node: {e:?}")))?;
        let sn = crate::iox::services::service_name(&output_service(&at), &at).map_err(|e| {
            TapError::Failed {
                port: name.clone(),
                message: e.to_string(),
            }
        })?;
        let service = node
            .service_builder(&sn)
            .publish_subscribe::<[Line64]>()
            .user_header::<SampleHeader>()
            .open()
            .map_err(|e| {
                if format!("{e:?}").contains("DoesNotExist") {
                    TapError::NotFound {
                        namespace: namespace.to_string(),
                        port: name.clone(),
                    }
                } else {
                    TapError::Failed {
                        port: name.clone(),
                        message: format!("{e:?}"),
                    }
                }
            })?;
        let (_, key) = crate::iox::services::read_attrs(service.attributes());
        let buffer = service.static_config().subscriber_max_buffer_size();
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| {
                if format!("{e:?}").contains("ExceedsMax") {
                    TapError::Busy { port: name.clone() }
                } else {
                    TapError::Failed {
                        port: name.clone(),
                        message: format!("{e:?}"),
                    }
                }
            })?;
        Ok(Tap {
            subscriber,
            service,
            _node: node,
            port: name,
            type_name: key.name,
            layout: key.layout,
            last: None,
            missed: 0,
            received: 0,
        })
    }

    /// The canonical payload type name the output was created with (`str`, `u64`, `[f64]`, a
    /// registered struct's name).
    pub fn type_name(&self) -> &str {
        &self.type_name
    }

    /// The payload layout the output was created with (`size=1;align=1;slice`).
    pub fn layout(&self) -> &str {
        &self.layout
    }

    /// `component.port`.
    pub fn port(&self) -> &str {
        &self.port
    }

    /// Whether the output's publisher is still there (its engine runs).
    pub fn sender_alive(&self) -> bool {
        self.service.dynamic_config().number_of_publishers() > 0
    }

    /// The next queued sample, if any (never waits).
    pub fn try_next(&mut self) -> Result<Option<TapSample>, TapError> {
        let s = self.subscriber.receive().map_err(|e| TapError::Failed {
            port: self.port.clone(),
            message: format!("{e:?}"),
        })?;
        let Some(s) = s else {
            return Ok(None);
        };
        let h = *s.user_header();
        let payload = s.payload();
        let n = (h.bytes as usize).min(payload.len() * LINE);
        let mut bytes = Vec::with_capacity(n);
        for line in payload {
            let take = (n - bytes.len()).min(LINE);
            bytes.extend_from_slice(&line.0[..take]);
            if bytes.len() == n {
                break;
            }
        }
        match self.last {
            Some((epoch, seq)) if epoch == h.epoch && h.seq > seq => {
                self.missed += h.seq - seq - 1;
            }
            _ => {}
        }
        self.last = Some((h.epoch, h.seq));
        self.received += 1;
        Ok(Some(TapSample {
            epoch: h.epoch,
            seq: h.seq,
            stamp_ns: h.stamp_ns,
            bytes,
        }))
    }

    /// Samples sent while this tap was connected that it did not see (gaps in the sequence
    /// numbers after its first sample).
    pub fn missed(&self) -> u64 {
        self.missed
    }

    /// Samples read.
    pub fn received(&self) -> u64 {
        self.received
    }
}
