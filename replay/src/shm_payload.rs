//! What crosses iceoryx2 shared memory between a Python actor and the replay server.
//!
//! A request is this fixed header plus a byte slice holding one protobuf `ker.v1.Episode`
//! (the same message the gRPC Insert stream carries, so `proto/` stays the one definition
//! of an episode); the response is a byte slice holding one `ker.v1.InsertAck`. The header's
//! Python twin is `actor/ker_actor/shm_payload.py`: iceoryx2 refuses to connect the two if
//! the type name, size or alignment differ, and `actor/tests/test_shm.py` compares every
//! field's offset against [`EpisodeHeader::layout`].

use iceoryx2::prelude::ZeroCopySend;

/// Bumped whenever the header or the payload's meaning changes.
pub const FORMAT: u32 = 1;

/// The request's user header.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("ker_v1_EpisodeHeader")]
#[repr(C)]
pub struct EpisodeHeader {
    /// [`FORMAT`] of the sender; anything else is refused as malformed.
    pub format: u32,
    /// Bytes of the encoded episode; the slice must be exactly this long.
    pub payload_len: u32,
    /// The episode's sequence, outside the protobuf so that a payload that does not decode
    /// can still be acknowledged (with an error) to the right pending request.
    pub sequence: u64,
}

impl EpisodeHeader {
    /// The layout as JSON (`replay shm-layout`), for the cross-language test.
    pub fn layout() -> serde_json::Value {
        serde_json::json!({
            // SAFETY: the caller of `type_name` vouches that every language's definition has
            // the same layout; the cross-language test checks exactly that.
            "type_name": unsafe { <Self as ZeroCopySend>::type_name() },
            "format": FORMAT,
            "size": size_of::<Self>(),
            "align": align_of::<Self>(),
            "fields": [
                ["format", std::mem::offset_of!(Self, format), size_of::<u32>()],
                ["payload_len", std::mem::offset_of!(Self, payload_len), size_of::<u32>()],
                ["sequence", std::mem::offset_of!(Self, sequence), size_of::<u64>()],
            ],
        })
    }
}
