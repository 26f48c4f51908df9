//! The write-ahead log: every stored real episode (with how its KER copies were made) is
//! written here before its ack goes out, so that a server killed between two checkpoints
//! (`kill -9`, OOM) comes back with every episode it acknowledged.
//!
//! Layout, in `DIR/wal/`: segments `wal-NNNNNNNNNN.log`, each the 8 bytes `KERWAL\0\0`, a
//! little-endian u32 format version, then records framed as a little-endian u32 length, a
//! little-endian u32 CRC-32 of the bytes and an encoded `ker.v1.WalRecord`. A checkpoint
//! starts a new segment first and deletes the older ones once it is in place; at start the
//! server loads the checkpoint, then the records of every segment left, skipping those the
//! checkpoint already holds. A last record cut short or failing its checksum at the end of
//! the newest segment (the server died inside the write, before the ack) is ignored; damage
//! anywhere else refuses the start with the segment's name.
//!
//! Each record is handed to the kernel with one `write` before the ack, so a killed process
//! loses nothing; what a power loss may take depends on [`SyncPolicy`].

use std::fs::{self, File, OpenOptions};
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::ValueEnum;
use ker_proto::v1 as pb;
use prost::Message;

use crate::error::PersistError;

/// Bumped whenever the segment layout or the record's meaning changes.
pub const FORMAT: u32 = 1;
const MAGIC: &[u8; 8] = b"KERWAL\0\0";
const HEADER: usize = 12;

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

/// What the segments left in a log hold.
#[derive(Debug, Default)]
pub struct Recovered {
    pub records: Vec<pb::WalRecord>,
    pub segments: usize,
    /// A record cut short at the end of the newest segment.
    pub torn_tail: bool,
}

/// Where the log of a data directory lives.
pub fn log_dir(dir: &Path) -> PathBuf {
    dir.join("wal")
}

fn segment_path(dir: &Path, number: u64) -> PathBuf {
    log_dir(dir).join(format!("wal-{number:010}.log"))
}

/// The segments in `dir`'s log, oldest first.
fn segments(dir: &Path) -> Result<Vec<(u64, PathBuf)>, PersistError> {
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

/// Reads every record of the log in `dir` (none when there is no log).
pub fn recover(dir: &Path) -> Result<Recovered, PersistError> {
    let found = segments(dir)?;
    let mut out = Recovered {
        segments: found.len(),
        ..Recovered::default()
    };
    for (i, (_, path)) in found.iter().enumerate() {
        let newest = i + 1 == found.len();
        let mut bytes = Vec::new();
        File::open(path)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .map_err(|e| PersistError::io("read", path, e))?;
        if bytes.len() < HEADER {
            // A segment made just before a crash may not have its header yet.
            if newest {
                out.torn_tail = !bytes.is_empty();
                continue;
            }
            return Err(PersistError::corrupt(
                path,
                "shorter than its 12-byte header",
            ));
        }
        if &bytes[..8] != MAGIC {
            return Err(PersistError::corrupt(
                path,
                "not a write-ahead log segment (bad magic)",
            ));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if version != FORMAT {
            return Err(PersistError::corrupt(
                path,
                &format!("format {version}, this server reads format {FORMAT}"),
            ));
        }
        let mut at = HEADER;
        while at < bytes.len() {
            let torn = |what: &str| {
                if newest {
                    Ok(())
                } else {
                    Err(PersistError::corrupt(
                        path,
                        &format!("{what} at byte {at} of an older segment"),
                    ))
                }
            };
            let Some(frame) = bytes.get(at..at + 8) else {
                torn("a record header cut short")?;
                out.torn_tail = true;
                break;
            };
            let len = u32::from_le_bytes(frame[..4].try_into().expect("4 bytes"));
            let crc = u32::from_le_bytes(frame[4..].try_into().expect("4 bytes"));
            if u64::from(len) > crate::framing::MAX_RECORD_BYTES {
                return Err(PersistError::corrupt(
                    path,
                    &format!("a record of {len} bytes at byte {at}"),
                ));
            }
            let Some(body) = bytes.get(at + 8..at + 8 + len as usize) else {
                torn("a record cut short")?;
                out.torn_tail = true;
                break;
            };
            if crc32fast::hash(body) != crc {
                // A power loss can leave the last record's bytes unwritten (zeros) yet counted.
                if newest && at + 8 + body.len() == bytes.len() {
                    out.torn_tail = true;
                    break;
                }
                return Err(PersistError::corrupt(
                    path,
                    &format!("checksum mismatch in the record at byte {at}"),
                ));
            }
            let record = pb::WalRecord::decode(body).map_err(|e| {
                PersistError::corrupt(path, &format!("undecodable record at byte {at}: {e}"))
            })?;
            out.records.push(record);
            at += 8 + len as usize;
        }
    }
    Ok(out)
}

impl Wal {
    /// Opens a fresh segment after any left in `dir` (those stay until the next checkpoint).
    pub fn open(dir: &Path, policy: SyncPolicy) -> Result<Self, PersistError> {
        let wal = log_dir(dir);
        fs::create_dir_all(&wal).map_err(|e| PersistError::io("create", &wal, e))?;
        let number = segments(dir)?.last().map_or(1, |(n, _)| n + 1);
        let file = create_segment(dir, number)?;
        Ok(Self {
            dir: dir.to_owned(),
            policy,
            segment: Mutex::new(Segment {
                number,
                file: Arc::new(file),
                written: 0,
                bytes: HEADER as u64,
            }),
            synced: Mutex::new(0),
        })
    }

    pub fn policy(&self) -> SyncPolicy {
        self.policy
    }

    /// Hands one record to the kernel (one `write`); it survives the process from here on.
    pub fn append(&self, record: &pb::WalRecord) -> Result<Ticket, PersistError> {
        let body = record.encode_to_vec();
        let mut frame = Vec::with_capacity(8 + body.len());
        frame.extend_from_slice(&(body.len() as u32).to_le_bytes());
        frame.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
        frame.extend_from_slice(&body);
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
        if *synced >= upto {
            return Ok(());
        }
        timed_sync(&file)
            .map_err(|e| PersistError::io("fsync", &segment_path(&self.dir, number), e))?;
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
            segment.bytes = HEADER as u64;
            (std::mem::replace(&mut segment.file, file), segment.written)
        };
        timed_sync(&old_file)
            .map_err(|e| PersistError::io("fsync", &segment_path(&self.dir, next - 1), e))?;
        *synced = (*synced).max(written);
        Ok(next - 1)
    }

    /// Deletes the segments numbered `through` and below, once a checkpoint holds them.
    pub fn remove_through(&self, through: u64) -> Result<usize, PersistError> {
        let mut removed = 0;
        for (n, path) in segments(&self.dir)? {
            if n <= through {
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
    let mut head = MAGIC.to_vec();
    head.extend_from_slice(&FORMAT.to_le_bytes());
    file.write_all(&head)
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
