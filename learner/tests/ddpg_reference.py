"""The expected numbers of learner/tests/ddpg.rs's update tests, worked out in numpy apart
from the learner: two DDPG + HER updates (learner/src/ddpg.rs) of a tiny actor and critic
from fixed weights on two fixed batches, with baselines' hyper-parameters.

What it does by hand, each step written out: the running normalisers (sums over every row
seen, std floored at 0.01, outputs clipped to ±5), the target y = clip(r + γ·Q'(x', μ'(x')),
−1/(1−γ), 0), the critic loss mean((Q(x, u) − y)²), the actor loss −mean(Q(x, π)) +
action_l2·mean(π²), their gradients by back-propagation through ReLU and tanh (both from
the parameters before the update), one Adam step of each network (Kingma & Ba, Algorithm 1:
m̂ / (√v̂ + ε), β = 0.9, 0.999), and the polyak step of the targets on the second update
(target_every = 2). Float64 throughout.

    .venv/bin/python learner/tests/ddpg_reference.py

prints the Rust constants that the test holds (the targets only after the update that
moves them; the batches, which learner/tests/sac.rs shares, in learner/tests/common/mod.rs).
"""

from __future__ import annotations

import numpy as np

GAMMA, CLIP_RETURN, ACTION_L2, POLYAK, LR, EPS = 0.98, 1 / (1 - 0.98), 1.0, 0.95, 1e-3, 1e-8
BETA1, BETA2 = 0.9, 0.999
NORM_EPS, NORM_CLIP, CLIP_OBS = 0.01, 5.0, 200.0
OBS, GOAL, ACT = 2, 1, 2

# Layers as (weight [inputs, outputs], bias [outputs]); one hidden ReLU layer of 2 units.
ACTOR = [
    ([[0.6, -0.4], [0.3, 0.8], [-0.5, 0.2]], [0.1, -0.1]),
    ([[0.7, -0.3], [-0.6, 0.9]], [0.05, -0.2]),
]
CRITIC = [
    ([[0.4, -0.3], [0.2, 0.5], [-0.6, 0.1], [0.3, -0.4], [0.5, 0.6]], [0.2, 0.1]),
    ([[0.8], [-0.7]], [0.3]),
]
TARGET_ACTOR = [
    ([[0.2, 0.5], [-0.7, 0.4], [0.6, -0.3]], [-0.1, 0.2]),
    ([[-0.4, 0.8], [0.5, 0.6]], [0.1, 0.0]),
]
# Large enough that r + γ·Q' leaves [−50, 0] on both sides for some rows.
TARGET_CRITIC = [
    ([[0.9, -0.8], [0.7, 0.6], [-0.5, 0.9], [0.4, 0.3], [-0.6, 0.8]], [0.1, 0.2]),
    ([[40.0], [-45.0]], [-20.0]),
]

# Two batches of 4 transitions: observations, goals, actions, next observations, rewards.
BATCHES = [
    (
        [[0.1, 0.5], [0.3, -0.2], [-0.4, 0.1], [0.2, 0.6]],
        [[0.5], [-0.3], [0.2], [0.0]],
        [[0.3, -0.6], [-0.9, 0.2], [0.5, 0.5], [0.0, -0.1]],
        [[0.2, 0.4], [0.1, -0.1], [-0.5, 0.3], [0.4, 0.5]],
        [-1.0, 0.0, -1.0, -1.0],
    ),
    (
        [[-0.2, 0.3], [0.5, 0.1], [0.0, -0.4], [0.3, 0.2]],
        [[0.1], [0.4], [-0.2], [0.3]],
        [[-0.5, 0.4], [0.2, 0.8], [-0.1, -0.7], [0.6, 0.0]],
        [[-0.1, 0.2], [0.6, 0.0], [0.1, -0.5], [0.2, 0.4]],
        [0.0, -1.0, -1.0, 0.0],
    ),
]


def f32(values):
    """The learner holds every input as float32: start from the same values."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def net(layers):
    return [(f32(w), f32(b)) for w, b in layers]


class Normalizer:
    def __init__(self, dim: int):
        self.sum, self.sumsq, self.count = np.zeros(dim), np.zeros(dim), 0

    def update(self, rows):
        rows = np.clip(rows, -CLIP_OBS, CLIP_OBS)
        self.sum += rows.sum(0)
        self.sumsq += (rows**2).sum(0)
        self.count += len(rows)

    def __call__(self, rows):
        mean = self.sum / self.count
        std = np.sqrt(np.maximum(self.sumsq / self.count - mean**2, NORM_EPS**2))
        return np.clip((np.clip(rows, -CLIP_OBS, CLIP_OBS) - mean) / std, -NORM_CLIP, NORM_CLIP)


def forward(layers, x):
    """Output and the inputs of every layer (for back-propagation)."""
    inputs = []
    for i, (w, b) in enumerate(layers):
        inputs.append(x)
        x = x @ w + b
        if i < len(layers) - 1:
            x = np.maximum(x, 0.0)
    return x, inputs


def backward(layers, inputs, grad_out):
    """Gradients of every (weight, bias) and of the network's input, from d loss / d output."""
    grads = [None] * len(layers)
    g = grad_out
    for i in reversed(range(len(layers))):
        w, _ = layers[i]
        grads[i] = (inputs[i].T @ g, g.sum(0))
        g = g @ w.T
        if i > 0:
            g = g * (inputs[i] > 0)
    return grads, g


def adam(layers, grads, state, t):
    out = []
    for k, ((w, b), (gw, gb)) in enumerate(zip(layers, grads, strict=True)):
        new = []
        for j, (p, g) in enumerate(((w, gw), (b, gb))):
            m, v = state.get((k, j), (np.zeros_like(p), np.zeros_like(p)))
            m = BETA1 * m + (1 - BETA1) * g
            v = BETA2 * v + (1 - BETA2) * g**2
            state[(k, j)] = (m, v)
            m_hat, v_hat = m / (1 - BETA1**t), v / (1 - BETA2**t)
            new.append(p - LR * m_hat / (np.sqrt(v_hat) + EPS))
        out.append(tuple(new))
    return out


def polyak(target, main):
    return [
        (POLYAK * tw + (1 - POLYAK) * mw, POLYAK * tb + (1 - POLYAK) * mb)
        for (tw, tb), (mw, mb) in zip(target, main, strict=True)
    ]


def smallest_gradient(grads):
    values = np.concatenate([np.abs(g).ravel() for pair in grads for g in pair])
    return values[values > 0].min()


def grad_norm(grads):
    """The L2 norm over every weight and bias gradient of one network."""
    return np.sqrt(sum(float((g**2).sum()) for pair in grads for g in pair))


def floats(values):
    """Rust f64 literals of a result."""
    return ", ".join(f"{v:.9}" for v in np.ravel(values))


def inputs(values):
    """float32 values, each as the shortest decimal that reads back as itself."""
    return ", ".join(np.format_float_positional(np.float32(v), trim="0") for v in np.ravel(values))


def layers(layers, show=floats):
    """A network as the Rust tests' `Net`: (weight, bias) per layer."""
    return ", ".join(f"(&[{show(w)}], &[{show(b)}])" for w, b in layers)


def print_batches():
    """The batches as learner/tests/common/mod.rs holds them."""
    for t, batch in enumerate(BATCHES, start=1):
        print(f"pub const BATCH_{t}: RefBatch = [{', '.join(f'&[{inputs(v)}]' for v in batch)}];")


def main():
    actor, critic = net(ACTOR), net(CRITIC)
    target_actor, target_critic = net(TARGET_ACTOR), net(TARGET_CRITIC)
    obs_norm, goal_norm = Normalizer(OBS), Normalizer(GOAL)
    actor_adam, critic_adam = {}, {}
    results = []
    for t, batch in enumerate(BATCHES, start=1):
        o, g, u, o2, r = (f32(v) for v in batch)
        r = r[:, None]
        n = len(o)
        obs_norm.update(o)
        goal_norm.update(g)
        x = np.concatenate([obs_norm(o), goal_norm(g)], 1)
        x2 = np.concatenate([obs_norm(o2), goal_norm(g)], 1)

        a2 = np.tanh(forward(target_actor, x2)[0])
        q2 = forward(target_critic, np.concatenate([x2, a2], 1))[0]
        unclipped = r + GAMMA * q2
        y = np.clip(unclipped, -CLIP_RETURN, 0.0)
        q, critic_inputs = forward(critic, np.concatenate([x, u], 1))
        critic_loss = ((q - y) ** 2).mean()
        critic_grads, _ = backward(critic, critic_inputs, 2 * (q - y) / n)

        out, actor_inputs = forward(actor, x)
        pi = np.tanh(out)
        q_pi, q_pi_inputs = forward(critic, np.concatenate([x, pi], 1))
        actor_loss = -q_pi.mean() + ACTION_L2 * (pi**2).mean()
        # d loss / d π: through the critic (its weights constants), plus the L2 term.
        _, d_input = backward(critic, q_pi_inputs, -np.ones_like(q_pi) / n)
        d_pi = d_input[:, OBS + GOAL :] + ACTION_L2 * 2 * pi / pi.size
        actor_grads, _ = backward(actor, actor_inputs, d_pi * (1 - pi**2))

        critic = adam(critic, critic_grads, critic_adam, t)
        actor = adam(actor, actor_grads, actor_adam, t)
        if t % 2 == 0:
            target_actor, target_critic = polyak(target_actor, actor), polyak(target_critic, critic)
        results.append(
            dict(
                critic_loss=critic_loss,
                unclipped_critic_loss=((q - unclipped) ** 2).mean(),
                actor_loss=actor_loss,
                actor_loss_without_l2=-q_pi.mean(),
                q_mean=q.mean(),
                target_q_mean=y.mean(),
                critic_grad_norm=grad_norm(critic_grads),
                actor_grad_norm=grad_norm(actor_grads),
                targets=unclipped.ravel(),
                smallest_gradient=min(map(smallest_gradient, (critic_grads, actor_grads))),
                actor=actor,
                critic=critic,
                target_actor=target_actor,
                target_critic=target_critic,
            )
        )

    print("// Printed by learner/tests/ddpg_reference.py.")
    for name, value in (
        ("actor", ACTOR),
        ("critic", CRITIC),
        ("target_actor", TARGET_ACTOR),
        ("target_critic", TARGET_CRITIC),
    ):
        print(f"const {name.upper()}_0: Net = &[{layers(value, inputs)}];")
    print("// The batches, for learner/tests/common/mod.rs:")
    print_batches()
    for t, res in enumerate(results, start=1):
        print(f"// Update {t}: r + γ·Q' = [{floats(res['targets'])}] before the clip;")
        print(f"// the critic loss would be {res['unclipped_critic_loss']:.9} without it,")
        print(f"// the actor loss {res['actor_loss_without_l2']:.9} without the L2 term;")
        print(f"// the smallest non-zero gradient is {res['smallest_gradient']:.3g}.")
        print(
            f"const STATS_{t}: [f64; 3] = "
            f"[{res['critic_loss']:.9}, {res['actor_loss']:.9}, {res['q_mean']:.9}];"
        )
        print(
            f"const DIAG_{t}: [f64; 3] = [{res['target_q_mean']:.9}, "
            f"{res['critic_grad_norm']:.9}, {res['actor_grad_norm']:.9}];"
        )
        moved = ("target_actor", "target_critic") if t % 2 == 0 else ()
        for name in ("actor", "critic", *moved):
            print(f"const {name.upper()}_{t}: Net = &[{layers(res[name])}];")


if __name__ == "__main__":
    main()
