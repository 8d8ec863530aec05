"""How much the lattice masks change the grasp targets: per view, of random object points, the share with a
labelled view, and the label cells that are collision-free under the object-frame masks (native) and under
``train.lattice_collision`` (the grasps as the network decodes them), with the time that takes.

    python benchmarks/lattice_mask_check.py DATA N_VIEWS
"""
import sys
if len(sys.argv) != 3:
    sys.exit("usage: python benchmarks/lattice_mask_check.py DATA N_VIEWS")
import time, numpy as np, torch
torch.set_num_threads(1)
from grasp_bench.simgraspnet.train import SimGraspNetDataset, _seed_labels, lattice_collision
ds = SimGraspNetDataset(sys.argv[1]); rng = np.random.default_rng(0)
for index in np.linspace(0, len(ds) - 1, int(sys.argv[2])).round().astype(int):
    s = ds.sample(int(index), 15000, "scene", rng)
    obj = np.flatnonzero(s["objectness"] > 0)
    seeds = s["points"][rng.choice(obj, min(1024, len(obj)), replace=False)].astype(np.float64)
    lab0 = _seed_labels(s, seeds, np.zeros(len(seeds), int))
    has = lab0["valid"] & (lab0["view"].max(1) > 0)
    best = np.where(has, lab0["view"].argmax(1), 0)
    lab = _seed_labels(s, seeds, best)
    t = time.perf_counter(); lat = lattice_collision(s, seeds, best, lab); dt = time.perf_counter() - t
    pos = lab["valid"][:, None, None] & (lab["mu"] > 0)
    g0 = pos & ~lab["collision"]; g1 = pos & ~lat["collision"]
    print(f"view {index}: seeds with a label view {has.mean():.2f}; label cells {pos.sum()} good native {g0.sum()} lattice {g1.sum()} both {(g0&g1).sum()}; "
          f"seeds with a good cell native {g0.any(axis=(1,2)).mean():.2f} lattice {g1.any(axis=(1,2)).mean():.2f}; {dt:.2f} s")
