//! The write-ahead log: every stored real episode (with how its KER copies were made) is
//! written here before its ack goes out, so that a server killed between two checkpoints
//! (`kill -9`, OOM) comes back with every episode it acknowledged.
//!
//! Layout, in `DIR/wal/`: segments `wal-NNNNNNNNNN.log`, each a [`crate::record_file`] of
//! `ker.v1.WalRecord`s (magic `KERWAL\0\0`). A checkpoint starts a new segment first and
//! names itself after it; the segments older than the checkpoint before it are deleted, so
//! that a damaged newest checkpoint can fall back to the older one and this log. At start
//! the server reads the segments from its checkpoint's on. A segment that ends cut short
//! (the server died inside that write, before its ack) with no record in a later segment is
//! cut back to its last whole record; any other damage, in any segment, refuses the start
//! with the segment's name.
//!
//! Each record is handed to the kernel with one `write` before the ack, so a killed process
//! loses nothing; what a power loss may take depends on [`SyncPolicy`].

use std::fs::{self, File, OpenOptions};
use std::io::{BufReader, ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::ValueEnum;
use ker_proto::v1 as pb;
use prost::Message;

use crate::error::PersistError;
use crate::record_file::{self, Damage, HEADER_BYTES, Kind, ReadError};

/// Bumped whenever the segment layout or the record's meaning changes.
pub const KIND: Kind = Kind {
    magic: b"KERWAL\0\0",
    version: 2,
};

/// When the log is forced to the disk, i.e. what a power loss (not a killed process) may
/// take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SyncPolicy {
    /// fdatasync before every ack, shared by the acks waiting at the same moment (group
    /// commit): nothing acknowledged is lost.
    Always,
    /// fdatasync every `--wal-sync-interval-ms` in the background: a power loss may take the
    /// acks of that interval.
    Interval,
    /// Never forced; the kernel writes back when it likes (about 30 s on Linux).
    Never,
}

/// The open log.
#[derive(Debug)]
pub struct Wal {
    dir: PathBuf,
    policy: SyncPolicy,
    segment: Mutex<Segment>,
    /// Highest record number known to be on disk; held while syncing, so that callers
    /// arriving during one fsync share the next one. Always taken before `segment`.
    synced: Mutex<u64>,
    /// Set by a failed fsync: the kernel may have dropped those pages, and a later fsync
    /// that succeeds proves nothing about them, so no record is called durable again.
    sync_failed: std::sync::atomic::AtomicBool,
}

#[derive(Debug)]
struct Segment {
    number: u64,
    file: Arc<File>,
    /// Records written so far (across segments): the number of the last one.
    written: u64,
    /// The segment's length after its last whole record, to cut a failed write back to.
    bytes: u64,
}

/// A written record, to be waited on with [`Wal::sync`].
#[derive(Debug, Clone, Copy)]
pub struct Ticket(u64);

/// What the segments of a log hold.
#[derive(Debug, Default)]
pub struct Recovered {
    pub records: Vec<pb::WalRecord>,
    /// The segments read.
    pub segments: usize,
    /// The newest segment ends in a record cut short: its path, the length of its whole
    /// records, and what was found.
    pub torn_tail: Option<(PathBuf, u64, Damage)>,
}

/// Where the log of a data directory lives.
pub fn log_dir(dir: &Path) -> PathBuf {
    dir.join("wal")
}

pub fn segment_path(dir: &Path, number: u64) -> PathBuf {
    log_dir(dir).join(format!("wal-{number:010}.log"))
}

/// The segments in `dir`'s log, oldest first.
pub fn segments(dir: &Path) -> Result<Vec<(u64, PathBuf)>, PersistError> {
    let wal = log_dir(dir);
    let entries = match fs::read_dir(&wal) {
        Ok(e) => e,
        Err(e) if e.kind() == ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(PersistError::io("list", &wal, e)),
    };
    let mut out = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| PersistError::io("list", &wal, e))?.path();
        let number = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("wal-")?.strip_suffix(".log")?.parse().ok());
        if let Some(n) = number {
            out.push((n, path));
        }
    }
    out.sort();
    Ok(out)
}

/// Reads the records of the segments numbered `from` on in `dir`'s log, which must follow
/// each other without a gap.
pub fn recover(dir: &Path, from: u64) -> Result<Recovered, PersistError> {
    let found: Vec<_> = segments(dir)?
        .into_iter()
        .filter(|(n, _)| *n >= from)
        .collect();
    if let Some((n, path)) = found
        .windows(2)
        .find(|w| w[1].0 != w[0].0 + 1)
        .map(|w| (w[0].0 + 1, w[1].1.clone()))
    {
        return Err(PersistError::corrupt(
            &path,
            &format!("segment {n} before it is missing"),
        ));
    }
    // The log after a checkpoint starts at its segment; with none, at the first ever.
    let first = from.max(1);
    if let Some((n, path)) = found.first().filter(|(n, _)| *n != first) {
        return Err(PersistError::corrupt(
            path,
            &format!(
                "the log starts at segment {n}, not {first}: the segments before it are gone \
                 (removed after a checkpoint that is not here)"
            ),
        ));
    }
    let mut out = Recovered {
        segments: found.len(),
        ..Recovered::default()
    };
    for (i, (_, path)) in found.iter().enumerate() {
        let newest = i + 1 == found.len();
        let file = File::open(path).map_err(|e| PersistError::io("open", path, e))?;
        let before = out.records.len();
        let read = read_segment(BufReader::new(file), &mut out.records);
        // A segment cut short is a write the server died in, before its ack, only when no
        // later segment holds a record (a checkpoint may have started the next segment
        // while that write was under way).
        if out.records.len() > before
            && let Some((torn, _, cut)) = out.torn_tail.take()
        {
            return Err(PersistError::damaged_log(&torn, &cut, false));
        }
        match read {
            Ok(()) => {}
            Err(ReadError::Damage(cut @ Damage::CutShort { at, .. }))
                if out.torn_tail.is_none() =>
            {
                out.torn_tail = Some((path.clone(), at.max(HEADER_BYTES), cut));
            }
            Err(ReadError::Damage(d)) => {
                return Err(PersistError::damaged_log(path, &d, newest));
            }
            Err(ReadError::Io(e)) => return Err(PersistError::io("read", path, e)),
        }
    }
    Ok(out)
}

fn read_segment(input: BufReader<File>, records: &mut Vec<pb::WalRecord>) -> Result<(), ReadError> {
    let mut reader = record_file::Reader::new(input, KIND)?;
    loop {
        let at = reader.position();
        let Some(body) = reader.next_record()? else {
            return Ok(());
        };
        let record = pb::WalRecord::decode(body.as_slice()).map_err(|e| Damage::Damaged {
            at,
            problem: format!("a record that checks out but does not decode: {e}"),
        })?;
        records.push(record);
    }
}

/// Cuts the newest segment back to its whole records, after [`recover`] found it torn, so
/// that it never lies behind a newer segment as damage.
pub fn cut_torn_tail(path: &Path, len: u64) -> Result<(), PersistError> {
    let file = OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(|e| PersistError::io("open", path, e))?;
    if len <= HEADER_BYTES {
        // Not even a whole header: write a fresh one.
        file.set_len(0)
            .and_then(|_| (&file).write_all(&record_file::header(KIND)))
            .map_err(|e| PersistError::io("rewrite", path, e))?;
    } else {
        file.set_len(len)
            .map_err(|e| PersistError::io("truncate", path, e))?;
    }
    file.sync_all()
        .map_err(|e| PersistError::io("fsync", path, e))
}

impl Wal {
    /// Opens a fresh segment after any left in `dir` (those stay until a checkpoint no
    /// longer needs them), numbered `at_least` or more.
    pub fn open(dir: &Path, policy: SyncPolicy, at_least: u64) -> Result<Self, PersistError> {
        let wal = log_dir(dir);
        fs::create_dir_all(&wal).map_err(|e| PersistError::io("create", &wal, e))?;
        let number = segments(dir)?
            .last()
            .map_or(1, |(n, _)| n + 1)
            .max(at_least);
        let file = create_segment(dir, number)?;
        Ok(Self {
            dir: dir.to_owned(),
            policy,
            segment: Mutex::new(Segment {
                number,
                file: Arc::new(file),
                written: 0,
                bytes: HEADER_BYTES,
            }),
            synced: Mutex::new(0),
            sync_failed: Default::default(),
        })
    }

    pub fn policy(&self) -> SyncPolicy {
        self.policy
    }

    /// Hands one record to the kernel (one `write`); it survives the process from here on.
    pub fn append(&self, record: &pb::WalRecord) -> Result<Ticket, PersistError> {
        let frame = record_file::frame(&record.encode_to_vec());
        let mut segment = lock(&self.segment);
        if let Err(e) = (&*segment.file).write_all(&frame) {
            // A partial frame would read as damage in the middle of the log: cut it off.
            let _ = segment.file.set_len(segment.bytes);
            return Err(PersistError::io(
                "append to",
                &segment_path(&self.dir, segment.number),
                e,
            ));
        }
        segment.bytes += frame.len() as u64;
        crate::metrics::wal_appended(frame.len() as u64);
        segment.written += 1;
        Ok(Ticket(segment.written))
    }

    /// Returns once the record is on disk, syncing if nobody has done it since.
    pub fn sync(&self, ticket: Ticket) -> Result<(), PersistError> {
        let mut synced = lock(&self.synced);
        if *synced >= ticket.0 {
            return Ok(());
        }
        self.sync_locked(&mut synced)
    }

    /// Syncs whatever has been written (the interval policy's tick).
    pub fn sync_now(&self) -> Result<(), PersistError> {
        let mut synced = lock(&self.synced);
        self.sync_locked(&mut synced)
    }

    fn sync_locked(&self, synced: &mut u64) -> Result<(), PersistError> {
        let (upto, file, number) = {
            let s = lock(&self.segment);
            (s.written, Arc::clone(&s.file), s.number)
        };
        if *synced >= upto && !self.failed() {
            return Ok(());
        }
        self.check_synced(timed_sync(&file), number)?;
        *synced = upto;
        Ok(())
    }

    /// Starts a new segment and returns the old one's number, once it is synced: the records
    /// in it and before it are all in a checkpoint that starts after this. Appends wait only
    /// for the swap, not for the file's creation or the sync; callers rotate one at a time.
    pub fn rotate(&self) -> Result<u64, PersistError> {
        let mut synced = lock(&self.synced);
        let next = lock(&self.segment).number + 1;
        let file = Arc::new(create_segment(&self.dir, next)?);
        let (old_file, written) = {
            let mut segment = lock(&self.segment);
            segment.number = next;
            segment.bytes = HEADER_BYTES;
            (std::mem::replace(&mut segment.file, file), segment.written)
        };
        self.check_synced(timed_sync(&old_file), next - 1)?;
        *synced = (*synced).max(written);
        Ok(next - 1)
    }

    fn failed(&self) -> bool {
        self.sync_failed.load(std::sync::atomic::Ordering::SeqCst)
    }

    /// An fsync's outcome, remembering a failure for good (see `sync_failed`).
    fn check_synced(&self, result: std::io::Result<()>, segment: u64) -> Result<(), PersistError> {
        let path = segment_path(&self.dir, segment);
        if let Err(e) = result {
            self.sync_failed
                .store(true, std::sync::atomic::Ordering::SeqCst);
            return Err(PersistError::io("fsync", &path, e));
        }
        if self.failed() {
            return Err(PersistError::io(
                "fsync",
                &path,
                std::io::Error::other(
                    "an earlier fsync of the log failed, so nothing since is known to be on \
                     disk; restart the server",
                ),
            ));
        }
        Ok(())
    }

    /// Deletes the segments numbered below `first`, once no checkpoint kept needs them.
    pub fn remove_before(&self, first: u64) -> Result<usize, PersistError> {
        let mut removed = 0;
        for (n, path) in segments(&self.dir)? {
            if n < first {
                fs::remove_file(&path).map_err(|e| PersistError::io("remove", &path, e))?;
                removed += 1;
            }
        }
        Ok(removed)
    }

    /// Syncs on an interval until `stop` (the interval policy).
    pub fn spawn_syncer(
        self: &Arc<Self>,
        every: Duration,
        stop: tokio_util::sync::CancellationToken,
    ) {
        let wal = Arc::clone(self);
        std::thread::Builder::new()
            .name("wal-sync".into())
            .spawn(move || {
                while !stop.is_cancelled() {
                    std::thread::sleep(every);
                    if let Err(e) = wal.sync_now() {
                        tracing::error!(error = %e, "write-ahead log sync failed");
                    }
                }
            })
            .expect("spawn the wal-sync thread");
    }
}

fn create_segment(dir: &Path, number: u64) -> Result<File, PersistError> {
    let path = segment_path(dir, number);
    let mut file = OpenOptions::new()
        .create_new(true)
        .append(true)
        .open(&path)
        .map_err(|e| PersistError::io("create", &path, e))?;
    file.write_all(&record_file::header(KIND))
        .map_err(|e| PersistError::io("write", &path, e))?;
    file.sync_all()
        .map_err(|e| PersistError::io("fsync", &path, e))?;
    File::open(log_dir(dir))
        .and_then(|d| d.sync_all())
        .map_err(|e| PersistError::io("fsync", &log_dir(dir), e))?;
    Ok(file)
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// `sync_data`, its latency recorded for the metrics.
fn timed_sync(file: &File) -> std::io::Result<()> {
    let start = std::time::Instant::now();
    let synced = file.sync_data();
    crate::metrics::wal_synced(start.elapsed());
    synced
}
