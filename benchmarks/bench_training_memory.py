"""Memory of a training process's scene cache: every scene of a SimGraspNet folder loaded the way
``grasp-bench train`` holds them, with the collision masks packed (as trained) and unpacked (as before).

    python benchmarks/bench_training_memory.py --data DIR

Each variant runs in its own fresh process (peak RSS cannot go down within one) and reports its peak
resident memory before and after caching all scenes. Every training process (``--processes N``) holds its
own cache, so N times the difference is what a run saves. Writes results/bench_training_memory.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

PROBE = """
import json, resource, sys
import numpy as np
from grasp_bench.simgraspnet import train as T
ds = T.SimGraspNetDataset(sys.argv[1])
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
if sys.argv[2] == "unpacked":  # the cache as it was: one bool per label cell
    T._cell_bits = lambda packed, shape: np.unpackbits(packed)[: int(np.prod(shape))].reshape(shape).astype(bool)
for name in ds.meta["scenes"]:
    ds.scene(name)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
print(json.dumps({"scenes": len(ds.meta["scenes"]), "peak_rss_gb_before": before, "peak_rss_gb_all_scenes": after}))
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, help="a `grasp-bench dataset make` folder")
    ap.add_argument("--out", default="results/bench_training_memory.json")
    args = ap.parse_args()
    results = {"data": str(args.data)}
    for variant in ("packed", "unpacked"):
        done = subprocess.run([sys.executable, "-c", PROBE, args.data, variant], capture_output=True, text=True,
                              check=True)
        results[variant] = json.loads(done.stdout.strip().splitlines()[-1])
    results["ratio_unpacked_to_packed"] = (results["unpacked"]["peak_rss_gb_all_scenes"]
                                           / results["packed"]["peak_rss_gb_all_scenes"])
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
