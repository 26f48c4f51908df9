"""The learner's updates in PyTorch, same networks, batch sizes, hyper-parameters and order
of work, for a speed comparison: DDPG (learner/src/ddpg.rs) and SAC and TQC
(learner/src/sac.rs, in Stable-Baselines3's order). Prints one JSON line per algorithm and
batch size.

    .bench-venv/bin/python learner/bench/torch_update.py [--threads N] [--device cuda]
        [--algos ddpg,sac,tqc] [--rows 256,1280] [--seconds 3]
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
# SAC and TQC: the learner's defaults (learner/src/config.rs).
SAC_GAMMA, CRITICS, QUANTILES, DROP = 0.95, 2, 25, 2


def mlp(inputs: int, outputs: int, last: bool = True) -> nn.Sequential:
    """Three hidden ReLU layers of 256, then a linear output (none with last=False)."""
    layers = [nn.Linear(inputs, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU()]
    layers += [nn.Linear(256, 256), nn.ReLU()]
    return nn.Sequential(*layers, *([nn.Linear(256, outputs)] if last else []))


def normalise(stats: dict, o, o2, g):
    """The inputs normalised as the learner does (the statistics' update is in the cost)."""
    x = torch.cat([o, g], 1)
    stats["mean"] = 0.99 * stats["mean"] + 0.01 * x.mean(0)
    stats["std"] = 0.99 * stats["std"] + 0.01 * x.std(0)
    x = ((x - stats["mean"]) / stats["std"]).clamp(-5, 5)
    x2 = ((torch.cat([o2, g], 1) - stats["mean"]) / stats["std"]).clamp(-5, 5)
    return x, x2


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
        self.stats = {
            "mean": torch.zeros(OBS + GOAL, device=device),
            "std": torch.ones(OBS + GOAL, device=device),
        }
        self.updates = 0

    def update(self, o, o2, g, u, r):
        x, x2 = normalise(self.stats, o, o2, g)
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


class Sac:
    """SAC (twin critics) or, with tqc, TQC (critics of QUANTILES quantiles, the top DROP
    per critic dropped from the pooled target): Stable-Baselines3's order of work, as
    learner/src/sac.rs."""

    def __init__(self, device: str, tqc: bool):
        self.tqc = tqc
        self.trunk = mlp(OBS + GOAL, 0, last=False).to(device)
        self.mean_head = nn.Linear(256, ACT).to(device)
        self.log_std_head = nn.Linear(256, ACT).to(device)
        outputs = QUANTILES if tqc else 1
        self.critics = nn.ModuleList(mlp(OBS + GOAL + ACT, outputs) for _ in range(CRITICS)).to(
            device
        )
        self.targets = copy.deepcopy(self.critics)
        actor = [*self.trunk.parameters(), *self.mean_head.parameters()]
        actor += [*self.log_std_head.parameters()]
        self.actor_opt = torch.optim.Adam(actor, lr=LR, eps=1e-8)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=LR, eps=1e-8)
        self.log_alpha = torch.zeros(1, device=device, requires_grad=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=LR, eps=1e-8)
        self.stats = {
            "mean": torch.zeros(OBS + GOAL, device=device),
            "std": torch.ones(OBS + GOAL, device=device),
        }

    def sample(self, x):
        h = self.trunk(x)
        mean, log_std = self.mean_head(h), self.log_std_head(h).clamp(-20, 2)
        eps = torch.randn_like(mean)
        gaussian = mean + log_std.exp() * eps
        a = torch.tanh(gaussian)
        log_prob = (-0.5 * eps.pow(2) - log_std - 0.9189385).sum(1, keepdim=True)
        return a, log_prob - torch.log(1 - a.pow(2) + 1e-6).sum(1, keepdim=True)

    def q(self, nets, x, a):
        return torch.stack([n(torch.cat([x, a], 1)) for n in nets], 1)

    def update(self, o, o2, g, u, r):
        x, x2 = normalise(self.stats, o, o2, g)
        pi, log_prob = self.sample(x)
        alpha = self.log_alpha.detach().exp()
        alpha_loss = -(self.log_alpha * (log_prob + -float(ACT)).detach()).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()
        with torch.no_grad():
            a2, log_prob2 = self.sample(x2)
            next_q = self.q(self.targets, x2, a2)
            if self.tqc:
                pooled, _ = torch.sort(next_q.reshape(len(x), -1))
                atoms = pooled[:, : CRITICS * (QUANTILES - DROP)]
                y = r + SAC_GAMMA * (atoms - alpha * log_prob2)
            else:
                y = r + SAC_GAMMA * (next_q.min(1).values - alpha * log_prob2)
        current = self.q(self.critics, x, u)
        if self.tqc:
            delta = y[:, None, None, :] - current[..., None]
            tau = (torch.arange(QUANTILES, device=x.device) + 0.5) / QUANTILES
            huber = torch.where(delta.abs() > 1, delta.abs() - 0.5, 0.5 * delta.pow(2))
            critic_loss = ((tau[None, None, :, None] - (delta < 0).float()).abs() * huber).mean()
        else:
            critic_loss = 0.5 * CRITICS * (current[..., 0] - y).pow(2).mean()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        self.critics.requires_grad_(False)
        q_pi = self.q(self.critics, x, pi)
        q_pi = q_pi.mean((1, 2))[:, None] if self.tqc else q_pi.min(1).values
        actor_loss = (alpha * log_prob - q_pi).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        self.critics.requires_grad_(True)
        with torch.no_grad():
            for t, s in zip(self.targets.parameters(), self.critics.parameters(), strict=True):
                t.mul_(POLYAK).add_((1 - POLYAK) * s)


def make(algo: str, device: str):
    return Ddpg(device) if algo == "ddpg" else Sac(device, tqc=algo == "tqc")


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument(
        "--threads",
        type=int,
        default=torch.get_num_threads(),
        help="torch's intra-op threads (default: all cores)",
    )
    p.add_argument("--device", default="cpu", help="torch device: cpu, or cuda for the GPU")
    p.add_argument("--algos", default="ddpg", help="comma-separated: ddpg, sac, tqc")
    p.add_argument("--rows", default="256,1280", help="comma-separated rows per batch")
    p.add_argument("--seconds", type=float, default=3.0, help="measured time per figure")
    a = p.parse_args()
    sync = torch.cuda.synchronize if a.device.startswith("cuda") else (lambda: None)
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    for algo in a.algos.split(","):
        for rows in map(int, a.rows.split(",")):
            learner = make(algo, a.device)
            batches = [
                [torch.rand(rows, d, device=a.device) * 2 - 1 for d in (OBS, OBS, GOAL, ACT)]
                + [-(torch.arange(rows, device=a.device) % 2).float()[:, None]]
                for _ in range(4)
            ]
            for i in range(5):
                learner.update(*batches[i % 4])
            sync()
            start, measured = time.perf_counter(), 0
            while measured < 5 or time.perf_counter() - start < a.seconds:
                learner.update(*batches[measured % 4])
                measured += 1
            sync()
            per_s = measured / (time.perf_counter() - start)
            impl = f"torch-{torch.__version__}" + ("" if a.device == "cpu" else f"-{a.device}")
            row = {"impl": impl, "algo": algo, "threads": a.threads, "batch": rows}
            print(json.dumps(row | {"updates": measured, "updates_per_s": round(per_s, 2)}))


if __name__ == "__main__":
    main()
