//! Checkpoints of the whole store: every table's stored trajectories (real and KER copies,
//! with their ids and origin) and its rate limiter's counts, so that a restarted server
//! samples exactly what it held and where the samples-per-insert ratio stood.
//!
//! Format (version [`FORMAT`]), in `DIR/replay.ckpt`: the magic `KERRPLY\0`, a little-endian
//! u32 version, then length-delimited `ker.v1.CheckpointRecord`s (see `proto/ker/v1/
//! replay.proto`): per table a `table` record followed by its episodes oldest first, then an
//! `end` record with the totals, without which the file is refused as truncated. A KER
//! copy written after its real episode carries only its transform (format 2; format 1
//! wrote every copy in full and is still read): a restore rebuilds it with the same maths
//! KER used, so a checkpoint of KER's 16 trajectories per episode is about the size of the
//! real episodes alone. A
//! checkpoint is written to `replay.ckpt.tmp`, fsynced, renamed over the old one and the
//! directory fsynced, so a crash leaves either the old checkpoint or the new one. Episodes
//! acknowledged after the last checkpoint are in the write-ahead log ([`crate::wal`]),
//! which a checkpoint truncates and a restore replays after the checkpoint.

use std::fs::{self, File};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use ker_proto::v1 as pb;
use pb::checkpoint_record::Record;
use prost::Message;

use crate::episode::{EpisodeData, validate};
use crate::error::PersistError;
use crate::framing::{MAX_RECORD_BYTES, read_varint};
use crate::server::Replay;
use crate::wal;

/// Bumped whenever the file's layout or a record's meaning changes.
pub const FORMAT: u32 = 2;
/// The oldest format this server still reads (1: every copy in full).
const OLDEST_FORMAT: u32 = 1;
const MAGIC: &[u8; 8] = b"KERRPLY\0";
const FILE: &str = "replay.ckpt";
/// Episodes copied out of a table under one read lock.
const PAGE: usize = 256;

/// What a checkpoint holds (and, after a restore, what the log added to it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    pub tables: u32,
    /// Trajectories in the checkpoint.
    pub episodes: u64,
    pub bytes: u64,
    /// Real episodes replayed from the write-ahead log (restore only).
    pub logged: u64,
    /// Log segments found (restore only).
    pub log_segments: usize,
}

pub fn path(dir: &Path) -> PathBuf {
    dir.join(FILE)
}

/// Restores `replay` from `dir`, then logs every insert there from now on; when the log had
/// segments, writes a checkpoint at once, so the log starts afresh (a record torn by the
/// crash is never left behind a newer segment, where it would read as damage).
pub fn open(
    replay: &Replay,
    dir: &Path,
    policy: wal::SyncPolicy,
) -> Result<(Option<Summary>, std::sync::Arc<wal::Wal>), PersistError> {
    let restored = restore(replay, dir)?;
    let log = std::sync::Arc::new(wal::Wal::open(dir, policy)?);
    replay.log_to(log.clone());
    if restored.is_some_and(|s| s.log_segments > 0) {
        write(replay, dir)?;
    }
    Ok((restored, log))
}

/// Writes a checkpoint of `replay` into `dir` (made if missing), atomically.
pub fn write(replay: &Replay, dir: &Path) -> Result<Summary, PersistError> {
    let _one_at_a_time = replay.checkpointing();
    let started = Instant::now();
    fs::create_dir_all(dir).map_err(|e| PersistError::io("create", dir, e))?;
    let tmp = dir.join(format!("{FILE}.tmp"));
    let file = File::create(&tmp).map_err(|e| PersistError::io("create", &tmp, e))?;
    let mut out = BufWriter::with_capacity(1 << 20, file);
    let io = |e| PersistError::io("write", &tmp, e);
    out.write_all(MAGIC).map_err(io)?;
    out.write_all(&FORMAT.to_le_bytes()).map_err(io)?;
    let mut summary = Summary::default();
    // The log's records from here on go to a new segment, so the old ones hold only
    // episodes stored before `last_id` is read, all of which this checkpoint holds.
    let rotated = replay.wal().map(|w| w.rotate()).transpose()?;
    // Everything stored up to now; episodes inserted while this runs wait for the next one.
    let last_id = replay.episode_ids().peek_next() - 1;
    let record = |r: Record, out: &mut BufWriter<File>| -> Result<u64, PersistError> {
        let bytes = pb::CheckpointRecord { record: Some(r) }.encode_length_delimited_to_vec();
        out.write_all(&bytes).map_err(io)?;
        Ok(bytes.len() as u64)
    };
    for env in replay.tables_now() {
        summary.bytes += record(
            Record::Table(env.limiter.checkpoint_record(&env.task.env_id)),
            &mut out,
        )?;
        summary.tables += 1;
        let mut after = 0;
        // The last real episode written: its copies right after it go without their data.
        let mut source = None;
        loop {
            let page = env.table.read(after, PAGE, false);
            let Some(last) = page.last() else { break };
            after = last.0.id;
            for (meta, data) in page.into_iter().filter(|(m, _)| m.id <= last_id) {
                let rebuilt_on_restore =
                    meta.source_id != meta.id && source == Some(meta.source_id);
                if meta.source_id == meta.id {
                    source = Some(meta.id);
                }
                let mut stored = meta.to_stored(data, &env.task.env_id);
                if rebuilt_on_restore {
                    stored.episode = None;
                }
                summary.bytes += record(Record::Episode(stored), &mut out)?;
                summary.episodes += 1;
            }
            if after >= last_id {
                break;
            }
        }
    }
    summary.bytes += record(
        Record::End(pb::CheckpointEnd {
            tables: summary.tables,
            episodes: summary.episodes,
            next_episode_id: last_id + 1,
        }),
        &mut out,
    )?;
    let file = out
        .into_inner()
        .map_err(|e| PersistError::io("write", &tmp, e.into_error()))?;
    file.sync_all()
        .map_err(|e| PersistError::io("fsync", &tmp, e))?;
    let target = path(dir);
    fs::rename(&tmp, &target).map_err(|e| PersistError::io("rename into place", &target, e))?;
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| PersistError::io("fsync", dir, e))?;
    if let (Some(wal), Some(through)) = (replay.wal(), rotated) {
        wal.remove_through(through)?;
    }
    tracing::info!(?summary, secs = started.elapsed().as_secs_f64(), path = %target.display(), "replay checkpoint written");
    Ok(summary)
}

/// Loads the checkpoint in `dir` into an empty `replay`, then the episodes the log holds
/// after it; None when there is neither yet.
pub fn restore(replay: &Replay, dir: &Path) -> Result<Option<Summary>, PersistError> {
    let checkpoint = restore_checkpoint(replay, dir)?;
    let log = wal::recover(dir)?;
    if checkpoint.is_none() && log.segments == 0 {
        return Ok(None);
    }
    let mut summary = checkpoint.unwrap_or_default();
    summary.log_segments = log.segments;
    summary.logged = replay_log(replay, log, &wal::log_dir(dir))?;
    Ok(Some(summary))
}

/// Puts back the log's episodes that the checkpoint does not hold, in id order, each with
/// its KER copies rebuilt from the logged transforms, and moves each table's rate-limiter
/// counts on to the largest logged (samples after the last logged insert are not counted).
fn replay_log(replay: &Replay, log: wal::Recovered, dir: &Path) -> Result<u64, PersistError> {
    let started = Instant::now();
    let first_new = replay.episode_ids().peek_next();
    let mut records: Vec<_> = log
        .records
        .into_iter()
        .filter(|r| r.episode_id >= first_new)
        .collect();
    records.sort_by_key(|r| r.episode_id);
    let mut counts: std::collections::BTreeMap<String, (u64, u64)> = Default::default();
    let mut next_id = first_new;
    for record in &records {
        let id = record.episode_id;
        let episode = record
            .episode
            .clone()
            .ok_or_else(|| PersistError::corrupt(dir, &format!("episode {id}: no data")))?;
        let valid = validate(
            episode,
            replay.config().tasks,
            replay.config().max_episode_steps,
        )
        .map_err(|e| PersistError::corrupt(dir, &format!("episode {id}: {e}")))?;
        let env = replay
            .resolve(&valid.task.env_id)
            .map_err(|e| PersistError::corrupt(dir, &e.to_string()))?;
        let count = counts.entry(valid.task.env_id.clone()).or_default();
        count.0 = count.0.max(record.inserted_transitions);
        count.1 = count.1.max(record.sampled_transitions);
        env.restore_logged(id, valid.data, &record.copies)
            .map_err(|e| PersistError::corrupt(dir, &e.to_string()))?;
        next_id = id
            .checked_add(1 + record.copies.len() as u64)
            .ok_or_else(|| {
                PersistError::corrupt(dir, &format!("episode {id}: an id past the last one"))
            })?;
    }
    replay.episode_ids().restore_next(next_id);
    for (env_id, (inserted, sampled)) in counts {
        let env = replay
            .resolve(&env_id)
            .map_err(|e| PersistError::corrupt(dir, &e.to_string()))?;
        env.limiter.advance_to(inserted, sampled);
    }
    if log.torn_tail {
        tracing::warn!(dir = %dir.display(), "the write-ahead log ends in a record cut short (the server died writing it, before its ack); ignored");
    }
    tracing::info!(
        episodes = records.len(),
        segments = log.segments,
        secs = started.elapsed().as_secs_f64(),
        "write-ahead log replayed"
    );
    Ok(records.len() as u64)
}

/// Loads `DIR/replay.ckpt`; None when there is none.
fn restore_checkpoint(replay: &Replay, dir: &Path) -> Result<Option<Summary>, PersistError> {
    let file_path = path(dir);
    let file = match File::open(&file_path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(PersistError::io("open", &file_path, e)),
    };
    let started = Instant::now();
    let mut input = BufReader::with_capacity(1 << 20, file);
    let mut head = [0u8; 12];
    input
        .read_exact(&mut head)
        .map_err(|_| PersistError::corrupt(&file_path, "shorter than its 12-byte header"))?;
    if &head[..8] != MAGIC {
        return Err(PersistError::corrupt(
            &file_path,
            "not a replay checkpoint (bad magic)",
        ));
    }
    let version = u32::from_le_bytes(head[8..12].try_into().expect("4 bytes"));
    if !(OLDEST_FORMAT..=FORMAT).contains(&version) {
        return Err(PersistError::corrupt(
            &file_path,
            &format!("format {version}, this server reads formats {OLDEST_FORMAT} to {FORMAT}"),
        ));
    }
    let mut summary = Summary {
        bytes: 12,
        ..Summary::default()
    };
    let mut table = None;
    // The last real episode read, which the copies after it are rebuilt from.
    let mut source: Option<(u64, EpisodeData)> = None;
    let mut buf = Vec::new();
    loop {
        let Some(len) =
            read_varint(&mut input).map_err(|e| PersistError::io("read", &file_path, e))?
        else {
            return Err(PersistError::corrupt(
                &file_path,
                "truncated: no end record",
            ));
        };
        if len > MAX_RECORD_BYTES {
            return Err(PersistError::corrupt(
                &file_path,
                &format!("a record claims {len} bytes"),
            ));
        }
        // Read as far as the file goes, so a damaged length cannot make a huge allocation.
        buf.clear();
        let got = input
            .by_ref()
            .take(len)
            .read_to_end(&mut buf)
            .map_err(|e| PersistError::io("read", &file_path, e))?;
        if got as u64 != len {
            return Err(PersistError::corrupt(
                &file_path,
                "truncated inside a record",
            ));
        }
        summary.bytes += len + prost::encoding::encoded_len_varint(len) as u64;
        let record = pb::CheckpointRecord::decode(buf.as_slice())
            .map_err(|e| PersistError::corrupt(&file_path, &format!("undecodable record: {e}")))?;
        match record.record {
            Some(Record::Table(t)) => {
                let env = replay
                    .resolve(&t.env_id)
                    .map_err(|e| PersistError::corrupt(&file_path, &e.to_string()))?;
                env.limiter.restore_record(&t);
                summary.tables += 1;
                table = Some(env);
                source = None;
            }
            Some(Record::Episode(stored)) => {
                let env = table.as_ref().ok_or_else(|| {
                    PersistError::corrupt(&file_path, "an episode before any table")
                })?;
                env.restore_record(
                    stored,
                    replay.config().tasks,
                    replay.config().max_episode_steps,
                    &mut source,
                )
                .map_err(|e| PersistError::corrupt(&file_path, &e.to_string()))?;
                summary.episodes += 1;
            }
            Some(Record::End(end)) => {
                if (end.tables, end.episodes) != (summary.tables, summary.episodes) {
                    return Err(PersistError::corrupt(
                        &file_path,
                        &format!(
                            "the end record counts {} tables and {} episodes, the file holds {} and {}",
                            end.tables, end.episodes, summary.tables, summary.episodes
                        ),
                    ));
                }
                replay.episode_ids().restore_next(end.next_episode_id);
                break;
            }
            None => return Err(PersistError::corrupt(&file_path, "an empty record")),
        }
    }
    tracing::info!(?summary, secs = started.elapsed().as_secs_f64(), path = %file_path.display(), "replay checkpoint restored");
    Ok(Some(summary))
}
