//! Feeds arbitrary bytes to the profile parser: it must report, never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let out = profiles::parse_bytes("fuzz.xml", data);
    // Rendering every diagnostic exercises the location and message code too.
    for d in &out.diagnostics {
        let _ = d.to_string();
    }
});
