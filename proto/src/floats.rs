//! The `bytes` float arrays of the wire format: little-endian float32, row-major.

use bytes::Bytes;

#[cfg(not(target_endian = "little"))]
compile_error!("the wire format's float arrays are little-endian; this target is not");

/// Owns the floats a `Bytes` views, so encoding a batch copies nothing.
struct FloatBuffer(Vec<f32>);

impl AsRef<[u8]> for FloatBuffer {
    fn as_ref(&self) -> &[u8] {
        // SAFETY: f32 has no padding and every byte pattern is a valid u8; the slice
        // borrows the vector it views for its lifetime, and the target is little-endian.
        unsafe { std::slice::from_raw_parts(self.0.as_ptr().cast::<u8>(), self.0.len() * 4) }
    }
}

/// Wraps floats as wire bytes without copying them.
pub fn to_bytes(values: Vec<f32>) -> Bytes {
    Bytes::from_owner(FloatBuffer(values))
}

/// A float array field whose length is not a whole number of floats.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("{field}: {len} bytes is not a whole number of 4-byte floats")]
pub struct FloatsError {
    pub field: &'static str,
    pub len: usize,
}

/// Reads a float array field.
pub fn from_bytes(field: &'static str, bytes: &[u8]) -> Result<Vec<f32>, FloatsError> {
    if !bytes.len().is_multiple_of(4) {
        return Err(FloatsError { field, len: bytes.len() });
    }
    Ok(bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_ragged_input() {
        let v = vec![1.5f32, -0.25, f32::MAX];
        let b = to_bytes(v.clone());
        assert_eq!(&b[..4], &1.5f32.to_le_bytes());
        assert_eq!(from_bytes("x", &b).unwrap(), v);
        assert_eq!(from_bytes("x", &b[..5]), Err(FloatsError { field: "x", len: 5 }));
    }
}
