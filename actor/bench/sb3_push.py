"""SB3's SAC on FetchPush-v4 with this replay server as its buffer (KER + HER + GER,
``ker_actor.sb3.KerReplayBuffer``) against SB3's own ``HerReplayBuffer``: the same
hyper-parameters, one seed each, a deterministic eval every ``--eval-every`` env steps.

    .venv/bin/python actor/bench/sb3_push.py --run-dir runs/sb3-push

writes, per method (``ker``, then ``her``; ``--methods her`` in a second process runs them
side by side, one core each), ``RUN_DIR/METHOD/eval.csv`` (env_steps, success_rate,
eval_episodes, wall_s, env_steps_per_s), ``replay.log`` beside it (the server's log,
``ker`` only), and ``RUN_DIR/command.txt``. Progress goes to stdout at every eval.

Resumable: at every eval the method's state goes to ``RUN_DIR/METHOD/state/`` (the model,
the VecNormalize statistics, SB3's buffer for ``her``, swapped in whole; ``ker``'s store is
the server's ``--data-dir`` there), and is packed into ``RUN_DIR/METHOD/state.tar.gz``
(replaced whole), which git keeps while the method is unfinished: a fresh clone, another
machine or a later session unpacks it and goes on. Run the same command again and a
stopped method goes on from its last eval; a finished one is skipped and its pack removed.
A resumed run is not bit-identical: the random streams start afresh, and ``ker``'s store
keeps the episodes stored after the last eval (up to ``--eval-every`` steps that ``her``'s
saved buffer drops).

The hyper-parameters are rl-baselines3-zoo's for FetchPush (its TQC/SAC + HER entry:
gamma 0.95, learning rate 1e-3, tau 0.05, 3 hidden layers, HER future with 4 sampled
goals), with a smaller batch and network by default for a 2-core CPU (``--batch-size``,
``--net``; the zoo's are 2048 and 512), and the observations normalised by SB3's
``VecNormalize`` for both buffers (``--no-normalize`` turns it off; rewards stay -1/0).
"""

from __future__ import annotations

import argparse
import csv
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tarfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ENV_ID = "FetchPush-v4"


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--run-dir",
        type=Path,
        default=ROOT / "runs" / "sb3-push",
        help="one folder per method; a run goes on from its last eval there",
    )
    p.add_argument("--methods", default="ker,her", help="comma-separated: ker, her")
    p.add_argument("--env", default=ENV_ID, help="gymnasium-robotics env id")
    p.add_argument("--steps", type=int, default=100_000, help="env steps per method")
    p.add_argument("--eval-every", type=int, default=5_000, help="env steps between evals")
    p.add_argument("--eval-episodes", type=int, default=20, help="episodes per eval")
    p.add_argument("--seed", type=int, default=1, help="seeds SB3, the envs and the server")
    p.add_argument("--batch-size", type=int, default=512, help="SAC's minibatch")
    p.add_argument("--net", default="256,256,256", help="hidden layer widths")
    p.add_argument(
        "--learning-starts", type=int, default=1_000, help="env steps before the first update"
    )
    p.add_argument("--gamma", type=float, default=0.95, help="discount")
    p.add_argument("--learning-rate", type=float, default=1e-3, help="Adam's, every network")
    p.add_argument("--tau", type=float, default=0.05, help="target networks' Polyak step")
    p.add_argument("--n-sampled-goal", type=int, default=4, help="HerReplayBuffer's")
    p.add_argument("--threads", type=int, default=1, help="torch's intra-op threads")
    p.add_argument("--no-normalize", action="store_true", help="no VecNormalize")
    p.add_argument(
        "--replay-bin",
        type=Path,
        default=Path(os.environ.get("KER_REPLAY_BIN", ROOT / "target" / "release" / "replay")),
        help="the replay server binary (default: $KER_REPLAY_BIN, else the release build)",
    )
    p.add_argument(
        "--replay-arg",
        action="append",
        default=[],
        help="extra `replay serve` argument (repeat it), e.g. --replay-arg=--ker-n=8",
    )
    return p.parse_args(argv)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_replay(args, log_path: Path, data_dir: Path) -> tuple[subprocess.Popen, str]:
    import grpc

    if not args.replay_bin.exists():
        sys.exit(f"{args.replay_bin} is missing: cargo build --release --workspace --all-targets")
    address = f"127.0.0.1:{free_port()}"
    cmd = [str(args.replay_bin), "serve", "--listen", address, "--data-dir", str(data_dir)]
    # SB3 sets the ratio of gradient steps to env steps: no rate limiter on the server.
    cmd += ["--samples-per-insert", "0", "--min-size", "1", *args.replay_arg]
    log = open(log_path, "ab")
    log.write(f"$ {shlex.join(cmd)}\n".encode())
    log.flush()
    proc = subprocess.Popen(cmd, stdout=log, stderr=log)
    with grpc.insecure_channel(address) as channel:
        try:
            grpc.channel_ready_future(channel).result(timeout=30)
        except grpc.FutureTimeoutError:
            proc.kill()
            sys.exit(f"replay did not start: see {log_path}")
    return proc, address


def last_row(csv_path: Path) -> dict | None:
    if not csv_path.exists():
        return None
    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    return rows[-1] if rows else None


def pack(out: Path) -> None:
    """``out/state/`` into ``out/state.tar.gz``, replaced whole (a live server's log may
    end in a record cut short, which its recovery skips)."""
    tmp = out / "state.tar.gz.tmp"
    with tarfile.open(tmp, "w:gz", compresslevel=6) as tar:
        tar.add(out / "state", arcname="state")
    tmp.replace(out / "state.tar.gz")


def unpack(out: Path) -> None:
    """The pack of an unfinished method, where this machine has no state of its own."""
    packed = out / "state.tar.gz"
    if packed.exists() and not (out / "state").exists():
        with tarfile.open(packed) as tar:
            tar.extractall(out, filter="data")
        print(f"[{out.name}] unpacked {packed} to resume from it", flush=True)


def trim(csv_path: Path, steps: int) -> dict:
    """Drops the rows past the saved state's env steps (a CSV newer than the pack it
    resumes from) and returns the last row kept."""
    with open(csv_path) as f:
        reader = csv.DictReader(f)
        fields, rows = reader.fieldnames, [r for r in reader if int(r["env_steps"]) <= steps]
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fields)
        w.writeheader()
        w.writerows(rows)
    return rows[-1]


def run_method(method: str, args) -> None:
    import gymnasium as gym
    import gymnasium_robotics
    import torch
    from stable_baselines3 import HerReplayBuffer

    gym.register_envs(gymnasium_robotics)
    out = args.run_dir / method
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "eval.csv"
    state = out / "state"
    last = last_row(csv_path)
    if last and int(last["env_steps"]) >= args.steps:
        (out / "state.tar.gz").unlink(missing_ok=True)
        print(f"[{method}] done already ({csv_path}): skipped", flush=True)
        return
    unpack(out)
    # The model, statistics and (her) buffer of the last eval, swapped in whole (saved).
    saved = state / "model"
    if not saved.exists() and saved.with_name("model.old").exists():
        # A crash between save_state's two renames: the last whole state, the CSV's last row.
        saved.with_name("model.old").rename(saved)
    resume = last is not None and (saved / "model.zip").exists()
    if resume:
        last = trim(csv_path, int((saved / "env_steps").read_text()))
    if not resume:
        shutil.rmtree(state, ignore_errors=True)
    saved.mkdir(parents=True, exist_ok=True)
    if method not in ("ker", "her"):
        sys.exit(f"unknown method {method!r}: ker or her")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)

    server = None
    try:
        if method == "ker":
            from ker_actor.sb3 import KerReplayBuffer

            server, address = start_replay(args, out / "replay.log", state / "replay-data")
            buffer_class = KerReplayBuffer
            buffer_kwargs = dict(address=address, env_id=args.env, seed=args.seed)
        else:
            buffer_class = HerReplayBuffer
            buffer_kwargs = dict(
                n_sampled_goal=args.n_sampled_goal, goal_selection_strategy="future"
            )
        train(method, args, out, last if resume else None, buffer_class, buffer_kwargs)
    finally:
        if server is not None:
            server.send_signal(signal.SIGTERM)
            try:
                server.wait(30)
            except subprocess.TimeoutExpired:
                server.kill()


def train(method: str, args, out: Path, last: dict | None, buffer_class, buffer_kwargs) -> None:
    """SAC from scratch, or from the saved state of the eval that ``last`` (a CSV row) logged."""
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    csv_path, saved = out / "eval.csv", out / "state" / "model"
    resume = last is not None
    env = DummyVecEnv([lambda: gym.make(args.env)])
    if not args.no_normalize:
        env = (
            VecNormalize.load(str(saved / "vecnormalize.pkl"), env)
            if resume
            else VecNormalize(env, norm_reward=False)
        )
    eval_env = gym.make(args.env)

    def normalize(obs):
        return obs if args.no_normalize else env.normalize_obs(obs)

    if resume:
        model = SAC.load(
            saved / "model.zip",
            env=env,
            device="cpu",
            custom_objects=dict(replay_buffer_kwargs=buffer_kwargs),
        )
        if method == "her":
            model.load_replay_buffer(saved / "replay_buffer.pkl")
        print(f"[{method}] resumed at {model.num_timesteps} env steps", flush=True)
        if model.num_timesteps >= args.steps:
            print(f"[{method}] the saved state has all {args.steps} steps: done", flush=True)
            return
    else:
        model = SAC(
            "MultiInputPolicy",
            env,
            replay_buffer_class=buffer_class,
            replay_buffer_kwargs=buffer_kwargs,
            buffer_size=args.steps,  # never wraps: as 1e6 would, but a 10x smaller saved state
            learning_starts=args.learning_starts,
            batch_size=args.batch_size,
            gamma=args.gamma,
            learning_rate=args.learning_rate,
            tau=args.tau,
            policy_kwargs=dict(net_arch=[int(w) for w in args.net.split(",")]),
            seed=args.seed,
            device="cpu",
        )
    # wall_s goes on from the last eval's on a resumed run.
    started = time.monotonic() - (float(last["wall_s"]) if resume else 0.0)
    if not resume:
        fields = ["env_steps", "success_rate", "eval_episodes", "wall_s", "env_steps_per_s"]
        with open(csv_path, "w", newline="") as f:
            csv.writer(f).writerow(fields)

    class Eval(BaseCallback):
        def __init__(self):
            super().__init__()
            self.last = (0, started)

        def _on_training_start(self) -> None:
            self.last = (self.num_timesteps, time.monotonic())

        def _on_step(self) -> bool:
            if self.num_timesteps % args.eval_every == 0:
                self.evaluate()
            return True

        def evaluate(self) -> None:
            now = time.monotonic()
            rate = (self.num_timesteps - self.last[0]) / max(now - self.last[1], 1e-9)
            wins = 0
            for e in range(args.eval_episodes):
                obs, _ = eval_env.reset(seed=1_000_000 + self.num_timesteps + e)
                done = False
                while not done:
                    action, _ = self.model.predict(normalize(obs), deterministic=True)
                    obs, _, terminated, truncated, info = eval_env.step(action)
                    done = terminated or truncated
                wins += bool(info["is_success"])
            success = wins / args.eval_episodes
            wall = time.monotonic() - started
            self.save_state()
            with open(csv_path, "a", newline="") as f:
                csv.writer(f).writerow(
                    [self.num_timesteps, success, args.eval_episodes, f"{wall:.1f}", f"{rate:.1f}"]
                )
            if self.num_timesteps < args.steps:
                pack(out)
            else:
                (out / "state.tar.gz").unlink(missing_ok=True)
            print(
                f"[{method}] {self.num_timesteps:>7} steps  success {success:.2f}  "
                f"{wall / 60:6.1f} min  {rate:5.1f} env steps/s",
                flush=True,
            )
            self.last = (self.num_timesteps, time.monotonic())

        def save_state(self) -> None:
            """Written before the eval's row, so that a row always has its state: into a
            fresh folder, then swapped for the last one, so a crash leaves one whole state."""
            tmp, old = saved.with_name("model.tmp"), saved.with_name("model.old")
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir()
            (tmp / "env_steps").write_text(str(self.num_timesteps))
            if not args.no_normalize:
                env.save(str(tmp / "vecnormalize.pkl"))
            if method == "her":
                self.model.save_replay_buffer(tmp / "replay_buffer.pkl")
            self.model.save(tmp / "model.zip")
            shutil.rmtree(old, ignore_errors=True)
            saved.rename(old)
            tmp.rename(saved)
            shutil.rmtree(old)

    try:
        model.learn(args.steps - model.num_timesteps, callback=Eval(), reset_num_timesteps=False)
    finally:
        if method == "ker":
            model.replay_buffer.close()
        env.close()
        eval_env.close()
    print(f"[{method}] {args.steps} steps in {(time.monotonic() - started) / 60:.1f} min")


def main(argv=None) -> None:
    args = parse_args(argv)
    args.run_dir.mkdir(parents=True, exist_ok=True)
    with open(args.run_dir / "command.txt", "a") as f:
        commit = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
        ).stdout.strip()
        f.write(
            f"{time.strftime('%Y-%m-%d %H:%M:%S')} commit {commit}: "
            f"{shlex.join([sys.executable, *sys.argv])}\n"
        )
    for method in args.methods.split(","):
        run_method(method.strip(), args)


if __name__ == "__main__":
    main()
