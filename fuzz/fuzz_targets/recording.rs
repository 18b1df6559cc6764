//! Arbitrary bytes read as an MCAP recording and replayed (see
//! `plume_fuzz::recording::exercise_recording`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    plume_fuzz::recording::exercise_recording(data);
});
