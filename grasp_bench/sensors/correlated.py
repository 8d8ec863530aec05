"""The ``fast_correlated`` tiers: the ``fast`` model with spatially correlated disparity error, per-unit
noise levels and per-material holes.

Real D435 depth error is smooth over many pixels: after a plane fit a real table shows mm-sized blobs
spanning tens of pixels (issue 17, from real frames), because the matcher aggregates cost over a window
and the SGM paths carry a smoothness penalty. Here the disparity error is the sum of

* a smooth part: a seeded Gaussian random field (:func:`correlated_field`) whose autocorrelation is
  exp(-(r / l)^2), ``l`` = :attr:`D435UnitNoise.correlation_length_px`, carrying
  :attr:`D435UnitNoise.correlated_share` of the variance;
* a white part with the rest, plus the lateral-jitter variance of the ``fast`` tier and each material's
  extra noise (``materials.IRMaterial.extra_noise_px``), added in quadrature.

Holes away from edges come in patches: a second field, thresholded per material so that a share
``IRMaterial.dropout_prob`` of its pixels returns nothing. Geometry (left band, occlusion crescent, edge
dropout, Min-Z) and quantisation are the ``fast`` tier's.

Unit presets (:data:`D435_UNITS`) name which D435 they model; the registered tiers pick one each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from scipy.ndimage import gaussian_filter
from scipy.special import ndtri

from grasp_bench.errors import ConfigError
from grasp_bench.sensors.intrinsics import SensorModel
from grasp_bench.sensors.materials import IR_MATERIAL_NAMES, material_table
from grasp_bench.sensors import noise as _noise

__all__ = ["D435_UNITS", "D435UnitNoise", "correlated_field", "correlated_noise"]


@dataclass(frozen=True)
class D435UnitNoise:
    """How noisy one D435 unit is, in stereo (IR imager) pixels."""

    name: str
    """What the preset models."""
    subpixel_px: float
    """Raw std of the disparity error, px, before any plane fit (Intel: RMS_z = z^2 s / (f B))."""
    correlated_share: float = 0.7
    """Share of the disparity error variance in the smooth part, 0-1."""
    correlation_length_px: float = 12.0
    """Lag, px, at which the smooth part's autocorrelation falls to 1/e. About a 7 x 7 matching block plus
    the SGM smoothing it drags along; set by hand to issue 17's "blobs spanning tens of pixels"."""
    hole_patch_px: float = 8.0
    """Correlation length of the hole patches away from edges, px."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.subpixel_px) and self.subpixel_px >= 0):
            raise ConfigError(f"D435UnitNoise.subpixel_px must be >= 0, got {self.subpixel_px!r}")
        if not 0.0 <= self.correlated_share <= 1.0:
            raise ConfigError(f"D435UnitNoise.correlated_share must lie in [0, 1], got {self.correlated_share!r}")
        for name in ("correlation_length_px", "hole_patch_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"D435UnitNoise.{name} must be positive, got {value!r}")


# Intel's subpixel figures are plane-fit RMS (the Depth Quality Tool fits a plane, then takes the RMS), and
# a fit absorbs part of a smooth error: with the default share and length, a 40 x 40 px quadratic fit
# (research/depth_sim.md §5's method, sensors/fidelity.py) keeps 0.81 of the raw std (measured in
# results/sensor_fidelity.md). Each preset's raw std is its quoted figure / 0.81.
_FIT_KEEPS = 0.81
D435_UNITS = MappingProxyType({
    # librealsense#3904 (agrunnet, Intel): subpixel "could in principle be as low as 0.032".
    "best_case": D435UnitNoise("best_case", subpixel_px=round(0.032 / _FIT_KEEPS, 3)),
    # Intel's stated typical subpixel, ~0.08 (librealsense#3904; Intel tuning guide).
    "intel_typical": D435UnitNoise("intel_typical", subpixel_px=round(0.08 / _FIT_KEEPS, 3)),
    # The real AnyGrasp RealSense frames of research/depth_sim.md §5 fit s_eff ~ 0.09-0.10.
    "anygrasp_sample": D435UnitNoise("anygrasp_sample", subpixel_px=round(0.095 / _FIT_KEEPS, 3)),
    # Issue 17: another real D435 frame at ~0.5 m is "well above" the AnyGrasp sample; no number was
    # given, so this is a stress setting (twice Intel's typical), not a measurement.
    "noisy_unit": D435UnitNoise("noisy_unit", subpixel_px=round(0.16 / _FIT_KEEPS, 3)),
})
"""Unit presets by name."""


def _gather_lerp(n: int, stride: int, offset: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower coarse-node index and weight of the upper node for pixels 0..n-1 of a grid of the given
    stride whose node ``offset`` sits on pixel 0."""
    pos = np.arange(n, dtype=np.float64) / stride + offset
    lower = np.floor(pos).astype(np.intp)
    return lower, (pos - lower).astype(np.float32)


def correlated_field(shape: tuple[int, int], length_px: float, rng: np.random.Generator) -> np.ndarray:
    """An H x W float32 zero-mean, unit-variance Gaussian random field with autocorrelation
    ~ exp(-(r / length_px)^2), drawn from ``rng``.

    White noise convolved with a Gaussian of std sigma = length_px / 2 has that autocorrelation (two such
    kernels convolve to a Gaussian of variance 2 sigma^2). To keep it cheap the convolution runs on a
    grid of stride ~ sigma / 2 px (``scipy.ndimage.gaussian_filter``, periodic, on a grid with a margin
    wider than the kernel so no wrap reaches the image) and the result is interpolated bilinearly; at a
    stride of sigma / 2 neighbouring nodes correlate at 0.94, so interpolation loses < 6% of the variance.
    """
    h, w = shape
    sigma = 0.5 * float(length_px)
    stride = max(1, int(round(sigma / 2)))
    sigma_c = sigma / stride
    radius = int(4.0 * sigma_c + 0.5)  # gaussian_filter's own truncation (truncate = 4)
    margin = radius + 1
    ny, nx = (h - 1) // stride + 2 + 2 * margin, (w - 1) // stride + 2 + 2 * margin
    coarse = rng.standard_normal((ny, nx), dtype=np.float32)
    coarse = gaussian_filter(coarse, sigma_c, mode="wrap", truncate=4.0)
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma_c) ** 2)
    k /= k.sum()
    coarse *= np.float32(1.0 / float((k * k).sum()))  # 2-D std of the filtered noise is sum(k^2)
    y0, ay = _gather_lerp(h, stride, margin)
    x0, ax = _gather_lerp(w, stride, margin)
    rows = coarse[y0] * (1.0 - ay)[:, None] + coarse[y0 + 1] * ay[:, None]
    return np.ascontiguousarray(rows[:, x0] * (1.0 - ax) + rows[:, x0 + 1] * ax)


def correlated_noise(
    depth: np.ndarray,
    sensor: SensorModel,
    rng: np.random.Generator,
    params: _noise.D435NoiseParams,
    unit: D435UnitNoise,
    material: np.ndarray | None = None,
) -> np.ndarray:
    """The correlated tier for ``unit``; ``material``: H x W uint8 index into ``IR_MATERIAL_NAMES``
    (None: everything ``matte``). ``params`` gives geometry, jitter and quantisation (its
    ``subpixel_px`` is replaced by the unit's)."""
    if material is None:
        material = np.zeros(depth.shape, np.uint8)
        material[:] = IR_MATERIAL_NAMES.index("matte")
    band, occluded = _noise.stereo_geometry_masks(depth, sensor, occlusion=params.occlusion_holes)
    invalid = band | occluded
    if params.edge_dropout_prob > 0:
        edge = _noise._left_edge_band(depth, params)
        candidates = np.flatnonzero(edge & (depth > 0))
        drop = rng.random(candidates.size) < params.edge_dropout_prob
        invalid.ravel()[candidates[drop]] = True
    # Patches of no return away from edges, per material: a smooth field above its (1 - p) quantile.
    threshold = ndtri(1.0 - np.clip(material_table("dropout_prob"), 1e-9, 1.0)).astype(np.float32)
    holes = correlated_field(depth.shape, unit.hole_patch_px, rng)
    invalid |= holes > threshold[material]

    fb = np.float32(sensor.stereo_focal_px * sensor.baseline_m)
    d = np.zeros_like(depth)
    np.divide(fb, depth, out=d, where=depth > 0)
    extra = material_table("extra_noise_px")[material]
    white_var = extra * extra
    white_var += np.float32(unit.subpixel_px**2 * (1.0 - unit.correlated_share))
    sigma_out_px = params.lateral_jitter_px * sensor.intrinsics.fx / sensor.stereo_focal_px
    if sigma_out_px > 0:
        d, jitter_var = _noise._lateral_jitter(depth, d, sigma_out_px, rng, fb)
        white_var += jitter_var
    valid = d > 0
    noise = rng.standard_normal(depth.shape, dtype=np.float32)
    noise *= np.sqrt(white_var)
    smooth = correlated_field(depth.shape, unit.correlation_length_px * sensor.intrinsics.fx
                              / sensor.stereo_focal_px, rng)
    smooth *= np.float32(unit.subpixel_px * math.sqrt(unit.correlated_share))
    d += noise
    d += smooth
    return _noise.disparity_to_depth(d, valid & ~invalid, sensor, params)
