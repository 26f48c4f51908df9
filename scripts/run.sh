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
# --run-dir and --tasks name paths from where the script was called, not from the root.
caller=$PWD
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
  --run-dir DIR            run folder (default runs/ENV-DATE in the repository; a relative
                           DIR is from the folder run.sh is called in, as is --tasks FILE)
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
# The option $1 takes a value: there is one after it ($# counts the option itself).
need_value() {
  if [ "$2" -lt 2 ]; then
    echo "run.sh: $1 takes a value" >&2; usage >&2; exit 2
  fi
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
    --env) need_value "$1" $#; env_id=$2; shift 2 ;;
    --actors) need_value "$1" $#; actors=$2; shift 2 ;;
    --envs) need_value "$1" $#; envs=$2; shift 2 ;;
    --max-env-steps) need_value "$1" $#; max_env_steps=$2; shift 2 ;;
    --stop-at-eval-success) need_value "$1" $#; stop_at=$2; shift 2 ;;
    --eval-every) need_value "$1" $#; eval_every=$2; shift 2 ;;
    --final-eval) need_value "$1" $#; final_eval=$2; shift 2 ;;
    --plain-her) ker=0; ger=0; shift ;;
    --no-ker) ker=0; shift ;;
    --no-ger) ger=0; shift ;;
    --run-dir) need_value "$1" $#; run_dir=$2; shift 2 ;;
    --resume) resume=(--resume); shift ;;
    --replay-port) need_value "$1" $#; replay_port=$2; shift 2 ;;
    --learner-port) need_value "$1" $#; learner_port=$2; shift 2 ;;
    --seed) need_value "$1" $#; seed=$2; shift 2 ;;
    --tasks) need_value "$1" $#; tasks=$2; shift 2 ;;
    --replay-arg) need_value "$1" $#; replay_extra+=("$2"); shift 2 ;;
    --replay-arg=*) replay_extra+=("${1#--replay-arg=}"); shift ;;
    --transport) need_value "$1" $#; transport=$2; shift 2 ;;
    --mujoco) need_value "$1" $#; mujoco=$2; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    --) shift; learner_extra=("$@"); break ;;
    *) echo "run.sh: unknown option $1" >&2; usage >&2; exit 2 ;;
  esac
done
# Numbers are checked here, before the build and the servers start: a mistake is told at
# once, not as a process that stops minutes later.
# The option $1's value $2 must be a whole number from $3 to $4; $5 says what it counts.
need_count() {
  if ! [[ "$2" =~ ^[0-9]+$ ]] || [ "${#2}" -gt 9 ] || [ "$2" -lt "$3" ] || [ "$2" -gt "$4" ]; then
    echo "run.sh: $1 takes $5, a whole number from $3 to $4, not $2" >&2; exit 2
  fi
}
need_count --seed "$seed" 0 999999999 "a seed"
need_count --final-eval "$final_eval" 0 999999999 "a number of episodes (0: none)"
need_count --actors "$actors" 1 4096 "a number of training actor processes"
need_count --envs "$envs" 1 4096 "a number of envs per actor process"
need_count --max-env-steps "$max_env_steps" 0 999999999 "a number of real env steps (0: until Ctrl-C)"
need_count --eval-every "$eval_every" 0 999999999 "a number of real env steps (0: back to back)"
need_count --replay-port "$replay_port" 1 65535 "a port"
need_count --learner-port "$learner_port" 1 65535 "a port"
if [ "$replay_port" = "$learner_port" ]; then
  echo "run.sh: the replay and learner ports must differ (--replay-port and --learner-port are both $replay_port)" >&2; exit 2
fi
[ -n "$tasks" ] && [[ "$tasks" != /* ]] && tasks=$caller/$tasks
[ -n "$run_dir" ] && [[ "$run_dir" != /* ]] && run_dir=$caller/$run_dir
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
  # Killed, a process cannot stop its own children (the actors' processes, which go on
  # retrying a replay server that is gone): they are killed with it.
  for p in "$@"; do
    pkill -KILL -P "$p" 2>/dev/null || true
    kill -KILL "$p" 2>/dev/null || true
  done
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

# A port that already answers is another process's (often another run's): a server started
# on it would fail to bind while the probe above found the other one, and this run's
# actors would feed that other run.
for flag in "--replay-port $replay_port" "--learner-port $learner_port"; do
  if (exec 3<>"/dev/tcp/127.0.0.1/${flag#* }") 2>/dev/null; then
    echo "run.sh: port ${flag#* } is in use (another run?): give ${flag% *} another number" >&2
    exit 2
  fi
done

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

# The learner ends the run. A replay server or actors that stop first would leave it waiting
# for batches or episodes that never come: that stops the run, naming the process and showing
# the end of its log.
status=0
while kill -0 "$learner_pid" 2>/dev/null; do
  for part in "replay server:$replay_pid:replay.log" "training actors:${actor_pids[0]}:actors.log" \
    "eval actor:${actor_pids[1]}:eval.log"; do
    IFS=: read -r name pid log <<<"$part"
    kill -0 "$pid" 2>/dev/null && continue
    # Gone at the same time as the learner: the learner's own end, handled below.
    kill -0 "$learner_pid" 2>/dev/null || break 2
    code=0
    wait "$pid" || code=$?
    echo "run.sh: the $name stopped (exit $code) before the learner; the end of $run_dir/$log:" >&2
    tail -n 20 "$run_dir/$log" >&2
    exit 1
  done
  sleep 1
done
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
