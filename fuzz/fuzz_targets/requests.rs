//! Every other RPC's request as the services decode it: the first byte picks the RPC, the
//! rest is the message (Sample, SampleStream, Stats, ReadEpisodes on the replay server;
//! GetPolicy's request on the learner). The server holds a few episodes, so requests that
//! pass the checks reach the sampler and the reader.
#![no_main]

mod common;

use ker_proto::v1 as pb;
use libfuzzer_sys::fuzz_target;
use prost::Message;
use rand::SeedableRng;

fn sample(request: &pb::SampleRequest) {
    let replay = common::replay();
    if replay.check_sample(request).is_ok() {
        if let Ok(batch) = common::block_on(replay.sample(request)) {
            assert_eq!(
                batch.actions.len(),
                4 * (batch.size * batch.action_dim) as usize,
                "B x action_dim f32s"
            );
        }
    } else {
        assert!(
            common::block_on(replay.sample(request)).is_err(),
            "a refused request is refused when sampled too"
        );
    }
}

fuzz_target!(|data: &[u8]| {
    static FILLED: std::sync::Once = std::sync::Once::new();
    FILLED.call_once(|| {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(7);
        for env_id in ["FetchPush-v4", "FetchReach-v4"] {
            let task = replay::task::TaskTable::builtin().find(env_id).unwrap();
            for _ in 0..4 {
                common::block_on(
                    common::replay().insert(replay::synthetic::episode(task, 50, &mut rng)),
                );
            }
        }
    });
    let Some((&which, body)) = data.split_first() else {
        return;
    };
    match which % 5 {
        0 => {
            if let Ok(r) = pb::SampleRequest::decode(body) {
                sample(&r);
            }
        }
        1 => {
            if let Ok(r) = pb::SampleStreamRequest::decode(body) {
                sample(&r.request.unwrap_or_default());
            }
        }
        2 => {
            if pb::StatsRequest::decode(body).is_ok() {
                let stats = common::replay().stats();
                assert!(!stats.tables.is_empty());
            }
        }
        3 => {
            if let Ok(r) = pb::ReadEpisodesRequest::decode(body) {
                let limit = r.limit.min(8);
                let _ = common::replay().read(&pb::ReadEpisodesRequest {
                    limit: if limit == 0 { 8 } else { limit },
                    ..r
                });
            }
        }
        _ => {
            let _ = pb::PolicyRequest::decode(body);
        }
    }
});
