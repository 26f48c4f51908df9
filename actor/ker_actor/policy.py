"""The learner's actor network as a numpy forward pass, and DDPG's exploration.

Layout and maths are those of ``proto/ker/v1/policy.proto``: normalise observation and
goal (clip ±clip), concatenate, then each layer ``x = act(x @ W + b)`` with W stored
[inputs, outputs] row-major as burn's Linear keeps it, and scale by max_action.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .wire import policy_pb2

Activation = Callable[[np.ndarray], np.ndarray]
# A layer: weight (in, out), bias (out,), activation.
Layer = tuple[np.ndarray, np.ndarray, Activation]

# By name as an exported policy file names them (policy_file.py), and by wire enum.
ACTIVATIONS_BY_NAME: dict[str, Activation] = {
    "identity": lambda x: x,
    "relu": lambda x: np.maximum(x, 0.0, out=x),
    "tanh": np.tanh,
}
_ACTIVATIONS = {
    policy_pb2.ACTIVATION_IDENTITY: ACTIVATIONS_BY_NAME["identity"],
    policy_pb2.ACTIVATION_RELU: ACTIVATIONS_BY_NAME["relu"],
    policy_pb2.ACTIVATION_TANH: ACTIVATIONS_BY_NAME["tanh"],
}


@dataclass(frozen=True)
class Normalizer:
    mean: np.ndarray
    std: np.ndarray
    clip: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.clip((x - self.mean) / self.std, -self.clip, self.clip)

    @classmethod
    def from_proto(cls, msg: policy_pb2.Normalizer, dim: int, field: str) -> Normalizer:
        mean = np.asarray(msg.mean, dtype=np.float32)
        std = np.asarray(msg.std, dtype=np.float32)
        if mean.shape != (dim,) or std.shape != (dim,):
            raise ValueError(
                f"{field}: mean and std must have {dim} values, got {mean.size} and {std.size}"
            )
        if not np.all(std > 0):
            raise ValueError(f"{field}.std: every value must be positive")
        return cls(mean, std, float(msg.clip))


@dataclass(frozen=True)
class NumpyPolicy:
    """A deterministic policy μ(o, g) of one published version."""

    version: int
    obs: Normalizer
    goal: Normalizer
    layers: tuple[Layer, ...]
    max_action: float

    @classmethod
    def from_proto(cls, msg: policy_pb2.Policy, obs_dim: int, goal_dim: int) -> NumpyPolicy:
        if not msg.layers:
            raise ValueError("layers: a policy needs at least one layer")
        layers: list[Layer] = []
        inputs = obs_dim + goal_dim
        for i, layer in enumerate(msg.layers):
            if layer.inputs != inputs:
                raise ValueError(f"layers[{i}].inputs: {layer.inputs}, expected {inputs}")
            w = np.asarray(layer.weight, dtype=np.float32)
            b = np.asarray(layer.bias, dtype=np.float32)
            if w.size != layer.inputs * layer.outputs or b.size != layer.outputs:
                raise ValueError(
                    f"layers[{i}]: weight must be {layer.inputs}x{layer.outputs} "
                    f"and bias {layer.outputs}"
                )
            layers.append(
                (
                    w.reshape(layer.inputs, layer.outputs),
                    b,
                    _ACTIVATIONS[layer.activation],
                )
            )
            inputs = layer.outputs
        return cls(
            version=msg.version,
            obs=Normalizer.from_proto(msg.obs, obs_dim, "obs"),
            goal=Normalizer.from_proto(msg.goal, goal_dim, "goal"),
            layers=tuple(layers),
            max_action=float(msg.max_action),
        )

    def __call__(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Actions for a batch: obs (M, obs_dim), goal (M, goal_dim) -> (M, action_dim)."""
        x = np.concatenate([self.obs(obs), self.goal(goal)], axis=1).astype(np.float32)
        for w, b, act in self.layers:
            x = act(x @ w + b)
        return self.max_action * x


def explore(
    actions: np.ndarray,
    rng: np.random.Generator,
    noise_eps: float,
    random_eps: float,
    max_u: float = 1.0,
) -> np.ndarray:
    """baselines' exploration: Gaussian noise (× max_u), clipped, then with probability
    random_eps a uniform random action instead."""
    u = actions + noise_eps * max_u * rng.standard_normal(actions.shape)
    u = np.clip(u, -max_u, max_u)
    random = rng.uniform(-max_u, max_u, size=actions.shape)
    pick = rng.random(actions.shape[0]) < random_eps
    u[pick] = random[pick]
    return u.astype(np.float32)
