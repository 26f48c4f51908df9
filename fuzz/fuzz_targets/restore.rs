//! What a restarting server reads from its data directory. The first byte picks the file
//! the rest becomes: a checkpoint, a raw newest log segment, one record framed with a valid
//! length and CRC (so mutations reach the record's decoding and replay, past the checksum),
//! or a raw older segment followed by an empty newest one. Damage must be refused with an
//! error (or a torn log tail skipped), never panic or store bad data.
#![no_main]

mod common;

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use replay::server::Replay;

fn scratch() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        std::env::temp_dir().join(format!("ker-fuzz-restore-{}", std::process::id()))
    })
}

const SEGMENT_HEADER: &[u8] = b"KERWAL\0\0\x01\0\0\0";

fuzz_target!(|data: &[u8]| {
    let Some((&which, body)) = data.split_first() else {
        return;
    };
    let dir = scratch();
    let _ = std::fs::remove_dir_all(dir);
    let log = replay::wal::log_dir(dir);
    std::fs::create_dir_all(&log).unwrap();
    let segment = |n: u32| log.join(format!("wal-{n:010}.log"));
    match which % 4 {
        0 => std::fs::write(replay::persistence::path(dir), body).unwrap(),
        1 => std::fs::write(segment(1), body).unwrap(),
        2 => {
            let mut framed = SEGMENT_HEADER.to_vec();
            framed.extend_from_slice(&(body.len() as u32).to_le_bytes());
            framed.extend_from_slice(&crc32fast::hash(body).to_le_bytes());
            framed.extend_from_slice(body);
            std::fs::write(segment(1), framed).unwrap();
        }
        _ => {
            std::fs::write(segment(1), body).unwrap();
            std::fs::write(segment(2), SEGMENT_HEADER).unwrap();
        }
    }
    let fresh = Replay::new(common::config()).unwrap();
    if replay::persistence::restore(&fresh, dir).is_ok() {
        // Whatever came back is usable: a batch can be drawn from every table.
        for table in fresh.stats().tables {
            let request = ker_proto::v1::SampleRequest {
                env_id: table.env_id,
                batch_size: 16,
                seed: 1,
                timeout_ms: 1,
            };
            let _ = common::block_on(fresh.sample(&request));
        }
    }
});
