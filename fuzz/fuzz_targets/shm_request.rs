//! The shared-memory transport's request: a 24-byte header (as the actor's ctypes twin lays
//! it out) and the payload it describes, checked, decoded and inserted.
#![no_main]

mod common;

use libfuzzer_sys::fuzz_target;
use replay::shm_payload::EpisodeHeader;

fuzz_target!(|data: &[u8]| {
    if data.len() < 24 {
        return;
    }
    let word = |at: usize| u32::from_le_bytes(data[at..at + 4].try_into().unwrap());
    let header = EpisodeHeader {
        format: word(0),
        payload_len: word(4),
        sequence: u64::from_le_bytes(data[8..16].try_into().unwrap()),
        episodes: word(16),
    };
    if let Ok(episodes) = replay::shm::decode(&header, &data[24..], 1 << 20) {
        episodes
            .into_iter()
            .flatten()
            .for_each(common::insert_and_use);
    }
});
