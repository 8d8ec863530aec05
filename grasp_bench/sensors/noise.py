"""D435 depth-noise tiers, applied to a rendered (ideal) depth image.

A tier is a name mapped to a function ``(depth, sensor_model, rng, params) -> depth``; :data:`NOISE_TIERS`
lists them. ``ideal`` returns the rendered depth. ``fast`` is the analytic single-view model of
``research/depth_sim.md`` §6 (Isaac-Sim-like disparity noise plus simkinect-like lateral jitter, with
the D4 stereo geometry). ``fast_correlated`` / ``fast_correlated_noisy`` (``correlated.py``) add smooth
error, per-material holes and a named unit's noise level; ``stereo`` (``stereo.py``: IR pattern + SGBM)
renders the scene itself, so :class:`~grasp_bench.sensors.camera.D435Camera` runs it.
``sapien_stereo`` (:data:`BACKEND_TIERS`) is SAPIEN's own active-stereo sensor, rendered by the SAPIEN backend
(``sim/sapien_stereo.py``, GPU only); ``sensor.noise`` accepts it with ``physics.backend=sapien``.

All randomness comes from the caller's ``np.random.Generator``, so one seed reproduces a frame bit for bit.
Depth is float32 metres along the optical axis; 0 means "no return" on input and on output.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from scipy.ndimage import maximum_filter1d

from grasp_bench.errors import ConfigError
from grasp_bench.sensors.intrinsics import SensorModel

__all__ = ["BACKEND_TIERS", "MATERIAL_TIERS", "NOISE_TIERS", "SCENE_TIERS", "SENSOR_TIERS", "D435NoiseParams",
           "apply_noise", "check_sensor_tier", "check_tier", "check_tier_backend", "disparity_to_depth",
           "stereo_geometry_masks"]


@dataclass(frozen=True)
class D435NoiseParams:
    """Parameters of the ``fast`` tier. Pixel quantities are in stereo (IR imager) pixels."""

    subpixel_px: float = 0.09
    """Std of the disparity error, px. Intel quotes ~0.08 (can be as low as 0.032, librealsense#3904); a real
    D435-class frame measured in research/depth_sim.md §5 fits 0.09-0.10. Gives RMS_z = z^2 s / (f B)."""
    lateral_jitter_px: float = 0.5
    """Std of the Gaussian per-pixel resampling shift, px (simkinect's "Gaussian shifts"); bilinear
    resampling across depth steps produces flying pixels."""
    disparity_quant_px: float = 1.0 / 32.0
    """Disparity resolution, px: the D4 ASIC reports 1/32 px subpixel steps (depth_sim.md §6 step 3)."""
    depth_quant_m: float = 0.001
    """Output depth unit, m: the default z16 stream has a 1 mm depth scale. 0 disables."""
    edge_dropout_prob: float = 0.4
    """Probability that a pixel in the band on the left side of a foreground edge returns nothing
    (depth_sim.md §6 step 6, p ~ 0.3-0.5; the real sample's holes are left-side crescents, §5)."""
    edge_jump_m: float = 0.005
    """Depth step between neighbouring pixels (3 x 3 Sobel estimate) that counts as an edge, m."""
    occlusion_holes: bool = True
    """Return nothing where the right imager cannot see the surface (the occlusion crescent left of a
    foreground object, width f B (1/z_fg - 1/z_bg) px), as the D4's left-right check does."""
    max_range_m: float = 10.0
    """Farthest depth returned, m (SAPIEN's D435 preset clips at 10 m)."""

    def __post_init__(self) -> None:
        non_negative = ("subpixel_px", "lateral_jitter_px", "disparity_quant_px", "depth_quant_m", "edge_jump_m")
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"D435NoiseParams.{name} must be a finite number >= 0, got {value!r}")
        if not 0.0 <= self.edge_dropout_prob <= 1.0:
            raise ConfigError(
                f"D435NoiseParams.edge_dropout_prob must lie in [0, 1], got {self.edge_dropout_prob!r}"
            )
        if not self.max_range_m > 0:
            raise ConfigError(f"D435NoiseParams.max_range_m must be positive, got {self.max_range_m!r}")


def _ideal(depth: np.ndarray, sensor: SensorModel, rng: np.random.Generator, params: D435NoiseParams, material=None):
    return depth.copy()


def stereo_geometry_masks(depth: np.ndarray, sensor: SensorModel, occlusion: bool = True):
    """Pixels the stereo pair cannot measure, from a clean depth image (0 = no return).

    Returns ``(left_band, occluded)``, two H x W bool arrays. Each pixel is mapped to the column r at which
    the right IR imager sees it, in stereo pixels: r = f_s ((u - cx) / fx - (x_ir + B) / z) + cx_s, which
    is u - d for a depth image taken in the left imager's frame. ``left_band``: r < 0, the point is left
    of the right imager's field of view (the D4's invalid band, f B / Z px wide in the IR image).
    ``occluded``: a pixel further right maps at or left of r, i.e. something nearer hides the point from
    the right imager (the crescent left of foreground objects).
    """
    intr = sensor.intrinsics
    h, w = depth.shape
    valid = depth > 0
    inv_z = np.zeros_like(depth)
    np.divide(np.float32(1.0), depth, out=inv_z, where=valid)
    step = sensor.stereo_focal_px / intr.fx  # stereo pixels per output pixel
    column = (np.arange(w, dtype=np.float32) - np.float32(intr.cx)) * np.float32(step)
    column += np.float32(sensor.stereo_cx)
    right_offset_px_m = np.float32(sensor.stereo_focal_px * (sensor.ir_offset_x_m + sensor.baseline_m))
    r = column[None, :] - right_offset_px_m * inv_z
    left_band = valid & (r < 0)
    if not occlusion:
        return left_band, np.zeros_like(valid)
    # Smallest r strictly to the right of each pixel (a running minimum from the right-hand edge).
    suffix_min = np.minimum.accumulate(r[:, ::-1], axis=1)[:, ::-1]
    right_min = np.empty_like(r)
    right_min[:, :-1] = suffix_min[:, 1:]
    right_min[:, -1] = np.inf
    # Half an output pixel of slack, so that steep but continuous surfaces are not flagged.
    occluded = valid & (right_min < r + np.float32(0.5 * step))
    return left_band, occluded


def _left_edge_band(depth: np.ndarray, params: D435NoiseParams) -> np.ndarray:
    """Pixels within 1 px of a depth edge on its left (far) side: where depth falls going right."""
    z = np.where(depth > 0, depth, np.float32(params.max_range_m))  # no return reads as far away
    p = np.pad(z, 1, mode="edge")
    # 3 x 3 Sobel, divided by 4 so that a step of h between neighbours reads h.
    dx = p[:, 2:] - p[:, :-2]
    gx = (dx[:-2] + 2.0 * dx[1:-1] + dx[2:]) * np.float32(0.25)
    dy = p[2:, :] - p[:-2, :]
    gy = (dy[:, :-2] + 2.0 * dy[:, 1:-1] + dy[:, 2:]) * np.float32(0.25)
    edge = (gx * gx + gy * gy > np.float32(params.edge_jump_m**2)) & (gx < 0)
    # Dilate by one pixel (3 x 3), separably.
    band = edge.copy()
    band[:, 1:] |= edge[:, :-1]
    band[:, :-1] |= edge[:, 1:]
    grown = band.copy()
    grown[1:] |= band[:-1]
    grown[:-1] |= band[1:]
    return grown


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """Grow a boolean mask by ``radius`` pixels (a square structuring element), separably."""
    size = 2 * radius + 1
    grown = maximum_filter1d(mask.view(np.uint8), size, axis=1, mode="constant")
    return maximum_filter1d(grown, size, axis=0, mode="constant").view(bool)


def _lateral_jitter(
    depth: np.ndarray,
    disparity: np.ndarray,
    sigma_px: float,
    rng: np.random.Generator,
    fb: np.float32,
    smooth_tol_m: float = 1e-4,
):
    """Gaussian-shift resampling (simkinect's "Gaussian shifts"): each pixel reads the depth bilinearly at
    its own position plus an N(0, sigma_px) shift per axis.

    Returns ``(disparity, extra_var)``. Where the depth is locally linear the bilinear read is exactly
    z + grad(z) . shift, a Gaussian with variance sigma^2 |grad d|^2 in disparity; there the shift is not
    drawn but returned as ``extra_var`` (px^2) for the caller to add to the axial noise, which is the same
    distribution at a fraction of the cost. Within a few pixels of a depth edge, a no-return pixel or the
    image border, the shifts are drawn and the depth resampled, which is what makes flying pixels. No-return
    neighbours are left out of the interpolation; a pixel whose valid neighbours carry less than half the
    weight returns nothing. Shifts are clipped at 4 sigma.
    """
    h, w = depth.shape
    clip = 4.0 * sigma_px
    radius = int(math.ceil(clip + 0.5))
    p = np.pad(depth, 1, mode="edge")
    two_z = depth + depth
    rough = np.abs(p[1:-1, 2:] + p[1:-1, :-2] - two_z) > smooth_tol_m
    rough |= np.abs(p[2:, 1:-1] + p[:-2, 1:-1] - two_z) > smooth_tol_m
    rough |= depth <= 0
    exact = _dilate(rough, radius)
    exact[:radius] = True
    exact[-radius:] = True
    exact[:, :radius] = True
    exact[:, -radius:] = True

    pd = np.pad(disparity, 1, mode="edge")
    gx = (pd[1:-1, 2:] - pd[1:-1, :-2]) * np.float32(0.5)
    gy = (pd[2:, 1:-1] - pd[:-2, 1:-1]) * np.float32(0.5)
    extra_var = gx * gx
    extra_var += gy * gy
    extra_var *= np.float32(sigma_px * sigma_px)
    extra_var[exact] = 0.0

    index = np.flatnonzero(exact)
    shift = rng.standard_normal((2, index.size), dtype=np.float32)
    shift *= np.float32(sigma_px)
    np.clip(shift, -clip, clip, out=shift)
    x = (index % w).astype(np.float32) + shift[0]
    y = (index // w).astype(np.float32) + shift[1]
    np.clip(x, 0, w - 1, out=x)
    np.clip(y, 0, h - 1, out=y)
    x0 = np.minimum(np.floor(x), w - 2)
    y0 = np.minimum(np.floor(y), h - 2)
    ax = x - x0
    ay = y - y0
    i00 = y0.astype(np.intp) * w + x0.astype(np.intp)
    flat = depth.ravel()
    z00, z01, z10, z11 = flat[i00], flat[i00 + 1], flat[i00 + w], flat[i00 + (w + 1)]
    bx = 1.0 - ax
    by = 1.0 - ay
    w00, w01, w10, w11 = bx * by, ax * by, bx * ay, ax * ay
    num = w00 * z00 + w01 * z01 + w10 * z10 + w11 * z11
    den = w00 * (z00 > 0) + w01 * (z01 > 0) + w10 * (z10 > 0) + w11 * (z11 > 0)
    resampled_d = np.zeros_like(num)
    np.divide(fb * den, num, out=resampled_d, where=(den >= 0.5) & (num > 0))
    out = disparity.copy()
    out.ravel()[index] = resampled_d
    return out, extra_var


def _fast(depth: np.ndarray, sensor: SensorModel, rng: np.random.Generator, params: D435NoiseParams, material=None):
    # Which pixels the stereo pair cannot see at all is geometry: decide it on the clean depth.
    band, occluded = stereo_geometry_masks(depth, sensor, occlusion=params.occlusion_holes)
    invalid = band | occluded
    if params.edge_dropout_prob > 0:
        edge = _left_edge_band(depth, params)
        candidates = np.flatnonzero(edge & (depth > 0))
        drop = rng.random(candidates.size) < params.edge_dropout_prob
        invalid.ravel()[candidates[drop]] = True

    # Noise lives in disparity d = f B / z (Intel tuning guide: RMS_z = z^2 s / (f B)).
    fb = np.float32(sensor.stereo_focal_px * sensor.baseline_m)
    d = np.zeros_like(depth)
    np.divide(fb, depth, out=d, where=depth > 0)
    noise = rng.standard_normal(depth.shape, dtype=np.float32)
    # Lateral: the matcher's window position wobbles by a fraction of an IR pixel.
    sigma_out_px = params.lateral_jitter_px * sensor.intrinsics.fx / sensor.stereo_focal_px
    if sigma_out_px > 0:
        d, extra_var = _lateral_jitter(depth, d, sigma_out_px, rng, fb)
        extra_var += np.float32(params.subpixel_px**2)
        noise *= np.sqrt(extra_var)
    else:
        noise *= np.float32(params.subpixel_px)
    valid = d > 0
    d += noise
    if params.disparity_quant_px > 0:
        q = np.float32(params.disparity_quant_px)
        d /= q
        np.round(d, out=d)
        d *= q
    return disparity_to_depth(d, valid & ~invalid, sensor, params, quantise_disparity=False)


def disparity_to_depth(
    d: np.ndarray, valid: np.ndarray, sensor: SensorModel, params: D435NoiseParams, quantise_disparity: bool = True
) -> np.ndarray:
    """Depth (m, 0 = no return) from a noisy disparity image ``d`` (stereo px) where ``valid``: the
    disparity quantised to ``params.disparity_quant_px`` (unless ``quantise_disparity`` is False, i.e.
    done already), Min-Z (d <= max_disparity_px) and range cut, depth rounded to ``params.depth_quant_m``."""
    if quantise_disparity and params.disparity_quant_px > 0:
        q = np.float32(params.disparity_quant_px)
        d = d / q
        np.round(d, out=d)
        d *= q
    fb = np.float32(sensor.stereo_focal_px * sensor.baseline_m)
    # d > d_max is nearer than Min-Z = f B / d_max; d <= 0 is beyond any range.
    valid = valid & (d > 0)
    valid &= d <= np.float32(sensor.max_disparity_px)
    out = np.zeros_like(d)
    np.divide(fb, d, out=out, where=valid)
    if params.depth_quant_m > 0:
        qz = np.float32(params.depth_quant_m)
        out /= qz
        np.round(out, out=out)
        out *= qz
    out[out > np.float32(params.max_range_m)] = 0.0
    return out


def _correlated_tier(unit: str) -> Callable:
    """The ``fast_correlated`` model for one D435 unit preset (``correlated.D435_UNITS``), imported on use."""

    def tier(depth, sensor, rng, params, material=None):
        from grasp_bench.sensors.correlated import D435_UNITS, correlated_noise

        return correlated_noise(depth, sensor, rng, params, D435_UNITS[unit], material)

    return tier


def _stereo(depth, sensor, rng, params, material=None):
    raise ConfigError(
        "the 'stereo' tier renders its own IR images from the scene, so it cannot be applied to a depth "
        "image; capture with D435Camera(noise_tier='stereo') (grasp_bench.sensors.stereo)"
    )


_TIERS: MappingProxyType[str, Callable] = MappingProxyType({
    "ideal": _ideal,
    "fast": _fast,
    # Issue 17: smooth error, per-material holes, and the noise level of a named unit.
    "fast_correlated": _correlated_tier("anygrasp_sample"),
    "fast_correlated_noisy": _correlated_tier("noisy_unit"),
    "stereo": _stereo,
})

SCENE_TIERS: frozenset[str] = frozenset({"stereo"})
"""Tiers that render the scene themselves (D435Camera handles them) instead of noising a depth image."""
MATERIAL_TIERS: frozenset[str] = frozenset({"fast_correlated", "fast_correlated_noisy", "stereo"})
"""Tiers that read the per-pixel IR material (``materials``)."""

NOISE_TIERS: tuple[str, ...] = tuple(_TIERS)
"""Names accepted by :func:`apply_noise`."""


BACKEND_TIERS: Mapping[str, str] = MappingProxyType({"sapien_stereo": "sapien"})
"""Tiers rendered by a physics backend's own sensor, not by D435Camera, with the backend each needs
(``sapien_stereo``: SAPIEN's active-stereo sensor, GPU only; ``sim/sapien_stereo.py``)."""

SENSOR_TIERS: tuple[str, ...] = NOISE_TIERS + tuple(BACKEND_TIERS)
"""Names accepted as ``sensor.noise``."""


def check_tier(tier: str) -> None:
    """Raise ConfigError unless ``tier`` is one of :data:`NOISE_TIERS`."""
    if isinstance(tier, str) and tier in BACKEND_TIERS:
        raise ConfigError(
            f"noise tier {tier!r} is rendered by the {BACKEND_TIERS[tier]} backend's own sensor "
            f"(grasp_bench.sim.{tier}), not by D435Camera's ray caster or apply_noise; "
            f"use one of: {', '.join(NOISE_TIERS)}"
        )
    if not isinstance(tier, str) or tier not in _TIERS:
        raise ConfigError(f"unknown noise tier {tier!r}; choose one of: {', '.join(SENSOR_TIERS)}")


def check_sensor_tier(tier: str) -> None:
    """Raise ConfigError unless ``tier`` is one of :data:`SENSOR_TIERS`."""
    if not (isinstance(tier, str) and tier in BACKEND_TIERS):
        check_tier(tier)


def check_tier_backend(tier: str, backend: str) -> None:
    """Raise ConfigError when ``tier`` needs a physics backend other than ``backend``."""
    needed = BACKEND_TIERS.get(tier)
    if needed is not None and backend != needed:
        raise ConfigError(
            f"noise={tier} needs physics.backend={needed}, got physics.backend={backend}; set "
            f"physics.backend={needed} (backend={needed}), or use noise=stereo for our CPU active-stereo model"
        )


def apply_noise(
    depth: np.ndarray,
    sensor_model: SensorModel,
    tier: str,
    rng: np.random.Generator,
    params: D435NoiseParams = D435NoiseParams(),
    material: np.ndarray | None = None,
) -> np.ndarray:
    """The depth image ``sensor_model`` would report for the ideal ``depth`` (H x W metres, 0 = no return),
    under noise tier ``tier``. Returns a new float32 array; 0 stays "no return". ``material``: H x W uint8
    index into ``materials.IR_MATERIAL_NAMES`` (the tiers in :data:`MATERIAL_TIERS` read it; None: all
    matte)."""
    check_tier(tier)
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(
            f"apply_noise needs a numpy Generator, got {type(rng).__name__}; pass np.random.default_rng(seed)"
        )
    depth = np.asarray(depth)
    intr = sensor_model.intrinsics
    if depth.shape != (intr.height, intr.width):
        raise ConfigError(
            f"depth image is {depth.shape} but the sensor model's image is {(intr.height, intr.width)}; "
            "render with the same intrinsics"
        )
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    if not np.all(np.isfinite(depth)) or np.any(depth < 0):
        raise ConfigError("depth must be finite and >= 0 (0 = no return); replace inf/NaN misses with 0")
    if material is not None:
        material = np.asarray(material)
        if material.shape != depth.shape or material.dtype != np.uint8:
            raise ConfigError(f"material must be an H x W uint8 index map like the depth {depth.shape}, got "
                              f"{material.dtype} {material.shape}; build it with materials.material_index_map")
    return _TIERS[tier](depth, sensor_model, rng, params, material)
