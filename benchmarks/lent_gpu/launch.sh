#!/usr/bin/env bash
# Run 3 of the GPU sequence: install the last kit part, then start the training job detached
# (setsid) so that it outlives this device call.
#   bash benchmarks/lent_gpu/launch.sh MINUTES [RESUME]
# RESUME: checkpoint to continue from; default assets/tracker/in_progress/tracker.pt where it exists
# (the committed run so far), 'none' for a fresh run.
# The training goes through torchrun with one rank: issue 3's one-GPU run of the multi-GPU command line.
# A dry run of the whole flow on a CPU machine (no kit, 4 humanoids):
#   NO_KIT=1 DEVICE=cpu NUM_ENVS=4 bash benchmarks/lent_gpu/launch.sh 1 && OUT=/tmp/out bash /tmp/gpu_poll.sh 300
set -euo pipefail
MINUTES=$1
RESUME=${2:-}
if [ -z "$RESUME" ] && [ -f assets/tracker/in_progress/tracker.pt ]; then RESUME=assets/tracker/in_progress/tracker.pt; fi
if [ "$RESUME" = none ]; then RESUME=; fi
DEVICE=${DEVICE:-cuda}
NUM_ENVS=${NUM_ENVS:-8192}
[ -n "${NO_KIT:-}" ] || bash .gpu/3/unpack.sh
rm -rf /tmp/repo && mkdir -p /tmp/repo && cp -r reaction envs tasks tools benchmarks pyproject.toml /tmp/repo/
if [ -d assets ]; then cp -r assets /tmp/repo/; fi
rm -rf /tmp/salsa_clips /tmp/pykit && cp -r outputs/salsa_clips /tmp/salsa_clips && cp -r outputs/pykit /tmp/pykit && cp benchmarks/lent_gpu/poll.sh /tmp/gpu_poll.sh
mkdir -p /tmp/results
cat > /tmp/job.sh <<JOB
#!/usr/bin/env bash
export PYTHONPATH=/tmp/site:/tmp/pykit:/tmp/repo
export WARP_CACHE_PATH=/tmp/warp_cache  # see warp_cache.sh
cd /tmp/repo
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > /tmp/results/gpu.txt 2>&1
python -m torch.distributed.run --standalone --nproc_per_node=1 -m tools.cli train tracker \
  --motions /tmp/salsa_clips/60_0{1..7}.npz --num-envs $NUM_ENVS --device $DEVICE --max-iterations 100000 \
  --max-minutes $MINUTES --log-dir /tmp/tracker_run --ppo.save-interval 50 ${RESUME:+--resume $RESUME} > /tmp/train_log.txt 2>&1
echo "train exit \$?" >> /tmp/train_log.txt
for f in tracker.pt train_summary.json scalars.jsonl train_config.json; do cp /tmp/tracker_run/\$f /tmp/results/; done
# Evaluate on the GPU while it is here (the kernels are cached by now); the CPU eval afterwards is the fallback.
timeout 150 python -m tools.cli eval tracker --checkpoint /tmp/results/tracker.pt --device $DEVICE --builtin \
  --motions /tmp/salsa_clips/60_0{1..7}.npz --json /tmp/results/eval_train.json > /tmp/results/eval_train.log 2>&1
timeout 90 python -m tools.cli eval tracker --checkpoint /tmp/results/tracker.pt --device $DEVICE \
  --motions /tmp/salsa_clips/60_1{0,1}.npz --json /tmp/results/eval_held_out.json > /tmp/results/eval_held_out.log 2>&1
touch /tmp/results/ALL_DONE
JOB
chmod +x /tmp/job.sh
setsid nohup /tmp/job.sh > /tmp/job_out.txt 2>&1 < /dev/null &
echo "job started"
