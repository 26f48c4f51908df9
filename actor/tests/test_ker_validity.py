"""KER's copies against MuJoCo: the replay server's reflections of a real episode, replayed
with their reflected actions from their reflected start, move the gripper where the copies
say, and the object too as far as pushing lets a replay follow it: at rest in its claimed
pose until the claim moves it, then moved alike at first contact (actor/bench/ker_validity.py).
A copy whose actions were not reflected, or whose object pose the table cannot hold, does
not."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from gymnasium_robotics.utils import rotations

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import ker_validity as kv  # noqa: E402
from ker_actor.rollout import make_env  # noqa: E402
from ker_actor.wire import f32, from_f32  # noqa: E402

ENV = "FetchPush-v4"
OBS_DIM = 25
# A copy follows when it stays within FOLLOWS_MM, above the replay procedure's own error
# (the start is set from the observation only, and the arm is not symmetric about every
# plane through its base); replaying the real actions in a rotated copy must miss by more
# than WRONG_MM. actor/bench/ker_validity.py measures both errors.
FOLLOWS_MM = 40
WRONG_MM = 100
# While the claim has the object at rest, the sim's stays in the claimed pose: the bounds
# are loose against the replay's own error and tight against a pose the table cannot hold.
REST_MM, REST_DEG = 1.0, 1.0
# At the first step the claim moves the object, the sim's displacement misses the claimed
# one by less than this fraction of it (1: the sim's object does not move).
CONTACT_MISS = 0.75
# A tilt about the object's own x axis (radians): a claimed pose no table holds.
TILT = 0.2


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
        # The object: pushed in every trajectory after some steps at rest, and both hold.
        object_errors = [
            (r["rest_steps"], r["rest_error"] * 1e3, r["rest_rot_error_deg"], r["contact_error"])
            for r in results
        ]
        assert all(
            0 < steps < len(s.episode.actions) and r["moved"]
            for (steps, *_), r, s in zip(object_errors, results, stored, strict=True)
        ), object_errors
        assert all(
            mm < REST_MM and deg < REST_DEG and miss < CONTACT_MISS
            for _, mm, deg, miss in object_errors
        ), object_errors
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
        wrong_result = kv.replay(env, wrong)
        assert wrong_result["grip_error"] * 1e3 > WRONG_MM
        assert wrong_result["contact_error"] > CONTACT_MISS, wrong_result

        # The copy's claimed orientations tilted: the table does not hold the object so.
        tilted = type(copy)()
        tilted.CopyFrom(copy)
        obs = from_f32(copy.episode.observations).reshape(-1, OBS_DIM).astype(np.float64)
        turned = rotations.euler2mat(obs[:, kv.OBJECT_ROT]) @ rotations.euler2mat([TILT, 0, 0])
        obs[:, kv.OBJECT_ROT] = rotations.mat2euler(turned)
        tilted.episode.observations = f32(obs)
        tilted_result = kv.replay(env, tilted)
        assert tilted_result["rest_rot_error_deg"] > REST_DEG, tilted_result
    finally:
        env.close()
