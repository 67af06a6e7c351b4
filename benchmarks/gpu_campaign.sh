#!/usr/bin/env bash
# One GPU lease, one campaign: train the four blind policies, benchmark, all in the background
# so that a training run may outlast one device call (10 min). Everything lands in /tmp/campaign.
#
#   bash benchmarks/gpu_campaign.sh start [PLAN]  # copy the tree, launch detached (setsid)
#   bash benchmarks/gpu_collect.sh SECONDS        # wait (at most SECONDS), pack into $OUT
#
# PLAN blind4 (default; 2026-12-14's lease): blind_rough alone (its throughput is the headline
# figure), the benchmark alone, then the three other policies side by side on the one GPU
# (they share it, so their steps/s are not throughput figures), then the vision benchmark.
# PLAN rough20: blind_rough alone for 18 min (the 20-minute curriculum target), the
# benchmark with brax's PPO, then the vision benchmark.
# PLAN rough_vision (2026-12-14, second lease): blind_rough (8192 envs, heading commands) and
# vision_rough (3072 envs, the paper's ~3000) side by side for ROUGH_MIN / VISION_MIN minutes
# (default 14 / 13), then the benchmark with brax's PPO and PPO at 16,384 envs alone, then
# the vision benchmark alone (limits BENCH_S / VBENCH_S seconds, default 330 / 120; 0 skips).
# PLAN vision: vision_rough alone (3072 envs) for VISION_MIN minutes or, where VISION_MIN is
# unset and LEASE_END (or $C/deadline) is given, until the deadline worked out as for finish
# (less 160 s: its compile takes 95-118 s); then the vision benchmark (VBENCH_S; by default
# 120 s with VISION_MIN, skipped with a deadline; measured alone on an H200 on 2026-12-19).
# INIT_FROM, as for finish but with no default: the run goes on from it (a policy file's critic
# warms up first), so that the vision policy, 61-85 minutes of H200 from convergence, gains
# across leases.
# PLAN bench (what 2026-12-14's third lease left unmeasured): env at 16,384, our PPO at 4,096,
# brax's PPO at 4,096 and our PPO at 16,384 (BENCH_S, default 540), then the vision benchmark
# with PPO at 3,072 envs (VBENCH_S, default 300).
# PLAN finish (what #7 still lacks): the `bench` plan's benchmark (BENCH_S, default 480; 0
# skips it: its rows were measured on 2026-12-15), then
# isaaclab_like (8,192 envs, heading commands) alone until the deadline: epoch seconds in
# $C/deadline (a later device call writes it once the lease's time left is known), else
# LEASE_END - 60 (LEASE_END: epoch seconds when the lease's device time runs out, worked out
# on the calling machine as `date +%s` + budget_left_s when the call is made, so the start-up
# minutes are already off it), else DEADLINE_S (default 1300) after the start. INIT_FROM: a
# run folder (one an earlier lease's collect brought back, carried in) whose learner/ the run
# starts from, or a policy file; by default the shipped catwalk_jax/policies/isaaclab_like.npz
# (its learner/ was lost with the session's machine), so that training goes on across leases;
# `none` trains from scratch. From a file the critic starts untrained: WARMUP_ITERS (default
# 50) train steps update it alone, and the action std starts at INIT_STD (default 0.5) where
# the file carries none. The two flat policies are not
# retrained: their shipped runs converged (benchmarks/convergence.py), so the GPU goes to the
# one that did not.
# PLAN pair (2026-12-15, second lease): isaaclab_like and blind_rough (8,192 envs each, heading
# commands) side by side until the deadline worked out as for `finish`: the first had not
# converged, the second was still gaining return; sharing the GPU halves each one's steps/s,
# but both runs get the lease (their alone throughput is measured above).
# The last collect of a lease may pass STOP_AFTER (see gpu_collect.sh): the runs then stop
# with SIGTERM and save, so LEASE_END can be the hopeful one (start-up minutes unknown).
# Order = priority: a lease may end early.
# Expects PYTHONPATH to hold the carried wheels (made by benchmarks/device_wheels.sh); `start`
# refuses to launch when a module the runs import is missing (CAMPAIGN_MODULES: that list).
set -u
C=${CAMPAIGN_DIR:-/tmp/campaign}  # CAMPAIGN_DIR: for tests
PLAN=${2:-blind4}
MODULES=${CAMPAIGN_MODULES:-jax mujoco mujoco.mjx brax flax optax orbax.checkpoint numpy hydra \
  omegaconf tensorboardX matplotlib imageio tqdm}
if [ "${1:-}" = start ]; then
  case $PLAN in blind4|rough20|rough_vision|vision|bench|finish|pair) ;;
    *) echo "error: plan '$PLAN' unknown; allowed: blind4, rough20, rough_vision, vision, bench, finish, pair" >&2
       exit 2;; esac
  # find_spec, not import: jax would take seconds to initialise the GPU here.
  missing=$(python3 -c 'import importlib.util as u, sys
def found(m):
    try: return u.find_spec(m) is not None
    except ImportError: return False
print(" ".join(m for m in sys.argv[1:] if not found(m)))' $MODULES) || missing="(python3 failed)"
  [ -z "$missing" ] || {
    echo "error: module(s) $missing missing on this machine; carry .whl/ made by" \
      "benchmarks/device_wheels.sh and put it on PYTHONPATH" >&2; exit 2; }
  mkdir -p $C && rm -rf $C/src && mkdir $C/src
  cp -r catwalk_jax experiments benchmarks pyproject.toml $C/src/
  # A snapshot made by `git archive` carries its commit in COMMIT (there is no .git there).
  { git rev-parse HEAD 2>/dev/null || cat COMMIT 2>/dev/null; } > $C/commit.txt
  git status --short > $C/git_status.txt 2>/dev/null || true
  setsid nohup env CAMPAIGN_DIR=$C ROUGH_MIN=${ROUGH_MIN:-14} VISION_MIN=${VISION_MIN:-} \
    BENCH_S=${BENCH_S:-} VBENCH_S=${VBENCH_S:-} DEADLINE_S=${DEADLINE_S:-1300} \
    LEASE_END=${LEASE_END:-} WARMUP_ITERS=${WARMUP_ITERS:-} INIT_STD=${INIT_STD:-} \
    INIT_FROM=$([ "${INIT_FROM:-none}" = none ] && echo "${INIT_FROM:-}" || realpath "$INIT_FROM") \
    bash $C/src/benchmarks/gpu_campaign.sh run $PLAN > $C/driver.log 2>&1 < /dev/null &
  sleep 2; echo "campaign $PLAN started (pid $!)"; exit 0
fi

cd $C/src
STARTED=$(date +%s)
export PYTHONPATH=/tmp/site:$C/src PYTHONUNBUFFERED=1 JAX_DEFAULT_MATMUL_PRECISION=highest
export JAX_COMPILATION_CACHE_DIR=$C/jax_cache
LOG=$C/log.txt
note() { echo "[$(date +%T)] $*" | tee -a $LOG; }
train() {  # name minutes mem_fraction overrides...
  local name=$1 minutes=$2 frac=$3; shift 3
  note "train $name: $*"
  XLA_PYTHON_CLIENT_MEM_FRACTION=$frac timeout $(( ${minutes%.*} * 60 + 240 )) \
    python3 -m catwalk_jax.train experiment=$name time_limit_min=$minutes iterations=100000 \
    checkpoint_every=0 export_every=100 evaluate=false progress=false tensorboard=false \
    out_dir=$C/runs/$name "$@" > $C/train_$name.log 2>&1
  note "train $name exit $? ; $(tail -n 1 $C/train_$name.log)"
}

{ nvidia-smi -L; nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,power.limit --format=csv
  python3 -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices())"
} >> $LOG 2>&1
nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used --format=csv -l 15 > $C/gpu_util.csv 2>&1 &
UTIL_PID=$!

warm_start_args() {  # path (a run folder or policy file; '' or none: from scratch) -> $warm
  warm=()
  [ -z "$1" ] || [ "$1" = none ] && return
  warm=(init_from=$1)
  # A file's critic starts untrained; its std starts at INIT_STD only where the file has none.
  [ -f "$1" ] && warm+=(ppo.critic_warmup_iterations=${WARMUP_ITERS:-50}
                        ppo.init_std=${INIT_STD:-0.5})
}

lease_deadline() {  # -> epoch seconds the runs must have stopped by
  if [ -e $C/deadline ]; then cat $C/deadline
  elif [ -n "${LEASE_END:-}" ]; then echo $(( LEASE_END - 60 ))
  else echo $(( STARTED + ${DEADLINE_S:-1300} )); fi
}

minutes_until() {  # deadline margin_s -> minutes of training, one decimal
  awk -v s=$(( $1 - $(date +%s) - $2 )) 'BEGIN { printf "%.1f", s / 60 }'
}

bench_rough() {  # seconds (0: skip) [ppo batch sizes]; BENCH_ENVS: the raw env batch sizes
  local seconds=$1; shift
  [ "$seconds" = 0 ] && { note "bench blind_rough skipped (0 s)"; return; }
  note "bench blind_rough"
  XLA_PYTHON_CLIENT_MEM_FRACTION=0.85 timeout $seconds python3 -m catwalk_jax.bench \
    experiment=blind_rough --batch-sizes ${BENCH_ENVS:-1024 4096 8192 16384} \
    --ppo-batch-sizes ${@:-4096 8192} --env-steps 50 \
    --ppo-iterations 3 --brax-batch 4096 --out $C/bench.json > $C/bench.log 2>&1
  note "bench exit $?"
}

if [ $PLAN = rough_vision ]; then
  train blind_rough ${ROUGH_MIN:-14} 0.42 ppo.num_envs=8192 &
  rough=$!
  sleep 45  # stagger the compiles
  train vision_rough ${VISION_MIN:-13} 0.42 ppo.num_envs=3072 &
  vision=$!
  wait $rough $vision  # not a bare `wait`: the nvidia-smi logger never ends
  [ ${BENCH_S:-330} -gt 0 ] && bench_rough ${BENCH_S:-330} 4096 16384
elif [ $PLAN = bench ]; then
  BENCH_ENVS=16384 bench_rough ${BENCH_S:-540} 4096 16384
  VBENCH_S=${VBENCH_S:-300} VBENCH_PPO=3072
elif [ $PLAN = finish ] || [ $PLAN = pair ]; then
  [ $PLAN = finish ] && BENCH_ENVS=16384 bench_rough ${BENCH_S:-480} 4096 16384
  VBENCH_S=${VBENCH_S:-0}
  deadline=$(lease_deadline)
  # 100 s: the compile (~60 s), the overrun past the time limit (~30 s), packing the results
  minutes=$(minutes_until $deadline 100)
  note "deadline $deadline: $minutes min of training (plan $PLAN)"
  if ! awk -v m=$minutes 'BEGIN { exit !(m >= 3) }'; then :
  elif [ $PLAN = finish ]; then
    warm_start_args "${INIT_FROM:-$C/src/catwalk_jax/policies/isaaclab_like.npz}"
    train isaaclab_like $minutes 0.85 ppo.num_envs=8192 "${warm[@]}"
  else
    train isaaclab_like $minutes 0.42 ppo.num_envs=8192 &
    first=$!
    sleep 40  # stagger the compiles
    train blind_rough $(awk -v m=$minutes 'BEGIN { printf "%.1f", m - 0.7 }') 0.42 \
      ppo.num_envs=8192 &
    wait $first $!  # not a bare `wait`: the nvidia-smi logger never ends
  fi
elif [ $PLAN = vision ]; then  # VISION_MIN=0: the benchmark alone
  warm_start_args "${INIT_FROM:-}"  # e.g. the shipped vision_rough.npz; none by default
  minutes=${VISION_MIN:-13}
  if [ -z "${VISION_MIN:-}" ] && { [ -e $C/deadline ] || [ -n "${LEASE_END:-}" ]; }; then
    deadline=$(lease_deadline)
    minutes=$(minutes_until $deadline 160)
    VBENCH_S=${VBENCH_S:-0}
    note "deadline $deadline: $minutes min of training (plan vision)"
    awk -v m=$minutes 'BEGIN { exit !(m >= 3) }' || minutes=0
  fi
  [ "$minutes" != 0 ] && train vision_rough $minutes 0.85 ppo.num_envs=3072 "${warm[@]}"
elif [ $PLAN = rough20 ]; then
  train blind_rough 18 0.85 ppo.num_envs=8192
  bench_rough 420
else
  train blind_rough 7.5 0.85 ppo.num_envs=8192
  bench_rough 480
  pids=()
  for name in blind_flat_baseline blind_flat_shaped isaaclab_like; do
    train $name 8 0.28 ppo.num_envs=4096 &
    pids+=($!)
    sleep 20  # stagger the compiles
  done
  wait "${pids[@]}"  # not a bare `wait`: the nvidia-smi logger never ends
fi

if [ ${VBENCH_S:-120} -gt 0 ]; then
  note "bench vision_rough"
  # VBENCH_PPO: the raw env batch sizes (plan bench: 3072 alone, so the PPO compile fits).
  XLA_PYTHON_CLIENT_MEM_FRACTION=0.85 timeout ${VBENCH_S:-120} python3 -m catwalk_jax.bench \
    experiment=vision_rough --batch-sizes ${VBENCH_PPO:-1024 3072} --ppo-batch-sizes 3072 \
    --env-steps 20 --ppo-iterations 1 --brax-batch 0 --out $C/bench_vision.json \
    > $C/bench_vision.log 2>&1
  note "bench vision exit $?"
fi
kill $UTIL_PID 2>/dev/null
touch $C/DONE
