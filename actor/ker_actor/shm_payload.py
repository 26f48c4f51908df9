"""The shared-memory request header, the Python twin of ``replay/src/shm_payload.rs``.

A request is this header plus a byte slice holding one encoded ``ker.v1.EpisodeBatch`` (1 to
``MAX_EPISODES_PER_REQUEST`` of ``proto/``'s episodes, with consecutive sequences); the
response a byte slice holding one ``ker.v1.InsertAckBatch``, an ack per episode, whose
code may be one that gRPC's never are: ``GIVEN_UP``. iceoryx2
refuses to connect the two sides when the type name, size or alignment differ, and
``actor/tests/test_shm.py`` checks every field's offset against ``replay shm-layout``.
"""

from __future__ import annotations

import ctypes

# Bumped whenever the header or the payload's meaning changes (Rust: FORMAT).
FORMAT = 3
# Most episodes in one request (Rust: MAX_EPISODES_PER_REQUEST).
MAX_EPISODES_PER_REQUEST = 16
# The ack code (gRPC's ABORTED) of an episode that a stopping server gave up unstored, with
# every later one of its request (the earlier ones are answered as usual): it is sent again
# (Rust: GIVEN_UP).
GIVEN_UP = 10


class EpisodeHeader(ctypes.Structure):
    _fields_ = [
        # FORMAT of the sender.
        ("format", ctypes.c_uint32),
        # Bytes of the encoded batch; the slice is exactly this long.
        ("payload_len", ctypes.c_uint32),
        # The first episode's sequence, so that a payload that does not decode can still be acked.
        ("sequence", ctypes.c_uint64),
        # Episodes in the batch; their sequences run on from ``sequence``.
        ("episodes", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "ker_v1_EpisodeHeader"
