"""`grasp-bench dataset make` and `grasp-bench train` (hooked into the CLI's build_parser)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from grasp_bench.cli.args import choices_text, positive_int


def dataset_config(args):
    """The SceneDataConfig that ``dataset make`` builds from its parsed arguments."""
    from grasp_bench.simgraspnet.labels import LabelConfig
    from grasp_bench.simgraspnet.scenes import ExecutionModel, SceneDataConfig

    return SceneDataConfig(
        num_scenes=args.scenes, num_views=args.views, first_seed=args.seed, object_set=args.object_set,
        objects_per_scene=args.objects, noise_tier=args.noise, labels=LabelConfig(num_points=args.label_points),
        tripod_views=args.tripod_views, suite=args.suite or "",
        execution=None if args.graspnet_masks else ExecutionModel(), backend=args.backend,
    )


def _cmd_dataset_make(args) -> int:
    from grasp_bench.simgraspnet.scenes import make_dataset

    config = dataset_config(args)
    out = make_dataset(Path(args.out), config, progress=not args.quiet, jobs=args.jobs)
    print(f"wrote {config.num_scenes} scene(s) x {config.num_views} view(s) to {out}")
    return 0


def add_dataset_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``dataset make`` on ``subparsers``."""
    p = subparsers.add_parser("dataset", help="generate SimGraspNet training data (labels, scenes, views)")
    sub = p.add_subparsers(dest="dataset_command", required=True)
    m = sub.add_parser("make", help="settle piles, label them and render every view")
    m.add_argument("--out", required=True, help="dataset folder")
    m.add_argument("--scenes", type=int, default=1)
    m.add_argument("--views", type=int, default=256, help="camera poses per scene on the quarter sphere")
    m.add_argument("--seed", type=int, default=0, help="seed of scene 0")
    m.add_argument("--object-set", default="delicate")
    m.add_argument("--objects", type=int, default=5, help="objects per pile")
    m.add_argument("--noise", default="fast", help=f"depth noise tier: {choices_text('noise')} (default: fast)")
    m.add_argument("--label-points", type=int, default=512, help="label points per object")
    m.add_argument("--tripod-views", type=float, default=0.0,
                   help="share of the views drawn around the benchmark tripod (0-1; the rest on the quarter sphere)")
    m.add_argument("--suite", default=None, help="use this suite's own layouts (diagnostic overfit data only: "
                   "never train a shipped model on them)")
    m.add_argument("--backend", default="pybullet", help="physics engine that settles the piles: pybullet or "
                                                         "sapien (the sapien extra)")
    m.add_argument("--graspnet-masks", action="store_true",
                   help="GraspNet's gripper and table rule in the scene masks (the old labels; for ablations)")
    m.add_argument("--jobs", type=int, default=1, help="worker processes (labels, then scenes); a rerun "
                                                       "into the same --out keeps the scenes already made")
    m.add_argument("--quiet", action="store_true", help="no progress bars")
    m.set_defaults(func=_cmd_dataset_make)
    return p


def _cmd_train(args) -> int:
    from grasp_bench.simgraspnet.train import TrainConfig, train

    config = TrainConfig(
        model=args.model, epochs=args.epochs, steps=args.steps, batch_size=args.batch_size, lr=args.lr, graspness=args.graspness,
        num_points=args.num_points, num_seeds=args.num_seeds, seed=args.seed, schedule=args.schedule,
        device=args.device if args.device != "auto" else ("cuda" if _cuda() else "cpu"),
        view_sampling=args.view_sampling, balanced_score=args.balanced_score, lattice_masks=args.lattice_masks,
        view_loss=args.view_loss, table_negatives=args.table_negatives,
    )
    summary = train(args.data, args.out, config, resume=args.resume, progress=not args.quiet, max_steps=args.max_steps,
                    max_minutes=args.max_minutes, processes=args.processes, keep_epochs=args.keep_epochs,
                    save_every=args.save_every)
    print(json.dumps(summary, indent=2))
    return 0


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def add_train_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``train`` on ``subparsers``."""
    p = subparsers.add_parser("train", help="train GSNet / EconomicGrasp / FineGrasp on a SimGraspNet dataset")
    p.add_argument("--model", required=True, choices=("gsnet", "economicgrasp", "finegrasp"))
    p.add_argument("--data", required=True, help="folder from `grasp-bench dataset make`")
    p.add_argument("--out", required=True, help="checkpoint path (.tar or .safetensors); optimiser state and "
                                                "losses are written beside it")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--steps", type=int, default=None,
                   help="total optimiser steps instead of --epochs; the learning-rate schedule spans them")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--lr", type=float, default=None, help="default: the paper's (GSNet/ECO 1e-3, FineGrasp 8e-3)")
    p.add_argument("--schedule", choices=("exponential", "cosine", "warmup_cosine"), default=None,
                   help="default: the paper's (GSNet exponential, ECO cosine, FineGrasp 10 %% warm-up + cosine)")
    p.add_argument("--graspness", choices=("scene", "instance"), default="scene")
    p.add_argument("--num-points", type=int, default=20000, help="points per view (a few thousand on CPU)")
    p.add_argument("--num-seeds", type=int, default=1024, help="seeds per view (fewer on CPU)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--view-sampling", choices=("predicted", "label", "mixed"), default="predicted",
                   help="view the grasp heads train on: the network's (papers), drawn from the label views, or "
                        "either with even odds per labelled seed (TrainConfig.view_sampling)")
    p.add_argument("--view-loss", choices=("regression", "softmax"), default="regression",
                   help="view head loss: the papers' smooth-L1 regression of 300 view scores, or cross-entropy "
                        "of their softmax against the label view graspness (TrainConfig.view_loss)")
    p.add_argument("--lattice-masks", action="store_true",
                   help="mask each seed's grasp targets as the network expresses them (its camera template view "
                        "and 15-degree bin, at the seed), not as the object-frame label they were re-indexed from")
    p.add_argument("--table-negatives", action="store_true",
                   help="EconomicGrasp/FineGrasp: teach the score head 'no grasp' on seeds that lie on the table")
    p.add_argument("--balanced-score", action="store_true",
                   help="GSNet: weight label-grasp and empty cells equally in the score loss")
    p.add_argument("--processes", type=int, default=1,
                   help="CPU processes training one model data-parallel (torch.distributed, gloo); e.g. 2 on 2 cores")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda")
    p.add_argument("--resume", action="store_true", help="continue from --out and its .train_state.pt")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many optimiser steps")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="wall-clock budget: stop after the step that reaches it and save (resumable)")
    p.add_argument("--save-every", type=positive_int, default=100, metavar="STEPS",
                   help="also save the checkpoint and the resumable state every STEPS optimiser steps within an "
                        "epoch (default 100), so a killed run loses at most that many steps")
    p.add_argument("--keep-epochs", action="store_true",
                   help="also keep each epoch's checkpoint as OUT-STEM.stepN.SUFFIX (N: optimiser steps), to score "
                        "the learning curve afterwards")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_train)
    return p
