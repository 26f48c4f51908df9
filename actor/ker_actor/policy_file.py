"""A policy exported by ``learner export`` (or written at each of the learner's
checkpoints as ``RUN/policy.safetensors``), loaded as the numpy forward pass the actors
use.

The layout is ``ker-policy/2`` (``learner/src/export.rs`` writes it; docs/operations.md
documents it): tensors ``obs.mean``, ``obs.std``, ``goal.mean``, ``goal.std`` and
``layers.{i}.weight`` ``[inputs, outputs]``, ``layers.{i}.bias``, and for SAC and TQC
``log_std.weight``, ``log_std.bias``; metadata ``format``, ``algorithm``, ``env_id``, the
dims, ``activations``, ``obs_clip``, ``goal_clip``, ``max_action``, ``policy_version``,
``updates`` and for SAC and TQC ``log_std_min``, ``log_std_max``. ``ker-policy/1`` files,
which have no ``algorithm``, are DDPG's. Any safetensors reader opens it:
``safetensors.numpy.load_file(path)`` or ``safetensors.torch.load_file(path)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .policy import ACTIVATIONS_BY_NAME, ALGORITHMS, LogStdHead, Normalizer, NumpyPolicy

FORMAT = "ker-policy/2"
# Formats this reader reads: the current one, and DDPG's before SAC and TQC.
FORMATS = (FORMAT, "ker-policy/1")


class PolicyFileError(ValueError):
    """The file is not a ``ker-policy/2`` (or ``/1``) safetensors file, or does not fit
    together."""


@dataclass(frozen=True)
class PolicyFile:
    policy: NumpyPolicy
    env_id: str
    obs_dim: int
    goal_dim: int
    action_dim: int
    # Learner updates done when the policy was published.
    updates: int


def load(path: str | Path) -> PolicyFile:
    """Reads and checks a policy file; errors name the file and the part that is wrong."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    try:
        with safe_open(str(path), framework="np") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except FileNotFoundError:
        raise PolicyFileError(f"{path}: no such file (learner export writes one)") from None
    except (SafetensorError, OSError) as e:
        raise PolicyFileError(f"{path}: not a safetensors file ({e})") from None

    def field(key: str) -> str:
        if key not in meta:
            raise PolicyFileError(f"{path}: metadata has no {key!r}")
        return meta[key]

    if field("format") not in FORMATS:
        raise PolicyFileError(f"{path}: format {meta['format']!r}, this reader reads {FORMATS}")
    # ker-policy/2 came with SAC and TQC: every such file names its algorithm.
    algorithm = field("algorithm") if meta["format"] == FORMAT else "ddpg"
    if algorithm not in ALGORITHMS.values():
        raise PolicyFileError(f"{path}: algorithm {algorithm!r} is not one of ddpg, sac, tqc")
    stochastic = algorithm != "ddpg"
    try:
        obs_dim, goal_dim, action_dim, count = (
            int(field(k)) for k in ("obs_dim", "goal_dim", "action_dim", "layers")
        )
        clips = {k: float(field(k)) for k in ("obs_clip", "goal_clip", "max_action")}
        version, updates = int(field("policy_version")), int(field("updates"))
        log_std_range = (
            (float(field("log_std_min")), float(field("log_std_max"))) if stochastic else None
        )
    except ValueError as e:
        raise PolicyFileError(f"{path}: a metadata number does not parse ({e})") from None

    def tensor(name: str) -> np.ndarray:
        if name not in tensors:
            raise PolicyFileError(f"{path}: no tensor {name!r}")
        t = tensors[name]
        if t.dtype != np.float32:
            raise PolicyFileError(f"{path}: {name} is {t.dtype}, expected float32")
        return t

    names = field("activations").split(",")
    if count != len(names):
        raise PolicyFileError(
            f"{path}: layers is {count} but activations names {len(names)}: {field('activations')}"
        )
    expected = {f"{part}.{kind}" for part in ("obs", "goal") for kind in ("mean", "std")}
    expected |= {f"layers.{i}.{kind}" for i in range(count) for kind in ("weight", "bias")}
    if stochastic:
        expected |= {"log_std.weight", "log_std.bias"}
    if set(tensors) - expected:
        raise PolicyFileError(
            f"{path}: tensors this layout has no place for: {sorted(set(tensors) - expected)}"
        )
    for i, name in enumerate(names):
        if name not in ACTIVATIONS_BY_NAME:
            raise PolicyFileError(
                f"{path}: activations[{i}] {name!r} is not one of relu, tanh, identity"
            )
    layers = [
        (f"layers.{i}", tensor(f"layers.{i}.weight"), tensor(f"layers.{i}.bias"), act)
        for i, act in enumerate(ACTIVATIONS_BY_NAME[n] for n in names)
    ]
    parts = {k: (tensor(f"{k}.mean"), tensor(f"{k}.std")) for k in ("obs", "goal")}
    try:
        obs, goal = (
            Normalizer.checked(*parts[k], clips[f"{k}_clip"], dim, k)
            for k, dim in (("obs", obs_dim), ("goal", goal_dim))
        )
        head = (
            LogStdHead(tensor("log_std.weight"), tensor("log_std.bias"), *log_std_range)
            if log_std_range is not None
            else None
        )
        policy = NumpyPolicy.assemble(
            version,
            obs,
            goal,
            layers,
            clips["max_action"],
            action_dim=action_dim,
            algorithm=algorithm,
            log_std=head,
        )
    except ValueError as e:
        raise PolicyFileError(f"{path}: {e}") from None
    return PolicyFile(policy, field("env_id"), obs_dim, goal_dim, action_dim, updates)
