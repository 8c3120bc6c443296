#!/usr/bin/env bash
# Swimmer DQN-full, 150 episodes, 8 seeds, the paper's learning rate: the Huber TD loss and double Q-learning
# beside checks/swimmer-dqn_full-150ep (the squared loss). Finished checks are skipped; GNU time -v logs.
#   bash results/swimmer_cpu_2026-12-17/run_loss_checks.sh
set -u
cd "$(dirname "$0")/../.."
HERE=results/swimmer_cpu_2026-12-17
CHECKS=(
  "huber|algo.dqn.loss=huber"
  "double|algo.dqn.double=true"
)
for entry in "${CHECKS[@]}"; do
  name="${entry%%|*}"; args="${entry#*|}"
  run="$HERE/checks/swimmer-dqn_full-150ep-$name"
  [ -f "$run/summary.json" ] && continue
  log="$HERE/logs/check-swimmer-dqn_full-150ep-$name.log"
  echo "# started $(date -u +%FT%TZ) on$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2), $(nproc) cores, commit $(git rev-parse --short HEAD)" > "$log"
  # shellcheck disable=SC2086
  /usr/bin/time -v python -m experiments.run env=swimmer algo=dqn_full seeds=8 budget=paper train.episodes=150 \
    $args run_dir="$run" overwrite=true train.progress=false >> "$log" 2>&1
done
