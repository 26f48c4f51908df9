"""KER's copies against MuJoCo: the replay server's reflections of a real episode, replayed
with their reflected actions from their reflected start, move the gripper where the copies
say (actor/bench/ker_validity.py); a copy whose actions were not reflected does not."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import ker_validity as kv  # noqa: E402
from ker_actor.rollout import make_env  # noqa: E402
from ker_actor.wire import from_f32  # noqa: E402

ENV = "FetchPush-v4"
# The replay procedure's own error for a real episode is ~4 mm (the start is set from the
# observation only) and grows to ~15 mm for a copy 0.19 rad away (the arm is not symmetric
# about every plane through its base); the real actions in a copy 0.07 rad away put the
# gripper ~200 mm off.
FOLLOWS_MM = 40
WRONG_MM = 100


def test_copies_replay_in_mujoco_as_they_claim_and_unreflected_actions_do_not(
    replay_server,
):
    server = replay_server("--seed", "7")
    kv.send_scripted(server.address, ENV, 1, seed=3)
    stored = kv.read_stored(server.address, ENV, 1, newest=False)
    kinds = {kv.TRANSFORMS[s.transform] for s in stored}
    assert kinds == {"real", "reflection", "rotation"} and len(stored) > 8
    env = make_env(ENV)
    try:
        results = [kv.replay(env, s) for s in stored]
        assert all(r["grip_error"] * 1e3 < FOLLOWS_MM for r in results), [
            round(r["grip_error"] * 1e3) for r in results
        ]
        real = next(s for s in stored if kv.TRANSFORMS[s.transform] == "real")
        copy = max(
            (s for s in stored if kv.TRANSFORMS[s.transform] == "reflection"),
            key=lambda s: abs(s.angle),
        )
        wrong = type(copy)()
        wrong.CopyFrom(copy)
        # The copy's start and claimed path with the real episode's (unreflected) actions.
        wrong.episode.actions = real.episode.actions
        assert not np.array_equal(from_f32(wrong.episode.actions), from_f32(copy.episode.actions))
        assert kv.replay(env, wrong)["grip_error"] * 1e3 > WRONG_MM
    finally:
        env.close()
