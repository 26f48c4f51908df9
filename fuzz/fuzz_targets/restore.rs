//! What a restarting server reads from its data directory. The first byte picks the file
//! the rest becomes: a raw checkpoint, a raw newest log segment, one log record framed with
//! valid checksums (so mutations reach the record's decoding and replay), a raw older
//! segment followed by an empty newest one, or checkpoint records (each behind a varint
//! length in the input) framed and closed with a valid digest, so that mutations reach the
//! checkpoint's decoding and its dispatch to the parts. Damage must be refused with an
//! error (or a torn log tail skipped), never panic or store bad data.
#![no_main]

mod common;

use std::path::PathBuf;
use std::sync::OnceLock;

use ker_proto::v1 as pb;
use libfuzzer_sys::fuzz_target;
use prost::Message;
use replay::server::Replay;
use replay::{persistence, record_file, wal};

fn scratch() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        std::env::temp_dir().join(format!("ker-fuzz-restore-{}", std::process::id()))
    })
}

/// The input's varint-delimited pieces as checkpoint records, framed, then a closing
/// record that checks out.
fn checkpoint(mut body: &[u8]) -> Vec<u8> {
    let mut w = record_file::Writer::new(Vec::new(), persistence::KIND).expect("in memory");
    while let Ok(len) = prost::encoding::decode_varint(&mut body) {
        let len = (len as usize).min(body.len());
        w.append(&body[..len]).expect("in memory");
        body = &body[len..];
        if body.is_empty() {
            break;
        }
    }
    let end = pb::CheckpointEnd {
        first_log_segment: 1,
        digest: w.digest(),
        ..Default::default()
    };
    let end = pb::CheckpointRecord {
        record: Some(pb::checkpoint_record::Record::End(end)),
    };
    w.append(&end.encode_to_vec()).expect("in memory");
    w.into_inner()
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, body)) = data.split_first() else {
        return;
    };
    let dir = scratch();
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(wal::log_dir(dir)).unwrap();
    let segment = |n: u64| wal::segment_path(dir, n);
    match which % 5 {
        0 => std::fs::write(persistence::path(dir, 1), body).unwrap(),
        1 => std::fs::write(segment(1), body).unwrap(),
        2 => {
            let mut framed = record_file::header(wal::KIND).to_vec();
            framed.extend_from_slice(&record_file::frame(body));
            std::fs::write(segment(1), framed).unwrap();
        }
        3 => {
            std::fs::write(segment(1), body).unwrap();
            std::fs::write(segment(2), record_file::header(wal::KIND)).unwrap();
        }
        _ => std::fs::write(persistence::path(dir, 1), checkpoint(body)).unwrap(),
    }
    let fresh = Replay::new(common::config()).unwrap();
    if persistence::restore(&fresh, dir).is_ok() {
        // Whatever came back is usable: a batch can be drawn from every table.
        for table in fresh.stats().tables {
            let request = pb::SampleRequest {
                env_id: table.env_id,
                batch_size: 16,
                seed: 1,
                timeout_ms: 1,
            };
            let _ = common::block_on(fresh.sample(&request));
        }
    }
});
