"""The learner's actor network as a numpy forward pass, DDPG's exploration, and SAC's and
TQC's sampling.

Layout and maths are those of ``proto/ker/v1/policy.proto``: normalise observation and
goal (clip ±clip), concatenate, then each layer ``x = act(x @ W + b)`` with W stored
[inputs, outputs] row-major as burn's Linear keeps it, and scale by max_action. A SAC or
TQC policy also carries a log-std head on the last hidden layer's output: its training
actors sample ``max_action · tanh(m + exp(clip(log_std)) · ε)``, m the last layer's output
before its tanh.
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
    def checked(
        cls, mean: np.ndarray, std: np.ndarray, clip: float, dim: int, name: str
    ) -> Normalizer:
        """A normaliser of ``dim`` values whose every std is positive; ValueError naming
        ``name`` if not."""
        if mean.shape != (dim,) or std.shape != (dim,):
            raise ValueError(
                f"{name}: mean and std must have {dim} values, got {mean.size} and {std.size}"
            )
        if not np.all(std > 0):
            raise ValueError(f"{name}.std: every value must be positive")
        return cls(mean, std, float(clip))

    @classmethod
    def from_proto(cls, msg: policy_pb2.Normalizer, dim: int, field: str) -> Normalizer:
        mean = np.asarray(msg.mean, dtype=np.float32)
        std = np.asarray(msg.std, dtype=np.float32)
        return cls.checked(mean, std, msg.clip, dim, field)


ALGORITHMS = {
    policy_pb2.ALGORITHM_DDPG: "ddpg",
    policy_pb2.ALGORITHM_SAC: "sac",
    policy_pb2.ALGORITHM_TQC: "tqc",
}


@dataclass(frozen=True)
class LogStdHead:
    """SAC's and TQC's log standard deviation head: weight (hidden, action), bias (action),
    its outputs clipped to [low, high]."""

    weight: np.ndarray
    bias: np.ndarray
    low: float
    high: float


@dataclass(frozen=True)
class NumpyPolicy:
    """A deterministic policy μ(o, g) of one published version; with a log-std head
    (SAC, TQC), also the squashed Gaussian around it that training actors sample."""

    version: int
    obs: Normalizer
    goal: Normalizer
    layers: tuple[Layer, ...]
    max_action: float
    # The learner's algorithm: ddpg, sac or tqc.
    algorithm: str = "ddpg"
    log_std: LogStdHead | None = None

    @classmethod
    def assemble(
        cls,
        version: int,
        obs: Normalizer,
        goal: Normalizer,
        layers: list[tuple[str, np.ndarray, np.ndarray, Activation]],
        max_action: float,
        action_dim: int | None = None,
        algorithm: str = "ddpg",
        log_std: LogStdHead | None = None,
    ) -> NumpyPolicy:
        """The one check that the parts fit together, for the wire's policies and the
        exported files alike: each (name, weight (inputs, outputs), bias, activation) takes
        the previous layer's outputs (observation and goal first), and the last gives
        ``action_dim`` actions when that is given; a SAC or TQC policy has a log-std head
        from the last layer's inputs to its outputs, a DDPG one none. ValueError naming the
        part if not."""
        if not layers:
            raise ValueError("layers: a policy needs at least one layer")
        inputs = obs.mean.size + goal.mean.size
        for name, w, b, _ in layers:
            if w.ndim != 2 or w.shape[0] != inputs:
                raise ValueError(f"{name}.weight: {list(w.shape)}, expected {inputs} inputs")
            if b.shape != (w.shape[1],):
                raise ValueError(f"{name}.bias: {list(b.shape)}, expected [{w.shape[1]}]")
            inputs = w.shape[1]
        if action_dim is not None and inputs != action_dim:
            raise ValueError(f"the last layer has {inputs} outputs, action_dim is {action_dim}")
        if (algorithm == "ddpg") != (log_std is None):
            raise ValueError(
                f"log_std: a {algorithm} policy {'has none' if log_std is None else 'has one'}"
                f", expected {'none' if algorithm == 'ddpg' else 'one'}"
            )
        if log_std is not None and layers[-1][3] is not ACTIVATIONS_BY_NAME["tanh"]:
            # sample() squashes with tanh whatever the layer says: the mean must be its tanh.
            raise ValueError(f"{layers[-1][0]}: a {algorithm} policy's last layer is tanh")
        if log_std is not None:
            shape = (layers[-1][1].shape[0], inputs)
            if log_std.weight.shape != shape or log_std.bias.shape != (inputs,):
                raise ValueError(
                    f"log_std: weight {list(log_std.weight.shape)} and bias "
                    f"{list(log_std.bias.shape)}, expected {list(shape)} and [{inputs}]"
                )
        return cls(
            version=version,
            obs=obs,
            goal=goal,
            layers=tuple((w, b, act) for _, w, b, act in layers),
            max_action=float(max_action),
            algorithm=algorithm,
            log_std=log_std,
        )

    @classmethod
    def from_proto(cls, msg: policy_pb2.Policy, obs_dim: int, goal_dim: int) -> NumpyPolicy:
        layers = [
            (f"layers[{i}]", *_matrix(layer, f"layers[{i}]"), _ACTIVATIONS[layer.activation])
            for i, layer in enumerate(msg.layers)
        ]
        if msg.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm: {msg.algorithm} is not one this actor knows")
        head = None
        if msg.HasField("log_std"):
            w, b = _matrix(msg.log_std, "log_std")
            head = LogStdHead(w, b, float(msg.log_std_min), float(msg.log_std_max))
        return cls.assemble(
            msg.version,
            Normalizer.from_proto(msg.obs, obs_dim, "obs"),
            Normalizer.from_proto(msg.goal, goal_dim, "goal"),
            layers,
            msg.max_action,
            algorithm=ALGORITHMS[msg.algorithm],
            log_std=head,
        )

    def __call__(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Actions for a batch: obs (M, obs_dim), goal (M, goal_dim) -> (M, action_dim)."""
        h = self._features(obs, goal)
        w, b, act = self.layers[-1]
        return self.max_action * act(h @ w + b)

    def sample(self, obs: np.ndarray, goal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """SAC's and TQC's exploration: a draw from the squashed Gaussian,
        max_action · tanh(m + exp(log_std) · ε)."""
        if self.log_std is None:
            raise ValueError(f"a {self.algorithm} policy has no distribution to sample")
        h = self._features(obs, goal)
        w, b, _ = self.layers[-1]
        head = self.log_std
        log_std = np.clip(h @ head.weight + head.bias, head.low, head.high)
        eps = rng.standard_normal(log_std.shape)
        return (self.max_action * np.tanh(h @ w + b + np.exp(log_std) * eps)).astype(np.float32)

    def _features(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The input of the last layer."""
        x = np.concatenate([self.obs(obs), self.goal(goal)], axis=1).astype(np.float32)
        for w, b, act in self.layers[:-1]:
            x = act(x @ w + b)
        return x


def _matrix(layer: policy_pb2.Layer, name: str) -> tuple[np.ndarray, np.ndarray]:
    """A wire layer's weight (inputs, outputs) and bias."""
    w = np.asarray(layer.weight, dtype=np.float32)
    if w.size != layer.inputs * layer.outputs:
        raise ValueError(
            f"{name}.weight: {w.size} values, inputs x outputs is {layer.inputs}x{layer.outputs}"
        )
    return w.reshape(layer.inputs, layer.outputs), np.asarray(layer.bias, dtype=np.float32)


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
