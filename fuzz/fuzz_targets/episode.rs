//! The Insert RPC's path after the gRPC framing: decode a `ker.v1.Episode`, validate it,
//! augment it with KER, store it, then sample HER + GER batches and read it back.
#![no_main]

mod common;

use libfuzzer_sys::fuzz_target;
use prost::Message;

fuzz_target!(|data: &[u8]| {
    if let Ok(episode) = ker_proto::v1::Episode::decode(data) {
        common::insert_and_use(episode);
    }
});
