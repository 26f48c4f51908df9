"""A reference for the learner's learning, not its speed: OpenAI baselines' DDPG + HER as
the ITER paper ran it (docs/DESIGN.md §5: 1 worker, an epoch of 100 cycles of 1 episode, 40
batches of 256 and one target update), written in PyTorch from the algorithm's description,
in one process with one env and no part of this project. Where it and `scripts/run.sh
--plain-her` learn a task alike, the task (or the simulator) sets the pace, not our learner.

--ker and --ger add the paper's augmentation the way the authors' code places it: KER's 16
trajectories per real episode stored in the buffer (and seen by the normalisers), GER's 4
jittered goals per sampled transition (a batch of 256 becomes 1,280), the maths written
again from docs/DESIGN.md §3–§4 in reference_augment.py. Where it and `scripts/run.sh` (KER +
GER) learn a task alike, our augmentation is not what sets the pace either.
`check_reference_ker.py` shows that its copies are the replay server's.

    learner/bench/setup-bench-venv.sh
    .bench-venv/bin/python learner/bench/reference_her.py --env FetchSlide-v4 --epochs 60 \\
        --csv results/reference/fetchslide-v4-her.csv
    .bench-venv/bin/python learner/bench/reference_her.py --env FetchSlide-v4 --epochs 20 \\
        --ker --ger --csv results/reference/fetchslide-v4-ker-ger.csv

One CSV row per epoch: the real env steps, the mean success of 10 deterministic test
episodes, the training episodes' success, the critic's loss and the wall time.
"""

from __future__ import annotations

import argparse
import copy
import csv
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import torch
from reference_augment import SYMMETRIES, ger, kaleidoscope
from torch import nn

gym.register_envs(gymnasium_robotics)


@dataclass(frozen=True)
class Config:
    """baselines' her/experiment/config.py DEFAULT_PARAMS, with ITER's one worker."""

    hidden: int = 256  # 3 layers
    lr: float = 1e-3  # Adam, actor and critic
    polyak: float = 0.95
    gamma: float = 0.98
    action_l2: float = 1.0
    clip_obs: float = 200.0
    norm_clip: float = 5.0
    norm_eps: float = 0.01
    noise_eps: float = 0.2  # Gaussian noise, times max_u
    random_eps: float = 0.3  # chance of a uniform random action
    future_p: float = 0.8  # replay_k = 4: 1 - 1 / (1 + 4)
    batch: int = 256
    batches_per_cycle: int = 40
    cycles_per_epoch: int = 100  # 1 episode each: 5,000 env steps on Fetch
    test_episodes: int = 10
    buffer_transitions: int = 1_000_000  # KER's copies count
    ker_reflections: int = 7  # n_KER = 8 with the real episode; 16 trajectories with the mirrors
    ger_copies: int = 4  # n_GER
    ger_radius: float = 0.05  # the success threshold


class Normalizer:
    """Running mean and std over every value seen, as baselines' Normalizer: the std floored
    at eps, the result clipped."""

    def __init__(self, size: int, eps: float, clip: float):
        self.sum, self.sumsq, self.count = np.zeros(size), np.zeros(size), 0
        self.mean, self.std = np.zeros(size), np.ones(size)
        self.eps, self.clip = eps, clip

    def update(self, x: np.ndarray) -> None:
        self.sum += x.sum(0)
        self.sumsq += (x**2).sum(0)
        self.count += len(x)
        self.mean = self.sum / self.count
        self.std = np.sqrt(np.maximum(self.eps**2, self.sumsq / self.count - self.mean**2))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.clip((x - self.mean) / self.std, -self.clip, self.clip)


def mlp(inputs: int, outputs: int, hidden: int) -> nn.Sequential:
    layers = [
        nn.Linear(inputs, hidden),
        nn.ReLU(),
        nn.Linear(hidden, hidden),
        nn.ReLU(),
        nn.Linear(hidden, hidden),
        nn.ReLU(),
        nn.Linear(hidden, outputs),
    ]
    for layer in layers:
        if isinstance(layer, nn.Linear):  # tf.layers.dense's defaults: Glorot uniform, zero bias
            nn.init.xavier_uniform_(layer.weight)
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class Episodes:
    """Whole episodes (o and ag have T+1 rows), sampled with HER's future strategy."""

    def __init__(self, capacity: int, t: int, dims: dict[str, int]):
        self.capacity, self.size, self.next = capacity, 0, 0
        rows = {"o": t + 1, "ag": t + 1, "g": t, "u": t}
        self.data = {k: np.zeros((capacity, rows[k], d), np.float32) for k, d in dims.items()}

    def store(self, episode: dict[str, np.ndarray]) -> None:
        for k, v in episode.items():
            self.data[k][self.next] = v
        self.next = (self.next + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(
        self, n: int, rng: np.random.Generator, future_p: float, reward
    ) -> dict[str, np.ndarray]:
        return her_transitions(self.data, self.size, n, rng, future_p, reward)


def her_transitions(
    data, episodes: int, n: int, rng, future_p: float, reward
) -> dict[str, np.ndarray]:
    t_max = data["u"].shape[1]
    ep, t = rng.integers(0, episodes, n), rng.integers(0, t_max, n)
    out = {
        "o": data["o"][ep, t],
        "o2": data["o"][ep, t + 1],
        "u": data["u"][ep, t],
        "g": data["g"][ep, t].copy(),
        "ag2": data["ag"][ep, t + 1],
    }
    her = rng.uniform(size=n) < future_p
    future = t + 1 + (rng.uniform(size=n) * (t_max - t)).astype(int)
    out["g"][her] = data["ag"][ep[her], future[her]]
    out["r"] = reward(out["ag2"], out["g"]).astype(np.float32)
    return out


class Agent:
    def __init__(self, dims: dict[str, int], max_u: float, cfg: Config):
        self.cfg, self.max_u = cfg, max_u
        o, g, u = dims["o"], dims["g"], dims["u"]
        self.actor, self.critic = (
            mlp(o + g, u, cfg.hidden),
            mlp(o + g + u, 1, cfg.hidden),
        )
        self.target_actor, self.target_critic = (
            copy.deepcopy(self.actor),
            copy.deepcopy(self.critic),
        )
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr)
        self.o_norm = Normalizer(o, cfg.norm_eps, cfg.norm_clip)
        self.g_norm = Normalizer(g, cfg.norm_eps, cfg.norm_clip)

    def clip(self, x: np.ndarray) -> np.ndarray:
        return np.clip(x, -self.cfg.clip_obs, self.cfg.clip_obs)

    def observe(self, o: np.ndarray, g: np.ndarray) -> None:
        """Updates the normalisers with raw observations and goals."""
        self.o_norm.update(self.clip(o))
        self.g_norm.update(self.clip(g))

    def inputs(self, o: np.ndarray, g: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(
            np.concatenate([self.o_norm(self.clip(o)), self.g_norm(self.clip(g))], -1),
            dtype=torch.float32,
        )

    def pi(
        self, o: np.ndarray, g: np.ndarray, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        with torch.no_grad():
            u = self.max_u * torch.tanh(self.actor(self.inputs(o[None], g[None])))[0].numpy()
        if explore:
            u = np.clip(
                u + self.cfg.noise_eps * self.max_u * rng.normal(size=u.shape),
                -self.max_u,
                self.max_u,
            )
            if rng.uniform() < self.cfg.random_eps:
                u = rng.uniform(-self.max_u, self.max_u, u.shape)
        return u

    def train(self, b: dict[str, np.ndarray]) -> float:
        x, x2 = self.inputs(b["o"], b["g"]), self.inputs(b["o2"], b["g"])
        u, r = torch.as_tensor(b["u"] / self.max_u), torch.as_tensor(b["r"])[:, None]
        clip_return = 1.0 / (1.0 - self.cfg.gamma)
        with torch.no_grad():
            u2 = torch.tanh(self.target_actor(x2))
            y = (r + self.cfg.gamma * self.target_critic(torch.cat([x2, u2], 1))).clamp(
                -clip_return, 0.0
            )
        critic_loss = (self.critic(torch.cat([x, u], 1)) - y).pow(2).mean()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        # Both gradients from the parameters before this update, as baselines' one sess.run.
        self.critic.requires_grad_(False)
        pi = torch.tanh(self.actor(x))
        actor_loss = (
            -self.critic(torch.cat([x, pi], 1)).mean() + self.cfg.action_l2 * pi.pow(2).mean()
        )
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.critic.requires_grad_(True)
        self.critic_opt.step()
        self.actor_opt.step()
        return critic_loss.item()

    def update_targets(self) -> None:
        with torch.no_grad():
            for net, target in (
                (self.actor, self.target_actor),
                (self.critic, self.target_critic),
            ):
                for p, tp in zip(net.parameters(), target.parameters(), strict=True):
                    tp.mul_(self.cfg.polyak).add_((1 - self.cfg.polyak) * p)


def episode(env, agent: Agent, explore: bool, rng: np.random.Generator, seed: int):
    obs, _ = env.reset(seed=seed)
    t = env.spec.max_episode_steps
    o, ag, g, u = [obs["observation"]], [obs["achieved_goal"]], [], []
    for _ in range(t):
        action = agent.pi(obs["observation"], obs["desired_goal"], explore, rng)
        g.append(obs["desired_goal"])
        u.append(action)
        obs, _, _, _, info = env.step(action)
        o.append(obs["observation"])
        ag.append(obs["achieved_goal"])
    return {
        "o": np.array(o),
        "ag": np.array(ag),
        "g": np.array(g),
        "u": np.array(u),
    }, float(info["is_success"])


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--env", default="FetchSlide-v4", help="Fetch env id (default FetchSlide-v4)")
    p.add_argument(
        "--epochs",
        type=int,
        default=60,
        help="epochs of 5,000 env steps (default 60: 300,000 steps)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of torch, numpy and the envs (default 0)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=torch.get_num_threads(),
        help="torch threads (default: all cores)",
    )
    p.add_argument(
        "--ker",
        action="store_true",
        help="store KER's 16 trajectories per real episode (default off)",
    )
    p.add_argument(
        "--ger",
        action="store_true",
        help="add GER's 4 jittered goals per sampled transition (default off)",
    )
    p.add_argument("--csv", type=Path, required=True, help="where to write one row per epoch")
    a = p.parse_args()
    if (a.ker or a.ger) and a.env not in SYMMETRIES:
        p.error(f"--ker and --ger need one of {', '.join(SYMMETRIES)}")
    cfg = Config()
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(a.seed)
    env, test_env = gym.make(a.env), gym.make(a.env)
    obs, _ = env.reset(seed=a.seed)
    dims = {
        "o": obs["observation"].size,
        "ag": obs["achieved_goal"].size,
        "g": obs["desired_goal"].size,
        "u": env.action_space.shape[0],
    }
    t = env.spec.max_episode_steps
    reward = lambda ag, g: env.unwrapped.compute_reward(ag, g, None)  # noqa: E731
    agent = Agent(dims, float(env.action_space.high[0]), cfg)
    sym = SYMMETRIES.get(a.env)
    buffer = Episodes(cfg.buffer_transitions // t, t, dims)
    a.csv.parent.mkdir(parents=True, exist_ok=True)
    start, episodes = time.time(), 0
    with open(a.csv, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(
            [
                "epoch",
                "env_steps",
                "test_success",
                "train_success",
                "critic_loss",
                "wall_s",
            ]
        )
        for epoch in range(1, a.epochs + 1):
            train_success, losses = [], []
            for _ in range(cfg.cycles_per_epoch):
                ep, success = episode(env, agent, True, rng, a.seed + episodes)
                episodes += 1
                train_success.append(success)
                for stored in kaleidoscope(ep, sym, rng, cfg.ker_reflections) if a.ker else [ep]:
                    buffer.store(stored)
                    # baselines normalises with the episode's own HER-relabelled transitions.
                    seen = her_transitions(
                        {k: v[None] for k, v in stored.items()},
                        1,
                        t,
                        rng,
                        cfg.future_p,
                        reward,
                    )
                    agent.observe(seen["o"], seen["g"])
                for _ in range(cfg.batches_per_cycle):
                    batch = buffer.sample(cfg.batch, rng, cfg.future_p, reward)
                    if a.ger:
                        batch = ger(batch, cfg.ger_copies, cfg.ger_radius, sym, rng, reward)
                    losses.append(agent.train(batch))
                agent.update_targets()
            test = [
                episode(test_env, agent, False, rng, 10**6 + epoch * 100 + i)[1]
                for i in range(cfg.test_episodes)
            ]
            row = [
                epoch,
                episodes * t,
                np.mean(test),
                np.mean(train_success),
                np.mean(losses),
                round(time.time() - start),
            ]
            out.writerow(row)
            f.flush()
            print(
                f"epoch {epoch:3d}  env steps {episodes * t:7d}  test {row[2]:.2f}  "
                f"train {row[3]:.2f}  "
                f"critic {row[4]:.4f}  {row[5]} s",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
