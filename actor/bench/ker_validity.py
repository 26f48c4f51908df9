"""How physical are KER's copies? Each stored trajectory (the real episode and its
reflections and rotations, as the replay server made them) is replayed in MuJoCo: the sim
is put in the trajectory's first state, its actions are applied, and the object's path is
compared with the one the trajectory claims (docs/DESIGN.md §3: "measure how physically valid a
copy is by replaying its reflected actions in MuJoCo from the reflected start").

    .venv/bin/python actor/bench/ker_validity.py [--env FetchPush-v4 FetchSlide-v4] [--episodes 16]
    .venv/bin/python actor/bench/ker_validity.py --env FetchSlide-v4 --from 127.0.0.1:50051

By default it collects contact-rich episodes with a scripted pusher (move behind the
object, push it towards the goal, with noise), sends them to a replay server of its own
(KER on, the server's defaults), and reads every stored trajectory back; --from reads the
real episodes and their copies from a running server instead (the newest: a training run's
policy episodes). The real episodes, replayed the same way, are the baseline: the start state is
set from the observation only (the arm's joints are reached by driving the gripper there),
so even they do not replay exactly. A copy is as physical as the data it came from when its
errors match the real episodes'. Prints a Markdown table per env.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

import grpc
import numpy as np
from bench_transport import REPLAY_BIN, free_port
from gymnasium_robotics.utils import rotations
from ker_actor.adder import EpisodeAdder, to_proto, wait_for_server
from ker_actor.rollout import EpisodeArrays, make_env
from ker_actor.wire import from_f32, replay_pb2, replay_pb2_grpc

# gymnasium-robotics' observation order for the object tasks (fetch_env._get_obs; the same
# layout as replay/src/task.rs): the slices a start state is set from.
GRIP_POS, OBJECT_POS, GRIPPER_STATE, OBJECT_ROT = (
    slice(0, 3),
    slice(3, 6),
    slice(9, 11),
    slice(11, 14),
)
# Physics steps (of n_substeps each) the arm gets to reach the start gripper position, as
# the env's own set-up gives it.
SETTLE_STEPS = 10
# Rounds of aiming the mocap so that the grip site, not the body it holds, lands on target.
AIM_ROUNDS = 3
# An object that moves less than this over a trajectory was not touched: such a copy is
# trivially physical, so the table reports the moved ones apart.
MOVED_M = 0.02
# A claimed object pose this close to its start is the object still at rest.
REST_M, REST_DEG = 5e-4, 0.5
TRANSFORMS = {
    replay_pb2.TRANSFORM_KIND_IDENTITY: "real",
    replay_pb2.TRANSFORM_KIND_REFLECTION: "reflection",
    replay_pb2.TRANSFORM_KIND_ROTATION: "rotation",
}


def scripted_episode(env, rng: np.random.Generator, seed: int) -> EpisodeArrays:
    """One episode of a noisy scripted pusher: behind the object (seen from the goal),
    down to its height, then through it towards the goal."""
    o, _ = env.reset(seed=seed)
    goal = o["desired_goal"].copy()
    obs, ag, actions, successes = [o["observation"]], [o["achieved_goal"]], [], []
    speed = rng.uniform(0.5, 1.0)
    for t in range(env.spec.max_episode_steps):
        grip, obj = obs[-1][GRIP_POS], obs[-1][OBJECT_POS]
        direction = (goal - obj)[:2] / max(np.linalg.norm((goal - obj)[:2]), 1e-6)
        behind = np.append(obj[:2] - 0.06 * direction, obj[2])
        if t < 10:
            target = behind + [0.0, 0.0, 0.05]
        elif t < 18:
            target = behind
        else:
            target = np.append(obj[:2] + 0.1 * direction, obj[2])
        gain = 10.0 if t < 18 else 10.0 * speed
        a = np.append(np.clip(gain * (target - grip), -1, 1), -1.0) + rng.normal(0, 0.1, 4)
        a = np.clip(a, -1, 1).astype(np.float32)
        o, _, _, _, info = env.step(a)
        obs.append(o["observation"])
        ag.append(o["achieved_goal"])
        actions.append(a)
        successes.append(bool(info["is_success"]))
    return EpisodeArrays(
        np.asarray(obs, np.float32),
        np.asarray(ag, np.float32),
        goal.astype(np.float32),
        np.asarray(actions, np.float32),
        np.asarray(successes),
    )


def read_stored(
    address: str, env_id: str, episodes: int, newest: bool
) -> list[replay_pb2.StoredEpisode]:
    """`episodes` real episodes the server holds for env_id (the oldest, or the newest), each
    with its copies."""
    with grpc.insecure_channel(address) as channel:
        stub = replay_pb2_grpc.ReplayServiceStub(channel)

        def read(after_id: int, limit: int) -> list[replay_pb2.StoredEpisode]:
            return list(
                stub.ReadEpisodes(
                    replay_pb2.ReadEpisodesRequest(env_id=env_id, after_id=after_id, limit=limit)
                )
            )

        def real_ids(stored: list[replay_pb2.StoredEpisode]) -> list[int]:
            return sorted(
                {s.source_id for s in stored if s.transform == replay_pb2.TRANSFORM_KIND_IDENTITY}
            )

        if not newest:
            stored = read(0, 0)
            keep = set(real_ids(stored)[:episodes])
        else:
            # The largest id, by bisection (ids only grow), then a window back from it, doubled
            # until it holds `episodes` real episodes (or everything).
            low, high = 0, 1 << 48
            while high - low > 1:
                mid = (low + high) // 2
                low, high = (mid, high) if read(mid, 1) else (low, mid)
            window = episodes
            while True:
                window *= 2
                after = max(0, low - window)
                stored = read(after, 0)
                if len(real_ids(stored)) > episodes or after == 0:
                    break
            # The oldest real episode in the window may have lost copies to its lower edge.
            keep = set(real_ids(stored)[-episodes:])
    return [s for s in stored if s.source_id in keep]


def send_scripted(address: str, env_id: str, episodes: int, seed: int) -> None:
    """Scripted episodes of env_id to the replay server at `address`, all acknowledged."""
    env, rng = make_env(env_id), np.random.default_rng(seed)
    adder = EpisodeAdder(address)
    for i in range(episodes):
        adder.add(to_proto(env_id, scripted_episode(env, rng, seed + i), "ker-validity", 0, False))
    env.close()
    if not adder.close(60):
        sys.exit(f"the replay server at {address} did not acknowledge every episode")


def collect(env_id: str, episodes: int, seed: int) -> list[replay_pb2.StoredEpisode]:
    """Scripted episodes through a replay server of our own; everything it stored."""
    if not REPLAY_BIN.exists():
        sys.exit(f"{REPLAY_BIN} is missing: cargo build --release --workspace --all-targets")
    address = f"127.0.0.1:{free_port()}"
    server = subprocess.Popen(
        [str(REPLAY_BIN), "serve", "--listen", address, "--samples-per-insert", "0"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_for_server(address, 30)
        send_scripted(address, env_id, episodes, seed)
        return read_stored(address, env_id, episodes, newest=False)
    finally:
        server.terminate()
        server.wait(20)


def set_start(env, first_obs: np.ndarray) -> None:
    """Puts the sim in the state a trajectory starts from, as far as its observation says:
    gripper position (the arm driven there by the mocap), fingers, object pose, at rest."""
    u = env.unwrapped
    model, data, utils, mujoco = u.model, u.data, u._utils, u._mujoco
    # Out of the arm's way while it moves, then placed.
    parked = utils.get_joint_qpos(model, data, "object0:joint").copy()
    parked[:3] = [0.0, 0.0, -1.0]
    utils.set_joint_qpos(model, data, "object0:joint", parked)
    # The gripper's orientation as at reset (the env keeps it pointing down).
    utils.reset_mocap2body_xpos(model, data)
    # The mocap holds the gripper body, not the grip site: aim, see where the site lands, correct.
    target = first_obs[GRIP_POS].astype(np.float64)
    for _ in range(AIM_ROUNDS):
        utils.set_mocap_pos(model, data, "robot0:mocap", target)
        for _ in range(SETTLE_STEPS):
            mujoco.mj_step(model, data, nstep=u.n_substeps)
        target = target + first_obs[GRIP_POS] - utils.get_site_xpos(model, data, "robot0:grip")
    for name, q in zip(
        ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint"),
        first_obs[GRIPPER_STATE],
        strict=True,
    ):
        utils.set_joint_qpos(model, data, name, q)
    utils.set_joint_qpos(
        model,
        data,
        "object0:joint",
        np.concatenate([first_obs[OBJECT_POS], rotations.euler2quat(first_obs[OBJECT_ROT])]),
    )
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)


def rotation_deg(euler_a: np.ndarray, euler_b: np.ndarray) -> np.ndarray:
    """The angle between orientations given as the observation's Euler angles, in degrees
    (through rotation matrices: the same orientation can have other angles)."""
    a = rotations.euler2mat(np.asarray(euler_a, np.float64))
    b = rotations.euler2mat(np.asarray(euler_b, np.float64))
    cos = (np.trace(np.swapaxes(a, -1, -2) @ b, axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def replay(env, stored: replay_pb2.StoredEpisode) -> dict:
    """Replays one stored trajectory; how far the sim's gripper and object are from where
    it claims.

    Pushing is chaotic (a contact point a few mm off sends the object elsewhere, even for a
    real episode), so the object is judged where the claim can be held to it: while the
    claim has it at rest, the sim's must stay in the claimed pose (``rest_*``: a claimed
    pose the table cannot hold, e.g. a tilted one, falls); and at the first step the claim
    moves it, the sim's must move alike (``contact_error``: the miss over the claimed
    displacement, 0 = the same move, 1 = no move). The path errors (``final_error``,
    ``max_error``) are for the table's comparison with the real episodes."""
    ep = stored.episode
    obs = from_f32(ep.observations).reshape(-1, env.observation_space["observation"].shape[0])
    ag = from_f32(ep.achieved_goals).reshape(len(obs), -1)
    goal = from_f32(ep.desired_goal)
    actions = from_f32(ep.actions).reshape(len(obs) - 1, -1)
    env.reset(seed=0)
    set_start(env, obs[0])
    env.unwrapped.goal = goal.astype(np.float64)
    path, sim = [], [obs[0]]
    for a in actions:
        o, *_ = env.step(a)
        path.append(o["achieved_goal"])
        sim.append(o["observation"])
    path, sim = np.asarray(path), np.asarray(sim)
    threshold = env.unwrapped.distance_threshold
    pos_error = np.linalg.norm(sim[:, OBJECT_POS] - obs[:, OBJECT_POS], axis=1)
    rot_error = rotation_deg(sim[:, OBJECT_ROT], obs[:, OBJECT_ROT])
    # Steps 0..moves-1 the claim has the object where it started.
    at_rest = (np.linalg.norm(obs[:, OBJECT_POS] - obs[0, OBJECT_POS], axis=1) < REST_M) & (
        rotation_deg(obs[:, OBJECT_ROT], obs[0, OBJECT_ROT]) < REST_DEG
    )
    moves = int(np.argmin(at_rest)) if not at_rest.all() else len(obs)
    contact_error = None
    if moves < len(obs):
        claimed = obs[moves, OBJECT_POS] - obs[moves - 1, OBJECT_POS]
        simulated = sim[moves, OBJECT_POS] - sim[moves - 1, OBJECT_POS]
        contact_error = np.linalg.norm(simulated - claimed) / np.linalg.norm(claimed)
    return {
        "kind": TRANSFORMS[stored.transform],
        "moved": np.linalg.norm(ag[-1] - ag[0]) > MOVED_M,
        "final_error": np.linalg.norm(path[-1] - ag[-1]),
        "max_error": np.max(np.linalg.norm(path - ag[1:], axis=1)),
        # The copy's outcome for its own goal (success or not at the last step) holds in the sim.
        "same_outcome": (np.linalg.norm(path[-1] - goal) < threshold)
        == (np.linalg.norm(ag[-1] - goal) < threshold),
        "grip_error": np.max(np.linalg.norm(sim[1:, GRIP_POS] - obs[1:, GRIP_POS], axis=1)),
        "rest_steps": moves,
        "rest_error": np.max(pos_error[:moves]),
        "rest_rot_error_deg": np.max(rot_error[:moves]),
        "contact_error": contact_error,
        "final_rot_error_deg": rot_error[-1],
    }


def table(env_id: str, results: list[dict]) -> list[str]:
    lines = [
        f"### {env_id}",
        "",
        "| trajectories | count | object moved | gripper max error mm (median) | "
        "final object error mm, moved: median / p90 | max object error mm, moved (median) "
        "| same outcome, moved |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for kind in TRANSFORMS.values():
        rows = [r for r in results if r["kind"] == kind]
        if not rows:
            continue
        moved = [r for r in rows if r["moved"]]
        final = np.array([r["final_error"] for r in moved]) * 1e3
        lines.append(
            f"| {kind} | {len(rows)} | {len(moved)} | "
            f"{1e3 * np.median([r['grip_error'] for r in rows]):.0f} | "
            + (
                f"{np.median(final):.0f} / {np.percentile(final, 90):.0f} | "
                f"{1e3 * np.median([r['max_error'] for r in moved]):.0f} | "
                f"{np.mean([r['same_outcome'] for r in moved]):.0%} |"
                if moved
                else "| | |"
            )
        )
    return lines


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--env",
        nargs="+",
        default=["FetchPush-v4", "FetchSlide-v4", "FetchPickAndPlace-v4"],
        help="object tasks to measure (default: all three)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=16,
        help="real episodes per env; each brings its KER copies (default 16)",
    )
    p.add_argument(
        "--from",
        dest="source",
        metavar="HOST:PORT",
        help="read the newest --episodes real episodes and their copies from this running replay "
        "server instead of collecting scripted ones (default: collect)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the scripted episodes (default 0)")
    a = p.parse_args()
    for env_id in a.env:
        stored = (
            read_stored(a.source, env_id, a.episodes, newest=True)
            if a.source
            else collect(env_id, a.episodes, a.seed)
        )
        if not stored:
            sys.exit(f"no stored episodes of {env_id} to replay")
        env = make_env(env_id)
        results = [replay(env, s) for s in stored]
        env.close()
        print("\n".join(table(env_id, results)) + "\n", flush=True)


if __name__ == "__main__":
    main()
