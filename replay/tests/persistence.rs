//! Checkpoints and the write-ahead log: a restored server holds exactly the trajectories
//! (ids, origin, data) and the rate limiter's counts it had, samples at once and
//! identically, goes on with fresh ids; what was acknowledged after the last checkpoint
//! comes back from the log; a damaged file is refused with a message that says what is wrong.

use std::fs;
use std::path::{Path, PathBuf};

use ker_proto::v1 as pb;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::persistence;
use replay::server::{Replay, ReplayConfig};
use replay::wal::{self, SyncPolicy};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ker-persistence-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    dir
}

/// Small enough that the ring wraps and evicts, so restore meets eviction order too.
fn small() -> ReplayConfig {
    ReplayConfig {
        capacity: 4_000,
        max_episode_steps: 50,
        ..ReplayConfig::default()
    }
}

async fn filled(episodes: usize) -> Replay {
    let replay = Replay::new(small()).unwrap();
    insert(&replay, episodes, 3).await;
    replay
}

async fn insert(replay: &Replay, episodes: usize, seed: u64) {
    let task = replay::task::TaskTable::builtin()
        .find("FetchPush-v4")
        .unwrap();
    let mut rng = SmallRng::seed_from_u64(seed);
    for _ in 0..episodes {
        let ack = replay
            .insert(replay::synthetic::episode(task, 50, &mut rng))
            .await;
        assert_eq!(ack.error_code, 0, "{}", ack.error);
    }
}

/// A server that logs to `dir`, restored from it first, as `replay serve --data-dir` starts.
fn logging(dir: &Path, policy: SyncPolicy) -> Replay {
    let replay = Replay::new(small()).unwrap();
    persistence::open(&replay, dir, policy).unwrap();
    replay
}

fn segments(dir: &Path) -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> = fs::read_dir(wal::log_dir(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    found.sort();
    found
}

fn limiter_counts(replay: &Replay) -> (u64, u64) {
    let t = &replay.stats().tables[0];
    (t.inserted_real_transitions, t.sampled_transitions)
}

fn request(seed: u64) -> pb::SampleRequest {
    pb::SampleRequest {
        env_id: "FetchPush-v4".into(),
        batch_size: 256,
        seed,
        timeout_ms: 1_000,
    }
}

fn stored(replay: &Replay) -> Vec<pb::StoredEpisode> {
    replay
        .read(&pb::ReadEpisodesRequest {
            env_id: "FetchPush-v4".into(),
            ..Default::default()
        })
        .unwrap()
}

#[tokio::test]
async fn a_restored_store_is_the_one_checkpointed() {
    let replay = filled(8).await;
    replay.sample(&request(1)).await.unwrap();
    let dir = scratch("roundtrip");
    let written = persistence::write(&replay, &dir).unwrap();
    assert!(
        !dir.join("replay.ckpt.tmp").exists(),
        "the temporary file was renamed into place"
    );

    let restored = Replay::new(small()).unwrap();
    let read = persistence::restore(&restored, &dir)
        .unwrap()
        .expect("a checkpoint");
    assert_eq!(
        (read.tables, read.episodes),
        (written.tables, written.episodes)
    );
    let before = stored(&replay);
    assert_eq!(before.len() as u64, written.episodes);
    assert_eq!(stored(&restored), before, "ids, origin and data come back");

    let (a, b) = (&replay.stats().tables[0], &restored.stats().tables[0]);
    assert_eq!(
        (
            a.real_episodes,
            a.augmented_episodes,
            a.real_transitions,
            a.augmented_transitions
        ),
        (
            b.real_episodes,
            b.augmented_episodes,
            b.real_transitions,
            b.augmented_transitions
        )
    );
    assert_eq!(
        (a.inserted_real_transitions, a.sampled_transitions),
        (b.inserted_real_transitions, b.sampled_transitions)
    );

    // Sampling goes on at once and, for a seed, gives the batch the old server would have.
    assert_eq!(
        restored.sample(&request(7)).await.unwrap(),
        replay.sample(&request(7)).await.unwrap()
    );
    // New episodes get ids after every restored one.
    let task = replay::task::TaskTable::builtin()
        .find("FetchPush-v4")
        .unwrap();
    let ack = restored
        .insert(replay::synthetic::episode(
            task,
            50,
            &mut SmallRng::seed_from_u64(9),
        ))
        .await;
    assert!(
        ack.episode_id > before.last().unwrap().id,
        "{} after {}",
        ack.episode_id,
        before.last().unwrap().id
    );
    fs::remove_dir_all(&dir).unwrap();
}

/// A checkpoint file of `records` (format `version`), as `persistence::write` lays it out.
fn checkpoint_file(dir: &Path, version: u32, records: Vec<pb::checkpoint_record::Record>) {
    use prost::Message;
    let mut bytes = b"KERRPLY\0".to_vec();
    bytes.extend_from_slice(&version.to_le_bytes());
    for r in records {
        bytes.extend(pb::CheckpointRecord { record: Some(r) }.encode_length_delimited_to_vec());
    }
    fs::create_dir_all(dir).unwrap();
    fs::write(persistence::path(dir), bytes).unwrap();
}

#[tokio::test]
async fn copies_are_stored_as_transforms_and_format_1_still_reads() {
    use pb::checkpoint_record::Record;
    use prost::Message;
    let replay = filled(8).await;
    let dir = scratch("compact");
    let written = persistence::write(&replay, &dir).unwrap();
    let episodes = stored(&replay);
    let full: usize = episodes.iter().map(|e| e.encoded_len()).sum();
    assert!(
        written.bytes * 8 < full as u64,
        "{} bytes, {full} with every copy in full",
        written.bytes
    );

    // The previous format, every copy in full, restores to the same store.
    let (inserted, sampled) = limiter_counts(&replay);
    let table = pb::CheckpointTable {
        env_id: "FetchPush-v4".into(),
        inserted_transitions: inserted,
        sampled_transitions: sampled,
    };
    let end = pb::CheckpointEnd {
        tables: 1,
        episodes: episodes.len() as u64,
        next_episode_id: episodes.last().unwrap().id + 1,
    };
    let mut records = vec![Record::Table(table.clone())];
    records.extend(episodes.iter().cloned().map(Record::Episode));
    records.push(Record::End(end));
    checkpoint_file(&dir, 1, records);
    let old = Replay::new(small()).unwrap();
    persistence::restore(&old, &dir).unwrap();
    assert_eq!(stored(&old), episodes);
    assert_eq!(
        old.sample(&request(5)).await.unwrap(),
        replay.sample(&request(5)).await.unwrap()
    );

    // A copy without data must follow its real episode.
    let copy = episodes.iter().find(|e| e.source_id != e.id).unwrap();
    let orphan = pb::StoredEpisode {
        episode: None,
        ..copy.clone()
    };
    let end = pb::CheckpointEnd {
        tables: 1,
        episodes: 1,
        next_episode_id: copy.id + 1,
    };
    checkpoint_file(
        &dir,
        2,
        vec![
            Record::Table(table),
            Record::Episode(orphan),
            Record::End(end),
        ],
    );
    let err = persistence::restore(&Replay::new(small()).unwrap(), &dir)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no data, and its source"), "{err}");
    fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test]
async fn no_checkpoint_means_an_empty_start() {
    let replay = Replay::new(ReplayConfig::default()).unwrap();
    assert_eq!(
        persistence::restore(&replay, &scratch("none")).unwrap(),
        None
    );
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
    let err = persistence::restore(&fresh(), &dir)
        .unwrap_err()
        .to_string();
    assert!(err.contains("truncated"), "{err}");

    let mut bad = good.clone();
    bad[0] = b'X';
    fs::write(&file, &bad).unwrap();
    let err = persistence::restore(&fresh(), &dir)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("bad magic") && err.contains("move it away"),
        "{err}"
    );

    // A damaged length prefix must not become a huge allocation (found by fuzz/restore).
    let mut huge = good[..12].to_vec();
    huge.extend_from_slice(&[0xff, 0xff, 0xff, 0xff, 0x0f]);
    fs::write(&file, &huge).unwrap();
    let err = persistence::restore(&fresh(), &dir)
        .unwrap_err()
        .to_string();
    assert!(err.contains("claims 4294967295 bytes"), "{err}");

    let mut newer = good;
    newer[8] = 99;
    fs::write(&file, &newer).unwrap();
    let err = persistence::restore(&fresh(), &dir)
        .unwrap_err()
        .to_string();
    assert!(err.contains("format 99"), "{err}");
    fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test]
async fn every_acknowledged_episode_survives_a_crash_without_a_checkpoint() {
    for policy in [SyncPolicy::Always, SyncPolicy::Interval, SyncPolicy::Never] {
        let dir = scratch(&format!("wal-only-{policy:?}"));
        let before = logging(&dir, policy);
        insert(&before, 7, 5).await;
        before.sample(&request(1)).await.unwrap();
        insert(&before, 1, 6).await;
        // Dropped without a checkpoint, as by kill -9: only the log has these episodes.
        let after = logging(&dir, policy);
        assert_eq!(
            stored(&after),
            stored(&before),
            "{policy:?}: every trajectory with its id, origin and data"
        );
        assert_eq!(
            limiter_counts(&after),
            limiter_counts(&before),
            "{policy:?}: the rate limiter's counts"
        );
        assert_eq!(
            after.sample(&request(7)).await.unwrap(),
            before.sample(&request(7)).await.unwrap()
        );
        fs::remove_dir_all(&dir).unwrap();
    }
}

#[tokio::test]
async fn a_checkpoint_truncates_the_log_and_a_restore_joins_both() {
    let dir = scratch("wal-and-checkpoint");
    let before = logging(&dir, SyncPolicy::Always);
    insert(&before, 5, 8).await;
    assert_eq!(segments(&dir).len(), 1);
    persistence::write(&before, &dir).unwrap();
    assert_eq!(
        segments(&dir).len(),
        1,
        "the checkpointed segment is gone, a fresh one takes new records"
    );
    insert(&before, 3, 9).await;

    let after = Replay::new(small()).unwrap();
    let summary = persistence::restore(&after, &dir)
        .unwrap()
        .expect("something to restore");
    assert_eq!(
        summary.logged, 3,
        "only the episodes after the checkpoint come from the log"
    );
    assert_eq!(stored(&after), stored(&before));
    assert_eq!(limiter_counts(&after), limiter_counts(&before));
    let next = after
        .insert(replay::synthetic::episode(
            replay::task::TaskTable::builtin()
                .find("FetchPush-v4")
                .unwrap(),
            50,
            &mut SmallRng::seed_from_u64(1),
        ))
        .await;
    assert!(next.episode_id > stored(&before).last().unwrap().id);
    fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test]
async fn a_crash_after_a_crash_loses_nothing_acknowledged() {
    let dir = scratch("wal-twice");
    let first = logging(&dir, SyncPolicy::Always);
    insert(&first, 3, 11).await;
    // Killed while writing a fourth record: its frame is cut short.
    let segment = segments(&dir).pop().unwrap();
    let mut bytes = fs::read(&segment).unwrap();
    let torn = bytes[12..12 + 8 + 100].to_vec();
    bytes.extend_from_slice(&torn);
    fs::write(&segment, &bytes).unwrap();
    let second = logging(&dir, SyncPolicy::Always);
    assert_eq!(stored(&second), stored(&first));
    assert_eq!(
        segments(&dir).len(),
        1,
        "the restart checkpointed, leaving only a fresh segment"
    );
    insert(&second, 2, 12).await;
    // Killed again before any checkpoint of its own.
    let third = logging(&dir, SyncPolicy::Always);
    assert_eq!(stored(&third), stored(&second));
    assert_eq!(limiter_counts(&third), limiter_counts(&second));
    fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test]
async fn a_torn_last_record_is_ignored_and_older_damage_refused() {
    let dir = scratch("wal-damage");
    let before = logging(&dir, SyncPolicy::Always);
    insert(&before, 3, 10).await;
    let full = stored(&before);
    let segment = segments(&dir).pop().unwrap();
    let good = fs::read(&segment).unwrap();

    // Killed in the middle of writing a fourth record: the three acknowledged ones come back.
    let mut torn = good.clone();
    torn.extend_from_slice(&good[12..12 + 8 + 100]);
    fs::write(&segment, &torn).unwrap();
    let after = Replay::new(small()).unwrap();
    assert_eq!(
        persistence::restore(&after, &dir).unwrap().unwrap().logged,
        3
    );
    assert_eq!(stored(&after), full);

    // The same damage in a segment that is not the newest is not a torn write.
    fs::write(&segment, &torn).unwrap();
    let newer = wal::log_dir(&dir).join("wal-9999999999.log");
    fs::write(&newer, b"KERWAL\0\0\x01\0\0\0").unwrap();
    let err = persistence::restore(&Replay::new(small()).unwrap(), &dir)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&segment.display().to_string()) && err.contains("older segment"),
        "{err}"
    );

    // A flipped bit inside a record fails its checksum.
    let mut flipped = good;
    flipped[12 + 8 + 10] ^= 0x40;
    fs::write(&segment, &flipped).unwrap();
    fs::remove_file(&newer).unwrap();
    let err = persistence::restore(&Replay::new(small()).unwrap(), &dir)
        .unwrap_err()
        .to_string();
    assert!(err.contains("checksum"), "{err}");
    fs::remove_dir_all(&dir).unwrap();
}
