"""Does a checkpoint fit the views it was trained on, and would inference see that fit?

    python benchmarks/train_eval_loss_gap.py CKPT DATA N_VIEWS [--out results/.../loss_gap.json]

Computes the training losses (``simgraspnet.train.training_loss``, the shipped recipe's flags) of CKPT on
N_VIEWS views of DATA, evenly spread, three ways on the same points and the same view draws:
``train`` (train mode: BatchNorm batch statistics, dropout on, as the optimiser saw them), ``no_dropout``
(batch statistics, dropout off) and ``eval`` (running statistics, no dropout, as the policy runs). A fit that
shows in ``train`` but not in ``eval`` would point at BatchNorm statistics or dropout; equal losses say the
network is as (un)fitted at inference as in training. No gradients, weights unchanged.
"""
from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np
import torch

from grasp_bench.policies.neural.backbone import torch_threads
from grasp_bench.policies.neural.checkpoint import load_model
from _json_report import emit
from grasp_bench.simgraspnet.train import SimGraspNetDataset, TrainConfig, _spconv_cpu_backward, training_loss


def _model_in(mode: str, base: torch.nn.Module) -> torch.nn.Module:
    model = copy.deepcopy(base)
    model.train(mode != "eval")
    if mode == "no_dropout":
        for module in model.modules():
            if isinstance(module, torch.nn.Dropout):
                module.eval()
    return model


def loss_gap(ckpt: Path, data: Path, n_views: int, family: str) -> dict:
    """Mean loss parts per mode over ``n_views`` views of ``data`` (the recipe of the shipped cards)."""
    cfg = TrainConfig(model=family, num_points=15000, num_seeds=256, view_sampling="label", view_loss="softmax",
                      lattice_masks=True, balanced_score=True, graspness="instance").resolved()
    dataset = SimGraspNetDataset(data)
    base = load_model(ckpt, family=family)
    modes = ("train", "no_dropout", "eval")
    models = {m: _model_in(m, base) for m in modes}
    parts: dict = {m: [] for m in modes}
    views = np.linspace(0, len(dataset) - 1, n_views).round().astype(int)
    for index in views:
        for mode in modes:
            # one seed per view for all three modes: the same points, seeds and drawn label views
            rng, gen = np.random.default_rng(int(index)), torch.Generator().manual_seed(int(index))
            sample = dataset.sample(int(index), cfg.num_points, cfg.graspness, rng)
            with torch.no_grad(), _spconv_cpu_backward():
                parts[mode].append(training_loss(models[mode], sample, cfg, gen)[1])
    mean = {m: {k: float(np.mean([p[k] for p in ps])) for k in ps[0]} for m, ps in parts.items()}
    return {"checkpoint": str(ckpt), "data": str(data), "family": family, "views": [int(v) for v in views], "losses": mean}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("data", type=Path, help="a `grasp-bench dataset make` folder")
    ap.add_argument("views", type=int, help="views to score, evenly spread")
    ap.add_argument("--family", default="finegrasp", choices=("gsnet", "economicgrasp", "finegrasp"))
    ap.add_argument("--out", type=Path, help="write the JSON here as well as to stdout")
    args = ap.parse_args()
    for path, what in ((args.checkpoint, "checkpoint file"), (args.data / "dataset.json", "dataset (its dataset.json)")):
        if not path.is_file():
            raise SystemExit(f"no {what} at {path}: pass a trained checkpoint and a `grasp-bench dataset make` folder")
    if args.views < 1:
        raise SystemExit(f"views must be >= 1, got {args.views}")
    with torch_threads(1):  # spconv on CPU is only correct single-threaded
        result = loss_gap(args.checkpoint, args.data, args.views, args.family)
    emit(result, args.out)


if __name__ == "__main__":
    main()
