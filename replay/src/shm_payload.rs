//! What crosses iceoryx2 shared memory between a Python actor and the replay server.
//!
//! A request is this fixed header plus a byte slice holding one protobuf `ker.v1.EpisodeBatch`:
//! the 1 to [`MAX_EPISODES_PER_REQUEST`] episodes an actor had waiting, each the same
//! `ker.v1.Episode` the gRPC Insert stream carries, so `proto/` stays the one definition of
//! an episode. The response is a byte slice holding one `ker.v1.InsertAckBatch`, whose acks
//! may carry one code gRPC's never do: [`GIVEN_UP`]. The header's
//! Python twin is `actor/ker_actor/shm_payload.py`: iceoryx2 refuses to connect the two if
//! the type name, size or alignment differ, and `actor/tests/test_shm.py` compares every
//! field's offset against [`EpisodeHeader::layout`].

use iceoryx2::prelude::ZeroCopySend;

/// Bumped whenever the header or the payload's meaning changes.
pub const FORMAT: u32 = 3;

/// The ack code (gRPC's ABORTED) of an episode that a stopping server gave up unstored,
/// with every later one of its request (the earlier ones are answered as usual): the
/// actor sends it again.
pub const GIVEN_UP: tonic::Code = tonic::Code::Aborted;

/// Most episodes in one request. Batching is what makes the transport cheap under load:
/// iceoryx2 charges each request and response a fixed cost (a response's loan scans every
/// client connection), and an actor batches only what queued up while its requests were in
/// flight, so a lone episode still goes out at once.
pub const MAX_EPISODES_PER_REQUEST: u32 = 16;

/// The request's user header.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("ker_v1_EpisodeHeader")]
#[repr(C)]
pub struct EpisodeHeader {
    /// [`FORMAT`] of the sender; anything else is refused as malformed.
    pub format: u32,
    /// Bytes of the encoded batch; the slice must be exactly this long.
    pub payload_len: u32,
    /// The first episode's sequence (the others follow it one by one), outside the protobuf
    /// so that a payload that does not decode can still be acknowledged (with errors) to
    /// the right pending episodes.
    pub sequence: u64,
    /// Episodes in the payload, 1 to [`MAX_EPISODES_PER_REQUEST`].
    pub episodes: u32,
}

impl EpisodeHeader {
    /// How many episodes the request announces, or why that count is out of range.
    pub fn episode_count(&self) -> Result<usize, String> {
        if (1..=MAX_EPISODES_PER_REQUEST).contains(&self.episodes) {
            Ok(self.episodes as usize)
        } else {
            Err(format!(
                "header.episodes: {} is not in 1..={MAX_EPISODES_PER_REQUEST}",
                self.episodes
            ))
        }
    }

    /// The layout as JSON (`replay shm-layout`), for the cross-language test.
    pub fn layout() -> serde_json::Value {
        serde_json::json!({
            // SAFETY: the caller of `type_name` vouches that every language's definition has
            // the same layout; the cross-language test checks exactly that.
            "type_name": unsafe { <Self as ZeroCopySend>::type_name() },
            "format": FORMAT,
            "max_episodes_per_request": MAX_EPISODES_PER_REQUEST,
            "given_up": GIVEN_UP as i32,
            "size": size_of::<Self>(),
            "align": align_of::<Self>(),
            "fields": [
                ["format", std::mem::offset_of!(Self, format), size_of::<u32>()],
                ["payload_len", std::mem::offset_of!(Self, payload_len), size_of::<u32>()],
                ["sequence", std::mem::offset_of!(Self, sequence), size_of::<u64>()],
                ["episodes", std::mem::offset_of!(Self, episodes), size_of::<u32>()],
            ],
        })
    }
}
