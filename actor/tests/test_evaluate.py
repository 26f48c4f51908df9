"""``ker-actor evaluate`` on policy files in the documented ``ker-policy/2`` layout (and
DDPG's ``ker-policy/1``, which has no ``algorithm``): the
result row, an MP4 whose frames show the scene, and the refusals that name what is wrong.
(The learner's own files go through the same command in tests/test_system.py.)"""

from __future__ import annotations

import csv
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest
from ker_actor.evaluate import wilson_interval
from safetensors import safe_open
from safetensors.numpy import load_file, save_file

# FetchReach-v4: observation 10, goal 3, action 4.
DIMS = (10, 3, 4)


def write_policy(path, hidden=16, seed=0, algo=None, **meta_overrides):
    """A random policy for FetchReach-v4 in the layout learner/src/export.rs writes: DDPG's
    in ``ker-policy/1`` without ``algorithm``, else ``ker-policy/2`` (with the log-std head
    for sac and tqc)."""
    obs, goal, action = DIMS
    rng = np.random.default_rng(seed)
    sizes = [obs + goal, hidden, hidden, action]
    tensors = {
        "obs.mean": np.zeros(obs, np.float32),
        "obs.std": np.ones(obs, np.float32),
        "goal.mean": np.zeros(goal, np.float32),
        "goal.std": np.ones(goal, np.float32),
    }
    for i, (n_in, n_out) in enumerate(zip(sizes, sizes[1:], strict=False)):
        tensors[f"layers.{i}.weight"] = rng.normal(0, 1, (n_in, n_out)).astype(np.float32)
        tensors[f"layers.{i}.bias"] = np.zeros(n_out, np.float32)
    meta = {
        "format": "ker-policy/1" if algo is None else "ker-policy/2",
        "env_id": "FetchReach-v4",
        "obs_dim": str(obs),
        "goal_dim": str(goal),
        "action_dim": str(action),
        "layers": "3",
        "activations": "relu,relu,tanh",
        "obs_clip": "5",
        "goal_clip": "5",
        "max_action": "1",
        "policy_version": "12",
        "updates": "480",
    }
    if algo is not None:
        meta["algorithm"] = algo
    if algo in ("sac", "tqc"):
        tensors["log_std.weight"] = rng.normal(0, 1, (hidden, action)).astype(np.float32)
        tensors["log_std.bias"] = np.zeros(action, np.float32)
        meta |= {"log_std_min": "-20", "log_std_max": "2"}
    meta.update(meta_overrides)
    save_file(tensors, str(path), metadata=meta)
    return path


def evaluate(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "ker_actor.cli", "evaluate", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


def test_an_evaluation_writes_its_row_and_a_video_of_the_scene(tmp_path):
    policy = write_policy(tmp_path / "policy.safetensors")
    videos = tmp_path / "videos"
    r = evaluate(
        "--policy", policy, "--episodes", "4", "--seed", "5", "--video", videos,
        "--video-episodes", "1",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "FetchReach-v4: success" in r.stdout and "95% interval" in r.stdout
    rows = list(csv.DictReader(open(tmp_path / "evaluation.csv")))
    assert len(rows) == 1
    row = rows[0]
    assert (row["episodes"], row["policy_version"], row["seed"]) == ("4", "12", "5")
    low, high = float(row["ci95_low"]), float(row["ci95_high"])
    assert 0.0 <= low <= float(row["success_rate"]) <= high <= 1.0
    # A FetchReach episode is 50 steps, and gymnasium returns -1 for each one that fails.
    assert -50.0 <= float(row["mean_return"]) <= 0.0

    mp4s = sorted(videos.glob("*.mp4"))
    assert len(mp4s) == 1, "only --video-episodes episodes are recorded"
    frames = iio.imread(mp4s[0])
    assert frames.ndim == 4 and frames.shape[0] >= 40 and frames.shape[-1] == 3
    first, last = frames[0].astype(float), frames[-1].astype(float)
    assert first.std() > 10, "the frames show a scene, not a blank image"
    assert np.abs(last - first).mean() > 0.5, "the arm moves between the first and last frame"

    # A second evaluation appends to the same CSV, with no second header.
    assert evaluate("--policy", policy, "--episodes", "2").returncode == 0
    assert len(list(csv.DictReader(open(tmp_path / "evaluation.csv")))) == 2


@pytest.mark.parametrize("algorithm", [None, "ddpg", "sac", "tqc"])
def test_a_deterministic_policy_scores_the_same_twice(tmp_path, algorithm):
    """Every algorithm's file is evaluated by its deterministic action (SAC's and TQC's mean):
    the same scene twice."""
    policy = write_policy(tmp_path / "p.safetensors", seed=3, algo=algorithm)
    out = [
        evaluate("--policy", policy, "--episodes", "3", "--csv", tmp_path / f"{k}.csv")
        for k in range(2)
    ]
    assert all(r.returncode == 0 for r in out), out[0].stderr
    rows = [next(csv.DictReader(open(tmp_path / f"{k}.csv"))) for k in range(2)]
    assert rows[0]["mean_final_distance"] == rows[1]["mean_final_distance"]
    assert float(rows[0]["mean_final_distance"]) > 0


@pytest.mark.parametrize(
    "algorithm, drop, message",
    [
        ("sac", "log_std.bias", "no tensor 'log_std.bias'"),
        ("tqc", "log_std_max", "metadata has no 'log_std_max'"),
        ("sac", "algorithm", "metadata has no 'algorithm'"),
    ],
)
def test_a_sac_or_tqc_file_without_its_log_std_head_is_refused(tmp_path, algorithm, drop, message):
    path = write_policy(tmp_path / "p.safetensors", algo=algorithm)
    tensors, meta = load_file(str(path)), safe_open(str(path), framework="np").metadata()
    tensors.pop(drop, None)
    meta.pop(drop, None)
    save_file(tensors, str(path), metadata=meta)
    r = evaluate("--policy", path, "--episodes", "1")
    assert r.returncode == 2 and message in r.stderr, r.stderr


def test_a_ddpg_file_with_a_log_std_head_is_refused(tmp_path):
    path = write_policy(tmp_path / "p.safetensors", algo="sac", algorithm="ddpg")
    r = evaluate("--policy", path, "--episodes", "1")
    assert r.returncode == 2 and "no place for: ['log_std.bias', 'log_std.weight']" in r.stderr


@pytest.mark.parametrize(
    "meta, message",
    [
        ({"format": "ker-policy/0"}, "format"),
        ({"activations": "relu,swish,tanh"}, "activations[1]"),
        ({"action_dim": "5"}, "action_dim"),
        ({"obs_dim": "ten"}, "does not parse"),
        ({"layers": "2"}, "layers is 2"),
        ({"format": "ker-policy/2", "algorithm": "ppo"}, "algorithm 'ppo'"),
        ({"format": "ker-policy/2", "algorithm": "sac"}, "metadata has no 'log_std_min'"),
        ({"algo": "tqc", "activations": "relu,relu,identity"}, "a tqc policy's last layer is tanh"),
    ],
)
def test_a_bad_policy_file_is_refused_naming_the_part(tmp_path, meta, message):
    policy = write_policy(tmp_path / "bad.safetensors", **meta)
    r = evaluate("--policy", policy, "--episodes", "1")
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert not (tmp_path / "evaluation.csv").exists()


def test_a_tensor_the_layout_has_no_place_for_is_refused(tmp_path):
    path = write_policy(tmp_path / "extra.safetensors")
    tensors = load_file(str(path))
    tensors["layers.3.weight"] = np.zeros((4, 4), np.float32)
    with safe_open(str(path), "np") as f:
        meta = f.metadata()
    save_file(tensors, str(path), metadata=meta)
    r = evaluate("--policy", path, "--episodes", "1")
    assert r.returncode == 2 and "layers.3.weight" in r.stderr, r.stderr


def test_the_wrong_env_or_file_is_refused_with_the_fix(tmp_path):
    policy = write_policy(tmp_path / "reach.safetensors")
    r = evaluate("--policy", policy, "--env", "FetchPush-v4", "--episodes", "1")
    assert r.returncode == 2 and "dims" in r.stderr and "FetchReach-v4" in r.stderr, r.stderr
    r = evaluate("--policy", tmp_path / "missing.safetensors")
    assert r.returncode == 2 and "learner export" in r.stderr, r.stderr
    (tmp_path / "junk.safetensors").write_bytes(b"not a tensor file")
    r = evaluate("--policy", tmp_path / "junk.safetensors")
    assert r.returncode == 2 and "not a safetensors file" in r.stderr, r.stderr
    r = evaluate("--policy", policy, "--episodes", "0")
    assert r.returncode == 2 and "--episodes" in r.stderr


def test_a_result_file_that_cannot_take_the_row_is_refused_before_any_episode(tmp_path):
    # Once found only after every episode had run: the result was lost to a traceback.
    policy = write_policy(tmp_path / "reach.safetensors")
    missing = tmp_path / "no" / "eval.csv"
    r = evaluate("--policy", policy, "--episodes", "500", "--csv", missing)
    assert r.returncode == 2 and f"--csv {missing}: the folder" in r.stderr, r.stderr
    assert "evaluating" not in r.stderr, "no episode ran"
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    r = evaluate("--policy", policy, "--episodes", "1", "--csv", other)
    assert r.returncode == 2 and "holds other columns (a, b)" in r.stderr, r.stderr
    assert other.read_text() == "a,b\n1,2\n"


def test_the_wilson_interval_matches_its_known_values():
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(0.2775, abs=1e-4)
    low, high = wilson_interval(5, 10)
    assert (low, high) == (pytest.approx(0.2366, abs=1e-4), pytest.approx(0.7634, abs=1e-4))
    low, high = wilson_interval(100, 100)
    assert high == 1.0 and low == pytest.approx(0.9630, abs=1e-4)
