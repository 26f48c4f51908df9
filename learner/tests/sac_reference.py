"""The expected numbers of learner/tests/sac.rs, worked out in PyTorch apart from the learner:
two SAC updates and two TQC updates (learner/src/sac.rs) of a tiny squashed Gaussian actor
and two critics, from fixed weights, on the two fixed batches of ddpg_reference.py, with
fixed noise.

Each update follows Stable-Baselines3's `SAC.train` and sb3-contrib's `TQC.train` line by
line: actions and log-densities from `torch.distributions.Normal` squashed by tanh (SB3's
1e-6 inside the log), the entropy coefficient's loss and Adam step first (α from before
the step weighs the entropy), the target from the target critics and the policy's next
action (SAC: the twins' minimum; TQC: the pooled quantiles sorted and the top ones
dropped), the critics' loss (SAC: 0.5·Σ MSE; TQC: sb3-contrib's own `quantile_huber_loss`)
and step, the actor's loss through the critics after their step, and the polyak step of
the targets; gradients by torch's autograd, steps by `torch.optim.Adam`. Float64
throughout; the running normalisers are ddpg_reference.py's.

    .venv/bin/python learner/tests/sac_reference.py

prints the Rust constants that the test holds (the batches are ddpg_reference.py's, in
learner/tests/common/mod.rs). Needs torch and sb3-contrib (actor/requirements-sb3.txt).
"""

from __future__ import annotations

import numpy as np
import torch
from ddpg_reference import BATCHES, GOAL, OBS, Normalizer, f32, floats, inputs, layers
from sb3_contrib.common.utils import quantile_huber_loss

torch.set_default_dtype(torch.float64)

# Adam's ε as large as the gradients, so that a step is about lr·g/(|g| + 1), not lr·sign(g):
# the parameters after each update check every gradient element by element.
GAMMA, POLYAK, EPS = 0.95, 0.95, 1.0
ACTOR_LR, CRITIC_LR, ALPHA_LR = 1e-2, 2e-2, 3e-2
INITIAL_ALPHA, TARGET_ENTROPY = 0.5, -2.0
LOG_STD_MIN, LOG_STD_MAX = -1.0, 0.5
QUANTILES, DROP = 3, 1

# Layers as (weight [inputs, outputs], bias [outputs]); one hidden ReLU layer of 2 units.
ACTOR = [
    ([[0.6, -0.4], [0.3, 0.8], [-0.5, 0.2]], [0.1, -0.1]),
    ([[0.7, -0.3], [-0.6, 0.9]], [0.05, -0.2]),
]
# Large enough that some rows leave [LOG_STD_MIN, LOG_STD_MAX] on each side.
LOG_STD = [([[0.9, -1.2], [-0.8, 1.1]], [-0.3, 0.2])]
CRITIC_HIDDEN = [
    ([[0.4, -0.3], [0.2, 0.5], [-0.6, 0.1], [0.3, -0.4], [0.5, 0.6]], [0.2, 0.1]),
    ([[-0.5, 0.3], [0.6, 0.2], [0.1, -0.7], [-0.2, 0.4], [0.3, 0.5]], [-0.1, 0.3]),
]
TARGET_HIDDEN = [
    ([[0.9, -0.8], [0.7, 0.6], [-0.5, 0.9], [0.4, 0.3], [-0.6, 0.8]], [0.1, 0.2]),
    ([[0.3, 0.4], [-0.8, 0.5], [0.6, -0.2], [0.7, 0.1], [-0.3, -0.6]], [0.0, -0.1]),
]
# Output layers: SAC's one value, TQC's three quantiles (unsorted on purpose).
SAC_OUT = [([[0.8], [-0.7]], [0.3]), ([[-0.4], [0.9]], [-0.2])]
SAC_TARGET_OUT = [([[1.1], [-0.6]], [-0.5]), ([[0.5], [0.7]], [0.4])]
TQC_OUT = [
    ([[0.8, -0.2, 0.5], [-0.7, 0.4, 0.1]], [0.3, -0.4, 0.0]),
    ([[-0.4, 0.6, 0.2], [0.9, -0.3, 0.5]], [-0.2, 0.1, 0.6]),
]
TQC_TARGET_OUT = [
    ([[1.1, 0.2, -0.9], [-0.6, 0.8, 0.3]], [-0.5, 0.2, 0.1]),
    ([[0.5, -1.0, 0.4], [0.7, 0.2, -0.8]], [0.4, -0.3, 0.2]),
]

# Standard normal draws per update: ε₁ for the actions on o, ε₂ for the next actions.
NOISE = [
    (
        [[0.5, -1.2], [0.3, 0.8], [-0.7, 0.1], [1.4, -0.4]],
        [[-0.2, 0.9], [1.1, -0.6], [0.4, 0.2], [-1.3, 0.7]],
    ),
    (
        [[-0.9, 0.3], [0.6, -1.5], [0.2, 1.0], [-0.1, -0.8]],
        [[0.8, 0.4], [-0.5, 1.2], [1.6, -0.3], [0.0, -1.1]],
    ),
]


def params(layers):
    return [
        (torch.tensor(f32(w)).requires_grad_(), torch.tensor(f32(b)).requires_grad_())
        for w, b in layers
    ]


def flat(layers):
    return [p for pair in layers for p in pair]


def mlp(layers, x):
    for i, (w, b) in enumerate(layers):
        x = x @ w + b
        if i < len(layers) - 1:
            x = torch.relu(x)
    return x


class Actor:
    def __init__(self):
        self.body, self.log_std = params(ACTOR), params(LOG_STD)

    def parameters(self):
        return flat(self.body) + flat(self.log_std)

    def action_log_prob(self, x, eps):
        """SB3's SquashedDiagGaussianDistribution: rsample as mean + std·ε, the Gaussian's
        log-density of it summed over dimensions, less Σ log(1 − tanh² + 1e-6)."""
        (w0, b0), (w1, b1) = self.body
        h = torch.relu(x @ w0 + b0)
        mean = h @ w1 + b1
        (ws, bs) = self.log_std[0]
        log_std = torch.clamp(h @ ws + bs, LOG_STD_MIN, LOG_STD_MAX)
        gaussian = mean + log_std.exp() * eps
        actions = torch.tanh(gaussian)
        log_prob = torch.distributions.Normal(mean, log_std.exp()).log_prob(gaussian).sum(1)
        log_prob = log_prob - torch.log(1 - actions**2 + 1e-6).sum(1)
        clamped = int(((h @ ws + bs) < LOG_STD_MIN).sum() + ((h @ ws + bs) > LOG_STD_MAX).sum())
        return actions, log_prob.reshape(-1, 1), clamped


def critics(hidden, out):
    return [params([h, o]) for h, o in zip(hidden, out, strict=True)]


def run(algo: str):
    out, target_out = (SAC_OUT, SAC_TARGET_OUT) if algo == "sac" else (TQC_OUT, TQC_TARGET_OUT)
    actor = Actor()
    qs, targets = critics(CRITIC_HIDDEN, out), critics(TARGET_HIDDEN, target_out)
    for net in targets:
        for p in flat(net):
            p.requires_grad_(False)
    log_alpha = torch.tensor([np.log(np.float32(INITIAL_ALPHA))], requires_grad=True)
    adam = dict(betas=(0.9, 0.999), eps=EPS)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=ACTOR_LR, **adam)
    critic_opt = torch.optim.Adam([p for q in qs for p in flat(q)], lr=CRITIC_LR, **adam)
    alpha_opt = torch.optim.Adam([log_alpha], lr=ALPHA_LR, **adam)
    obs_norm, goal_norm = Normalizer(OBS), Normalizer(GOAL)
    results = []
    for batch, (eps1, eps2) in zip(BATCHES, NOISE, strict=True):
        o, g, u, o2, r = (f32(v) for v in batch)
        obs_norm.update(o)
        goal_norm.update(g)
        x = torch.tensor(np.concatenate([obs_norm(o), goal_norm(g)], 1))
        x2 = torch.tensor(np.concatenate([obs_norm(o2), goal_norm(g)], 1))
        u, r = torch.tensor(u), torch.tensor(r).reshape(-1, 1)

        actions_pi, log_prob, clamped = actor.action_log_prob(x, torch.tensor(f32(eps1)))
        alpha = torch.exp(log_alpha.detach())
        alpha_loss = -(log_alpha * (log_prob + TARGET_ENTROPY).detach()).mean()
        alpha_opt.zero_grad()
        alpha_loss.backward()
        alpha_opt.step()

        with torch.no_grad():
            next_actions, next_log_prob, _ = actor.action_log_prob(x2, torch.tensor(f32(eps2)))
            nx = torch.cat([x2, next_actions], 1)
            if algo == "sac":
                next_q = torch.cat([mlp(t, nx) for t in targets], 1)
                next_q, _ = torch.min(next_q, dim=1, keepdim=True)
                y = r + GAMMA * (next_q - alpha * next_log_prob)
            else:
                next_quantiles = torch.stack([mlp(t, nx) for t in targets], 1)
                n_target = QUANTILES * len(targets) - DROP * len(targets)
                pooled, _ = torch.sort(next_quantiles.reshape(len(x), -1))
                y = r + GAMMA * (pooled[:, :n_target] - alpha * next_log_prob)

        xu = torch.cat([x, u], 1)
        if algo == "sac":
            current = [mlp(q, xu) for q in qs]
            critic_loss = 0.5 * sum(torch.nn.functional.mse_loss(c, y) for c in current)
            q_mean = torch.cat(current, 1).mean()
        else:
            current = torch.stack([mlp(q, xu) for q in qs], 1)
            critic_loss = quantile_huber_loss(current, y.unsqueeze(1), sum_over_quantiles=False)
            q_mean = current.mean()
        critic_opt.zero_grad()
        critic_loss.backward()
        critic_grad_norm = grad_norm([p for q in qs for p in flat(q)])
        critic_opt.step()

        xpi = torch.cat([x, actions_pi], 1)
        if algo == "sac":
            q_pi, _ = torch.min(torch.cat([mlp(q, xpi) for q in qs], 1), dim=1, keepdim=True)
        else:
            q_pi = torch.stack([mlp(q, xpi) for q in qs], 1).mean(dim=2).mean(dim=1, keepdim=True)
        actor_loss = (alpha * log_prob - q_pi).mean()
        actor_opt.zero_grad()
        actor_loss.backward()
        actor_grad_norm = grad_norm(actor.parameters())
        actor_opt.step()

        with torch.no_grad():
            for q, t in zip(qs, targets, strict=True):
                for p, tp in zip(flat(q), flat(t), strict=True):
                    tp.mul_(POLYAK).add_(p, alpha=1 - POLYAK)
        stats = [
            critic_loss.item(),
            actor_loss.item(),
            q_mean.item(),
            y.mean().item(),
            critic_grad_norm,
            actor_grad_norm,
            alpha.item(),
            log_prob.mean().item(),
        ]
        nets = {
            "actor": actor.body,
            "actor_log_std": actor.log_std,
            **{f"critic{k}": q for k, q in enumerate(qs)},
            **{f"target_critic{k}": t for k, t in enumerate(targets)},
        }
        # The values after this update (the tensors move on in place).
        nets = {
            name: [(w.detach().numpy().copy(), b.detach().numpy().copy()) for w, b in net]
            for name, net in nets.items()
        }
        results.append((stats, nets, log_alpha.item(), clamped))
    return results


def grad_norm(parameters):
    return float(np.sqrt(sum(float((p.grad**2).sum()) for p in parameters)))


def main():
    print("// Printed by learner/tests/sac_reference.py.")
    for name, value in (
        ("actor", ACTOR),
        ("log_std", LOG_STD),
        ("critic_hidden", CRITIC_HIDDEN),
        ("target_hidden", TARGET_HIDDEN),
        ("sac_out", SAC_OUT),
        ("sac_target_out", SAC_TARGET_OUT),
        ("tqc_out", TQC_OUT),
        ("tqc_target_out", TQC_TARGET_OUT),
    ):
        print(f"const {name.upper()}: Net = &[{layers(value, inputs)}];")
    for t, (eps1, eps2) in enumerate(NOISE, start=1):
        print(f"const NOISE_{t}: [&[f64]; 2] = [&[{inputs(eps1)}], &[{inputs(eps2)}]];")
    for algo in ("sac", "tqc"):
        for t, (stats, nets, log_alpha, clamped) in enumerate(run(algo), start=1):
            print(f"// {algo.upper()} update {t}: {clamped} of 8 log-stds on o clamped.")
            print(f"const {algo.upper()}_STATS_{t}: [f64; 8] = [{floats(stats)}];")
            print(f"const {algo.upper()}_LOG_ALPHA_{t}: f64 = {log_alpha:.9};")
            print(f"const {algo.upper()}_NETS_{t}: &[(&str, Net)] = &[")
            for name, net in nets.items():
                print(f'    ("{name}", &[{layers(net)}]),')
            print("];")


if __name__ == "__main__":
    main()
