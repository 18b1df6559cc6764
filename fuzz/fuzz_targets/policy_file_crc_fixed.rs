//! As `policy_file`, but the CRC is first recomputed over `data[..L-4]` (`L` the total length
//! at bytes 16..20, when it fits in the data), so that mutations reach the postcard header
//! decoder, the layout and shape checks, the value checks and the policies.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut data = data.to_vec();
    plume_fuzz::fix_crc(&mut data);
    plume_fuzz::exercise(&data);
});
