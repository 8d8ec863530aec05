"""Neural grasp policies on CPU: GSNet, EconomicGrasp and FineGrasp with their official weights.

* ``backbone``: MinkUNet14D on spconv 2.x (MinkowskiEngine kernels convert exactly);
* ``ops``: furthest point sampling and the first-k cylinder query without CUDA;
* ``models``: the three networks with the official module names, and their decode;
* ``checkpoint``: reading official and grasp-bench checkpoints, :func:`checkpoint_info`;
* ``policy``: the Policy plug-ins ``gsnet``, ``economicgrasp`` and ``finegrasp``.

Nothing heavy is imported here: the names below load their module (torch, spconv) on first use.
"""

from __future__ import annotations

import importlib

__all__ = [
    "CheckpointReport",
    "EconomicGraspPolicy",
    "FineGraspPolicy",
    "GSNetPolicy",
    "build_model",
    "checkpoint_info",
    "format_report",
    "load_model",
    "save_checkpoint",
]

_WHERE = {
    "CheckpointReport": "checkpoint",
    "checkpoint_info": "checkpoint",
    "format_report": "checkpoint",
    "load_model": "checkpoint",
    "save_checkpoint": "checkpoint",
    "build_model": "models",
    "GSNetPolicy": "policy",
    "EconomicGraspPolicy": "policy",
    "FineGraspPolicy": "policy",
}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
