//! Fuzz target: `spoolbench_can::fuzzing::cannelloni_datagram` on arbitrary bytes.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    spoolbench_can::fuzzing::cannelloni_datagram(data);
});
