#!/usr/bin/env bash
# Wait for the detached GPU job (up to WAIT s), then bring back what it has so far under $OUT.
WAIT=${1:-540}
export PYTHONPATH=/tmp/site:/tmp/pykit:/tmp/repo
t0=$(date +%s)
while [ ! -f /tmp/results/ALL_DONE ] && [ $(( $(date +%s) - t0 )) -lt "$WAIT" ]; do sleep 10; done
grep -v "^\s*$" /tmp/train_log.txt | grep -iv "warning" | tail -c 6000
[ -f /tmp/results/ALL_DONE ] && echo "ALL_DONE" || echo "still running"
cd /tmp/repo && python benchmarks/train_tracker_gpu.py snapshot --clips /tmp/salsa_clips --out "$OUT/snapshot" 2>&1 | tail -2
cp -r /tmp/results "$OUT/results"; cp /tmp/train_log.txt /tmp/job_out.txt "$OUT/" 2>/dev/null
# the full training checkpoint (optimizer included) in parts under 16 MiB, for a later resume
if [ -f /tmp/tracker_run/model_final.pt ]; then mkdir -p "$OUT/full" && split -b 15m -d /tmp/tracker_run/model_final.pt "$OUT/full/model_final.pt.part"; fi
# Warp's kernel cache, once per machine after the first iteration (kernels compiled), for the next session
if [ -s /tmp/tracker_run/scalars.jsonl ] && [ ! -f /tmp/warp_cache_saved ]; then
  bash /tmp/repo/benchmarks/lent_gpu/warp_cache.sh save "$OUT" && touch /tmp/warp_cache_saved
fi
ls -la "$OUT" "$OUT/results" | head -40
