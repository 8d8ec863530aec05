"""Write what the robot will see for one scene: spec, depth, RGB, segmentation, camera, preview PNG."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from grasp_bench.errors import ConfigError


def depth_preview(depth: np.ndarray) -> np.ndarray:
    """H x W x 3 uint8 visualisation of a depth image: near = bright, no return = black."""
    valid = depth > 0
    out = np.zeros(depth.shape + (3,), np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth[valid], [1, 99])
        scale = np.clip((hi - depth) / max(hi - lo, 1e-6), 0, 1)
        out[..., 0] = (255 * scale).astype(np.uint8)
        out[..., 1] = (255 * scale**1.5).astype(np.uint8)
        out[..., 2] = (255 * (1 - scale) * 0.6).astype(np.uint8)
        out[~valid] = 0
    return out


def segmentation_preview(seg: np.ndarray) -> np.ndarray:
    """H x W x 3 uint8 with one colour per segment id (-1 black)."""
    rng = np.random.default_rng(7)
    palette = rng.integers(40, 255, size=(max(int(seg.max()) + 2, 2), 3)).astype(np.uint8)
    out = palette[np.clip(seg + 1, 0, None)]
    out[seg < 0] = 0
    return out


def write_scene_files(suite: str | None, scene: int, seed: int, noise: str | None, camera: str | None,
                      out: Path) -> list[Path]:
    """Build scene ``scene`` of ``suite`` under evaluation seed ``seed`` exactly as an evaluation
    would (same env, same seeds) and write its files into ``out``; returns the paths written.
    None for ``suite``, ``noise`` or ``camera``: the config tree's default."""
    import gymnasium as gym
    from PIL import Image

    from grasp_bench.config import resolve
    from grasp_bench.observation import Observation

    settings = resolve(suite=suite, noise=noise, camera=camera)
    noise, camera = settings.sensor.noise, settings.sensor.camera
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; pass a folder (it is created if missing)")
    env = gym.make("ClutterClear-Delicate-v0", config=settings.to_dict(), privileged=True)
    try:
        obs, info = env.reset(seed=seed, options={"scene": scene})
    finally:
        env.close()
    out.mkdir(parents=True, exist_ok=True)  # only once the scene is built: a failure leaves no empty folder
    frame = Observation.from_gym(obs, info["privileged"])
    truth = frame.privileged
    segmentation = truth["segmentation"]
    written = []

    def save(name: str, writer) -> None:
        path = out / name
        writer(path)
        written.append(path)

    save("scene.json", lambda p: p.write_text(json.dumps({
        "spec": info["scene"],
        "objects": {str(i): {"name": truth["object_names"][i], "segment_id": i + 1,
                             "T_world_object": np.round(truth["object_poses"][i], 9).tolist()}
                    for i in sorted(truth["object_names"])},
        "rejected_objects": info["rejected_objects"],
    }, indent=2)))
    save("camera.json", lambda p: p.write_text(json.dumps({
        "intrinsics": {k: getattr(frame.intrinsics, k) for k in ("width", "height", "fx", "fy", "cx", "cy")},
        "K": frame.intrinsics.K.tolist(),
        "T_world_camera": np.asarray(frame.T_world_camera).tolist(),
        "noise_tier": noise, "camera_preset": camera,
        "frames": "camera frame OpenCV (x right, y down, z forward); world z up, table top z = 0; metres",
    }, indent=2)))
    save("depth.npy", lambda p: np.save(p, frame.depth))
    save("segmentation.npy", lambda p: np.save(p, segmentation))
    save("rgb.png", lambda p: Image.fromarray(frame.rgb).save(p))
    preview = np.concatenate([frame.rgb, depth_preview(frame.depth), segmentation_preview(segmentation)], axis=1)
    save("preview.png", lambda p: Image.fromarray(preview).save(p))
    return written
