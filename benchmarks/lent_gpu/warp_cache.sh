#!/usr/bin/env bash
# Carries Warp's CUDA kernel cache from one lent machine to the next, so that a later session
# skips the ~3 minutes of first-step kernel compilation (most of a short device budget).
#   bash benchmarks/lent_gpu/warp_cache.sh save OUT   # on the GPU: /tmp/warp_cache -> OUT/warp_cache/part*
#   bash benchmarks/lent_gpu/warp_cache.sh restore    # on the GPU: outputs/warp_cache/part* -> /tmp/warp_cache
# The training job runs with WARP_CACHE_PATH=/tmp/warp_cache. Compiled kernels are only valid for
# the same compute capability and driver, so a cache from another card or driver is left unused.
set -euo pipefail
CACHE=/tmp/warp_cache
origin() { nvidia-smi --query-gpu=compute_cap,driver_version --format=csv,noheader | head -1; }
case "$1" in
  save)
    [ -d "$CACHE" ] || { echo "warp cache: nothing at $CACHE"; exit 0; }
    origin > "$CACHE/origin.txt"
    mkdir -p "$2/warp_cache"
    tar czf - -C "$CACHE" . | split -b 15m -d - "$2/warp_cache/part"
    echo "warp cache: saved $(du -sh "$CACHE" | cut -f1) as $(ls "$2/warp_cache" | wc -l) parts ($(cat "$CACHE/origin.txt"))"
    ;;
  restore)
    if ! ls outputs/warp_cache/part* > /dev/null 2>&1; then echo "warp cache: none carried, kernels compile on first use"; exit 0; fi
    rm -rf "$CACHE.new" && mkdir -p "$CACHE.new"
    cat outputs/warp_cache/part* | tar xzf - -C "$CACHE.new"
    if [ "$(cat "$CACHE.new/origin.txt")" != "$(origin)" ]; then
      echo "warp cache: made on '$(cat "$CACHE.new/origin.txt")', this machine is '$(origin)': not used"
      rm -rf "$CACHE.new"; exit 0
    fi
    rm -rf "$CACHE" && mv "$CACHE.new" "$CACHE"
    echo "warp cache: restored $(du -sh "$CACHE" | cut -f1) ($(cat "$CACHE/origin.txt"))"
    ;;
  *) echo "usage: warp_cache.sh save OUT | restore" >&2; exit 2 ;;
esac
