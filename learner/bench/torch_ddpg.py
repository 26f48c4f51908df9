"""The learner's DDPG update (learner/src/ddpg.rs) in PyTorch, same networks, batch sizes
and hyper-parameters, for a speed comparison. Prints one JSON line per batch size.

    .bench-venv/bin/python learner/bench/torch_ddpg.py [--threads N] [--device cuda]
"""

from __future__ import annotations

import argparse
import copy
import json
import time

import torch
from torch import nn

OBS, GOAL, ACT = 25, 3, 4
GAMMA, CLIP_RETURN, POLYAK, ACTION_L2, LR = 0.98, 50.0, 0.95, 1.0, 1e-3


def mlp(inputs: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(inputs, 256),
        nn.ReLU(),
        nn.Linear(256, 256),
        nn.ReLU(),
        nn.Linear(256, 256),
        nn.ReLU(),
        nn.Linear(256, outputs),
    )


class Ddpg:
    def __init__(self, device: str):
        self.actor = mlp(OBS + GOAL, ACT).to(device)
        self.critic = mlp(OBS + GOAL + ACT, 1).to(device)
        self.target_actor, self.target_critic = (
            copy.deepcopy(self.actor),
            copy.deepcopy(self.critic),
        )
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=LR, eps=1e-8)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=LR, eps=1e-8)
        self.mean = torch.zeros(OBS + GOAL, device=device)
        self.std = torch.ones(OBS + GOAL, device=device)
        self.updates = 0

    def update(self, o, o2, g, u, r):
        # Normalise as the learner does (statistics update included in the cost).
        x = torch.cat([o, g], 1)
        self.mean = 0.99 * self.mean + 0.01 * x.mean(0)
        self.std = 0.99 * self.std + 0.01 * x.std(0)
        x = ((x - self.mean) / self.std).clamp(-5, 5)
        x2 = ((torch.cat([o2, g], 1) - self.mean) / self.std).clamp(-5, 5)
        with torch.no_grad():
            a2 = torch.tanh(self.target_actor(x2))
            y = (r + GAMMA * self.target_critic(torch.cat([x2, a2], 1))).clamp(-CLIP_RETURN, 0)
        q = self.critic(torch.cat([x, u], 1))
        critic_loss = (q - y).pow(2).mean()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        # As the learner: both gradients from the parameters before the update, and the
        # critic's weights constants in the actor's loss.
        self.critic.requires_grad_(False)
        pi = torch.tanh(self.actor(x))
        actor_loss = -self.critic(torch.cat([x, pi], 1)).mean() + ACTION_L2 * pi.pow(2).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.critic.requires_grad_(True)
        self.critic_opt.step()
        self.actor_opt.step()
        self.updates += 1
        if self.updates % 40 == 0:
            with torch.no_grad():
                for t, s in zip(
                    list(self.target_actor.parameters()) + list(self.target_critic.parameters()),
                    list(self.actor.parameters()) + list(self.critic.parameters()),
                    strict=True,
                ):
                    t.mul_(POLYAK).add_((1 - POLYAK) * s)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument(
        "--threads",
        type=int,
        default=torch.get_num_threads(),
        help="torch's intra-op threads (default: all cores)",
    )
    p.add_argument("--device", default="cpu", help="torch device: cpu, or cuda for the GPU")
    a = p.parse_args()
    sync = torch.cuda.synchronize if a.device.startswith("cuda") else (lambda: None)
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    for rows in (256, 1280):
        ddpg = Ddpg(a.device)
        batches = [
            [torch.rand(rows, d, device=a.device) * 2 - 1 for d in (OBS, OBS, GOAL, ACT)]
            + [-(torch.arange(rows, device=a.device) % 2).float()[:, None]]
            for _ in range(4)
        ]
        measured = 400 if rows == 256 else 100
        for i in range(20):
            ddpg.update(*batches[i % 4])
        sync()
        start = time.perf_counter()
        for i in range(measured):
            ddpg.update(*batches[i % 4])
        sync()
        per_s = measured / (time.perf_counter() - start)
        print(
            json.dumps(
                {
                    "impl": f"torch-{torch.__version__}"
                    + ("" if a.device == "cpu" else f"-{a.device}"),
                    "threads": a.threads,
                    "batch": rows,
                    "updates_per_s": round(per_s, 1),
                }
            )
        )


if __name__ == "__main__":
    main()
