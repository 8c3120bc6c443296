#!/usr/bin/env bash
# CartPole at the paper's budget, 8 seeds, under observation noise: the runs of this folder.
# Each setting runs once (a finished run is skipped), logged with GNU time -v.
#   bash results/cartpole_noise_cpu/run_all.sh [sigma ...]      (default: 0.3 0.1 0)
#   RUN_ONLY="rpsr_dqn dqn_kframes" bash results/cartpole_noise_cpu/run_all.sh 0.1   (only these settings)
set -u
cd "$(dirname "$0")/../.."
HERE=results/cartpole_noise_cpu
mkdir -p "$HERE/runs" "$HERE/logs"
SETTINGS=(
  "dqn_kframes|algo=dqn_kframes"
  "rpsr_dqn|algo=rpsr_dqn"
  "dqn_1frame|algo=dqn_1frame"
  "drqn|algo=drqn"
  "dqn_kframes-input_norm|algo=dqn_kframes algo.dqn.input_norm=explore"
  "rpsr_dqn-input_norm|algo=rpsr_dqn algo.dqn.input_norm=explore"
  "rpsr_dqn-q_obs|algo=rpsr_dqn algo.psr_input=q_obs"
)
SIGMAS=("$@")
[ ${#SIGMAS[@]} -eq 0 ] && SIGMAS=(0.3 0.1 0)
for sigma in "${SIGMAS[@]}"; do
  for entry in "${SETTINGS[@]}"; do
    name="${entry%%|*}"; args="${entry#*|}"
    if [ -n "${RUN_ONLY:-}" ] && [[ " $RUN_ONLY " != *" $name "* ]]; then continue; fi
    # sigma = 0 with the paper's settings is results/cartpole_cpu_2026-12-17's runs: only the variants run.
    if [ "$sigma" = "0" ] && [[ "$name" != *-* ]]; then continue; fi
    run="$HERE/runs/noise${sigma}-${name}"
    [ -f "$run/summary.json" ] && continue
    log="$HERE/logs/noise${sigma}-${name}.log"
    echo "# started $(date -u +%FT%TZ) on$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2), $(nproc) cores, commit $(git rev-parse --short HEAD)" > "$log"
    # shellcheck disable=SC2086
    /usr/bin/time -v python -m experiments.run env=cartpole budget=paper seeds=8 env.obs_noise="$sigma" \
      $args run_dir="$run" overwrite=true train.progress=false >> "$log" 2>&1
  done
done
