"""Paired-simulation throughput over several world counts; one JSON per count plus a summary.

    python -m benchmarks.sim_scaling --device cuda --worlds 1024 4096 8192 --out results/
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from reaction.io.files import atomic_write_text
from reaction.sim.throughput import SimThroughputConfig, measure_sim_throughput


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096, 8192])
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--out", type=Path, default=Path("bench_results"))
    args = parser.parse_args()
    summary = []
    for worlds in args.worlds:
        result = measure_sim_throughput(SimThroughputConfig(worlds=worlds, seconds=args.seconds, device=args.device, out=args.out / f"sim_{worlds}.json"))
        summary.append({k: result[k] for k in ("worlds", "device_name", "pair_steps_per_s", "raw_solver_steps_per_s", "overhead_fraction", "min_pelvis_height_m", "nan")})
    atomic_write_text(args.out / "sim_summary.json", json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
