"""Are the labels' "has a grasp" points spatially coherent, i.e. learnable from local geometry?

    python benchmarks/label_coherence.py DATA [--scene 0] [--radius-m 0.005]

For each object of one scene of a SimGraspNet folder: the share of its label points that have any
collision-free label view (the base rate), and, for a labelled point, the share of its neighbours within
``--radius-m`` that are labelled too. A neighbour share well above the base rate means the property is a
smooth function of the surface, which a point network can learn; a share at the base rate would mean
noise that no network could predict. Prints one line per object.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.spatial import cKDTree

from grasp_bench.simgraspnet.train import SimGraspNetDataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data")
    parser.add_argument("--scene", type=int, default=0, help="index into the dataset's scene list")
    parser.add_argument("--radius-m", type=float, default=0.005)
    args = parser.parse_args()
    dataset = SimGraspNetDataset(args.data)
    scene = dataset.scene(dataset.meta["scenes"][args.scene])
    for name, obj in zip(scene.meta["object_names"], scene.objects):
        points = obj["labels"].points
        labelled = obj["view_graspness"].max(axis=1) > 0
        neighbours = cKDTree(points).query_ball_point(points, args.radius_m)
        share = [labelled[[j for j in n if j != i]].mean() for i, n in enumerate(neighbours) if labelled[i] and len(n) > 1]
        print(f"{name:20s} {len(points):4d} points, base rate {labelled.mean():.2f}, "
              f"labelled neighbours of a labelled point {np.mean(share) if share else float('nan'):.2f}")


if __name__ == "__main__":
    main()
