#!/usr/bin/env bash
# Wait for the detached GPU job (up to WAIT s), then bring back what it has so far under $OUT.
# The device tool returns at most 8 files, so the small ones travel together in results.tgz:
#   train_log.txt, results.tgz (summaries, scalars, config, eval JSONs and logs), tracker.pt (the
#   final export, or a snapshot of the newest periodic checkpoint while the job still runs),
#   full/model_final.pt.part* (3 files: the training checkpoint with the optimizer, once done),
#   warp_cache/part* (once per machine).
# Unpack here with: mkdir -p R && tar xzf FILES_AT/results.tgz -C R
WAIT=${1:-540}
export PYTHONPATH=/tmp/site:/tmp/pykit:/tmp/repo
t0=$(date +%s)
while [ ! -f /tmp/results/ALL_DONE ] && [ $(( $(date +%s) - t0 )) -lt "$WAIT" ]; do sleep 10; done
grep -v "^\s*$" /tmp/train_log.txt | grep -iv "warning" | tail -c 6000
[ -f /tmp/results/ALL_DONE ] && echo "ALL_DONE" || echo "still running"
rm -rf /tmp/bundle && mkdir -p /tmp/bundle && cp -r /tmp/results/. /tmp/bundle/
cp /tmp/job_out.txt /tmp/bundle/ 2>/dev/null
# A sweep (sweep.sh): each variant's small files in the bundle, its final tracker.pt beside it.
for run in /tmp/sweep/*/; do
  [ -d "$run" ] || continue
  name=$(basename "$run")
  mkdir -p "/tmp/bundle/sweep/$name"
  for f in scalars.jsonl train_summary.json train_config.json; do cp "$run/$f" "/tmp/bundle/sweep/$name/" 2>/dev/null; done
  [ -f "$run/tracker.pt" ] && cp "$run/tracker.pt" "$OUT/sweep_$name.pt"
done
if [ ! -f /tmp/bundle/tracker.pt ] && [ -d /tmp/tracker_run ]; then
  (cd /tmp/repo && python benchmarks/train_tracker_gpu.py snapshot --clips /tmp/salsa_clips --out /tmp/bundle 2>&1 | tail -2)
fi
[ -f /tmp/bundle/tracker.pt ] && mv /tmp/bundle/tracker.pt "$OUT/tracker.pt"
tar czf "$OUT/results.tgz" -C /tmp/bundle .
cp /tmp/train_log.txt "$OUT/" 2>/dev/null
# the full training checkpoint (optimizer included) in parts under 16 MiB, for a later resume
if [ -f /tmp/results/ALL_DONE ] && [ -f /tmp/tracker_run/model_final.pt ]; then
  mkdir -p "$OUT/full" && split -b 15m -d /tmp/tracker_run/model_final.pt "$OUT/full/model_final.pt.part"
fi
# Warp's kernel cache, once per machine after the first iteration (kernels compiled), for the next session
if [ -s /tmp/tracker_run/scalars.jsonl ] && [ ! -f /tmp/warp_cache_saved ]; then
  bash /tmp/repo/benchmarks/lent_gpu/warp_cache.sh save "$OUT" && touch /tmp/warp_cache_saved
fi
echo "coming back ($(find "$OUT" -type f | wc -l) files, at most 8):"; find "$OUT" -type f | sort
tar tzf "$OUT/results.tgz"
