//! Checkpoints and the write-ahead log: a restored server holds exactly the trajectories
//! (ids, origin, data), the rate limiter's counts and the stats' totals it had, samples at
//! once and identically, goes on with fresh ids; what was acknowledged after the last
//! checkpoint comes back from the log; a damaged checkpoint is passed over for the one
//! before it, and damage nothing can stand in for is refused with the file and the reason.

use std::fs;
use std::path::{Path, PathBuf};

use ker_proto::v1 as pb;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::persistence;
use replay::record_file;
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
    let names: Vec<_> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(
        names,
        ["replay-0000000001.ckpt"],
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
    assert_eq!(totals(a), totals(b), "the stats' totals");
    assert!(
        totals(a).0 == 8 && totals(a).2 > 0 && totals(a).5 == 1,
        "{:?}",
        totals(a)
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

/// A stats message's running totals: inserted, rejected copies, evicted, evals, eval
/// successes, sampled batches.
fn totals(t: &pb::TableStats) -> (u64, u64, u64, u64, u64, u64) {
    (
        t.inserted_real_episodes,
        t.copies_rejected,
        t.evicted_episodes,
        t.eval_episodes,
        t.eval_successes,
        t.sampled_batches,
    )
}

/// A checkpoint file of `records`, laid out and closed as `persistence::write` does, named
/// for log segment 1.
fn checkpoint_file(dir: &Path, records: Vec<pb::checkpoint_record::Record>) {
    use prost::Message;
    let mut w = record_file::Writer::new(Vec::new(), persistence::KIND).unwrap();
    for r in records {
        w.append(&pb::CheckpointRecord { record: Some(r) }.encode_to_vec())
            .unwrap();
    }
    let end = pb::CheckpointEnd {
        first_log_segment: 1,
        digest: w.digest(),
        ..Default::default()
    };
    let end = pb::checkpoint_record::Record::End(end);
    w.append(&pb::CheckpointRecord { record: Some(end) }.encode_to_vec())
        .unwrap();
    fs::create_dir_all(dir).unwrap();
    fs::write(persistence::path(dir, 1), w.into_inner()).unwrap();
}

#[tokio::test]
async fn copies_are_stored_as_transforms_and_one_without_its_source_is_refused() {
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

    // A copy without data must follow its real episode.
    let copy = episodes.iter().find(|e| e.source_id != e.id).unwrap();
    let orphan = pb::StoredEpisode {
        episode: None,
        ..copy.clone()
    };
    fs::remove_dir_all(&dir).unwrap();
    checkpoint_file(
        &dir,
        vec![
            Record::Table(pb::CheckpointTable {
                env_id: "FetchPush-v4".into(),
                ker_digest: None,
            }),
            Record::Episode(orphan),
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
async fn a_damaged_only_checkpoint_is_refused_with_the_reason() {
    let replay = filled(2).await;
    let dir = scratch("damaged");
    persistence::write(&replay, &dir).unwrap();
    let file = persistence::path(&dir, 1);
    let good = fs::read(&file).unwrap();
    let refused = |bytes: &[u8]| {
        fs::write(&file, bytes).unwrap();
        let err = persistence::restore(&Replay::new(small()).unwrap(), &dir)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(&file.display().to_string()) && err.contains("move"),
            "{err}"
        );
        err
    };

    let err = refused(&good[..good.len() - 3]);
    assert!(err.contains("cut short"), "{err}");
    let err = refused(&good[..good.len() / 2]);
    assert!(err.contains("cut short"), "{err}");
    let mut bad = good.clone();
    bad[0] = b'X';
    assert!(refused(&bad).contains("bad magic"));
    // An older format (no checksums) is refused by its number, not read.
    let mut older = good.clone();
    older[8] = 2;
    let err = refused(&older);
    assert!(
        err.contains("format 2; this server reads format 3 only"),
        "{err}"
    );
    // A length that checks out but is impossible must not become a huge allocation.
    let mut huge = good[..12].to_vec();
    huge.extend_from_slice(&record_file::frame(&[])[..]);
    huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    let head = crc32c(&huge[12..20]);
    huge[20..24].copy_from_slice(&head.to_le_bytes());
    assert!(refused(&huge).contains("a record of 4294967295 bytes"));
    // Records dropped whole keep every frame's checksum; the closing digest catches it.
    let second = 12 + 12 + u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let len = u32::from_le_bytes(good[second..second + 4].try_into().unwrap()) as usize;
    let mut dropped = good[..second].to_vec();
    dropped.extend_from_slice(&good[second + 12 + len..]);
    let err = refused(&dropped);
    assert!(err.contains("checksum of the file"), "{err}");
    fs::remove_dir_all(&dir).unwrap();
}

fn crc32c(bytes: &[u8]) -> u32 {
    // CRC-32C of `bytes`: the body checksum record_file puts in a frame.
    let framed = record_file::frame(bytes);
    u32::from_le_bytes(framed[4..8].try_into().unwrap())
}

/// Two checkpoints and the log after the older: whatever one byte of the newest checkpoint
/// is flipped to, the restart falls back to the older one and the log, and serves exactly
/// what was acknowledged; the damaged file is set aside and a fresh checkpoint written.
#[tokio::test]
async fn a_damaged_newest_checkpoint_falls_back_to_the_older_and_the_log() {
    let dir = scratch("fallback");
    let before = logging(&dir, SyncPolicy::Always);
    insert(&before, 4, 21).await;
    let older = persistence::write(&before, &dir).unwrap().path.unwrap();
    insert(&before, 3, 22).await;
    before.sample(&request(2)).await.unwrap();
    let newer = persistence::write(&before, &dir).unwrap().path.unwrap();
    insert(&before, 2, 23).await;
    let expected = stored(&before);
    let good = fs::read(&newer).unwrap();
    let mut bad = good.clone();
    bad[good.len() * 7 / 10] ^= 0x04;
    fs::write(&newer, &bad).unwrap();

    let after = Replay::new(small()).unwrap();
    let (summary, _log) = persistence::open(&after, &dir, SyncPolicy::Always).unwrap();
    let summary = summary.unwrap();
    assert_eq!(summary.path.as_deref(), Some(older.as_path()));
    assert_eq!(summary.skipped.len(), 1);
    assert_eq!(summary.skipped[0].0, newer);
    assert_eq!(summary.logged, 5, "the episodes after the older checkpoint");
    assert_eq!(stored(&after), expected);
    assert_eq!(limiter_counts(&after), limiter_counts(&before));
    assert!(newer.with_extension("ckpt.damaged").exists(), "set aside");
    let kept = persistence::checkpoints(&dir).unwrap();
    assert_eq!(kept.len(), 2, "{kept:?}");
    assert!(kept.iter().all(|(_, p)| *p != newer));
    drop(after);

    // Without the log that leads past it, falling back would lose episodes: refused.
    let dir2 = scratch("fallback-no-log");
    let before = logging(&dir2, SyncPolicy::Always);
    insert(&before, 3, 24).await;
    persistence::write(&before, &dir2).unwrap();
    insert(&before, 2, 25).await;
    let newer = persistence::write(&before, &dir2).unwrap().path.unwrap();
    let segment = wal::segment_path(&dir2, persistence::checkpoints(&dir2).unwrap()[1].0);
    fs::remove_file(&segment).unwrap();
    fs::write(&newer, &fs::read(&newer).unwrap()[..100]).unwrap();
    let err = persistence::restore(&Replay::new(small()).unwrap(), &dir2)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&newer.display().to_string()) && err.contains("would lose episodes"),
        "{err}"
    );
    fs::remove_dir_all(&dir).unwrap();
    fs::remove_dir_all(&dir2).unwrap();
}

/// One byte flipped at random places of every file of a store with two checkpoints and a
/// log: each start either serves exactly what was acknowledged, or refuses naming the
/// damaged file. A damaged checkpoint never refuses (the other one stands in for it).
#[tokio::test]
async fn a_flipped_byte_anywhere_is_never_served() {
    use rand::Rng;
    let dir = scratch("flips");
    let before = logging(&dir, SyncPolicy::Always);
    insert(&before, 4, 31).await;
    persistence::write(&before, &dir).unwrap();
    insert(&before, 3, 32).await;
    persistence::write(&before, &dir).unwrap();
    insert(&before, 3, 33).await;
    let expected = stored(&before);
    drop(before);
    let mut files: Vec<PathBuf> = persistence::checkpoints(&dir)
        .unwrap()
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    files.extend(segments(&dir));
    assert_eq!(files.len(), 4, "two checkpoints, two segments: {files:?}");
    let pristine: Vec<Vec<u8>> = files.iter().map(|f| fs::read(f).unwrap()).collect();
    let mut rng = SmallRng::seed_from_u64(45);
    let (mut served, mut refused) = (0, 0);
    for case in 0..240 {
        let work = scratch("flips-case");
        fs::create_dir_all(wal::log_dir(&work)).unwrap();
        let which = case % files.len();
        let mut target = PathBuf::new();
        for (i, (f, bytes)) in files.iter().zip(&pristine).enumerate() {
            let to = work.join(f.strip_prefix(&dir).unwrap());
            let mut bytes = bytes.clone();
            if i == which {
                let at = rng.random_range(0..bytes.len());
                bytes[at] ^= 1 << rng.random_range(0..8);
                target = to.clone();
            }
            fs::write(&to, bytes).unwrap();
        }
        let after = Replay::new(small()).unwrap();
        match persistence::open(&after, &work, SyncPolicy::Never) {
            Ok(_) => {
                assert_eq!(
                    stored(&after),
                    expected,
                    "case {case}: {}",
                    target.display()
                );
                served += 1;
            }
            Err(e) => {
                let e = e.to_string();
                assert!(
                    target.extension().is_some_and(|x| x == "log")
                        && e.contains(&target.display().to_string()),
                    "case {case}: {e}"
                );
                refused += 1;
            }
        }
        fs::remove_dir_all(&work).unwrap();
    }
    assert!(
        served > 120 && refused > 0,
        "{served} served, {refused} refused"
    );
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
async fn checkpoints_keep_the_log_from_the_older_one_on_and_a_restore_joins_both() {
    let dir = scratch("wal-and-checkpoint");
    let before = logging(&dir, SyncPolicy::Always);
    insert(&before, 5, 8).await;
    assert_eq!(segments(&dir).len(), 1);
    persistence::write(&before, &dir).unwrap();
    assert_eq!(
        segments(&dir).len(),
        1,
        "with one checkpoint, the segment before it is gone; a fresh one takes new records"
    );
    insert(&before, 1, 7).await;
    persistence::write(&before, &dir).unwrap();
    persistence::write(&before, &dir).unwrap();
    let kept: Vec<u64> = persistence::checkpoints(&dir)
        .unwrap()
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    assert_eq!(kept, [3, 4], "the newest two");
    assert_eq!(
        segments(&dir).len(),
        2,
        "segments 3 and 4, from the older one on"
    );
    insert(&before, 3, 9).await;

    let after = Replay::new(small()).unwrap();
    let summary = persistence::restore(&after, &dir)
        .unwrap()
        .expect("something to restore");
    assert_eq!(
        summary.logged, 3,
        "only the episodes after the newest checkpoint come from the log"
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
    let torn = bytes[12..12 + 12 + 100].to_vec();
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
async fn a_torn_last_record_is_cut_off_and_other_damage_refused() {
    let dir = scratch("wal-damage");
    let before = logging(&dir, SyncPolicy::Always);
    insert(&before, 3, 10).await;
    let full = stored(&before);
    let segment = segments(&dir).pop().unwrap();
    let good = fs::read(&segment).unwrap();

    // Killed in the middle of writing a fourth record: the three acknowledged ones come back,
    // and the segment is cut back to them.
    let mut torn = good.clone();
    torn.extend_from_slice(&good[12..12 + 12 + 100]);
    fs::write(&segment, &torn).unwrap();
    let after = Replay::new(small()).unwrap();
    let (summary, _log) = persistence::open(&after, &dir, SyncPolicy::Always).unwrap();
    assert_eq!(summary.unwrap().logged, 3);
    assert_eq!(stored(&after), full);
    drop(after);
    fs::remove_dir_all(&dir).unwrap();

    let dir = scratch("wal-damage");
    let before = logging(&dir, SyncPolicy::Always);
    insert(&before, 3, 10).await;
    drop(before);
    // Behind a segment that holds only its header (a checkpoint started it during that
    // write), the same cut is still a torn write: the three come back.
    fs::write(&segment, &torn).unwrap();
    let newer = wal::segment_path(&dir, 2);
    fs::write(&newer, record_file::header(wal::KIND)).unwrap();
    let after = Replay::new(small()).unwrap();
    assert_eq!(
        persistence::restore(&after, &dir).unwrap().unwrap().logged,
        3
    );
    // Behind a segment that holds a record, it is damage.
    let first_len = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let mut later = record_file::header(wal::KIND).to_vec();
    later.extend_from_slice(&good[12..12 + 12 + first_len]);
    fs::write(&newer, &later).unwrap();
    let err = persistence::restore(&Replay::new(small()).unwrap(), &dir)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&segment.display().to_string()) && err.contains("cut short"),
        "{err}"
    );
    fs::remove_file(&newer).unwrap();

    // A flipped bit inside the last, acknowledged record fails its checksum: refused, with
    // how to drop it if it was a write the power cut.
    let mut flipped = good;
    let at = flipped.len() - 5;
    flipped[at] ^= 0x40;
    fs::write(&segment, &flipped).unwrap();
    let err = persistence::restore(&Replay::new(small()).unwrap(), &dir)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("checksum") && err.contains("truncate -s"),
        "{err}"
    );
    fs::remove_dir_all(&dir).unwrap();
}

/// A server with `small()`'s settings but `tasks` (the built-in table's text edited) and
/// `max_episode_steps`, restoring from `dir`: the error's text, or None when it restores.
fn restore_with(dir: &Path, tasks: &str, max_episode_steps: usize) -> Option<String> {
    let config = ReplayConfig {
        tasks: replay::task::TaskTable::parse(tasks, "edited")
            .unwrap()
            .leak(),
        max_episode_steps,
        ..small()
    };
    persistence::restore(&Replay::new(config).unwrap(), dir)
        .err()
        .map(|e| e.to_string())
}

#[tokio::test]
async fn whole_data_that_other_settings_refuse_is_refused_as_such_never_as_damage() {
    let builtin = replay::task::TaskTable::builtin_toml();
    let moved_pivot = builtin.replace("pivot = [0.695, 0.75, 0.0]", "pivot = [0.7, 0.75, 0.0]");
    let other_bound = builtin.replace("theta_max = 0.1443", "theta_max = 0.1");
    let parts: Vec<&str> = builtin.split("[[task]]").collect();
    let reach_only = format!("{}[[task]]{}", parts[0], parts[1]);
    assert!(reach_only.contains("FetchReach-v4") && !reach_only.contains("FetchPush-v4"));
    let dirs = [("settings-checkpoint", true), ("settings-log", false)];
    for (name, checkpointed) in dirs {
        let dir = scratch(name);
        let before = logging(&dir, SyncPolicy::Never);
        insert(&before, 6, 4).await;
        if checkpointed {
            persistence::write(&before, &dir).unwrap();
        }
        drop(before);
        let files = |dir: &Path| {
            let mut names: Vec<_> = fs::read_dir(dir)
                .unwrap()
                .map(|e| e.unwrap().file_name())
                .collect();
            names.sort();
            names
        };
        let untouched = files(&dir);
        for (tasks, steps, says) in [
            (
                moved_pivot.as_str(),
                50,
                "made with another symmetry of FetchPush-v4",
            ),
            (
                builtin,
                40,
                "50 steps is more than the server's limit of 40",
            ),
            (reach_only.as_str(), 50, "unknown env \"FetchPush-v4\""),
        ] {
            let err = restore_with(&dir, tasks, steps)
                .unwrap_or_else(|| panic!("{name}: restored despite {says}"));
            assert!(err.contains(says), "{name}: {err}");
            assert!(err.contains("the data is whole"), "{name}: {err}");
            assert!(!err.contains("restore a good copy"), "{name}: {err}");
            assert_eq!(
                files(&dir),
                untouched,
                "{name}: nothing set aside or renamed"
            );
        }
        // What only chooses new copies (the angle bound) may change across a restart.
        assert_eq!(restore_with(&dir, &other_bound, 50), None, "{name}");
        assert_eq!(restore_with(&dir, builtin, 50), None, "{name}");
        fs::remove_dir_all(&dir).unwrap();
    }
}
