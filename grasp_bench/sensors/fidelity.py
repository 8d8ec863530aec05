"""Depth-sensor fidelity statistics: the same numbers for a simulated tier and a real frame.

The metrics are those of research/depth_sim.md §5 (measured there on real RealSense frames):

* plane-fit RMS by depth band: quadratic fits z(u, v) over square patches that hold one smooth surface;
* the fit residuals' autocorrelation at horizontal lags of 1, 2, 4 and 8 px (real error is smooth);
* the share of horizontally neighbouring valid pixels that report the same depth (quantisation);
* the invalid share within ``edge_px`` of a depth edge and elsewhere (the left invalid band is measured
  apart, as its width, and left out of both);
* with a segmentation, each segment's valid share.

Input is any depth image in metres (0 = no return); nothing here needs the intrinsics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter

__all__ = ["FidelityConfig", "depth_statistics", "format_statistics"]


@dataclass(frozen=True)
class FidelityConfig:
    """How the statistics are taken."""

    patch_px: int = 40
    """Side of the square patches of the plane fits, px (depth_sim.md §5 used 40 x 40)."""
    min_patch_valid: float = 0.95
    """Share of a patch's pixels that must be valid for it to be fitted."""
    edge_jump_m: float = 0.01
    """Depth step between neighbouring pixels that counts as a depth edge, m."""
    edge_px: int = 3
    """Half-width of the band around depth edges, px (depth_sim.md §5: within 3 px)."""
    band_m: float = 0.05
    """Width of the depth bands of the plane-fit table, m."""
    lags_px: tuple[int, ...] = (1, 2, 4, 8)


def _fill_rows(depth: np.ndarray) -> np.ndarray:
    """Each invalid pixel takes the last valid value to its left in its row (the row's first valid value
    before it), so holes neither make nor hide depth edges."""
    valid = depth > 0
    idx = np.where(valid, np.arange(depth.shape[1])[None, :], 0)
    np.maximum.accumulate(idx, axis=1, out=idx)
    filled = np.take_along_axis(depth, idx, axis=1)
    first = np.argmax(valid, axis=1)
    lead = np.arange(depth.shape[1])[None, :] < first[:, None]
    filled = np.where(lead, depth[np.arange(depth.shape[0]), first][:, None], filled)
    return filled


def _edges(depth: np.ndarray, segmentation: np.ndarray | None, cfg: FidelityConfig) -> np.ndarray:
    """Pixels within ``edge_px`` of a depth edge (of the segmentation's boundaries too, when given)."""
    z = _fill_rows(depth)
    edge = np.zeros(depth.shape, bool)
    jump = np.abs(np.diff(z, axis=1)) > cfg.edge_jump_m
    edge[:, 1:] |= jump
    edge[:, :-1] |= jump
    jump = np.abs(np.diff(z, axis=0)) > cfg.edge_jump_m
    edge[1:] |= jump
    edge[:-1] |= jump
    if segmentation is not None:
        b = segmentation[:, 1:] != segmentation[:, :-1]
        edge[:, 1:] |= b
        edge[:, :-1] |= b
        b = segmentation[1:] != segmentation[:-1]
        edge[1:] |= b
        edge[:-1] |= b
    return maximum_filter(edge, size=2 * cfg.edge_px + 1, mode="constant")


def _left_band_px(depth: np.ndarray) -> int:
    """Width of the invalid band along the left border: leading columns in which most rows return nothing."""
    col_valid = (depth > 0).mean(axis=0)
    good = np.flatnonzero(col_valid > 0.5)
    return int(good[0]) if good.size else depth.shape[1]


def _patch_fits(depth, segmentation, near_edge, cfg):
    """Quadratic fits over the clean patches: (median depth, rms, residual image, valid mask) per patch."""
    p = cfg.patch_px
    h, w = depth.shape
    v, u = np.mgrid[0:p, 0:p].astype(np.float64)
    u, v = (u - p / 2) / p, (v - p / 2) / p
    design = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1).reshape(-1, 6)
    out = []
    for y in range(0, h - p + 1, p):
        for x in range(0, w - p + 1, p):
            z = depth[y:y + p, x:x + p].astype(np.float64)
            ok = z > 0
            if ok.mean() < cfg.min_patch_valid or near_edge[y:y + p, x:x + p].any():
                continue
            if segmentation is not None and np.unique(segmentation[y:y + p, x:x + p]).size > 1:
                continue
            m = ok.ravel()
            coef, *_ = np.linalg.lstsq(design[m], z.ravel()[m], rcond=None)
            res = np.where(ok, z - (design @ coef).reshape(p, p), 0.0)
            out.append((float(np.median(z[ok])), float(np.sqrt(np.mean(res[ok] ** 2))), res, ok))
    return out


def depth_statistics(depth: np.ndarray, segmentation: np.ndarray | None = None,
                     config: FidelityConfig = FidelityConfig()) -> dict:
    """The fidelity statistics of one depth image (H x W metres, 0 = no return), as a JSON-able dict;
    ``segmentation``: H x W int ids (-1 = background), optional."""
    depth = np.asarray(depth, dtype=np.float32)
    if segmentation is not None:
        segmentation = np.asarray(segmentation)
        if segmentation.shape != depth.shape:
            raise ValueError(f"segmentation {segmentation.shape} and depth {depth.shape} differ in shape")
    valid = depth > 0
    band = _left_band_px(depth)
    near_edge = _edges(depth, segmentation, config)
    inside = np.ones(depth.shape, bool)
    inside[:, :band] = False
    if segmentation is not None:
        inside &= segmentation >= 0  # nothing to see beyond the scene
    fits = _patch_fits(depth, segmentation, near_edge, config)

    bands: dict[str, dict] = {}
    for z, rms, _, _ in fits:
        lo = np.floor(z / config.band_m) * config.band_m
        key = f"{lo:.2f}-{lo + config.band_m:.2f}"
        bands.setdefault(key, {"depth_m": [], "rms_mm": []})
        bands[key]["depth_m"].append(z)
        bands[key]["rms_mm"].append(1000 * rms)
    plane = {k: {"patches": len(b["rms_mm"]), "median_depth_m": round(float(np.median(b["depth_m"])), 4),
                 "median_rms_mm": round(float(np.median(b["rms_mm"])), 3)} for k, b in sorted(bands.items())}

    autocorr = {}
    for lag in config.lags_px:
        num = den = 0.0
        for _, _, res, ok in fits:
            pair = ok[:, :-lag] & ok[:, lag:]
            num += float(np.sum((res[:, :-lag] * res[:, lag:])[pair]))
            den += float(np.sum(res[ok] ** 2)) * pair.sum() / max(ok.sum(), 1)
        # Residuals below 10 um are rounding and the quadratic's misfit, not sensor error: nothing to correlate.
        npix = sum(int(ok.sum()) for _, _, _, ok in fits)
        autocorr[str(lag)] = round(num / den, 4) if npix and den / npix > 1e-10 else None

    pair = valid[:, 1:] & valid[:, :-1]
    equal = (depth[:, 1:] == depth[:, :-1]) & pair
    stats = {
        "valid_fraction": round(float(valid.mean()), 5),
        "left_band_px": band,
        "plane_fit_rms_by_band": plane,
        "residual_autocorrelation": autocorr,
        "neighbour_equal_fraction": round(float(equal.sum() / max(pair.sum(), 1)), 4),
        "invalid_near_edges": round(float((~valid & near_edge & inside).sum() / max((near_edge & inside).sum(), 1)), 5),
        "invalid_elsewhere": round(float((~valid & ~near_edge & inside).sum() / max((~near_edge & inside).sum(), 1)),
                                   5),
    }
    if segmentation is not None:
        stats["valid_fraction_by_segment"] = {
            str(int(s)): round(float(valid[(segmentation == s) & inside].mean()), 4)
            for s in np.unique(segmentation) if s >= 0 and ((segmentation == s) & inside).any()
        }
    return stats


def format_statistics(stats: dict) -> str:
    """A short plain-text report of :func:`depth_statistics`' result."""
    lines = [f"valid {100 * stats['valid_fraction']:.2f}%, left band {stats['left_band_px']} px",
             f"invalid near depth edges {100 * stats['invalid_near_edges']:.2f}%, "
             f"elsewhere {100 * stats['invalid_elsewhere']:.2f}%",
             f"neighbour-equal {100 * stats['neighbour_equal_fraction']:.1f}%",
             "residual autocorrelation " + ", ".join(
                 f"lag {k}: {v if v is None else f'{v:.2f}'}" for k, v in stats["residual_autocorrelation"].items()),
             "plane-fit RMS by depth band:"]
    for band, b in stats["plane_fit_rms_by_band"].items():
        lines.append(f"  {band} m: {b['median_rms_mm']:.2f} mm ({b['patches']} patches, median z {b['median_depth_m']:.3f})")
    for seg, frac in stats.get("valid_fraction_by_segment", {}).items():
        lines.append(f"  segment {seg}: {100 * frac:.1f}% valid")
    return "\n".join(lines)
