#!/usr/bin/env bash
# One lent-GPU session: environment and training throughput. Run from the repo root
# on the device machine with the wheels of .whl/ installed (see benchmarks/RESULTS.md).
# Writes JSON and logs under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1 RPSR_JAX_CACHE_DIR=/tmp/jax_cache
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
python -c "import jax; print(jax.devices())" >> "$OUT/gpu.txt" 2>&1
timeout ${ENV_T:-240} python -m benchmarks.env_throughput --batch-sizes 1,64,1024,4096,16384,65536 \
  --tasks ${ENV_TASKS:-reacher,cartpole,swimmer} --steps 200 --gym-steps 4000 --gym-max-batch 256 --no-drift \
  --machine-tag gpu --out "$OUT/env_throughput_gpu.json" > "$OUT/env.log" 2>&1
echo "env rc=$?" >> "$OUT/gpu.txt"
timeout ${TRAIN_T:-300} python -m benchmarks.train_throughput --tasks cartpole,reacher --seeds 1,8 --chunks 5 \
  --set algo.psr.refine_epochs=${REFINE_EPOCHS:-5} --out "$OUT/train_throughput_gpu.json" > "$OUT/train.log" 2>&1
echo "train rc=$?" >> "$OUT/gpu.txt"
tail -30 "$OUT/env.log" "$OUT/train.log"
