#!/usr/bin/env bash
# The main job: the whole system on one machine, no Docker. Builds what it needs (release
# binaries, the venv), starts the replay server, the learner, P training actors and one eval
# actor, shows the learner's progress, and leaves progress.csv, curve.png, checkpoints and
# every log in the run folder, with the resolved configuration of every process in
# RUN/config/. Ctrl-C stops everything cleanly.
#
# The whole script is one { ... } block, so bash has read all of it before it runs any: an
# edit written in place under a running run cannot make it go on at a shifted offset.
{
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"

usage() {
  cat <<EOF
usage: scripts/run.sh [options] [-- learner options]

  --env ID                 task (default FetchPush-v4); any env id of the replay server's
                           task table (--tasks)
  --tasks FILE             the replay server's task table (default: the built-in Fetch-v4
                           one; e.g. replay/tasks/point-maze.toml)
  --actors P               training actor processes (default: cores - 1, at least 1)
  --envs M                 envs per actor process (default 2)
  --max-env-steps N        stop after N real env steps (default 100000; 0 = until Ctrl-C)
  --stop-at-eval-success X stop once eval success reaches X (default: never)
  --eval-every N           10 eval episodes each time the real env steps reach a multiple of N
                           (the paper's epoch: 5000); default 0: eval rounds back to back, 5 s apart
  --plain-her              turn KER and GER off (the baseline)
  --no-ker                 turn KER off only (GER alone)
  --no-ger                 turn GER off only (KER alone)
  --final-eval N           when the learner stops by itself, N deterministic episodes of the
                           final policy (RUN/policy.safetensors) by \`ker-actor evaluate\`,
                           into RUN/final-eval.csv (default 100; 0: none)
  --run-dir DIR            run folder (default runs/ENV-DATE)
  --resume                 continue the learner from the run folder's checkpoint (needs
                           --run-dir; a run folder with checkpoints needs --resume)
  --replay-port N          replay server port (default 50051)
  --learner-port N         learner's policy port (default 50052)
  --seed N                 seeds every process: the replay server, the learner, the training
                           actors (one stream per process and env) and the eval actor
                           (default 0)
  --replay-arg ARG         one more word for \`replay serve\` (repeatable), e.g.
                           --replay-arg=--ker-trajectories=8 --replay-arg=--ger-radius=0.1
                           --replay-arg=--her-future-p=0.5 (see target/release/replay serve --help)
  --transport grpc|shm     how actors hand episodes to the replay server (default grpc;
                           shm: iceoryx2 shared memory, service ker/run-REPLAYPORT)
  --mujoco VERSION         actors simulate with this MuJoCo release instead of the pinned
                           one, from their own venv .venv-mujoco-VERSION (default: the pin;
                           for comparing physics versions)
Everything after -- goes to the learner (see target/release/learner --help).
EOF
}

env_id=FetchPush-v4
actors=$(( $(nproc) > 1 ? $(nproc) - 1 : 1 ))
envs=2
max_env_steps=100000
stop_at=""
eval_every=0
final_eval=100
ker=1
ger=1
run_dir=""
resume=()
replay_port=50051
learner_port=50052
seed=0
transport=grpc
mujoco=""
tasks=""
replay_extra=()
learner_extra=()
command_line=("$0" "$@")
while [ $# -gt 0 ]; do
  case "$1" in
    --env) env_id=$2; shift 2 ;;
    --actors) actors=$2; shift 2 ;;
    --envs) envs=$2; shift 2 ;;
    --max-env-steps) max_env_steps=$2; shift 2 ;;
    --stop-at-eval-success) stop_at=$2; shift 2 ;;
    --eval-every) eval_every=$2; shift 2 ;;
    --final-eval) final_eval=$2; shift 2 ;;
    --plain-her) ker=0; ger=0; shift ;;
    --no-ker) ker=0; shift ;;
    --no-ger) ger=0; shift ;;
    --run-dir) run_dir=$2; shift 2 ;;
    --resume) resume=(--resume); shift ;;
    --replay-port) replay_port=$2; shift 2 ;;
    --learner-port) learner_port=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --tasks) tasks=$2; shift 2 ;;
    --replay-arg) replay_extra+=("$2"); shift 2 ;;
    --replay-arg=*) replay_extra+=("${1#--replay-arg=}"); shift ;;
    --transport) transport=$2; shift 2 ;;
    --mujoco) mujoco=$2; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    --) shift; learner_extra=("$@"); break ;;
    *) echo "run.sh: unknown option $1" >&2; usage >&2; exit 2 ;;
  esac
done
if ! [[ "$seed" =~ ^[0-9]+$ ]]; then
  echo "run.sh: --seed takes a non-negative integer, not $seed" >&2; exit 2
fi
if ! [[ "$final_eval" =~ ^[0-9]+$ ]]; then
  echo "run.sh: --final-eval takes a number of episodes (0: none), not $final_eval" >&2; exit 2
fi
if [ -n "$tasks" ] && [ ! -f "$tasks" ]; then
  echo "run.sh: --tasks $tasks: no such file (replay/tasks/ has examples)" >&2; exit 2
fi
case "$transport" in
  grpc|shm) ;;
  *) echo "run.sh: --transport must be grpc or shm, not $transport" >&2; exit 2 ;;
esac
if [ -n "$mujoco" ] && ! [[ "$mujoco" =~ ^[0-9]+(\.[0-9]+)*$ ]]; then
  echo "run.sh: --mujoco takes a release number such as 2.3.7, not $mujoco" >&2; exit 2
fi
if [ ${#resume[@]} -gt 0 ] && [ -z "$run_dir" ]; then
  echo "run.sh: --resume goes on with a run: add --run-dir DIR, the folder it wrote" >&2; exit 2
fi
# A new learner beside a run's replay store (restored from its folder either way) would
# train on another policy's episodes and counts: going on with a run is asked for by name.
if [ ${#resume[@]} -eq 0 ] && [ -n "$run_dir" ] \
  && compgen -G "$run_dir/checkpoints/checkpoint-*" > /dev/null; then
  echo "run.sh: $run_dir holds a run's checkpoints: add --resume to go on with it, or give" \
    "another --run-dir" >&2
  exit 2
fi
run_dir=${run_dir:-runs/$env_id-$(date +%Y%m%d-%H%M%S)}
mkdir -p "$run_dir"

if [ "${KER_SKIP_BUILD:-0}" != 1 ]; then
  echo "== building release binaries (first time: several minutes)"
  # The whole workspace with every target, as the tests and the benchmarks build it: cargo
  # picks dependency features by what it builds, so a narrower build here would compile
  # most of it a second time for them.
  cargo build --release --locked --workspace --all-targets
fi
echo "== python venv"
if [ -n "$mujoco" ]; then
  export KER_VENV=$root/.venv-mujoco-$mujoco KER_MUJOCO=$mujoco
fi
venv=${KER_VENV:-$root/.venv}
scripts/setup-venv.sh

# The store lives in the run folder (checkpoint + write-ahead log), so --resume finds the
# episodes and the rate limiter's counts where the run left them.
replay_args=(--data-dir "$run_dir/replay" --seed "$seed")
[ -n "$tasks" ] && replay_args+=(--tasks "$tasks")
actor_transport=(--transport "$transport")
if [ "$transport" = shm ]; then
  replay_args+=(--shm --shm-service "ker/run-$replay_port")
  actor_transport+=(--shm-service "ker/run-$replay_port")
fi
if [ "$ker" = 0 ]; then
  replay_args+=(--ker-trajectories 1)
fi
if [ "$ger" = 0 ]; then
  replay_args+=(--ger-copies 0)
fi
# Last, so that they override the switches above.
replay_args+=(${replay_extra[@]+"${replay_extra[@]}"})
# Stops processes in order (actors, so they flush to a live server; then the learner,
# which writes its checkpoint; then the replay server), each with SIGTERM and up to 15 s.
stop_in_order() {
  for p in "$@"; do kill -TERM "$p" 2>/dev/null || true; done
  for _ in $(seq 1 150); do
    alive=0
    for p in "$@"; do kill -0 "$p" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && return 0  # explicit: a bare return in a trap handler returns the interrupted wait's status
    sleep 0.1
  done
  for p in "$@"; do kill -KILL "$p" 2>/dev/null || true; done
}
# Every pid stop_all reads is set before the traps, so a signal at any stage of the start
# finds them (empty until their process starts) under set -u.
replay_pid=""
learner_pid=""
progress_pid=""
cpu_pid=""
actor_pids=()
stop_all() {
  trap - INT TERM EXIT
  # The progress view first, so that it ends its line before anything else is printed; the
  # CPU sampler next, so that its last sample still sees every process.
  for p in "$progress_pid" "$cpu_pid"; do
    [ -n "$p" ] || continue
    kill "$p" 2>/dev/null || true
    wait "$p" 2>/dev/null || true
  done
  progress_pid=""
  cpu_pid=""
  echo "== stopping"
  # ${a[@]+...}: bash before 4.4 calls an empty array unbound.
  [ ${#actor_pids[@]} -gt 0 ] && stop_in_order ${actor_pids[@]+"${actor_pids[@]}"}
  [ -n "$learner_pid" ] && stop_in_order "$learner_pid"
  [ -n "$replay_pid" ] && stop_in_order "$replay_pid"
  # A signal between a `cmd &` and the `pid=$!` after it leaves that job unrecorded.
  local left
  left=$(jobs -p)
  # shellcheck disable=SC2086  # one pid per word
  [ -n "$left" ] && stop_in_order $left
  if [ -s "$run_dir/eval.csv" ]; then
    "$venv"/bin/python scripts/plot.py "$run_dir/eval.csv" -o "$run_dir/curve.png" --label "$env_id" || true
  fi
  if [ -s "$run_dir/cpu.csv" ]; then
    echo "== where the CPU went ($run_dir/cpu.csv)"
    "$venv"/bin/python scripts/cpu_share.py summary "$run_dir/cpu.csv" || true
  fi
  echo "== run folder: $run_dir (progress.csv, eval.csv, cpu.csv, curve.png, policy.safetensors, checkpoints/, replay/, *.log)"
}
# A signal stops everything and ends the script at once (not at the eval wait below).
trap 'stop_all; exit 130' INT
trap 'stop_all; exit 143' TERM
trap stop_all EXIT

# Waits until process $2 (the $1, logging to $4) listens on port $3; fails, with the end of
# its log, if it stops first. The next stage starts only once this one is up.
wait_listening() {
  local name=$1 pid=$2 port=$3 log=$4
  while ! (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; do
    if ! kill -0 "$pid" 2>/dev/null; then
      echo "run.sh: the $name stopped while starting; the end of $log:" >&2
      tail -n 20 "$log" >&2
      return 1
    fi
    sleep 0.1
  done
}

replay_addr=127.0.0.1:$replay_port
learner_addr=127.0.0.1:$learner_port
replay_cmd=(target/release/replay serve --listen "$replay_addr" "${replay_args[@]}")
learner_cmd=(target/release/learner --replay "http://$replay_addr" --listen "$learner_addr" --env "$env_id" --run-dir "$run_dir"
  --max-env-steps "$max_env_steps" --seed "$seed" ${resume[@]+"${resume[@]}"})
[ -n "$stop_at" ] && learner_cmd+=(--stop-at-eval-success "$stop_at")
learner_cmd+=(${learner_extra[@]+"${learner_extra[@]}"})
actor_cmd=("$venv"/bin/ker-actor --env "$env_id" --replay "$replay_addr" --learner "$learner_addr" --processes "$actors" --envs "$envs"
  --seed "$seed" "${actor_transport[@]}" --actor-id train --progress-interval 30 --tensorboard "$run_dir/tensorboard")
eval_pacing=(--pause 5)
[ "$eval_every" != 0 ] && eval_pacing=(--eval-every "$eval_every")
eval_cmd=("$venv"/bin/ker-actor --env "$env_id" --replay "$replay_addr" --learner "$learner_addr" --eval --envs 10 "${eval_pacing[@]}"
  --eval-log "$run_dir/eval.csv" --seed $((seed + 100000)) "${actor_transport[@]}" --actor-id eval --progress-interval 60)

# The resolved configuration: every process's command line (runnable as it stands), the
# task table and the learner's hyper-parameters (which the learner writes itself).
mkdir -p "$run_dir/config"
commit=$(git rev-parse --short=12 HEAD 2>/dev/null || echo unknown)
# Uncommitted changes to what a run executes (not results, prose, tests or the reports).
dirty=$(git diff --quiet HEAD -- . ':!results' ':!docs' ':!*.md' ':(exclude,glob)**/tests/**' \
  ':!scripts/matrix.py' ':!scripts/seeds.py' ':!scripts/plot.py' 2>/dev/null && echo no || echo yes)
# One row per start of the run (a resumed run adds one), so its results say which code made
# them: scripts/matrix.py keeps the file with the run's CSVs.
[ -s "$run_dir/commits.csv" ] || echo "started_utc,commit,uncommitted_changes" >"$run_dir/commits.csv"
echo "$(date -u +%FT%TZ),$commit,$dirty" >>"$run_dir/commits.csv"
{
  echo "# $(date -u +%FT%TZ) $commit$([ "$dirty" = no ] || echo ' (uncommitted changes)')"
  printf '# run.sh:'; printf ' %q' "${command_line[@]}"; echo
  for cmd in replay_cmd learner_cmd actor_cmd eval_cmd; do
    declare -n words=$cmd
    printf '%q ' "${words[@]}"; echo
  done
} >"$run_dir/config/commands.sh"
if [ -n "$tasks" ]; then cp "$tasks" "$run_dir/config/tasks.toml"; else target/release/replay tasks >"$run_dir/config/tasks.toml"; fi

echo "== replay server on $replay_addr"
"${replay_cmd[@]}" >>"$run_dir/replay.log" 2>&1 &
replay_pid=$!
wait_listening "replay server" "$replay_pid" "$replay_port" "$run_dir/replay.log"
echo "== learner on $learner_addr"
"${learner_cmd[@]}" >>"$run_dir/learner.out" 2>>"$run_dir/learner.log" &
learner_pid=$!
# The learner's full progress lines go to learner.out; the terminal gets a bar toward the
# budget with an ETA (plain lines when stdout is not a terminal).
"$venv"/bin/python scripts/progress.py "$run_dir/progress.csv" --max-env-steps "$max_env_steps" --until-pid "$learner_pid" &
progress_pid=$!
wait_listening learner "$learner_pid" "$learner_port" "$run_dir/learner.log"
echo "== $actors actor process(es) x $envs envs, and one eval actor"
"${actor_cmd[@]}" >>"$run_dir/actors.log" 2>&1 &
actor_pids+=($!)
"${eval_cmd[@]}" >>"$run_dir/eval.log" 2>&1 &
actor_pids+=($!)
# Each process's CPU time (with its children), for the wall-time breakdown; often enough that
# the learner, which ends by itself, is read a few seconds before it ends.
"$venv"/bin/python scripts/cpu_share.py sample "$run_dir/cpu.csv" --interval-s 5 \
  replay="$replay_pid" learner="$learner_pid" actors="${actor_pids[0]}" eval="${actor_pids[1]}" &
cpu_pid=$!

status=0
wait "$learner_pid" || status=$?
# The learner stops at --max-env-steps; the eval actor still holds its last policy, so the
# eval due at the budget is waited for (up to 2 min) before everything stops.
if [ "$status" = 0 ] && [ "$eval_every" != 0 ] && [ "$max_env_steps" != 0 ]; then
  for _ in $(seq 1 120); do
    awk -F, -v m="$max_env_steps" 'NR > 1 && $2 >= m { f = 1 } END { exit !f }' "$run_dir/eval.csv" 2>/dev/null && break
    sleep 1
  done
fi
# The learner has exited: the progress view shows its last rows and ends by itself.
[ -n "$progress_pid" ] && { wait "$progress_pid" 2>/dev/null || true; progress_pid=""; }
# The learner stopped by itself, at a limit: score the policy it exported last, with every
# other process stopped first so that the evaluation has the cores.
if [ "$status" = 0 ] && [ "$final_eval" != 0 ] && [ -s "$run_dir/policy.safetensors" ]; then
  stop_all
  echo "== final evaluation: $final_eval episodes of $run_dir/policy.safetensors"
  "$venv"/bin/ker-actor evaluate --policy "$run_dir/policy.safetensors" --env "$env_id" \
    --episodes "$final_eval" --seed $((seed + 200000)) --csv "$run_dir/final-eval.csv" || status=$?
fi
exit "$status"
}
