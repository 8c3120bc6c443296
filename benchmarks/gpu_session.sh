#!/usr/bin/env bash
# One lent-GPU call. Run from the repo root on the device machine with the wheels of
# .whl/ (benchmarks/device_wheels.sh fetches them) installed on PYTHONPATH. Writes JSON and logs under
# $OUT; every script saves its JSON after each measurement, so a step cut off by its
# time limit keeps what it measured.
#
#   STEPS=bench  training throughput (CartPole, Reacher; 1 and 8 seeds; Reacher 8 seeds
#                with 16 envs a seed) and MJX env throughput at large batches
#   STEPS=run    full runs: RUNS="env:algo env:algo ..." at the paper's budget, SEEDS seeds,
#                each under RUN_T seconds; run directories (without checkpoints) go to $OUT/runs
#   STEPS=full   the comparison's runs, all at once: RUNS="env:algo ..." at the paper's budget with
#                SEEDS seeds, launched in parallel, each under RUN_T seconds. Batched for the GPU:
#                DQN-family runs step E_DQN envs a seed with E_DQN updates a vector step (the paper's
#                one gradient update per env step; DRQN's per-env sequence ring gets 50000/E_DQN
#                steps, the paper's capacity in all), RPSP steps E_RPSP envs a seed. An entry
#                env:algo:a=1,b=2 adds its own overrides (they win, also over the chunk and
#                checkpoint defaults: Hydra keeps the last value of a repeated key). Run directories
#                (no checkpoints) and logs come back as one archive, $OUT/full.tgz (the device
#                returns at most 8 files).
#   STEPS=queue  QUEUE="env:algo env:algo|env:algo ...": groups of such runs one after another
#                (a group's runs at once), all within DEADLINE seconds of the script's start.
set -uo pipefail
export PYTHONUNBUFFERED=1 RPSR_JAX_CACHE_DIR=/tmp/jax_cache
# launch ENV ALGO OWN_OVERRIDES TIMEOUT: one paper-budget run of the comparison, batched
# for the GPU (see STEPS=full above), its log under $OUT/logs, its wall time in gpu.txt.
launch() {
  local e=$1 a=$2 own=$3 T=$4 E=${E_DQN:-64} ER=${E_RPSP:-32} args t0 name
  case $a in
    rpsp) args="env.num_envs=$ER" ;;
    drqn) args="env.num_envs=$E algo.dqn.replay_ratio=$E algo.dqn.buffer_capacity=$(( (50000 + E - 1) / E ))" ;;
    *) args="env.num_envs=$E algo.dqn.replay_ratio=$E" ;;
  esac
  args="$args ${own//,/ }"
  name=$e-$a
  t0=$(date +%s)
  TQDM_MININTERVAL=15 XLA_PYTHON_CLIENT_PREALLOCATE=false timeout "$T" \
    python -m experiments.run env=$e algo=$a seeds=${SEEDS:-8} budget=paper \
    train.chunk_steps=${CHUNK:-250} train.checkpoint_every=1000000 run_dir=/tmp/runs/$name $args ${RUN_ARGS:-} \
    > "$OUT/logs/run-$name.log" 2>&1
  echo "full $e $a rc=$? wall_s=$(( $(date +%s) - t0 )) timeout=$T args: $args" >> "$OUT/gpu.txt"
}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
python -c "import jax; print(jax.devices())" >> "$OUT/gpu.txt" 2>&1
nproc >> "$OUT/gpu.txt"
for step in ${STEPS:-bench}; do
  case $step in
  bench)
    timeout ${TRAIN_T:-300} python -m benchmarks.train_throughput --tasks cartpole,reacher --seeds 1,8 --chunks 3 \
      --set algo.psr.explore_episodes=40 --set algo.psr.explore_max_len=60 --set algo.psr.refine=false \
      --out "$OUT/train_throughput_gpu.json" > "$OUT/train.log" 2>&1
    echo "train rc=$?" >> "$OUT/gpu.txt"
    timeout ${TRAIN16_T:-150} python -m benchmarks.train_throughput --tasks reacher --seeds 8 --chunks 3 \
      --set algo.psr.explore_episodes=40 --set algo.psr.explore_max_len=60 --set algo.psr.refine=false \
      --set env.num_envs=16 --set algo.dqn.replay_ratio=16 \
      --out "$OUT/train_throughput_gpu_16envs.json" > "$OUT/train16.log" 2>&1
    echo "train16 rc=$?" >> "$OUT/gpu.txt"
    timeout ${ENV_T:-120} python -m benchmarks.env_throughput --batch-sizes 1,1024,16384,65536 \
      --tasks ${ENV_TASKS:-reacher,swimmer} --steps 100 --no-gym --no-drift \
      --machine-tag gpu --out "$OUT/env_throughput_gpu.json" > "$OUT/env.log" 2>&1
    echo "env rc=$?" >> "$OUT/gpu.txt"
    ;;
  run)
    mkdir -p "$OUT/runs"
    for ea in ${RUNS:-cartpole:rpsr_dqn}; do
      e=${ea%%:*}; a=${ea##*:}; d=/tmp/runs/$e-$a
      t0=$(date +%s)
      timeout ${RUN_T:-300} python -m experiments.run env=$e algo=$a seeds=${SEEDS:-8} budget=paper \
        train.progress=false run_dir=$d ${RUN_ARGS:-} > "$OUT/run-$e-$a.log" 2>&1
      echo "run $e $a rc=$? wall_s=$(( $(date +%s) - t0 ))" >> "$OUT/gpu.txt"
      mkdir -p "$OUT/runs/$e-$a" && (cd $d && find . -path ./checkpoints -prune -o -type f -print | \
        grep -v '\.npz$' | xargs -I{} cp --parents {} "$OUT/runs/$e-$a/") 2>/dev/null
    done
    ;;
  full|queue)
    # full: RUNS all at once, each under RUN_T s. queue: QUEUE="group|group|...", the groups
    # one after another, the runs of a group at once, all under DEADLINE s from this
    # script's start (a group gets what is left); full.tgz is rewritten after each group,
    # so a call cut off later still returns the groups that ended.
    rm -rf /tmp/runs  # a warm machine keeps /tmp: the CLI would (rightly) refuse to reuse a run dir
    mkdir -p /tmp/runs "$OUT/logs"
    nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used --format=csv -l 10 > "$OUT/logs/smi.csv" 2>&1 &
    smi=$!
    if [ "$step" = full ]; then groups=("${RUNS:-cartpole:rpsr_dqn}"); else IFS='|' read -r -a groups <<< "$QUEUE"; fi
    for group in "${groups[@]}"; do
      T=${RUN_T:-500}
      [ "$step" = queue ] && T=$(( ${DEADLINE:-570} - SECONDS ))
      [ "$T" -lt 30 ] && { echo "queue: no time left for: $group" >> "$OUT/gpu.txt"; continue; }
      pids=()
      for ea in $group; do
        IFS=: read -r e a own <<< "$ea"
        launch "$e" "$a" "${own:-}" "$T" &
        pids+=($!)
      done
      wait "${pids[@]}"
      cp "$OUT/gpu.txt" "$OUT/logs/"
      (cd /tmp && tar czf "$OUT/full.tgz" --exclude=checkpoints runs -C "$OUT" logs)
    done
    kill $smi 2>/dev/null
    rm -rf "$OUT/logs"
    ;;
  esac
done
cat "$OUT/gpu.txt"; tail -n 12 "$OUT"/*.log
