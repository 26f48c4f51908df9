//! The `bytes` float arrays of the wire format: little-endian float32, row-major.

use bytes::Bytes;

#[cfg(not(target_endian = "little"))]
compile_error!("the wire format's float arrays are little-endian; this target is not");

/// Owns the floats a `Bytes` views, so encoding a batch copies nothing.
struct FloatBuffer(Vec<f32>);

impl AsRef<[u8]> for FloatBuffer {
    fn as_ref(&self) -> &[u8] {
        bytemuck::cast_slice(&self.0)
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
        return Err(FloatsError {
            field,
            len: bytes.len(),
        });
    }
    // One memcpy (the bytes need not be 4-aligned; the target is little-endian) into memory
    // not zeroed first (zeroing would touch every byte once more; a per-float loop is slower).
    let len = bytes.len() / 4;
    let mut values = Vec::<f32>::with_capacity(len);
    // SAFETY: the vector has room for `len` floats, exactly `bytes.len()` bytes, which do not
    // overlap `bytes`; every bit pattern is a valid f32, so all `len` are initialised.
    unsafe {
        std::ptr::copy_nonoverlapping(
            bytes.as_ptr(),
            values.as_mut_ptr().cast::<u8>(),
            bytes.len(),
        );
        values.set_len(len);
    }
    Ok(values)
}

/// Changes a float array field in place, e.g. to trim or damage an episode: `field` names
/// it in the error when its bytes are not whole floats.
pub fn edit(
    field: &'static str,
    bytes: &mut Bytes,
    change: impl FnOnce(&mut Vec<f32>),
) -> Result<(), FloatsError> {
    let mut values = from_bytes(field, bytes)?;
    change(&mut values);
    *bytes = to_bytes(values);
    Ok(())
}

#[cfg(test)]
mod tests {
    use prost::Message;

    use super::*;
    use crate::v1 as pb;

    /// `ker.v1.Episode` as it was when its float arrays were packed `repeated float`.
    #[derive(Clone, PartialEq, prost::Message)]
    struct RepeatedFloatEpisode {
        #[prost(string, tag = "1")]
        env_id: String,
        #[prost(float, repeated, tag = "2")]
        observations: Vec<f32>,
        #[prost(float, repeated, tag = "3")]
        achieved_goals: Vec<f32>,
        #[prost(float, repeated, tag = "4")]
        desired_goal: Vec<f32>,
        #[prost(float, repeated, tag = "5")]
        actions: Vec<f32>,
    }

    #[test]
    fn episodes_written_with_repeated_float_read_the_same_and_back() {
        let old = RepeatedFloatEpisode {
            env_id: "FetchPush-v4".into(),
            observations: vec![1.25, -0.5, 3e-8],
            achieved_goals: vec![1.3, 0.75, 0.42],
            desired_goal: vec![],
            actions: vec![-1.0, 0.0, 1.0, 0.5],
        };
        let bytes = old.encode_to_vec();
        let new = pb::Episode::decode(bytes.as_slice()).unwrap();
        assert_eq!(
            from_bytes("observations", &new.observations).unwrap(),
            old.observations
        );
        assert_eq!(
            from_bytes("achieved_goals", &new.achieved_goals).unwrap(),
            old.achieved_goals
        );
        assert!(new.desired_goal.is_empty());
        assert_eq!(from_bytes("actions", &new.actions).unwrap(), old.actions);
        assert_eq!(
            new.encode_to_vec(),
            bytes,
            "and the new encoding is the old one, byte for byte"
        );
    }

    #[test]
    fn round_trip_and_ragged_input() {
        let v = vec![1.5f32, -0.25, f32::MAX];
        let b = to_bytes(v.clone());
        assert_eq!(&b[..4], &1.5f32.to_le_bytes());
        assert_eq!(from_bytes("x", &b).unwrap(), v);
        assert_eq!(
            from_bytes("x", &b[..5]),
            Err(FloatsError { field: "x", len: 5 })
        );
        let mut e = b.clone();
        edit("x", &mut e, |v| v[1] = 2.0).unwrap();
        assert_eq!(from_bytes("x", &e).unwrap(), [1.5, 2.0, f32::MAX]);
        let mut ragged = b.slice(..5);
        assert_eq!(
            edit("x", &mut ragged, |_| ()),
            Err(FloatsError { field: "x", len: 5 })
        );
    }
}
