//! The one file format of everything the server keeps on disk, its checkpoints
//! ([`crate::persistence`]) and its write-ahead log ([`crate::wal`]): a header, then framed
//! records, with one writer and one reader.
//!
//! - Header (12 bytes): 8 magic bytes that name the kind of file, a little-endian u32
//!   format version.
//! - Frame (12 bytes, then the body): the body's length (u32), the CRC-32C of the body and
//!   the CRC-32C of those 8 bytes, all little-endian; the body is one encoded protobuf
//!   message.
//!
//! The header's own checksum is what tells a record the writer never finished from damage.
//! A file that ends inside a frame whose header checks out, or inside a header, or in a
//! tail of zeros (space a file system handed to a write whose data never reached the disk)
//! is [`Damage::CutShort`]: only a writer that died inside its last write leaves that. Any
//! other failing check is [`Damage::Damaged`], wherever it is. What either means is the
//! caller's call: a checkpoint is refused for both, the log's newest segment may end cut
//! short.

use std::io::{self, BufRead, Read, Write};

/// A record larger than this is damage, not data (an episode is at most a few MB).
pub const MAX_RECORD_BYTES: u64 = 256 << 20;
pub const HEADER_BYTES: u64 = 12;
const FRAME_BYTES: usize = 12;

/// The kind of a file: its magic and the one format version this build reads and writes.
#[derive(Debug, Clone, Copy)]
pub struct Kind {
    pub magic: &'static [u8; 8],
    pub version: u32,
}

/// Where and why a file's records stop before its end.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Damage {
    #[error("cut short at byte {at}: {problem}")]
    CutShort { at: u64, problem: String },
    #[error("damaged at byte {at}: {problem}")]
    Damaged { at: u64, problem: String },
}

/// Why a file cannot be read as records.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error(transparent)]
    Damage(#[from] Damage),
    #[error(transparent)]
    Io(#[from] io::Error),
}

fn crc(bytes: &[u8]) -> u32 {
    crc32c::crc32c(bytes)
}

/// One record's frame and body, as one buffer (the log hands it to the kernel in one write).
pub fn frame(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(FRAME_BYTES + body.len());
    let len = u32::try_from(body.len()).expect("records are far below 4 GiB");
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(&crc(body).to_le_bytes());
    let head_crc = crc(&out);
    out.extend_from_slice(&head_crc.to_le_bytes());
    out.extend_from_slice(body);
    out
}

/// A file's header bytes.
pub fn header(kind: Kind) -> [u8; HEADER_BYTES as usize] {
    let mut out = [0u8; HEADER_BYTES as usize];
    out[..8].copy_from_slice(kind.magic);
    out[8..].copy_from_slice(&kind.version.to_le_bytes());
    out
}

/// Writes a header, then records; keeps the CRC-32C of everything written, which a
/// checkpoint's closing record carries.
#[derive(Debug)]
pub struct Writer<W: Write> {
    out: W,
    digest: u32,
    bytes: u64,
}

impl<W: Write> Writer<W> {
    pub fn new(mut out: W, kind: Kind) -> io::Result<Self> {
        let head = header(kind);
        out.write_all(&head)?;
        Ok(Self {
            out,
            digest: crc(&head),
            bytes: HEADER_BYTES,
        })
    }

    /// Appends one record; returns the bytes it took.
    pub fn append(&mut self, body: &[u8]) -> io::Result<u64> {
        let framed = frame(body);
        self.out.write_all(&framed)?;
        self.digest = crc32c::crc32c_append(self.digest, &framed);
        self.bytes += framed.len() as u64;
        Ok(framed.len() as u64)
    }

    /// CRC-32C of every byte written so far.
    pub fn digest(&self) -> u32 {
        self.digest
    }

    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    pub fn into_inner(self) -> W {
        self.out
    }
}

/// Reads a file's records in order, checking every frame.
#[derive(Debug)]
pub struct Reader<R: BufRead> {
    input: R,
    /// Bytes consumed: where the next frame starts.
    at: u64,
    /// CRC-32C of the bytes before the last record returned.
    digest_before: u32,
    digest: u32,
}

impl<R: BufRead> Reader<R> {
    /// Checks the header against `kind`. A file of another format is damage at byte 8,
    /// whose message names both versions.
    pub fn new(mut input: R, kind: Kind) -> Result<Self, ReadError> {
        let mut head = Vec::with_capacity(HEADER_BYTES as usize);
        (&mut input).take(HEADER_BYTES).read_to_end(&mut head)?;
        if head.len() < HEADER_BYTES as usize {
            return Err(Damage::CutShort {
                at: 0,
                problem: format!("{} bytes, shorter than the 12-byte header", head.len()),
            }
            .into());
        }
        if &head[..8] != kind.magic {
            return Err(Damage::Damaged {
                at: 0,
                problem: format!(
                    "bad magic (expected {:?})",
                    String::from_utf8_lossy(kind.magic).trim_end_matches('\0')
                ),
            }
            .into());
        }
        let version = u32::from_le_bytes(head[8..].try_into().expect("4 bytes"));
        if version != kind.version {
            return Err(Damage::Damaged {
                at: 8,
                problem: format!(
                    "format {version}; this server reads format {} only",
                    kind.version
                ),
            }
            .into());
        }
        let digest = crc(&head);
        Ok(Self {
            input,
            at: HEADER_BYTES,
            digest_before: digest,
            digest,
        })
    }

    /// Where the next record's frame starts.
    pub fn position(&self) -> u64 {
        self.at
    }

    /// CRC-32C of every byte before the record `next` returned last.
    pub fn digest_before_last(&self) -> u32 {
        self.digest_before
    }

    /// The next record's body; None at a clean end of the file.
    pub fn next_record(&mut self) -> Result<Option<Vec<u8>>, ReadError> {
        let at = self.at;
        let mut head = Vec::with_capacity(FRAME_BYTES);
        (&mut self.input)
            .take(FRAME_BYTES as u64)
            .read_to_end(&mut head)?;
        if head.is_empty() {
            return Ok(None);
        }
        let zero_tail = |reader: &mut Self, seen: &[u8]| -> io::Result<bool> {
            Ok(seen.iter().all(|&b| b == 0) && reader.rest_is_zero()?)
        };
        if head.len() < FRAME_BYTES {
            return Err(Damage::CutShort {
                at,
                problem: format!("a record header of {} of its 12 bytes", head.len()),
            }
            .into());
        }
        let len = u32::from_le_bytes(head[..4].try_into().expect("4 bytes"));
        let body_crc = u32::from_le_bytes(head[4..8].try_into().expect("4 bytes"));
        let head_crc = u32::from_le_bytes(head[8..].try_into().expect("4 bytes"));
        if crc(&head[..8]) != head_crc {
            if zero_tail(self, &head)? {
                return Err(Damage::CutShort {
                    at,
                    problem:
                        "zeros from here to the end (a write whose data never reached the disk)"
                            .into(),
                }
                .into());
            }
            return Err(Damage::Damaged {
                at,
                problem: "checksum mismatch in a record's header".into(),
            }
            .into());
        }
        if u64::from(len) > MAX_RECORD_BYTES {
            return Err(Damage::Damaged {
                at,
                problem: format!("a record of {len} bytes"),
            }
            .into());
        }
        // Read as far as the file goes, so a long length cannot make a huge allocation.
        let mut body = Vec::new();
        (&mut self.input)
            .take(u64::from(len))
            .read_to_end(&mut body)?;
        if body.len() < len as usize {
            return Err(Damage::CutShort {
                at,
                problem: format!("a record of {len} bytes, {} of them written", body.len()),
            }
            .into());
        }
        if crc(&body) != body_crc {
            return Err(Damage::Damaged {
                at,
                problem: "checksum mismatch in a record".into(),
            }
            .into());
        }
        self.digest_before = self.digest;
        self.digest = crc32c::crc32c_append(crc32c::crc32c_append(self.digest, &head), &body);
        self.at += (FRAME_BYTES + body.len()) as u64;
        Ok(Some(body))
    }

    /// Whether every byte left in the input is zero (consumes them).
    fn rest_is_zero(&mut self) -> io::Result<bool> {
        loop {
            let buf = self.input.fill_buf()?;
            if buf.is_empty() {
                return Ok(true);
            }
            if buf.iter().any(|&b| b != 0) {
                return Ok(false);
            }
            let n = buf.len();
            self.input.consume(n);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KIND: Kind = Kind {
        magic: b"TESTREC\0",
        version: 7,
    };

    fn file(bodies: &[&[u8]]) -> Vec<u8> {
        let mut w = Writer::new(Vec::new(), KIND).unwrap();
        for b in bodies {
            w.append(b).unwrap();
        }
        w.into_inner()
    }

    fn read_all(bytes: &[u8]) -> Result<Vec<Vec<u8>>, Damage> {
        let mut r = match Reader::new(bytes, KIND) {
            Ok(r) => r,
            Err(ReadError::Damage(d)) => return Err(d),
            Err(e) => panic!("{e}"),
        };
        let mut out = Vec::new();
        loop {
            match r.next_record() {
                Ok(Some(b)) => out.push(b),
                Ok(None) => return Ok(out),
                Err(ReadError::Damage(d)) => return Err(d),
                Err(e) => panic!("{e}"),
            }
        }
    }

    #[test]
    fn records_read_back_with_the_writers_digest() {
        let bodies: [&[u8]; 3] = [b"one", b"", b"three"];
        let mut w = Writer::new(Vec::new(), KIND).unwrap();
        let mut digests = Vec::new();
        for b in bodies {
            digests.push(w.digest());
            w.append(b).unwrap();
        }
        let bytes = w.into_inner();
        let mut r = Reader::new(bytes.as_slice(), KIND).unwrap();
        for (b, d) in bodies.iter().zip(digests) {
            assert_eq!(r.next_record().unwrap().unwrap(), *b);
            assert_eq!(r.digest_before_last(), d);
        }
        assert!(r.next_record().unwrap().is_none());
        assert_eq!(r.position(), bytes.len() as u64);
    }

    #[test]
    fn a_file_cut_anywhere_reads_as_cut_short_after_its_whole_records() {
        let bytes = file(&[b"first record", b"second"]);
        let first_end = HEADER_BYTES as usize + FRAME_BYTES + 12;
        for cut in 0..bytes.len() {
            let got = read_all(&bytes[..cut]);
            match got {
                Ok(records) => assert!(
                    cut == HEADER_BYTES as usize || cut == first_end,
                    "cut at {cut} read clean: {records:?}"
                ),
                Err(Damage::CutShort { .. }) => {}
                Err(d) => panic!("cut at {cut}: {d}"),
            }
        }
    }

    #[test]
    fn any_flipped_byte_is_damage_never_a_clean_read_or_a_cut() {
        let bytes = file(&[b"first record", b"second"]);
        for at in 0..bytes.len() {
            for bit in [0x01, 0x80] {
                let mut bad = bytes.clone();
                bad[at] ^= bit;
                match read_all(&bad) {
                    Err(Damage::Damaged { .. }) => {}
                    other => panic!("flip at {at}: {other:?}"),
                }
            }
        }
    }

    #[test]
    fn a_zero_tail_is_a_cut_and_zeros_inside_are_damage() {
        let mut bytes = file(&[b"first record"]);
        let whole = bytes.len() as u64;
        bytes.extend_from_slice(&[0; 40]);
        assert!(matches!(read_all(&bytes), Err(Damage::CutShort { at, .. }) if at == whole));
        bytes.extend_from_slice(&frame(b"later"));
        assert!(matches!(read_all(&bytes), Err(Damage::Damaged { at, .. }) if at == whole));
    }

    #[test]
    fn another_kind_or_version_is_refused_by_name() {
        let bytes = file(&[b"x"]);
        let other = Kind {
            magic: b"OTHERRC\0",
            version: 7,
        };
        let err = Reader::new(bytes.as_slice(), other)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("bad magic") && err.contains("OTHERRC"),
            "{err}"
        );
        let newer = Kind { version: 8, ..KIND };
        let err = Reader::new(bytes.as_slice(), newer)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("format 7") && err.contains("format 8"),
            "{err}"
        );
    }
}
