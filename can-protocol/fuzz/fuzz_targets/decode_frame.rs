//! Fuzz target: `spoolbench_can::fuzzing::decode_frames` on arbitrary bytes.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    spoolbench_can::fuzzing::decode_frames(data);
});
