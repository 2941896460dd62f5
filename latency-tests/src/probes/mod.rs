//! The probes of the paper's Table 1: the sender and receiver components that `latency-tests`
//! deploys through the engine (registered by [`register`], which this crate's binary adds to the
//! platform's registry before it runs as `opros`).
//!
//! * [`ProbeSender`] (registered as `ProbeSender`): every cycle of its periodic executor it
//!   takes a `CLOCK_MONOTONIC` timestamp and sends one message — over a data output, an event
//!   output, or as a non-blocking call of a required service port, whose answer it then
//!   awaits in `on_update` and logs: it waits with the port's own wait
//!   ([`RequiredPort::wait`](rt_executor::port::RequiredPort::wait)), which spins briefly and
//!   then sleeps until the provider's answer wakes it, bounded by `call_timeout_us`. The round
//!   trip is therefore not quantised by polling steps, and a realtime caller does not starve a
//!   provider thread that the kernel wakes on the caller's core.
//! * [`ProbeReceiver`] (registered as `ProbeReceiver`): receives on a data input (in
//!   `on_execute`: a spinning receiver when the component is aperiodic, a woken one when it is
//!   passive), an event input (`on_event`) or a provided service port (`on_request`), and takes
//!   a timestamp as soon as it holds the message.
//!
//! # Messages
//!
//! The payload is exactly what the paper sends: one `int` (`i32`) or a million of them
//! (`[i32]`). The first element is the message's *key*
//! ([`key`]): the sender's index and the round, the release time of the sender's cycle divided
//! by its period. Release times are absolute `CLOCK_MONOTONIC` multiples of the period, so
//! senders of one application agree on the round. Timestamps never travel in the message: each
//! side logs `(key, time)` and the logs are joined afterwards, which is valid because
//! `CLOCK_MONOTONIC` is shared by every process of a host.
//!
//! A million ints are the key followed by 1, 2, ..., 999,999 ([`fill_million`]); every receiver
//! reads all of them, sums them and counts a mismatch when the sum is not the one the key
//! implies ([`expected_checksum`]); it takes its timestamp after that read. They are sent in
//! one of two ways (property `fill`):
//! * `zero-copy`: loaned from the port and all 4 MB written in place (as a producer that
//!   generates its data directly in the loan); the timestamp is taken before the fill;
//! * `copy-in`: the sender keeps its million ints in its own `Vec` (only the key changes per
//!   round) and the port copies them into the loan (`OutputPort::send_copy`); the timestamp is
//!   taken before the copy. Service requests are always copied in (a required port copies the
//!   request).
//!
//! # Steady state
//!
//! Logs are pre-sized in `on_initialize` (`capacity` records); a full log counts overflow and
//! drops the record, it never grows. Sending, receiving and logging allocate nothing, lock
//! nothing and print nothing. The log is written to the file named by property `log` when the
//! component stops (`on_stop`; or when it is destroyed without having stopped, after an
//! error), off the realtime path.
//!
//! # Properties
//!
//! | property | values | default |
//! |---|---|---|
//! | `kind` | `data`, `event`, `service` | `data` |
//! | `payload` | `int`, `1M` | `int` |
//! | `fill` (sender, `1M`) | `zero-copy`, `copy-in` | `zero-copy` |
//! | `index` (sender) | 0..=255, the sender's number in the key | 0 |
//! | `capacity` | records the log holds | 100000 |
//! | `log` | file written on stop | none (not written) |
//! | `spin_yield` (receiver) | `true`: `sched_yield` after an empty poll, so that several spinning receivers can share a core | `false` |
//! | `call_timeout_us` (sender, service) | how long after the cycle's release `on_update` waits for the answer | 100000 |
//!
//! Ports: data/event senders output `out`, receivers input `in`; service senders require and
//! receivers provide `probe`, of service type `LatencyProbe` (`void probe(int)`, non-blocking)
//! or `LatencyProbeBig` (`void probe(std::vector<int>)`, non-blocking).

mod common;
mod log;
mod message;
mod receiver;
mod sender;

pub use log::{LogCounters, ProbeLog, Record, Tag};
pub use message::{
    Fill, Kind, MAX_SENDER_INDEX, MILLION, Payload, Probe, ProbeBig, checksum, checksum_bytes,
    expected_checksum, fill_million, fill_million_init, key, probe_big_service, probe_service,
    split_key,
};
pub use receiver::ProbeReceiver;
pub use sender::ProbeSender;

use rt_executor::registry::Registry;

/// Registers `ProbeSender` and `ProbeReceiver`.
pub fn register(r: &mut Registry) {
    r.component(
        "ProbeSender",
        "Latency test (Table 1): sends one timestamped int or million ints per cycle over a data, event or service port",
        |_| Ok(Box::new(ProbeSender::default())),
    );
    r.component(
        "ProbeReceiver",
        "Latency test (Table 1): logs when it holds each message of a data, event or service port",
        |_| Ok(Box::new(ProbeReceiver::default())),
    );
}
