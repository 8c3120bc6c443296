#!/usr/bin/env bash
# A task at the paper's budget, 8 seeds, under observation noise: the runs of results/<task>_noise_cpu.
# Each setting runs once (a finished run is skipped), logged with GNU time -v, in the order below.
#   bash results/run_noise.sh cartpole [sigma ...]      (default sigmas: 0.3 0.1 0)
#   RUN_ONLY="rpsr_dqn dqn_kframes" bash results/run_noise.sh reacher 0.3   (only these settings)
set -u
cd "$(dirname "$0")/.."
TASK="${1:?usage: bash results/run_noise.sh cartpole|swimmer|reacher [sigma ...]}"; shift
HERE="results/${TASK}_noise_cpu"
mkdir -p "$HERE/runs" "$HERE/logs"
SETTINGS=(
  "rpsr_dqn|algo=rpsr_dqn"
  "dqn_kframes|algo=dqn_kframes"
  "dqn_1frame|algo=dqn_1frame"
  "rpsr_dqn-input_norm|algo=rpsr_dqn algo.dqn.input_norm=explore"
  "dqn_kframes-input_norm|algo=dqn_kframes algo.dqn.input_norm=explore"
  "drqn|algo=drqn"
  "rpsr_dqn-q_obs|algo=rpsr_dqn algo.psr_input=q_obs"
  "rpsr_dqn-scale_components|algo=rpsr_dqn algo.psr.scale_inputs=components"
)
SIGMAS=("$@")
[ ${#SIGMAS[@]} -eq 0 ] && SIGMAS=(0.3 0.1 0)
for sigma in "${SIGMAS[@]}"; do
  for entry in "${SETTINGS[@]}"; do
    name="${entry%%|*}"; args="${entry#*|}"
    if [ -n "${RUN_ONLY:-}" ] && [[ " $RUN_ONLY " != *" $name "* ]]; then continue; fi
    # sigma = 0 with the paper's settings is results/<task>_cpu_2026-12-17's runs: only the variants run.
    if [ "$sigma" = "0" ] && [[ "$name" != *-* ]]; then continue; fi
    run="$HERE/runs/noise${sigma}-${name}"
    [ -f "$run/summary.json" ] && continue
    log="$HERE/logs/noise${sigma}-${name}.log"
    echo "# started $(date -u +%FT%TZ) on$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2), $(nproc) cores, commit $(git rev-parse --short HEAD)" > "$log"
    # shellcheck disable=SC2086
    /usr/bin/time -v python -m experiments.run env="$TASK" budget=paper seeds=8 env.obs_noise="$sigma" \
      $args run_dir="$run" overwrite=true train.progress=false >> "$log" 2>&1
  done
done
