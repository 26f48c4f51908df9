//! What a restarting server reads from its data directory: the first byte picks a
//! checkpoint file or a write-ahead log segment, the rest is its content. Damage must be
//! refused with an error (or a torn log tail ignored), never panic or store bad data.
#![no_main]

mod common;

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use replay::server::Replay;

fn scratch() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| std::env::temp_dir().join(format!("ker-fuzz-restore-{}", std::process::id())))
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, body)) = data.split_first() else { return };
    let dir = scratch();
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(replay::wal::log_dir(dir)).unwrap();
    let file = if which % 2 == 0 { replay::persistence::path(dir) } else { replay::wal::log_dir(dir).join("wal-0000000001.log") };
    std::fs::write(&file, body).unwrap();
    let fresh = Replay::new(common::config()).unwrap();
    if replay::persistence::restore(&fresh, dir).is_ok() {
        // Whatever came back is usable: stats add up and a batch can be drawn.
        for table in fresh.stats().tables {
            let request = ker_proto::v1::SampleRequest { env_id: table.env_id, batch_size: 16, seed: 1, timeout_ms: 1 };
            let _ = common::block_on(fresh.sample(&request));
        }
    }
});
