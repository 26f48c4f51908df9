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

from .client import Batch, BatchStream, InsertResult, ReplayClient, ReplayError, StoredEpisode
from .episode import EpisodeArrays

__all__ = [
    "Batch",
    "BatchStream",
    "EpisodeArrays",
    "InsertResult",
    "ReplayClient",
    "ReplayError",
    "StoredEpisode",
]
