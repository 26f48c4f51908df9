"""The gRPC stubs, generated from ``proto/`` by grpcio-tools, and the float arrays' encoding.

The ``.proto`` files are the one source of truth. The stubs are generated when the package
is built (``actor/setup.py`` runs ``actor/build_proto.py``) into ``ker_actor/_proto/``, and
for the repository's editable install by ``scripts/setup-venv.sh`` into the same folder of
the source tree; a test fails when they are stale against ``proto/``.
"""

from __future__ import annotations

import numpy as np

try:
    from ._proto import policy_pb2, policy_pb2_grpc, replay_pb2, replay_pb2_grpc
except ModuleNotFoundError as e:
    if e.name is None or not e.name.startswith(f"{__package__}._proto"):
        raise
    raise ModuleNotFoundError(
        "ker_actor's gRPC stubs (ker_actor/_proto) are missing: they are generated when the "
        "package is built, so install it with `pip install ./actor` (or a wheel from "
        "`python -m build actor`); in the repository, run scripts/setup-venv.sh, or "
        "`python actor/build_proto.py` with grpcio-tools installed",
        name=e.name,
    ) from None


def f32(values) -> bytes:
    """A float array field of the wire format: little-endian float32, row-major."""
    return np.ascontiguousarray(values, dtype="<f4").tobytes()


def from_f32(data: bytes) -> np.ndarray:
    """The values of a float array field (read-only; copy to change them)."""
    return np.frombuffer(data, dtype="<f4")


__all__ = [
    "f32",
    "from_f32",
    "policy_pb2",
    "policy_pb2_grpc",
    "replay_pb2",
    "replay_pb2_grpc",
]
