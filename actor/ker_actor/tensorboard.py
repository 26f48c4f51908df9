"""TensorBoard event files for the actors' episode statistics, in the format the learner
writes its own in (``learner/src/tensorboard.rs``): TensorFlow's record file of ``Event``
protos, each record its length (u64, little-endian), the masked CRC-32C of those 8 bytes,
the payload and its masked CRC-32C. Standard library only: the few protobuf fields written
are encoded here by hand, with TensorFlow's field numbers.
"""

from __future__ import annotations

import os
import socket
import struct
import time
from pathlib import Path


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _crc_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), as TFRecord files checksum their records."""
    c = 0xFFFFFFFF
    for b in data:
        c = _TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def masked_crc(data: bytes) -> int:
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _varint(n: int) -> bytes:
    n &= (1 << 64) - 1  # int64 as two's complement, as protobuf encodes negatives
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _field_bytes(number: int, payload: bytes) -> bytes:
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def _event(step: int, file_version: str | None = None, scalars: dict | None = None) -> bytes:
    """Event{wall_time = 1 (double), step = 2 (int64), file_version = 3 | summary = 5},
    Summary{value = 1 (repeated)}, Summary.Value{tag = 1, simple_value = 2 (float)}."""
    out = bytes([1 << 3 | 1]) + struct.pack("<d", time.time())
    out += _varint(2 << 3) + _varint(step)
    if file_version is not None:
        out += _field_bytes(3, file_version.encode())
    if scalars is not None:
        values = b"".join(
            _field_bytes(
                1, _field_bytes(1, tag.encode()) + bytes([2 << 3 | 5]) + struct.pack("<f", v)
            )
            for tag, v in scalars.items()
        )
        out += _field_bytes(5, values)
    return out


class EventWriter:
    """Appends scalar events to a new ``events.out.tfevents.*`` file in ``logdir``."""

    def __init__(self, logdir: str | Path):
        self.logdir = Path(logdir)
        self.logdir.mkdir(parents=True, exist_ok=True)
        name = f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}.{os.getpid()}"
        self.path = self.logdir / name
        self._file = open(self.path, "ab")
        self._write(_event(0, file_version="brain.Event:2"))

    def _write(self, payload: bytes) -> None:
        header = struct.pack("<Q", len(payload))
        self._file.write(header + struct.pack("<I", masked_crc(header)))
        self._file.write(payload + struct.pack("<I", masked_crc(payload)))
        self._file.flush()

    def scalars(self, step: int, values: dict[str, float]) -> None:
        """One event of ``values`` at ``step``; NaNs and infinities are left out."""
        finite = {k: float(v) for k, v in values.items() if v == v and abs(v) != float("inf")}
        self._write(_event(step, scalars=finite))

    def close(self) -> None:
        self._file.close()
