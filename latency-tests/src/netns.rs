//! The two "hosts" of the remote rows ([`test_kit::netns::NetPair`]): the senders' namespace (`a`,
//! [`SENDER_HOST`]) and the receivers' (`b`, [`RECEIVER_HOST`]). The senders' supervisor runs in
//! one, the receivers' in the other, and their engines talk over Zenoh (TCP over the veth pair),
//! as two machines on one link would.

pub use test_kit::netns::NetPair;

/// Address of the senders' namespace.
pub const SENDER_HOST: &str = "10.78.0.1";
/// Address of the receivers' namespace.
pub const RECEIVER_HOST: &str = "10.78.0.2";

/// Creates the pair: `a` the senders' host, `b` the receivers'.
pub fn create() -> Result<NetPair, String> {
    NetPair::create("lt", SENDER_HOST, RECEIVER_HOST)
}
