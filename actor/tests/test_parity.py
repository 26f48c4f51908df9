"""numpy's forward pass matches burn's on the same weights and inputs, for a DDPG policy and
for a TQC policy's deterministic (mean) action.

The vectors are written by the learner's Rust tests `writes_the_policy_parity_vector` and
`writes_the_tqc_policy_parity_vector` (tests/run.sh runs cargo test before pytest)."""

import json
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import json_format
from ker_actor.policy import NumpyPolicy
from ker_actor.wire import policy_pb2

TARGET = Path(__file__).resolve().parents[2] / "target"


@pytest.mark.parametrize(
    "name, test, algorithm",
    [("policy-parity.json", "ddpg", "ddpg"), ("policy-parity-tqc.json", "sac", "tqc")],
)
def test_numpy_policy_matches_burn(name, test, algorithm):
    vector = TARGET / name
    assert vector.exists(), (
        f"{vector} is missing: run `cargo test --release --workspace --test {test}` first"
    )
    v = json.loads(vector.read_text())
    msg = json_format.ParseDict(v["policy"], policy_pb2.Policy())
    assert msg.version == 9 and len(msg.layers) == 4
    policy = NumpyPolicy.from_proto(msg, v["obs_dim"], v["goal_dim"])
    assert policy.algorithm == algorithm
    obs = np.asarray(v["observations"], np.float32).reshape(-1, v["obs_dim"])
    goals = np.asarray(v["goals"], np.float32).reshape(-1, v["goal_dim"])
    burn = np.asarray(v["actions"], np.float32).reshape(len(obs), -1)
    np.testing.assert_allclose(policy(obs, goals), burn, atol=2e-5)
    assert np.abs(burn).max() > 0.01, "the vector exercises more than zeros"
