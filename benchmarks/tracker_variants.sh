#!/usr/bin/env bash
# Tracker training variants side by side on one GPU, each from scratch for the same wall time, so
# that their curves compare at (about) equal env steps:
#   bash benchmarks/tracker_variants.sh OUT MINUTES NUM_ENVS SALSA_BVH_DIR [NAME=ARGS ...]
# 1. converts the CMU salsa pairs on the GPU into OUT/clips while a short warm-up run compiles the
#    kernels; 2. trains every variant on salsa 01-07 plus the built-in interactions, logs in OUT/NAME.
# Without NAME=ARGS it runs the comparison recorded in assets/tracker/in_progress/README.md.
set -uo pipefail
out=$1; minutes=$2; envs=$3; salsa=$4; shift 4
variants=("$@")
if [ ${#variants[@]} -eq 0 ]; then
  variants=(
    "previous=--ppo.init-std 0.15 --ppo.entropy-coef 0 --ppo.learning-rate 1e-4 --ppo.clipped-value-loss"
    "chosen="
    "chosen_local=--task.rewards.local-position-weight 0.2 --task.rewards.position-weight 0.3"
  )
fi
mkdir -p "$out/clips"
python -m tools.cli data convert --format bvh --device cuda --out "$out/clips" "$salsa" > "$out/convert.log" 2>&1 &
convert=$!
python -m tools.cli train tracker --device cuda --num-envs 64 --max-iterations 2 --log-dir "$out/warmup" > "$out/warmup.log" 2>&1
wait $convert || { echo "conversion failed"; exit 1; }
train_clips=$(ls "$out"/clips/60_0[1-7].npz)
pids=()
for variant in "${variants[@]}"; do
  name=${variant%%=*}
  # shellcheck disable=SC2086  # the variant's arguments and the clip list split into words on purpose
  python -m tools.cli train tracker --motions $train_clips --device cuda --num-envs "$envs" --max-iterations 100000 \
    --max-minutes "$minutes" --log-dir "$out/$name" --ppo.save-interval 100000 ${variant#*=} > "$out/$name.log" 2>&1 &
  pids+=($!)
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
exit $status
