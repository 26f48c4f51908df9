"""The numpy forward pass on known weights, the proto's layout, and exploration."""

import numpy as np
import pytest
from ker_actor.policy import NumpyPolicy, explore
from ker_actor.wire import policy_pb2


def layer(w, b, act):
    w = np.asarray(w, dtype=np.float32)
    return policy_pb2.Layer(
        inputs=w.shape[0], outputs=w.shape[1], weight=w.ravel(), bias=b, activation=act
    )


def small_policy(clip=5.0):
    # obs_dim 2, goal_dim 1: inputs 3 -> 2 hidden (relu) -> 1 output (tanh).
    return policy_pb2.Policy(
        version=7,
        obs=policy_pb2.Normalizer(mean=[1.0, 0.0], std=[2.0, 1.0], clip=clip),
        goal=policy_pb2.Normalizer(mean=[0.5], std=[0.5], clip=clip),
        layers=[
            layer(
                [[1.0, -1.0], [0.5, 0.0], [0.0, 2.0]],
                [0.1, -0.2],
                policy_pb2.ACTIVATION_RELU,
            ),
            layer([[1.0], [-0.5]], [0.0], policy_pb2.ACTIVATION_TANH),
        ],
        max_action=2.0,
    )


def test_forward_pass_on_known_weights():
    p = NumpyPolicy.from_proto(small_policy(), obs_dim=2, goal_dim=1)
    assert p.version == 7
    obs = np.array([[3.0, 1.0], [1.0, -2.0]], dtype=np.float32)
    goal = np.array([[1.0], [0.0]], dtype=np.float32)
    # Row 0: x = [(3-1)/2, 1, (1-0.5)/0.5] = [1, 1, 1]; h = relu([1.6, 0.8]); y = tanh(1.6 - 0.4).
    # Row 1: x = [0, -2, -1]; h = relu([-1.1, -2.2]) = 0; y = tanh(0).
    np.testing.assert_allclose(p(obs, goal), [[2.0 * np.tanh(1.2)], [0.0]], rtol=1e-6)


def test_inputs_are_clipped_after_normalising():
    p = NumpyPolicy.from_proto(small_policy(clip=1.0), obs_dim=2, goal_dim=1)
    # obs[0] normalises as (x - 1) / 2. Raw 2.0 lies outside the clip of 1 but normalises
    # inside it, to 0.5, and is kept (clipping first would make it 0); raw 1e6 and -1e6
    # normalise far outside and are cut to 1 and -1; obs[1] (mean 0, std 1) is cut at 1.
    raw = np.array([[2.0, 3.0], [1e6, -0.5], [-1e6, 0.0]], np.float32)
    np.testing.assert_allclose(p.obs(raw), [[0.5, 1.0], [1.0, -0.5], [-1.0, 0.0]])
    # The forward pass sees the clipped inputs: 1e6 acts as 3.0 (which normalises to 1).
    far = p(np.array([[1e6, 0.0]], np.float32), np.array([[0.5]], np.float32))
    edge = p(np.array([[3.0, 0.0]], np.float32), np.array([[0.5]], np.float32))
    np.testing.assert_allclose(far, edge)


def test_policies_that_do_not_fit_are_refused():
    with pytest.raises(ValueError, match="obs: mean and std must have 3 values, got 2"):
        NumpyPolicy.from_proto(small_policy(), obs_dim=3, goal_dim=1)
    wide = small_policy()
    wide.layers[1].CopyFrom(layer(np.ones((3, 1)), [0.0], policy_pb2.ACTIVATION_TANH))
    with pytest.raises(ValueError, match=r"layers\[1\].weight: \[3, 1\], expected 2 inputs"):
        NumpyPolicy.from_proto(wide, obs_dim=2, goal_dim=1)
    short = small_policy()
    del short.layers[1].bias[:]
    with pytest.raises(ValueError, match=r"layers\[1\].bias: \[0\], expected \[1\]"):
        NumpyPolicy.from_proto(short, obs_dim=2, goal_dim=1)
    bad = small_policy()
    bad.obs.std[0] = 0.0
    with pytest.raises(ValueError, match="obs.std"):
        NumpyPolicy.from_proto(bad, obs_dim=2, goal_dim=1)


def test_exploration_adds_noise_and_randomises_the_configured_share():
    rng = np.random.default_rng(1)
    zero = np.zeros((20_000, 4), dtype=np.float32)
    noisy = explore(zero, rng, noise_eps=0.2, random_eps=0.0)
    assert abs(noisy.std() - 0.2) < 0.01
    u = explore(zero, rng, noise_eps=0.2, random_eps=0.3)
    assert np.all(np.abs(u) <= 1.0)
    # Noise of std 0.2 almost never passes 0.8; uniform random actions do a fifth of the time.
    assert abs((np.abs(u[:, 0]) > 0.8).mean() - 0.3 * 0.2) < 0.01
    np.testing.assert_array_equal(explore(zero + 2.0, rng, 0.0, 0.0), zero + 1.0)


def sac_policy(log_std_min=-20.0, log_std_max=2.0, bias=0.0):
    """small_policy with a log-std head on its 2 hidden units (SAC)."""
    p = small_policy()
    p.algorithm = policy_pb2.ALGORITHM_SAC
    p.log_std.CopyFrom(layer([[0.0], [0.0]], [bias], policy_pb2.ACTIVATION_IDENTITY))
    p.log_std_min, p.log_std_max = log_std_min, log_std_max
    return p


def test_a_sac_policy_samples_a_squashed_gaussian_around_its_mean_action():
    obs = np.array([[3.0, 1.0]] * 20000, dtype=np.float32)
    goal = np.array([[1.0]] * 20000, dtype=np.float32)
    rng = np.random.default_rng(0)
    # log_std clipped to log(0.5): pre-tanh draws are 1.2 + 0.5·ε (see the forward pass test).
    p = NumpyPolicy.from_proto(sac_policy(log_std_max=np.log(0.5), bias=3.0), 2, 1)
    assert p.algorithm == "sac"
    np.testing.assert_allclose(p(obs[:1], goal[:1]), [[2.0 * np.tanh(1.2)]], rtol=1e-6)
    pre_tanh = np.arctanh(p.sample(obs, goal, rng) / 2.0)
    assert abs(pre_tanh.mean() - 1.2) < 0.02 and abs(pre_tanh.std() - 0.5) < 0.02
    # A vanishing std draws the mean action itself.
    tight = NumpyPolicy.from_proto(sac_policy(log_std_max=-20.0), 2, 1)
    np.testing.assert_allclose(tight.sample(obs[:3], goal[:3], rng), tight(obs[:3], goal[:3]))


def test_a_policy_whose_head_does_not_fit_its_algorithm_is_refused():
    with pytest.raises(ValueError, match="log_std: a ddpg policy has one"):
        p = sac_policy()
        p.algorithm = policy_pb2.ALGORITHM_DDPG
        NumpyPolicy.from_proto(p, 2, 1)
    with pytest.raises(ValueError, match="log_std: a tqc policy has none"):
        p = small_policy()
        p.algorithm = policy_pb2.ALGORITHM_TQC
        NumpyPolicy.from_proto(p, 2, 1)
    wide = sac_policy()
    wide.log_std.CopyFrom(layer([[0.0], [0.0], [0.0]], [0.0], policy_pb2.ACTIVATION_IDENTITY))
    with pytest.raises(ValueError, match=r"log_std: weight \[3, 1\]"):
        NumpyPolicy.from_proto(wide, 2, 1)
