"""The gRPC stubs, generated from ``proto/`` by grpcio-tools, and the float arrays' encoding.

The ``.proto`` files are the one source of truth: the stubs are generated at set-up
(``scripts/setup-venv.sh``) into ``_gen/`` and regenerated on import whenever a ``.proto``
file changed since, so no stale copy can be used.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import sys
from pathlib import Path

import numpy as np

PACKAGE_DIR = Path(__file__).resolve().parent
GEN_DIR = PACKAGE_DIR / "_gen"
PROTO_DIR = Path(os.environ.get("KER_PROTO_DIR", PACKAGE_DIR.parents[1] / "proto"))
PROTOS = ["ker/v1/replay.proto", "ker/v1/policy.proto"]
STAMP = GEN_DIR / "STAMP"


def _digest() -> str | None:
    if not all((PROTO_DIR / p).is_file() for p in PROTOS):
        return None
    h = hashlib.sha256()
    for p in PROTOS:
        h.update((PROTO_DIR / p).read_bytes())
    return h.hexdigest()


def generate() -> None:
    """(Re)generates the stubs from the .proto files."""
    from grpc_tools import protoc

    digest = _digest()
    if digest is None:
        raise RuntimeError(
            f"no .proto files under {PROTO_DIR}; set KER_PROTO_DIR to the repo's proto/ folder"
        )
    GEN_DIR.mkdir(exist_ok=True)
    with open(GEN_DIR / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if STAMP.exists() and STAMP.read_text() == digest:
            return
        include = Path(protoc.__file__).parent / "_proto"
        args = [
            "protoc",
            f"-I{PROTO_DIR}",
            f"-I{include}",
            f"--python_out={GEN_DIR}",
            f"--grpc_python_out={GEN_DIR}",
        ]
        if protoc.main(args + [str(PROTO_DIR / p) for p in PROTOS]) != 0:
            raise RuntimeError(f"protoc failed on {PROTOS} in {PROTO_DIR}")
        STAMP.write_text(digest)


def _ensure() -> None:
    digest = _digest()
    if digest is not None and (not STAMP.exists() or STAMP.read_text() != digest):
        generate()
    if not STAMP.exists():
        raise RuntimeError("the gRPC stubs were never generated: run scripts/setup-venv.sh")


_ensure()
sys.path.insert(0, str(GEN_DIR))

from ker.v1 import policy_pb2, policy_pb2_grpc, replay_pb2, replay_pb2_grpc  # noqa: E402


def f32(values) -> bytes:
    """A float array field of the wire format: little-endian float32, row-major."""
    return np.ascontiguousarray(values, dtype="<f4").tobytes()


def from_f32(data: bytes) -> np.ndarray:
    """The values of a float array field (read-only; copy to change them)."""
    return np.frombuffer(data, dtype="<f4")


__all__ = [
    "f32",
    "from_f32",
    "generate",
    "policy_pb2",
    "policy_pb2_grpc",
    "replay_pb2",
    "replay_pb2_grpc",
]

if __name__ == "__main__":
    generate()
    print(f"stubs generated in {GEN_DIR}")
