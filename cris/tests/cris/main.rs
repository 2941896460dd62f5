//! Integration tests of the cris crate without a robot: codec vectors, the slcan codec and the
//! SDO client against third-party peers (python-can, python-canopen) over a null-modem cable of
//! two pseudo-terminals, the simulated base, and the zero-allocation proofs. One test binary for
//! the crate. The drivers against simulated and emulated robots are tested in `opros-cris-sim`.

mod codec;
mod python_can;
mod python_sdo;
mod sim;

#[global_allocator]
static GLOBAL: test_kit::alloc::CountingAlloc = test_kit::alloc::CountingAlloc;

/// The numeric field `key` of node `node` in a peer's `STATE`/`READY` JSON.
pub fn jnum(v: &serde_json::Value, node: u8, key: &str) -> i64 {
    v[node.to_string()][key]
        .as_i64()
        .unwrap_or_else(|| panic!("no {key} of node {node} in {v}"))
}

/// The string field `key` of node `node` in a peer's `STATE` JSON.
pub fn jstr(v: &serde_json::Value, node: u8, key: &str) -> String {
    v[node.to_string()][key].as_str().unwrap_or("").to_owned()
}
