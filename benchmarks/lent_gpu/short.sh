#!/usr/bin/env bash
# Run 3, synchronous (bash benchmarks/lent_gpu/short.sh ITERATIONS): last kit part, then a short torchrun (one rank) tracker training into $OUT.
set -uo pipefail
ITERS=${1:-6}
bash .gpu/3/unpack.sh || exit 1
export PYTHONPATH=/tmp/site:$PWD/outputs/pykit:$PWD
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
python -m torch.distributed.run --standalone --nproc_per_node=1 -m tools.cli train tracker \
  --motions outputs/salsa_clips/60_0{1..7}.npz --num-envs 8192 --device cuda --max-iterations "$ITERS" \
  --log-dir /tmp/tracker_run --ppo.save-interval 50 > "$OUT/train_log.txt" 2>&1
echo "train exit $?" >> "$OUT/train_log.txt"
for f in tracker.pt train_summary.json scalars.jsonl train_config.json; do cp /tmp/tracker_run/$f "$OUT/" 2>/dev/null; done
grep -v "^\s*$" "$OUT/train_log.txt" | grep -iv warning | tail -c 4000
