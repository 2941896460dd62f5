//! Integration tests of the simulators with the cris drivers: the Create 2 driver against the
//! emulator (in memory on synthetic time, and behind a pseudo-terminal on the wall clock, with a
//! cross-check against the third-party client pycreate2), the CiA 402 base against simulated
//! drives (in memory, over slcan on a pty) and against python-canopen drives, the
//! zero-allocation proofs of the drivers' frame I/O, and the PREEMPT_RT guest (opt-in). One
//! test binary for the crate.

mod cia402_memory;
mod cia402_pty;
mod create2_memory;
mod create2_pty;
mod kobuki_memory;
mod kobuki_pty;
mod odrive_memory;
mod odrive_pty;
mod rt_guest;

#[global_allocator]
static GLOBAL: test_kit::alloc::CountingAlloc = test_kit::alloc::CountingAlloc;

/// The repository root.
pub fn repo_root() -> std::path::PathBuf {
    let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    here.parent().unwrap_or(here).to_owned()
}
