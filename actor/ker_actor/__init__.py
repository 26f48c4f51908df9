"""MuJoCo Fetch actors for the KER/GER system, and a client of its replay server.

For your own training code: :class:`ReplayClient` (``client``) inserts episodes
(:class:`EpisodeArrays`, ``episode``) and samples HER + GER batches; importing the package
loads neither gymnasium nor MuJoCo.

Modules, in the order data flows (Acme's actor / adder / variable-source split):
- ``config``: the actor's settings, defaults from the paper's DDPG+HER set-up;
- ``wire``: the gRPC stubs, generated from ``proto/`` (the one source of truth) into
  ``_proto/`` when the package is built;
- ``episode``: an episode's arrays and their wire form;
- ``client``: the replay client (insert, sample, sample_stream, stats, read_episodes);
- ``policy``: the numpy forward pass of the learner's actor network, and exploration;
- ``variable_source``: keeps the newest policy the learner publishes;
- ``rollout``: steps M envs together with batched inference and cuts episodes;
- ``adder``: streams episodes to the replay server, resending what was not acknowledged;
- ``evaluation``: when an eval actor runs its rounds (every N real env steps), and their log;
- ``policy_file``: a policy exported by the learner (safetensors), as the numpy forward pass;
- ``evaluate``: ``ker-actor evaluate``, deterministic episodes of an exported policy (video);
- ``cli``: ``ker-actor``, which runs P processes of the above.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    # For type checkers and editors; the aliases mark them as re-exported.
    from .client import Batch as Batch
    from .client import BatchStream as BatchStream
    from .client import InsertResult as InsertResult
    from .client import ReplayClient as ReplayClient
    from .client import ReplayError as ReplayError
    from .client import StoredEpisode as StoredEpisode
    from .episode import EpisodeArrays as EpisodeArrays

# Where each public name lives. They load on first use (PEP 562), so that `ker-actor health`,
# a container's health check run every few seconds on a busy node, imports neither grpc
# nor numpy.
_HOMES = {
    "Batch": "client",
    "BatchStream": "client",
    "EpisodeArrays": "episode",
    "InsertResult": "client",
    "ReplayClient": "client",
    "ReplayError": "client",
    "StoredEpisode": "client",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str) -> object:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f".{home}", __name__), name)
    globals()[name] = value
    return value
