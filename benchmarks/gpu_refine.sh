#!/usr/bin/env bash
# One lent-GPU call (wheels of .whl/ on PYTHONPATH, repo root): refinement variants on the GPU
# (benchmarks/refine_variants.py), the same with XLA's CUDA-graph command buffers for loops,
# and the Reacher 8-seed preparation on the host's CPU cores (train.prepare_on=cpu, 8 CPU devices)
# followed by training chunks on the GPU (benchmarks/train_throughput.py). Outputs under $OUT.
set -uo pipefail
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > $OUT/gpu.txt 2>&1; nproc >> $OUT/gpu.txt
timeout ${A_T:-230} python -m benchmarks.refine_variants --task reacher --seeds 8 --epochs 2 \
  --variants stepwise-u4,hoisted-u4,hoisted-cusolver,hoisted-planes --out $OUT/rv_gpu.json > $OUT/rv_gpu.log 2>&1
echo "A rc=$?" >> $OUT/gpu.txt
XLA_FLAGS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1" \
  timeout ${B_T:-120} python -m benchmarks.refine_variants --task reacher --seeds 8 --epochs 2 \
  --variants hoisted-u4,stepwise-u4 --out $OUT/rv_gpu_cmdbuf.json > $OUT/rv_gpu_cmdbuf.log 2>&1
echo "B rc=$?" >> $OUT/gpu.txt
XLA_FLAGS=--xla_force_host_platform_device_count=8 timeout ${C_T:-200} python -m benchmarks.train_throughput \
  --tasks reacher --seeds 8 --chunks 2 --chunk-steps 250 --set train.prepare_on=cpu --set algo.psr.refine_epochs=5 \
  --set env.num_envs=64 --set algo.dqn.replay_ratio=64 --out $OUT/train_cpuprep.json > $OUT/train_cpuprep.log 2>&1
echo "C rc=$?" >> $OUT/gpu.txt
