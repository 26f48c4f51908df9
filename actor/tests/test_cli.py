"""The actor's entry point without a server: settings refused by the dataclass itself, flags
and help built from it, the exit codes' numbers, and the actor apart from its loop."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from ker_actor.actor import Actor
from ker_actor.adder import EpisodeAdder, EpisodeSink
from ker_actor.cli import ExitCode, build_parser, parse_args, run_actor
from ker_actor.config import ActorConfig, ConfigError
from ker_actor.rollout import EpisodeArrays

# Defaults the command line takes from the environment or the host, not from the dataclass.
CLI_DEFAULTS = {"actor_id", "token_file", "tls_ca"}


def test_a_config_with_no_envs_is_refused_in_code_as_on_the_command_line():
    with pytest.raises(ConfigError) as e:
        run_actor(ActorConfig(envs=0))
    message = str(e.value)
    assert "--envs must be at least 1" in message and "ActorConfig.envs is 0" in message, message
    # main() makes each process's config with replace, which checks again.
    with pytest.raises(ConfigError, match="ActorConfig.envs is -1"):
        dataclasses.replace(ActorConfig(), envs=-1)
    with pytest.raises(ConfigError, match="--eval-every and --eval-log need --eval"):
        ActorConfig(eval_every=5000)
    with pytest.raises(ConfigError, match=r"--random-eps must be within \[0, 1\]"):
        ActorConfig(random_eps=1.5)
    # The replay server refuses longer ids: every episode would be refused.
    with pytest.raises(ConfigError, match="--actor-id must be at most 120 bytes"):
        ActorConfig(actor_id="x" * 121)
    ActorConfig(envs=1, eval=True, eval_every=5000)


def test_files_the_actor_writes_are_checked_at_start_naming_their_flag(tmp_path):
    # Once a traceback (a heartbeat in a missing folder), a KeyError (a CSV of other
    # columns as the eval log) or a lost round (a log in a missing folder, found at the
    # first row).
    with pytest.raises(ConfigError, match=f"--heartbeat {tmp_path}/no/hb: the folder"):
        ActorConfig(heartbeat=str(tmp_path / "no" / "hb"))
    with pytest.raises(ConfigError, match=f"--eval-log {tmp_path}/no/eval.csv: the folder"):
        ActorConfig(eval=True, eval_log=str(tmp_path / "no" / "eval.csv"))
    other = tmp_path / "progress.csv"
    other.write_text("env_steps,updates\n1,2\n")
    with pytest.raises(
        ConfigError, match="--eval-log .* holds other columns \\(env_steps, updates\\)"
    ):
        ActorConfig(eval=True, eval_log=str(other))
    with pytest.raises(ConfigError, match="is a folder"):
        ActorConfig(heartbeat=str(tmp_path))
    # A new file, an empty one and the actor's own log are fine.
    ActorConfig(eval=True, eval_log=str(tmp_path / "eval.csv"), heartbeat=str(tmp_path / "hb"))
    (tmp_path / "empty.csv").touch()
    ActorConfig(eval=True, eval_log=str(tmp_path / "empty.csv"))
    from ker_actor.evaluation import COLUMNS

    (tmp_path / "own.csv").write_text(",".join(COLUMNS) + "\n")
    ActorConfig(eval=True, eval_log=str(tmp_path / "own.csv"))


def test_an_unexpected_error_exits_with_its_own_code_and_its_traceback(monkeypatch, caplog):
    import ker_actor.cli as cli

    def broken(config):
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli, "run_actor", broken)
    assert cli.run_guarded(ActorConfig(actor_id="a")) == ExitCode.FAILED
    assert "[a] failed: an unexpected error" in caplog.text and "RuntimeError: a bug" in caplog.text


def test_every_field_has_its_flag_with_the_help_and_default_the_dataclass_gives():
    parser = build_parser()
    by_dest = {a.dest: a for a in parser._actions}
    help_text = " ".join(parser.format_help().split())
    for f in dataclasses.fields(ActorConfig):
        action = by_dest.get(f.name)
        assert action is not None, f"ActorConfig.{f.name} has no flag"
        assert action.option_strings == [f.metadata["flag"]], (f.name, action.option_strings)
        assert action.help == f.metadata["help"] and f.metadata["help"], f.name
        assert " ".join(f.metadata["help"].split()) in help_text, f.name
    assert set(by_dest) - {f.name for f in dataclasses.fields(ActorConfig)} == {
        "help",
        "processes",
        "check_config",
    }
    config, processes, check = parse_args([])
    assert processes == 1 and not check
    for f in dataclasses.fields(ActorConfig):
        if f.name not in CLI_DEFAULTS:
            assert getattr(config, f.name) == f.default, f.name


def test_exit_codes_keep_the_numbers_scripts_and_tests_read():
    assert {c.name: int(c) for c in ExitCode} == {
        "OK": 0,
        "EPISODES_REFUSED": 1,
        "USAGE": 2,
        "REPLAY_UNREACHABLE": 3,
        "NOT_ACKNOWLEDGED": 4,
        "LEARNER_LOST": 5,
        "ACCESS_REFUSED": 6,
        "FAILED": 7,
    }
    # No code a run can end with is Python's own for an uncaught exception (1) but the one
    # that means refused episodes.
    assert ExitCode.FAILED != 1


def test_the_grpc_adder_is_an_episode_sink():
    # The shm adder needs a server to be made: test_shm checks one.
    adder = EpisodeAdder("127.0.0.1:1")
    try:
        assert isinstance(adder, EpisodeSink)
    finally:
        adder.close(timeout_s=0)


class Policy:
    """A DDPG-like policy (no distribution); with ``sampled``, a SAC-like one whose draws
    are that value."""

    def __init__(self, version: int, action: float, sampled: float | None = None):
        self.version, self.action, self.sampled = version, action, sampled
        self.log_std = None if sampled is None else "a head"

    def __call__(self, obs, goal):
        return np.full((obs.shape[0], 4), self.action, dtype=np.float32)

    def sample(self, obs, goal, rng):
        return np.full((obs.shape[0], 4), self.sampled, dtype=np.float32)


class Policies:
    def __init__(self):
        self.policy = None

    def current(self):
        return self.policy

    @property
    def version(self):
        return self.policy.version if self.policy else 0


class Sink:
    def __init__(self):
        self.added = []

    def add(self, episode, should_stop=lambda: False):
        self.added.append(episode)
        return len(self.added)


def episode() -> EpisodeArrays:
    return EpisodeArrays(
        np.zeros((3, 10), np.float32),
        np.zeros((3, 3), np.float32),
        np.zeros(3, np.float32),
        np.zeros((2, 4), np.float32),
        np.zeros(2, bool),
    )


@pytest.mark.parametrize("eval", [True, False])
def test_an_eval_round_acts_with_the_policy_it_began_with_and_training_with_the_newest(eval):
    space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    policies, sink = Policies(), Sink()
    config = ActorConfig(eval=eval, random_eps=0.0, noise_eps=0.0)
    actor = Actor(config, policies, sink, space)
    obs, goal = np.zeros((2, 10), np.float32), np.zeros((2, 3), np.float32)
    actor.begin_round()
    random = actor.select_action(obs, goal)
    assert random.shape == (2, 4) and np.all(np.abs(random) <= 1) and actor.version == 0
    policies.policy = Policy(1, 0.25)
    actor.begin_round()
    # A newer policy arrives mid-round.
    policies.policy = Policy(2, 0.5)
    expected = 0.25 if eval else 0.5
    assert np.allclose(actor.select_action(obs, goal), expected)
    actor.observe(episode(), lambda: False)
    (sent,) = sink.added
    assert sent.policy_version == 1 and sent.eval == eval and sent.actor_id == config.actor_id


@pytest.mark.parametrize("eval", [True, False])
def test_a_sac_policy_explores_by_its_own_draws_and_evaluates_by_its_mean(eval):
    """No DDPG noise on top: with every action meant to be random for DDPG, a training actor
    still acts with the policy's draw."""
    space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    policies = Policies()
    actor = Actor(ActorConfig(eval=eval, random_eps=1.0, noise_eps=1.0), policies, Sink(), space)
    policies.policy = Policy(3, 0.25, sampled=-0.75)
    actor.begin_round()
    obs, goal = np.zeros((5, 10), np.float32), np.zeros((5, 3), np.float32)
    assert np.all(actor.select_action(obs, goal) == (0.25 if eval else -0.75))
