//! Arbitrary bytes into `PolicyFile::parse`; a file that parses is checked and run
//! (see `plume_fuzz::exercise`). Most mutations stop at the CRC: `policy_file_crc_fixed`
//! gets past it.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    plume_fuzz::exercise(data);
});
