"""numpy's forward pass matches burn's on the same weights and inputs.

The vector is written by the learner's Rust test `writes_the_policy_parity_vector`
(tests/run.sh runs cargo test before pytest)."""

import json
from pathlib import Path

import numpy as np
from google.protobuf import json_format
from ker_actor.policy import NumpyPolicy
from ker_actor.wire import policy_pb2

VECTOR = Path(__file__).resolve().parents[2] / "target" / "policy-parity.json"


def test_numpy_policy_matches_burn():
    assert VECTOR.exists(), (
        f"{VECTOR} is missing: run `cargo test --release --workspace --test ddpg` first"
    )
    v = json.loads(VECTOR.read_text())
    msg = json_format.ParseDict(v["policy"], policy_pb2.Policy())
    assert msg.version == 9 and len(msg.layers) == 4
    policy = NumpyPolicy.from_proto(msg, v["obs_dim"], v["goal_dim"])
    obs = np.asarray(v["observations"], np.float32).reshape(-1, v["obs_dim"])
    goals = np.asarray(v["goals"], np.float32).reshape(-1, v["goal_dim"])
    burn = np.asarray(v["actions"], np.float32).reshape(len(obs), -1)
    np.testing.assert_allclose(policy(obs, goals), burn, atol=2e-5)
    assert np.abs(burn).max() > 0.01, "the vector exercises more than zeros"
