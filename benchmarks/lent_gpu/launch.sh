#!/usr/bin/env bash
# Run 4 of the GPU sequence: install the last kit part, then start the training job detached
# (setsid) so that it outlives this device call.
#   bash benchmarks/lent_gpu/launch.sh MINUTES [RESUME]
# RESUME: checkpoint to continue from; default assets/tracker/in_progress/tracker.pt where it exists
# (the committed run so far), 'none' for a fresh run. TRAIN_ARGS: more `train tracker` options, e.g.
# TRAIN_ARGS="--ppo.desired-kl 0.02" (a resumed run may change the PPO step size, nothing else).
#   bash benchmarks/lent_gpu/launch.sh stage   (only copy the carried clips and packages to /tmp)
#   bash benchmarks/lent_gpu/launch.sh sweep MINUTES   (benchmarks and a config comparison instead, see sweep.sh)
# The training goes through torchrun with one rank: issue 3's one-GPU run of the multi-GPU command line.
# A dry run of the whole flow on a CPU machine (no kit, 4 humanoids):
#   NO_KIT=1 DEVICE=cpu NUM_ENVS=4 bash benchmarks/lent_gpu/launch.sh 1 && OUT=/tmp/out bash /tmp/gpu_poll.sh 300
set -euo pipefail
MINUTES=$1
SWEEP=
if [ "$MINUTES" = sweep ]; then SWEEP=1; MINUTES=$2; shift; fi
RESUME=${2:-}
if [ -z "$RESUME" ] && [ -f assets/tracker/in_progress/tracker.pt ]; then RESUME=assets/tracker/in_progress/tracker.pt; fi
if [ "$RESUME" = none ]; then RESUME=; fi
DEVICE=${DEVICE:-cuda}
NUM_ENVS=${NUM_ENVS:-8192}
rm -rf /tmp/repo && mkdir -p /tmp/repo && cp -r reaction envs tasks tools benchmarks pyproject.toml /tmp/repo/
if [ -d assets ]; then cp -r assets /tmp/repo/; fi
# Clips and pure-Python packages: carried with this call, or staged in /tmp by an earlier call when
# the kit part and they together exceed what one call may carry (64 MiB):
#   carry ["outputs/salsa_clips", "outputs/pykit"]  bash benchmarks/lent_gpu/launch.sh stage
for staged in salsa_clips pykit; do
  if [ -d outputs/$staged ]; then rm -rf /tmp/$staged && cp -r outputs/$staged /tmp/$staged; fi
  [ -d /tmp/$staged ] || { echo "outputs/$staged: carry it with this call or stage it first"; exit 1; }
done
[ "$MINUTES" = stage ] && { echo "staged"; exit 0; }
[ -n "${NO_KIT:-}" ] || bash .gpu/3/unpack.sh
cp benchmarks/lent_gpu/poll.sh /tmp/gpu_poll.sh
rm -rf /tmp/results /tmp/tracker_run /tmp/sweep /tmp/throughput_run /tmp/warp_cache_saved /tmp/train_log.txt && mkdir -p /tmp/results  # nothing of an earlier job on this machine
if [ -n "$SWEEP" ]; then
  touch /tmp/warp_cache_saved  # the kernels are those of the restored cache: nothing new to bring back
  cat > /tmp/job.sh <<SWEEPJOB
#!/usr/bin/env bash
export PYTHONPATH=/tmp/site:/tmp/pykit:/tmp/repo WARP_CACHE_PATH=/tmp/warp_cache
export DEVICE=$DEVICE BENCH_ENVS=$NUM_ENVS SWEEP_ENVS=${SWEEP_ENVS:-2048} SWEEP_VARIANTS="${SWEEP_VARIANTS:-}" SKIP_THROUGHPUT=${SKIP_THROUGHPUT:-}
cd /tmp/repo
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > /tmp/results/gpu.txt 2>&1
bash benchmarks/lent_gpu/sweep.sh $MINUTES $RESUME
SWEEPJOB
  chmod +x /tmp/job.sh
  setsid nohup /tmp/job.sh > /tmp/job_out.txt 2>&1 < /dev/null &
  echo "sweep job started"
  exit 0
fi
cat > /tmp/job.sh <<JOB
#!/usr/bin/env bash
export PYTHONPATH=/tmp/site:/tmp/pykit:/tmp/repo
export WARP_CACHE_PATH=/tmp/warp_cache  # see warp_cache.sh
cd /tmp/repo
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > /tmp/results/gpu.txt 2>&1
# Rollout throughput under solver iteration caps 50 / 20 / 10, with the policy resumed from (about a minute).
if [ -n "$RESUME" ] && [ -z "\${SKIP_SOLVER_BENCH:-}" ]; then
  timeout 240 python -m benchmarks.solver_iterations --checkpoint $RESUME --motions /tmp/salsa_clips/60_0{1..7}.npz \
    --num-envs $NUM_ENVS --device $DEVICE --json /tmp/results/solver_iterations.json > /tmp/results/solver_iterations.log 2>&1
fi
python -m torch.distributed.run --standalone --nproc_per_node=1 -m tools.cli train tracker \
  --motions /tmp/salsa_clips/60_0{1..7}.npz --num-envs $NUM_ENVS --device $DEVICE --max-iterations 100000 \
  --max-minutes $MINUTES --log-dir /tmp/tracker_run --ppo.save-interval 50 ${RESUME:+--resume $RESUME} ${TRAIN_ARGS:-} > /tmp/train_log.txt 2>&1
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
