//! Checkpoints: a restored server holds exactly the trajectories (ids, origin, data) and the
//! rate limiter's counts it had, samples at once and identically, goes on with fresh ids;
//! a damaged file is refused with a message that says what is wrong.

use std::fs;
use std::path::PathBuf;

use ker_proto::v1 as pb;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::persistence;
use replay::server::{Replay, ReplayConfig};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ker-persistence-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    dir
}

/// Small enough that the ring wraps and evicts, so restore meets eviction order too.
fn small() -> ReplayConfig {
    ReplayConfig { capacity: 4_000, max_episode_steps: 50, ..ReplayConfig::default() }
}

async fn filled(episodes: usize) -> Replay {
    let replay = Replay::new(small()).unwrap();
    let task = replay::task::find("FetchPush-v4").unwrap();
    let mut rng = SmallRng::seed_from_u64(3);
    for _ in 0..episodes {
        let ack = replay.insert(replay::synthetic::episode(task, 50, &mut rng)).await;
        assert_eq!(ack.error_code, 0, "{}", ack.error);
    }
    replay
}

fn request(seed: u64) -> pb::SampleRequest {
    pb::SampleRequest { env_id: "FetchPush-v4".into(), batch_size: 256, seed, timeout_ms: 1_000 }
}

fn stored(replay: &Replay) -> Vec<pb::StoredEpisode> {
    replay.read(&pb::ReadEpisodesRequest { env_id: "FetchPush-v4".into(), ..Default::default() }).unwrap()
}

#[tokio::test]
async fn a_restored_store_is_the_one_checkpointed() {
    let replay = filled(8).await;
    replay.sample(&request(1)).await.unwrap();
    let dir = scratch("roundtrip");
    let written = persistence::write(&replay, &dir).unwrap();
    assert!(!dir.join("replay.ckpt.tmp").exists(), "the temporary file was renamed into place");

    let restored = Replay::new(small()).unwrap();
    let read = persistence::restore(&restored, &dir).unwrap().expect("a checkpoint");
    assert_eq!((read.tables, read.episodes), (written.tables, written.episodes));
    let before = stored(&replay);
    assert_eq!(before.len() as u64, written.episodes);
    assert_eq!(stored(&restored), before, "ids, origin and data come back");

    let (a, b) = (&replay.stats().tables[0], &restored.stats().tables[0]);
    assert_eq!(
        (a.real_episodes, a.augmented_episodes, a.real_transitions, a.augmented_transitions),
        (b.real_episodes, b.augmented_episodes, b.real_transitions, b.augmented_transitions)
    );
    assert_eq!((a.inserted_real_transitions, a.sampled_transitions), (b.inserted_real_transitions, b.sampled_transitions));

    // Sampling goes on at once and, for a seed, gives the batch the old server would have.
    assert_eq!(restored.sample(&request(7)).await.unwrap(), replay.sample(&request(7)).await.unwrap());
    // New episodes get ids after every restored one.
    let task = replay::task::find("FetchPush-v4").unwrap();
    let ack = restored.insert(replay::synthetic::episode(task, 50, &mut SmallRng::seed_from_u64(9))).await;
    assert!(ack.episode_id > before.last().unwrap().id, "{} after {}", ack.episode_id, before.last().unwrap().id);
    fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test]
async fn no_checkpoint_means_an_empty_start() {
    let replay = Replay::new(ReplayConfig::default()).unwrap();
    assert_eq!(persistence::restore(&replay, &scratch("none")).unwrap(), None);
}

#[tokio::test]
async fn damaged_checkpoints_are_refused_with_the_reason() {
    let replay = filled(2).await;
    let dir = scratch("damaged");
    persistence::write(&replay, &dir).unwrap();
    let file = persistence::path(&dir);
    let good = fs::read(&file).unwrap();
    let fresh = || Replay::new(small()).unwrap();

    fs::write(&file, &good[..good.len() - 3]).unwrap();
    let err = persistence::restore(&fresh(), &dir).unwrap_err().to_string();
    assert!(err.contains("truncated"), "{err}");

    let mut bad = good.clone();
    bad[0] = b'X';
    fs::write(&file, &bad).unwrap();
    let err = persistence::restore(&fresh(), &dir).unwrap_err().to_string();
    assert!(err.contains("bad magic") && err.contains("move it away"), "{err}");

    let mut newer = good;
    newer[8] = 99;
    fs::write(&file, &newer).unwrap();
    let err = persistence::restore(&fresh(), &dir).unwrap_err().to_string();
    assert!(err.contains("format 99"), "{err}");
    fs::remove_dir_all(&dir).unwrap();
}
