"""``ker-actor evaluate``: deterministic episodes of an exported policy, with no learner and
no replay server. Prints the success rate with its 95 % interval, appends a CSV row, and
with ``--video DIR`` records the first episodes as MP4s (gymnasium's ``RecordVideo``,
MuJoCo's offscreen renderer, headless).

    ker-actor evaluate --policy runs/push/policy.safetensors --episodes 100 --video videos/
"""

from __future__ import annotations

import argparse
import csv
import ctypes.util
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import gymnasium as gym

    from .policy_file import PolicyFile

COLUMNS = [
    "policy",
    "env_id",
    "policy_version",
    "updates",
    "episodes",
    "successes",
    "success_rate",
    "ci95_low",
    "ci95_high",
    "mean_return",
    "mean_final_distance",
    "seed",
    "unix_time",
]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ker-actor evaluate",
        description=(
            "Run deterministic episodes of an exported policy (learner export, or a run's "
            "policy.safetensors) and report its success rate; needs no learner and no "
            "replay server."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--policy",
        type=Path,
        required=True,
        help="a ker-policy/2 (or /1) safetensors file from `learner export`",
    )
    p.add_argument("--env", help="the gymnasium env id (default: the one the policy names)")
    p.add_argument("--episodes", type=int, default=100, help="episodes to run")
    p.add_argument("--seed", type=int, default=0, help="episode e resets with seed + e")
    p.add_argument("--video", type=Path, help="folder for MP4s of the first episodes")
    p.add_argument(
        "--video-episodes", type=int, default=3, help="how many episodes --video records"
    )
    p.add_argument(
        "--csv",
        type=Path,
        help="file the result row is appended to (default: evaluation.csv beside --policy)",
    )
    return p


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % for the default z): unlike the
    normal approximation it stays inside [0, 1] and is not empty at 0 or n successes."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def choose_gl_backend() -> str:
    """MuJoCo's headless OpenGL: EGL where its library is installed, else OSMesa. Set
    before MuJoCo is imported; MUJOCO_GL set by the caller wins."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    for backend, lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(lib):
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
    raise SystemExit(
        "ker-actor evaluate --video: no headless OpenGL library (EGL or OSMesa) found; "
        "install one: apt-get install libegl1 libgl1-mesa-dri (or libosmesa6)"
    )


@dataclass(frozen=True)
class Result:
    episodes: int
    successes: int
    mean_return: float
    # Distance from the achieved to the desired goal after the last step.
    mean_final_distance: float

    @property
    def rate(self) -> float:
        return self.successes / self.episodes


def run_episodes(env, policy, episodes: int, seed: int, progress=None) -> Result:
    """Deterministic episodes: the policy's action, no exploration noise."""
    import numpy as np

    from .rollout import succeeded

    successes, returns, distances = 0, [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        done, total, info = False, 0.0, {}
        while not done:
            action = policy(obs["observation"][None], obs["desired_goal"][None])[0]
            # Clipped to the env's bounds, as the actors' Rollout clips.
            action = np.clip(action, env.action_space.low, env.action_space.high)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            done = terminated or truncated
        successes += succeeded(info)
        returns.append(total)
        distances.append(float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])))
        if progress is not None:
            progress(e + 1, successes)
    return Result(episodes, successes, float(np.mean(returns)), float(np.mean(distances)))


def append_row(path: Path, row: dict) -> None:
    new = not path.exists() or path.stat().st_size == 0
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        if new:
            w.writeheader()
        w.writerow(row)


def result_file(args: argparse.Namespace) -> Path:
    return args.csv or args.policy.with_name("evaluation.csv")


class Refused(Exception):
    """What makes an evaluation impossible to start, said on stderr (exit code USAGE)."""


def open_env(args: argparse.Namespace) -> tuple[PolicyFile, gym.Env, str]:
    """The policy file, and the env it runs on (wrapped to record videos with --video);
    Refused, saying what to fix, when they do not fit together."""
    from .output_file import unwritable
    from .policy_file import PolicyFileError, load

    if args.episodes < 1:
        raise Refused("--episodes must be at least 1")
    problem = unwritable(result_file(args), "--csv", COLUMNS)
    if problem:
        raise Refused(problem)
    if args.video is not None:
        choose_gl_backend()
    # After the GL backend is chosen: MuJoCo reads it when gymnasium-robotics loads it.
    import gymnasium as gym

    try:
        pf = load(args.policy)
    except PolicyFileError as e:
        raise Refused(str(e)) from None
    env_id = args.env or pf.env_id
    from .rollout import EnvError, env_dims, make_env

    try:
        env = make_env(env_id, render_mode="rgb_array" if args.video is not None else None)
    except EnvError as e:
        raise Refused(str(e)) from None
    dims = env_dims(env)
    if dims != (pf.obs_dim, pf.goal_dim, pf.action_dim):
        env.close()
        raise Refused(
            f"{env_id} has obs/goal/action dims {dims}; the policy "
            f"(trained on {pf.env_id}) takes {(pf.obs_dim, pf.goal_dim, pf.action_dim)}"
        )
    if args.video is None:
        return pf, env, env_id
    args.video.mkdir(parents=True, exist_ok=True)
    try:
        video = gym.wrappers.RecordVideo(
            env,
            str(args.video),
            episode_trigger=lambda e: e < args.video_episodes,
            name_prefix=f"{env_id}-v{pf.policy.version}",
            disable_logger=True,
        )
    except gym.error.DependencyNotInstalled as e:
        env.close()
        raise Refused(f"--video: {e}; install the extra: pip install 'ker-actor[video]'") from None
    return pf, video, env_id


def report(args: argparse.Namespace, pf: PolicyFile, env_id: str, result: Result) -> None:
    """The result line on stdout, and its row appended to the CSV."""
    low, high = wilson_interval(result.successes, result.episodes)
    print(
        f"{env_id}: success {result.rate:.3f} ({result.successes}/{result.episodes}), "
        f"95% interval [{low:.3f}, {high:.3f}], mean return {result.mean_return:.2f}, "
        f"final distance to the goal {result.mean_final_distance:.4f}"
    )
    append_row(
        result_file(args),
        {
            "policy": str(args.policy),
            "env_id": env_id,
            "policy_version": pf.policy.version,
            "updates": pf.updates,
            "episodes": result.episodes,
            "successes": result.successes,
            "success_rate": f"{result.rate:.4f}",
            "ci95_low": f"{low:.4f}",
            "ci95_high": f"{high:.4f}",
            "mean_return": f"{result.mean_return:.3f}",
            "mean_final_distance": f"{result.mean_final_distance:.5f}",
            "seed": args.seed,
            "unix_time": f"{time.time():.0f}",
        },
    )


def main(argv: list[str] | None = None) -> int:
    from .cli import ExitCode

    args = build_parser().parse_args(argv)
    try:
        pf, env, env_id = open_env(args)
    except Refused as e:
        print(f"ker-actor evaluate: {e}", file=sys.stderr)
        return ExitCode.USAGE
    every = max(1, args.episodes // 10)

    def progress(done: int, successes: int) -> None:
        if done % every == 0 or done == args.episodes:
            print(
                f"  {done}/{args.episodes} episodes, {successes} successes",
                file=sys.stderr,
                flush=True,
            )

    print(
        f"evaluating {args.policy} (policy version {pf.policy.version}, {pf.updates} updates) "
        f"on {env_id}: {args.episodes} episodes from seed {args.seed}",
        file=sys.stderr,
        flush=True,
    )
    try:
        result = run_episodes(env, pf.policy, args.episodes, args.seed, progress)
    finally:
        env.close()
    report(args, pf, env_id, result)
    if args.video is not None:
        print(f"videos in {args.video}", file=sys.stderr)
    return ExitCode.OK
