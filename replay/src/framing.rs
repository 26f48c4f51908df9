//! The checkpoint's framing, records behind a length, and the bound on a record's length
//! that tells damage from data (the write-ahead log, with its own frames, shares the bound).

use std::io::Read;

/// A record larger than this is damage, not data (an episode is at most a few MB).
pub const MAX_RECORD_BYTES: u64 = 256 << 20;

/// A protobuf varint, or None at a clean end of input.
pub fn read_varint(input: &mut impl Read) -> std::io::Result<Option<u64>> {
    let mut value = 0u64;
    for shift in (0..64).step_by(7) {
        let mut byte = [0u8];
        if input.read(&mut byte)? == 0 {
            return if shift == 0 {
                Ok(None)
            } else {
                Err(std::io::ErrorKind::UnexpectedEof.into())
            };
        }
        value |= u64::from(byte[0] & 0x7f) << shift;
        if byte[0] & 0x80 == 0 {
            return Ok(Some(value));
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::InvalidData,
        "varint longer than 10 bytes",
    ))
}
