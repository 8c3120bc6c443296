#!/usr/bin/env bash
# Swimmer DQN-full, 8 seeds, the paper's learning rate: the Huber TD loss and double Q-learning.
#   bash results/swimmer_cpu_2026-12-17/run_loss_checks.sh          150 episodes, checks/ (beside checks/swimmer-dqn_full-150ep)
#   bash results/swimmer_cpu_2026-12-17/run_loss_checks.sh full     the paper's budget, td_options/ (beside runs/swimmer-dqn_full)
# Finished runs are skipped; GNU time -v logs.
set -u
cd "$(dirname "$0")/../.."
HERE=results/swimmer_cpu_2026-12-17
MODE="${1:-checks}"
case "$MODE" in
  checks) PREFIX="$HERE/checks/swimmer-dqn_full-150ep"; LOGPREFIX="$HERE/logs/check-swimmer-dqn_full-150ep"
          EXTRA="train.episodes=150" ;;
  full)   PREFIX="$HERE/td_options/swimmer-dqn_full"; LOGPREFIX="$HERE/logs/run-swimmer-dqn_full"; EXTRA="" ;;
  *) echo "usage: $0 [checks|full]" >&2; exit 2 ;;
esac
CHECKS=(
  "huber|algo.dqn.loss=huber"
  "double|algo.dqn.double=true"
)
for entry in "${CHECKS[@]}"; do
  name="${entry%%|*}"; args="${entry#*|}"
  if [ -n "${RUN_ONLY:-}" ] && [[ " $RUN_ONLY " != *" $name "* ]]; then continue; fi
  run="$PREFIX-$name"
  [ -f "$run/summary.json" ] && continue
  log="$LOGPREFIX-$name.log"
  echo "# started $(date -u +%FT%TZ) on$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2), $(nproc) cores, commit $(git rev-parse --short HEAD)" > "$log"
  # shellcheck disable=SC2086
  /usr/bin/time -v python -m experiments.run env=swimmer algo=dqn_full seeds=8 budget=paper $EXTRA \
    $args run_dir="$run" overwrite=true train.progress=false >> "$log" 2>&1
done
