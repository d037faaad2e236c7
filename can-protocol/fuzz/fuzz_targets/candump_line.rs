//! Fuzz target: `spoolbench_can::fuzzing::candump_lines` on arbitrary bytes.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    spoolbench_can::fuzzing::candump_lines(data);
});
