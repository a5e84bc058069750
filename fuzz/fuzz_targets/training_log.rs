//! The `training_log` target of `fuzz/targets.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    targets::training_log(&targets::input_file("training_log", data));
});
