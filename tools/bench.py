"""`physreaction bench sim`: throughput of the paired simulation against the bare solver."""

from __future__ import annotations

import json

from reaction.sim.throughput import SimThroughputConfig as BenchSimArgs
from reaction.sim.throughput import measure_sim_throughput


def run_bench_sim(args: BenchSimArgs) -> dict:
    result = measure_sim_throughput(args)
    print(json.dumps(result, indent=2))
    return result
