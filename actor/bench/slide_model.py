"""What the Slide analysis (docs/fetchslide.md) says of FetchSlide-v4's model under the MuJoCo
release of the interpreter that runs this: where the puck rests on the table, and how often
the arm's joints sit at a bound (gym's FetchSlide-v1 ran on a MuJoCo that left them
unlimited). 40 episodes: every other one of uniform random actions, the rest reaching
along +x at full speed with a slow sideways sweep.

    .venv/bin/python actor/bench/slide_model.py
    .venv-mujoco-2.3.7/bin/python actor/bench/slide_model.py   # after run.sh --mujoco 2.3.7
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import gymnasium_robotics
import mujoco
import numpy as np

gym.register_envs(gymnasium_robotics)

# A joint within this of a bound counts as at it (radians or metres).
AT_BOUND = 1e-3


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--env", default="FetchSlide-v4", help="Fetch env id (default FetchSlide-v4)")
    p.add_argument("--episodes", type=int, default=40, help="episodes to step (default 40)")
    a = p.parse_args()
    env = gym.make(a.env)
    m, d = env.unwrapped.model, env.unwrapped.data
    name = lambda j: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)  # noqa: E731
    arm = [j for j in range(m.njnt) if m.jnt_limited[j] and "finger" not in name(j)]
    at_bound = dict.fromkeys(arm, 0)
    rests, steps = [], 0
    rng = np.random.default_rng(0)
    for ep in range(a.episodes):
        o, _ = env.reset(seed=ep)
        rests.append(o["observation"][5])
        for t in range(env.spec.max_episode_steps):
            action = (
                rng.uniform(-1, 1, 4) if ep % 2 else np.array([1.0, 0.3 * np.sin(t / 5), 0.0, 0.0])
            )
            env.step(action)
            steps += 1
            for j in arm:
                q, (lo, hi) = d.qpos[m.jnt_qposadr[j]], m.jnt_range[j]
                at_bound[j] += q <= lo + AT_BOUND or q >= hi - AT_BOUND
    print(
        f"{a.env} on MuJoCo {mujoco.__version__}: the puck rests at z {np.mean(rests):.4f} m "
        f"(table top 0.400, puck half-height 0.020)"
    )
    print(f"{'joint':28} {'range':>16} {'steps at a bound':>17}")
    for j in arm:
        lo, hi = m.jnt_range[j]
        print(f"{name(j):28} {f'{lo:.2f} .. {hi:.2f}':>16} {100 * at_bound[j] / steps:>16.1f}%")


if __name__ == "__main__":
    main()
