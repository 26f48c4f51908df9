//! What every target shares: one small replay server per process (so the fuzzer's inputs
//! fill it, wrap its ring and evict, as a long-running server does) and a runtime whose
//! clock jumps ahead whenever everything waits, so a rate-limited sample or a long
//! `timeout_ms` costs no real time.
// Each target uses the part of this it needs.
#![allow(dead_code)]

use std::sync::OnceLock;

use replay::rate_limiter::RateLimiterConfig;
use replay::server::{Replay, ReplayConfig};
use tokio::runtime::Runtime;

pub fn config() -> ReplayConfig {
    ReplayConfig {
        capacity: 20_000,
        max_episode_steps: 60,
        max_batch_size: 512,
        rate_limit: RateLimiterConfig::off(),
        seed: Some(1),
        ..ReplayConfig::default()
    }
}

pub fn replay() -> &'static Replay {
    static REPLAY: OnceLock<Replay> = OnceLock::new();
    REPLAY.get_or_init(|| Replay::new(config()).expect("a valid config"))
}

pub fn block_on<F: std::future::Future>(f: F) -> F::Output {
    static RUNTIME: OnceLock<Runtime> = OnceLock::new();
    RUNTIME
        .get_or_init(|| {
            tokio::runtime::Builder::new_current_thread()
                .enable_time()
                .start_paused(true)
                .build()
                .expect("a runtime")
        })
        .block_on(f)
}

/// Inserts `episode` the way both transports do; a stored one must then be sampled from and
/// read back.
pub fn insert_and_use(episode: ker_proto::v1::Episode) {
    let replay = replay();
    let env_id = episode.env_id.clone();
    let ack = block_on(replay.insert(episode));
    if ack.error_code == 0 && ack.episode_id != 0 {
        let request = ker_proto::v1::SampleRequest {
            env_id: env_id.clone(),
            batch_size: 64,
            seed: 3,
            timeout_ms: 1,
        };
        let batch =
            block_on(replay.sample(&request)).expect("a table that just stored an episode samples");
        assert_eq!(
            batch.rewards.len(),
            4 * (batch.goal_copies * batch.size) as usize,
            "one f32 reward per goal copy and row"
        );
        let read = ker_proto::v1::ReadEpisodesRequest {
            env_id,
            after_id: ack.episode_id - 1,
            limit: 1,
            real_only: true,
        };
        assert!(
            !replay.read(&read).expect("the table exists").is_empty(),
            "the newest episode is never the one evicted"
        );
    }
}
