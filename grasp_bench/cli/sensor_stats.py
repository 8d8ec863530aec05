"""`grasp-bench sensor-stats DEPTH [--seg SEG]`: the depth-fidelity statistics of one frame
(``grasp_bench.sensors.fidelity``), for a simulated tier's output and a real camera's frame alike."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from grasp_bench.errors import ConfigError


def _read_image(path: Path, what: str) -> np.ndarray:
    if not path.is_file():
        raise ConfigError(f"{what} file not found: {path}")
    if path.suffix == ".npy":
        return np.load(path, allow_pickle=False)
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as data:
            if len(data.files) != 1:
                raise ConfigError(f"{path} holds {len(data.files)} arrays ({', '.join(data.files)}); save one")
            return data[data.files[0]]
    if path.suffix.lower() in (".png", ".tif", ".tiff"):
        from PIL import Image

        return np.asarray(Image.open(path))
    raise ConfigError(f"{what} {path}: read .npy, .npz, .png or .tif files")


def read_depth(path: Path, depth_scale: float) -> np.ndarray:
    """Depth in metres: float arrays are taken as metres, integer ones (a RealSense z16 frame, a 16-bit
    PNG) are multiplied by ``depth_scale``."""
    raw = _read_image(path, "depth")
    if raw.ndim != 2:
        raise ConfigError(f"depth {path} must be a single-channel H x W image, got shape {raw.shape}")
    depth = raw.astype(np.float32) * np.float32(depth_scale) if raw.dtype.kind in "ui" else raw.astype(np.float32)
    depth[~np.isfinite(depth)] = 0.0
    return depth


def _cmd_sensor_stats(args) -> int:
    from grasp_bench.sensors.fidelity import depth_statistics, format_statistics

    depth = read_depth(Path(args.depth), args.depth_scale)
    seg = None
    if args.seg:
        seg = _read_image(Path(args.seg), "segmentation")
        if seg.shape != depth.shape:
            raise ConfigError(f"segmentation {seg.shape} and depth {depth.shape} must have the same shape")
    stats = depth_statistics(depth, seg)
    print(json.dumps(stats, indent=2) if args.json else format_statistics(stats))
    return 0


def add_sensor_stats_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``sensor-stats`` on ``subparsers``."""
    p = subparsers.add_parser(
        "sensor-stats",
        help="depth-fidelity statistics of one frame: plane-fit RMS by depth band, residual autocorrelation, "
             "neighbour-equal share, holes near edges and elsewhere",
    )
    p.add_argument("depth", metavar="DEPTH", help="depth image: .npy/.npz (float metres or integer units) or "
                                                  "16-bit .png/.tif")
    p.add_argument("--seg", metavar="SEG", help="segmentation image of the same size (ids, -1 = background): "
                                                "adds per-segment valid shares")
    p.add_argument("--depth-scale", type=float, default=0.001,
                   help="metres per unit of an integer depth image (default: %(default)s, RealSense z16)")
    p.add_argument("--json", action="store_true", help="print the statistics as JSON")
    p.set_defaults(func=_cmd_sensor_stats)
    return p
