//! Checkpoints of the whole store, so that a restarted server samples exactly what it held
//! and where its rate limiters stood, and never serves a damaged checkpoint.
//!
//! A checkpoint is the file `DIR/replay-NNNNNNNNNN.ckpt`, a [`crate::record_file`] of
//! `ker.v1.CheckpointRecord`s (magic `KERRPLY\0`): per table a `table` record, its rate
//! limiter's and its stats' own records, then its episodes oldest first; last an `end`
//! record with the totals and the CRC-32C of every byte before it. NNNNNNNNNN is the first
//! log segment after the checkpoint: the checkpoint starts that segment before it reads the
//! store, so that episodes acknowledged from then on are in the log ([`crate::wal`]). A KER
//! copy written after its real episode carries only its transform, and a restore rebuilds it
//! with the maths KER used.
//!
//! Writing: to `replay-N.ckpt.tmp`, fsynced, renamed into place and the directory fsynced,
//! so a crash leaves the checkpoints there were before. The newest two are kept, with every
//! log segment from the older one's on.
//!
//! Restoring is a dispatch over record kinds: each part takes its own records (the table
//! its episodes, the rate limiter its counts, the stats their totals). The newest checkpoint
//! is first checked whole (every frame's checksums, then the closing digest) and only then
//! loaded, so a damaged one leaves the store untouched; it is then skipped, loudly, for the
//! one before it, with the log on top. Where no checkpoint checks out, the start is refused
//! with every file's fault.

use std::fs::{self, File};
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use ker_proto::v1 as pb;
use pb::checkpoint_record::Record;
use prost::Message;

use crate::episode::validate;
use crate::error::PersistError;
use crate::record_file::{self, Damage, Kind, ReadError};
use crate::server::{EnvTable, Replay};
use crate::wal;

/// Bumped whenever the file's layout or a record's meaning changes.
pub const KIND: Kind = Kind {
    magic: b"KERRPLY\0",
    version: 3,
};
/// Checkpoints kept: the newest, and the one a damaged newest falls back to.
const KEEP: usize = 2;
/// Episodes copied out of a table under one read lock.
const PAGE: usize = 256;
const PREFIX: &str = "replay-";
const SUFFIX: &str = ".ckpt";

/// What a checkpoint holds (and, after a restore, what the log added to it).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Summary {
    pub tables: u32,
    /// Trajectories in the checkpoint.
    pub episodes: u64,
    pub bytes: u64,
    /// The checkpoint restored or written.
    pub path: Option<PathBuf>,
    /// Real episodes replayed from the write-ahead log (restore only).
    pub logged: u64,
    /// Log segments read (restore only).
    pub log_segments: usize,
    /// Newer checkpoints found damaged and passed over, with why (restore only).
    pub skipped: Vec<(PathBuf, String)>,
    /// The log's newest segment ended in a record cut short: the segment, the length of
    /// its whole records, and what was found (restore only).
    pub torn_tail: Option<(PathBuf, u64, Damage)>,
}

/// The checkpoint whose log continues in segment `first_log_segment`.
pub fn path(dir: &Path, first_log_segment: u64) -> PathBuf {
    dir.join(format!("{PREFIX}{first_log_segment:010}{SUFFIX}"))
}

/// The checkpoints in `dir`, oldest first, by their log segment numbers.
pub fn checkpoints(dir: &Path) -> Result<Vec<(u64, PathBuf)>, PersistError> {
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(PersistError::io("list", dir, e)),
    };
    let mut out = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| PersistError::io("list", dir, e))?.path();
        if let Some(n) = number(&path) {
            out.push((n, path));
        }
    }
    out.sort();
    Ok(out)
}

/// Restores `replay` from `dir` and logs every insert there from now on. A damaged
/// checkpoint passed over is renamed `*.damaged` (kept for a look, never read again) and a
/// log's torn tail is cut off; when the log added episodes or a checkpoint was passed
/// over, a checkpoint is written at once.
pub fn open(
    replay: &Replay,
    dir: &Path,
    policy: wal::SyncPolicy,
) -> Result<(Option<Summary>, Arc<wal::Wal>), PersistError> {
    let restored = restore(replay, dir)?;
    let mut at_least = 1;
    if let Some(s) = &restored {
        for (path, why) in &s.skipped {
            let aside = path.with_extension("ckpt.damaged");
            fs::rename(path, &aside).map_err(|e| PersistError::io("rename aside", path, e))?;
            tracing::error!(path = %path.display(), moved_to = %aside.display(), %why, "a damaged replay checkpoint was passed over for the one before it and the log");
        }
        if let Some((path, len, why)) = &s.torn_tail {
            tracing::warn!(path = %path.display(), %why, "the write-ahead log ends in a record cut short (the server died writing it, before its ack); cut back to its last whole record");
            wal::cut_torn_tail(path, *len)?;
        }
        at_least = s.path.as_deref().and_then(number).unwrap_or(1);
    }
    let log = Arc::new(wal::Wal::open(dir, policy, at_least)?);
    replay.log_to(log.clone());
    if restored
        .as_ref()
        .is_some_and(|s| s.logged > 0 || !s.skipped.is_empty())
    {
        write(replay, dir)?;
    }
    Ok((restored, log))
}

/// The log segment number in a checkpoint's file name.
fn number(path: &Path) -> Option<u64> {
    path.file_name()?
        .to_str()?
        .strip_prefix(PREFIX)?
        .strip_suffix(SUFFIX)?
        .parse()
        .ok()
}

/// Writes a checkpoint of `replay` into `dir` (made if missing), atomically, then removes
/// the checkpoints and log segments no kept checkpoint needs.
pub fn write(replay: &Replay, dir: &Path) -> Result<Summary, PersistError> {
    let _one_at_a_time = replay.checkpointing();
    let started = Instant::now();
    fs::create_dir_all(dir).map_err(|e| PersistError::io("create", dir, e))?;
    // The log's records from here on go to a new segment, so the older ones hold only
    // episodes stored before `last_id` is read, all of which this checkpoint holds.
    let rotated = replay.wal().map(|w| w.rotate()).transpose()?;
    let newest = checkpoints(dir)?.last().map_or(0, |(n, _)| *n);
    let first = rotated.map_or(0, |r| r + 1).max(newest + 1);
    let tmp = path(dir, first).with_extension("ckpt.tmp");
    let file = File::create(&tmp).map_err(|e| PersistError::io("create", &tmp, e))?;
    let io = |e| PersistError::io("write", &tmp, e);
    let mut out = record_file::Writer::new(std::io::BufWriter::with_capacity(1 << 20, file), KIND)
        .map_err(io)?;
    let mut summary = Summary::default();
    // Everything stored up to now; episodes inserted while this runs wait for the next one.
    let last_id = replay.episode_ids().peek_next() - 1;
    let mut record =
        |r: Record| out.append(&pb::CheckpointRecord { record: Some(r) }.encode_to_vec());
    for env in replay.tables_now() {
        record(Record::Table(pb::CheckpointTable {
            env_id: env.task.env_id.clone(),
            ker_digest: env.ker_digest,
        }))
        .map_err(io)?;
        record(Record::RateLimiter(env.limiter.checkpoint_record())).map_err(io)?;
        record(Record::Stats(env.stats.checkpoint_record())).map_err(io)?;
        summary.tables += 1;
        summary.episodes += write_episodes(&env, last_id, &mut record).map_err(io)?;
    }
    let end = pb::CheckpointEnd {
        tables: summary.tables,
        episodes: summary.episodes,
        next_episode_id: last_id + 1,
        first_log_segment: first,
        digest: out.digest(),
    };
    out.append(
        &pb::CheckpointRecord {
            record: Some(Record::End(end)),
        }
        .encode_to_vec(),
    )
    .map_err(io)?;
    summary.bytes = out.bytes();
    let file = out
        .into_inner()
        .into_inner()
        .map_err(|e| PersistError::io("write", &tmp, e.into_error()))?;
    file.sync_all()
        .map_err(|e| PersistError::io("fsync", &tmp, e))?;
    let target = path(dir, first);
    fs::rename(&tmp, &target).map_err(|e| PersistError::io("rename into place", &target, e))?;
    sync_dir(dir)?;
    prune(replay, dir)?;
    tracing::info!(?summary, secs = started.elapsed().as_secs_f64(), path = %target.display(), "replay checkpoint written");
    summary.path = Some(target);
    Ok(summary)
}

/// Writes `env`'s trajectories up to `last_id` through `record`; returns how many. A KER
/// copy right after its real episode goes without its data.
fn write_episodes(
    env: &EnvTable,
    last_id: u64,
    record: &mut impl FnMut(Record) -> std::io::Result<u64>,
) -> std::io::Result<u64> {
    let mut written = 0;
    let mut after = 0;
    let mut source = None;
    loop {
        let page = env.table.read(after, PAGE, false);
        let Some(last) = page.last() else { break };
        after = last.0.id;
        for (meta, data) in page.into_iter().filter(|(m, _)| m.id <= last_id) {
            let rebuilt_on_restore = meta.source_id != meta.id && source == Some(meta.source_id);
            if meta.source_id == meta.id {
                source = Some(meta.id);
            }
            let mut stored = meta.to_stored(data, &env.task.env_id);
            if rebuilt_on_restore {
                stored.episode = None;
            }
            record(Record::Episode(stored))?;
            written += 1;
        }
        if after >= last_id {
            break;
        }
    }
    Ok(written)
}

fn sync_dir(dir: &Path) -> Result<(), PersistError> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| PersistError::io("fsync", dir, e))
}

/// Keeps the newest [`KEEP`] checkpoints and the log segments from the oldest kept one's
/// on; removes what a crash left of an unfinished checkpoint.
fn prune(replay: &Replay, dir: &Path) -> Result<(), PersistError> {
    let all = checkpoints(dir)?;
    let keep_from = all.len().saturating_sub(KEEP);
    for (_, old) in &all[..keep_from] {
        fs::remove_file(old).map_err(|e| PersistError::io("remove", old, e))?;
    }
    if let (Some(wal), Some((oldest, _))) = (replay.wal(), all.get(keep_from)) {
        wal.remove_before(*oldest)?;
    }
    let entries = fs::read_dir(dir).map_err(|e| PersistError::io("list", dir, e))?;
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with(PREFIX) && name.ends_with(".ckpt.tmp") {
            let _ = fs::remove_file(entry.path());
        }
    }
    Ok(())
}

/// Loads the newest checkpoint in `dir` that checks out into an empty `replay`, then the
/// episodes the log holds after it; None when there is neither a checkpoint nor a log.
/// Touches no file: [`open`] acts on what the summary reports.
pub fn restore(replay: &Replay, dir: &Path) -> Result<Option<Summary>, PersistError> {
    let mut skipped: Vec<(u64, PathBuf, String)> = Vec::new();
    let mut chosen = None;
    for (first, path) in checkpoints(dir)?.into_iter().rev() {
        match verify(&path, first) {
            Ok(()) => {
                chosen = Some((first, path));
                break;
            }
            Err(e) => {
                tracing::error!(path = %path.display(), error = %e, "replay checkpoint damaged; trying the one before it");
                skipped.push((first, path, e.to_string()));
            }
        }
    }
    if chosen.is_none() && !skipped.is_empty() {
        return Err(PersistError::NoGoodCheckpoint {
            dir: dir.to_owned(),
            faults: skipped
                .iter()
                .map(|(_, p, why)| format!("{}: {why}", p.display()))
                .collect::<Vec<_>>()
                .join("; "),
        });
    }
    let from = chosen.as_ref().map_or(0, |(first, _)| *first);
    // The log must reach each checkpoint passed over, or what only it held is gone.
    if let Some((newer, path, why)) = skipped.first()
        && !wal::segment_path(dir, *newer).exists()
    {
        return Err(PersistError::corrupt(
            path,
            &format!(
                "{why}; and the log from the checkpoint before it on does not reach it \
                 (segment {newer} is missing), so falling back would lose episodes"
            ),
        ));
    }
    let mut summary = match &chosen {
        Some((_, path)) => load(replay, path)?,
        None => Summary::default(),
    };
    let log = wal::recover(dir, from)?;
    if chosen.is_none() && log.segments == 0 {
        return Ok(None);
    }
    summary.skipped = skipped.into_iter().map(|(_, p, why)| (p, why)).collect();
    summary.log_segments = log.segments;
    summary.torn_tail = log.torn_tail.clone();
    summary.logged = replay_log(replay, log, &wal::log_dir(dir))?;
    Ok(Some(summary))
}

fn read_error(path: &Path) -> impl Fn(ReadError) -> PersistError + '_ {
    move |e| match e {
        ReadError::Damage(d) => PersistError::corrupt(path, &d.to_string()),
        ReadError::Io(e) => PersistError::io("read", path, e),
    }
}

fn reader(path: &Path) -> Result<record_file::Reader<BufReader<File>>, PersistError> {
    let file = File::open(path).map_err(|e| PersistError::io("open", path, e))?;
    record_file::Reader::new(BufReader::with_capacity(1 << 20, file), KIND)
        .map_err(read_error(path))
}

/// Checks a whole checkpoint without loading it: every frame, then that it closes with an
/// `end` record whose digest and log segment agree with the file.
fn verify(path: &Path, first_log_segment: u64) -> Result<(), PersistError> {
    let started = Instant::now();
    let mut input = reader(path)?;
    let mut last = None;
    while let Some(body) = input.next_record().map_err(read_error(path))? {
        last = Some(body);
    }
    let end = last
        .and_then(|b| pb::CheckpointRecord::decode(b.as_slice()).ok())
        .and_then(|r| match r.record {
            Some(Record::End(end)) => Some(end),
            _ => None,
        })
        .ok_or_else(|| PersistError::corrupt(path, "no end record: the file is incomplete"))?;
    if end.digest != input.digest_before_last() {
        return Err(PersistError::corrupt(
            path,
            "the end record's checksum of the file does not match its records",
        ));
    }
    if end.first_log_segment != first_log_segment {
        return Err(PersistError::corrupt(
            path,
            &format!(
                "its end record says the log after it starts at segment {}, its name {first_log_segment}",
                end.first_log_segment
            ),
        ));
    }
    tracing::debug!(path = %path.display(), secs = started.elapsed().as_secs_f64(), "replay checkpoint checked");
    Ok(())
}

/// Loads a checkpoint [`verify`] passed into an empty `replay`, each record by the part
/// it belongs to.
fn load(replay: &Replay, path: &Path) -> Result<Summary, PersistError> {
    let started = Instant::now();
    let corrupt = |problem: &str| PersistError::corrupt(path, problem);
    let mut input = reader(path)?;
    let mut summary = Summary::default();
    let mut table: Option<Arc<EnvTable>> = None;
    // The symmetry the current table's copies were made with.
    let mut ker_digest = None;
    // The last real episode read, which the copies after it are rebuilt from.
    let mut source = None;
    let current = |table: &Option<Arc<EnvTable>>| {
        table
            .clone()
            .ok_or_else(|| corrupt("a table's record before any table"))
    };
    while let Some(body) = input.next_record().map_err(read_error(path))? {
        let record = pb::CheckpointRecord::decode(body.as_slice())
            .map_err(|e| corrupt(&format!("undecodable record: {e}")))?;
        match record.record.ok_or_else(|| corrupt("an empty record"))? {
            Record::Table(t) => {
                table = Some(replay.resolve(&t.env_id).map_err(|e| {
                    PersistError::settings(path, &format!("table {:?}: {e}", t.env_id))
                })?);
                ker_digest = t.ker_digest;
                source = None;
                summary.tables += 1;
            }
            Record::RateLimiter(r) => current(&table)?.limiter.restore_record(&r),
            Record::Stats(s) => current(&table)?.stats.restore_record(&s),
            Record::Episode(stored) => {
                current(&table)?
                    .restore_record(
                        stored,
                        replay.config().tasks,
                        replay.config().max_episode_steps,
                        &mut source,
                        ker_digest,
                    )
                    .map_err(|e| PersistError::restoring(path, &e))?;
                summary.episodes += 1;
            }
            Record::End(end) => {
                if (end.tables, end.episodes) != (summary.tables, summary.episodes) {
                    return Err(corrupt(&format!(
                        "the end record counts {} tables and {} episodes, the file holds {} and {}",
                        end.tables, end.episodes, summary.tables, summary.episodes
                    )));
                }
                replay.episode_ids().restore_next(end.next_episode_id);
                summary.bytes = input.position();
                summary.path = Some(path.to_owned());
                tracing::info!(
                    ?summary,
                    secs = started.elapsed().as_secs_f64(),
                    "replay checkpoint restored"
                );
                return Ok(summary);
            }
        }
    }
    Err(corrupt("no end record: the file is incomplete"))
}

/// Puts back the log's episodes that the checkpoint does not hold, in id order, each with
/// its KER copies rebuilt from the logged transforms, counts them in the stats, and moves
/// each table's rate-limiter counts on to the largest logged (samples after the last
/// logged insert are not counted).
fn replay_log(replay: &Replay, log: wal::Recovered, dir: &Path) -> Result<u64, PersistError> {
    let started = Instant::now();
    let first_new = replay.episode_ids().peek_next();
    let mut records: Vec<_> = log
        .records
        .into_iter()
        .filter(|r| r.episode_id >= first_new)
        .collect();
    records.sort_by_key(|r| r.episode_id);
    let corrupt = |problem: &str| PersistError::corrupt(dir, problem);
    let mut counts: std::collections::BTreeMap<String, (u64, u64)> = Default::default();
    let mut next_id = first_new;
    for record in &records {
        let id = record.episode_id;
        let episode = record
            .episode
            .clone()
            .ok_or_else(|| corrupt(&format!("episode {id}: no data")))?;
        let valid = validate(
            episode,
            replay.config().tasks,
            replay.config().max_episode_steps,
        )
        .map_err(|e| PersistError::settings(dir, &format!("episode {id}: {e}")))?;
        let env = replay
            .resolve(&valid.task.env_id)
            .map_err(|e| PersistError::settings(dir, &format!("episode {id}: {e}")))?;
        let count = counts.entry(valid.task.env_id.clone()).or_default();
        count.0 = count.0.max(record.inserted_transitions);
        count.1 = count.1.max(record.sampled_transitions);
        env.restore_logged(id, valid.data, &record.copies, record.ker_digest)
            .map_err(|e| PersistError::restoring(dir, &e))?;
        next_id = id
            .checked_add(1 + record.copies.len() as u64)
            .ok_or_else(|| corrupt(&format!("episode {id}: an id past the last one")))?;
    }
    replay.episode_ids().restore_next(next_id);
    for (env_id, (inserted, sampled)) in counts {
        let env = replay
            .resolve(&env_id)
            .map_err(|e| corrupt(&e.to_string()))?;
        env.limiter.advance_to(inserted, sampled);
    }
    tracing::info!(
        episodes = records.len(),
        segments = log.segments,
        secs = started.elapsed().as_secs_f64(),
        "write-ahead log replayed"
    );
    Ok(records.len() as u64)
}
