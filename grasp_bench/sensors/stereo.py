"""The ``stereo`` tier: render the D435's two IR images with its dot pattern and match them with SGBM.

Pipeline (research/depth_sim.md §4.1 and §6, after SAPIEN's active-stereo sensor; no code is taken from
it):

1. Rig. The depth image is the left IR imager's. The right imager sits ``baseline_m`` (50 mm) along the
   camera x axis, the projector 29 mm along it (SAPIEN's D435 preset: the projector is 29 mm right of the
   left IR imager and 21 mm left of the right one), all with the same orientation, so the pair needs no
   rectification. The right view and a half-resolution projector view (for pattern shadows) are ray cast
   with the same renderer as the left one.
2. IR images. Each pixel's 3-D point is projected into the projector's pattern (a fixed, procedurally
   generated dot pattern standing in for the D435's: 13k dots of ~28 px area, the median blob area of
   SAPIEN's ``d435_pattern_1070.png``, in a 1070 x 1070 texture over 102 deg; depth_sim.md §2.2). Brightness =
   reflectance x (pattern x lit x cos(incidence) x (z0 / r)^2 x gain + ambient), with a specular lobe for
   shiny materials and a subsurface glow for translucent ones (``materials.IRMaterial``); then SAPIEN's IR
   noise (multiplicative speckle, Gamma(1333.33, 1/1333.33), drawn here as its normal approximation with
   the same std 1/sqrt(1333.33); additive thermal noise N(0, 0.25) grey levels) and 8-bit rounding.
3. Matching: OpenCV ``StereoSGBM`` in 3-way mode with the parameters of depth_sim.md §4.2 (7 x 7 block,
   P2 = 32 bs^2, uniqueness 15, left-right check 1 px, speckle filter 100 px / 2) except two set by
   measurement against the real frames' statistics (issue 17, results/sensor_fidelity.md): a weak
   P1 = 1 bs^2 and a search of 80 px (down to 0.27 m at 848 x 480) instead of the D4's 126 px. Both
   images are zero-padded on the left by the search range so that only the physical band x - d < 0 is
   lost (SAPIEN's ``pad_lr``).
4. Texture test (too few pixels of enough IR contrast around a pixel: no depth, as the D4's texture
   thresholds do), median filter of the disparity (SAPIEN's default 3), d > 126 px dropped (Min-Z),
   z = f B / d, 1 mm output unit (``noise.disparity_to_depth``). SGBM's disparity resolution is 1/16 px;
   the D4 reports 1/32 px steps, so slanted planes show slightly coarser terraces than a real unit.

Everything random is drawn from the caller's Generator (the pattern is fixed: a unit's projector does not
change between frames), and OpenCV's SGBM is deterministic, so one seed gives one frame.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.observation import CameraIntrinsics
from grasp_bench.sensors.intrinsics import SensorModel
from grasp_bench.sensors.materials import IR_MATERIAL_NAMES, instance_materials, material_table
from grasp_bench.sensors.noise import D435NoiseParams, disparity_to_depth
from grasp_bench.sensors.raycast import MeshInstance, RaycastRenderer, RenderedFrame

__all__ = ["StereoParams", "StereoRig", "dot_pattern"]

_PATTERN_SEED = 435  # the pattern is part of the unit, not of the frame: one fixed seed


@dataclass(frozen=True)
class StereoParams:
    """The active-stereo rig and matcher. Lengths in metres, image quantities in IR pixels / grey levels."""

    projector_offset_m: float = 0.029
    """Projector position along the camera x axis from the left imager (SAPIEN D435 preset)."""
    projector_fov_deg: float = 102.0
    """Full field of the square dot pattern (SAPIEN D435 preset)."""
    pattern_size_px: int = 1070
    """Side of the pattern texture (SAPIEN's d435_pattern_1070.png)."""
    pattern_dots: int = 13000
    """Number of dots, chosen so that ~4.7k land in the 848 x 480 view of a table at 0.5 m, as SAPIEN's
    D435 pattern does (depth_sim.md §2.2; its ~6.1k decoded blobs include merged neighbours)."""
    dot_radius_px: float = 3.0
    """Dot radius in pattern pixels: ~28 px of area, the median blob of SAPIEN's pattern (depth_sim.md §2.2).
    With 2.0 (12% of the texture lit, as SAPIEN's is above grey 128) the plane RMS came out 1.4x the real
    frames' (issue 17): the sharper, smaller dots lock the subpixel estimate to whole pixels."""
    pattern_blur_px: float = 1.0
    """Std of the low-pass applied to the pattern texture before sampling, pattern px (anti-aliasing)."""
    shadow_scale: float = 0.5
    """Resolution of the projector's shadow render relative to the pattern's field at IR resolution."""
    gain: float = 300.0
    """Grey level of a dot on a reflectance-1 surface facing the projector at ``reference_depth_m``."""
    reference_depth_m: float = 0.5
    ambient: float = 12.0
    """Grey level of ambient (unpatterned) IR on a reflectance-1 surface."""
    specular_gain: float = 600.0
    """Peak grey level of the specular lobe per unit ``IRMaterial.specular`` (saturates the image)."""
    specular_exponent: float = 40.0
    """Phong exponent of the lobe (n . h)^k."""
    speckle_std: float = 1.0 / math.sqrt(1333.33)
    """Multiplicative IR noise std (SAPIEN: Gamma(shape 1333.33, scale 1/1333.33))."""
    thermal_std: float = 0.25
    """Additive IR noise std, grey levels (SAPIEN default)."""
    sgbm_mode: str = "3way"
    """OpenCV SGBM variant: "3way" (fast, parallel) or "hh" (full 8-path SGM, ~3x the matching time). On a
    slanted plane at 0.5 m the disparity error std was 0.158 px with "3way" and 0.111 px with "hh", whose
    whole-pixel locking is weaker (measured for issue 17; results/sensor_fidelity.md uses "3way")."""
    num_disparities: int | None = None
    """SGBM search range 0..num_disparities, px (multiple of 16); None: the least multiple of 16 that reaches
    ``search_min_depth_m`` (80 px at 848 x 480, 128 at 1280 x 720). The D4 searches a fixed 126 px."""
    search_min_depth_m: float = 0.27
    """Nearest depth the default search reaches, m: nearer than anything the benchmark's tripods see, at
    ~60% of the matching time of a 128-px search at 848 x 480. Nearer surfaces match wrongly or not at
    all: lower it (or set ``num_disparities=128``) for close-range work. (A search that starts above 0
    would save more but fills the left invalid band with false matches: the pixels whose true match lies
    off the right image then find one among fewer candidates.)"""
    block_size: int = 7
    p1_per_px: int = 1
    """SGM penalty for a 1-px disparity change, per block pixel (P1 = p1_per_px bs^2). OpenCV's rule of
    thumb (8) flattens a slanted table into whole-pixel terraces (plane RMS 1.48x the real frames'); 1
    gives 0.98x (issue 17, results/sensor_fidelity.md)."""
    p2_per_px: int = 32
    """SGM penalty for larger changes, per block pixel (P2 = p2_per_px bs^2)."""
    uniqueness_ratio: int = 15
    disp12_max_diff: int = 1
    speckle_window: int = 100
    speckle_range: int = 2
    pre_filter_cap: int = 63
    texture_window_px: int = 15
    texture_diff_threshold: float = 6.0
    """Least grey-level step to a pixel's left neighbour for it to count as texture; 0 disables the test."""
    texture_count: int = 8
    """Least number of texture pixels in the ``texture_window_px`` square for a match to count. The D4
    depth engine's texture test works this way (advanced-mode ``textureDifferenceThreshold`` and
    ``textureCountThreshold``, librealsense ``STDepthControlGroup``): a surface whose dots are too faint (a
    dark one) returns nothing, where SGBM alone would fill it from its neighbours. A count, not a mean
    step, so that it tests the dots' contrast rather than their spacing. 6 / 8 are chosen, not D4 defaults:
    a dark (reflectance 0.05) box loses about half its pixels, matte surfaces under 1%."""
    median_px: int = 3
    """Median filter of the disparity, px (SAPIEN's default 3; 1 disables)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.search_min_depth_m, (int, float)) and self.search_min_depth_m > 0):
            raise ConfigError(f"StereoParams.search_min_depth_m must be positive, got {self.search_min_depth_m!r}")
        if self.num_disparities is not None and (self.num_disparities <= 0 or self.num_disparities % 16):
            raise ConfigError(f"StereoParams.num_disparities must be a positive multiple of 16, got "
                              f"{self.num_disparities!r}")
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ConfigError(f"StereoParams.block_size must be odd and positive, got {self.block_size!r}")
        if self.sgbm_mode not in ("3way", "hh"):
            raise ConfigError(f"StereoParams.sgbm_mode must be '3way' or 'hh', got {self.sgbm_mode!r}")
        if self.median_px not in (1, 3, 5):
            raise ConfigError(f"StereoParams.median_px must be 1, 3 or 5, got {self.median_px!r}")


@functools.lru_cache(maxsize=2)
def dot_pattern(params: StereoParams = StereoParams()) -> np.ndarray:
    """The projector's fixed pattern: pattern_size^2 float32 in [0, 1], Gaussian-edged dots."""
    n = int(params.pattern_size_px)
    rng = np.random.default_rng(_PATTERN_SEED)
    centres = rng.random((int(params.pattern_dots), 2)) * n
    out = np.zeros((n, n), np.float32)
    r = float(params.dot_radius_px)
    half = int(math.ceil(2 * r))
    offsets = np.arange(-half, half + 1)
    for cx, cy in centres:
        x0, y0 = int(cx), int(cy)
        xs, ys = x0 + offsets, y0 + offsets
        keep_x, keep_y = (xs >= 0) & (xs < n), (ys >= 0) & (ys < n)
        dx = (xs[keep_x] + 0.5 - cx)[None, :]
        dy = (ys[keep_y] + 0.5 - cy)[:, None]
        # A soft-edged disc: 1 inside r - 0.5, falling to 0 over one pixel.
        blob = np.clip(r + 0.5 - np.sqrt(dx * dx + dy * dy), 0.0, 1.0).astype(np.float32)
        patch = out[np.ix_(ys[keep_y], xs[keep_x])]
        out[np.ix_(ys[keep_y], xs[keep_x])] = np.maximum(patch, blob)
    out.setflags(write=False)  # shared by every rig through the cache
    return out


def _translate_x(T_world_camera: np.ndarray, dx: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = dx
    return np.asarray(T_world_camera, dtype=float) @ T


@dataclass
class _Cache:
    pattern: np.ndarray | None = None
    rays: dict = field(default_factory=dict)
    matcher: object = None


class StereoRig:
    """Renders and matches the D435's IR pair for :class:`~grasp_bench.sensors.camera.D435Camera`."""

    def __init__(self, sensor: SensorModel, noise_params: D435NoiseParams, renderer: RaycastRenderer | None = None,
                 params: StereoParams = StereoParams()) -> None:
        intr = sensor.intrinsics
        if sensor.ir_offset_x_m != 0 or abs(sensor.stereo_focal_px - intr.fx) > 1e-6 or sensor.stereo_cx != intr.cx:
            raise ConfigError(
                "the 'stereo' tier renders the IR pair in the depth image's own frame, so the camera preset must "
                "be an IR-frame one (d435_848x480); colour-registered presets (graspnet_1280x720) are not "
                "supported yet"
            )
        self.sensor = sensor
        self.noise_params = noise_params
        self.params = params
        self.renderer = renderer if renderer is not None else RaycastRenderer()
        self._cache = _Cache()

    def __getstate__(self) -> dict:
        # OpenCV matchers do not pickle; the caches are rebuilt on first use.
        return {"sensor": self.sensor, "noise_params": self.noise_params, "params": self.params,
                "renderer": self.renderer}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._cache = _Cache()

    # -- pieces ------------------------------------------------------------------------------------------
    @property
    def num_disparities(self) -> int:
        """The SGBM search range, px: ``params.num_disparities``, or the least multiple of 16 reaching
        ``params.search_min_depth_m`` (d = f B / z)."""
        if self.params.num_disparities is not None:
            return self.params.num_disparities
        d_max = self.sensor.stereo_focal_px * self.sensor.baseline_m / self.params.search_min_depth_m
        return int(16 * math.ceil(d_max / 16))

    def _pattern(self) -> np.ndarray:
        if self._cache.pattern is None:
            import cv2

            pattern = dot_pattern(self.params)
            if self.params.pattern_blur_px > 0:
                # Band-limit the texture before it is point-sampled at each pixel centre: a sharp dot
                # sampled at one phase in the left image and another in the right one shifts its centroid,
                # a disparity error locked to the sub-pixel phase.
                pattern = cv2.GaussianBlur(pattern, (0, 0), self.params.pattern_blur_px)
            self._cache.pattern = pattern
        return self._cache.pattern

    def _matcher(self):
        if self._cache.matcher is None:
            try:
                import cv2
            except ImportError as exc:
                raise ConfigError(
                    "the 'stereo' noise tier needs OpenCV: pip install 'grasp-bench[stereo]' "
                    "(opencv-python-headless)"
                ) from exc
            p = self.params
            area = p.block_size * p.block_size
            # P1 = 8 bs^2, P2 = 32 bs^2 for one channel (OpenCV's documented rule; depth_sim.md §4.2).
            self._cache.matcher = cv2.StereoSGBM_create(
                minDisparity=0, numDisparities=self.num_disparities, blockSize=p.block_size, P1=p.p1_per_px * area,
                P2=p.p2_per_px * area, disp12MaxDiff=p.disp12_max_diff, preFilterCap=p.pre_filter_cap,
                uniquenessRatio=p.uniqueness_ratio, speckleWindowSize=p.speckle_window,
                speckleRange=p.speckle_range,
                mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY if p.sgbm_mode == "3way" else cv2.STEREO_SGBM_MODE_HH,
            )
        return self._cache.matcher

    def _rays(self, intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
        rays = self._cache.rays.get(intr)
        if rays is None:
            xr = ((np.arange(intr.width) - intr.cx) / intr.fx).astype(np.float32)
            yr = ((np.arange(intr.height) - intr.cy) / intr.fy).astype(np.float32)
            rays = self._cache.rays[intr] = (xr, yr)
        return rays

    def _projector_intrinsics(self) -> tuple[CameraIntrinsics, float]:
        p = self.params
        f_pattern = 0.5 * p.pattern_size_px / math.tan(math.radians(p.projector_fov_deg) / 2)
        # The shadow render covers the IR image's field seen from the projector, at shadow_scale resolution.
        intr = self.sensor.intrinsics
        s = p.shadow_scale
        w, h = int(round(intr.width * s * 1.1)), int(round(intr.height * s * 1.1))
        shadow = CameraIntrinsics(width=w, height=h, fx=intr.fx * s, fy=intr.fy * s, cx=(w - 1) / 2, cy=(h - 1) / 2)
        return shadow, f_pattern

    def _ir_image(self, depth: np.ndarray, material: np.ndarray, projector_x_m: float, shadow: np.ndarray,
                  shadow_intr: CameraIntrinsics, f_pattern: float, rng: np.random.Generator) -> np.ndarray:
        """The uint8 IR image of one imager from its depth (0 = nothing hit) and material map; the projector
        sits at ``projector_x_m`` along this imager's x axis."""
        import cv2

        p = self.params
        intr = self.sensor.intrinsics
        f32 = np.float32
        xr, yr = self._rays(intr)
        xz = xr[None, :]  # X / Z, broadcast over rows
        yz = yr[:, None]  # Y / Z, broadcast over columns
        hit = depth > 0
        Z = np.where(hit, depth, f32(1.0))
        tx = f32(projector_x_m)
        xp = f32(1.0) / Z
        xp *= -tx
        xp += xz  # the point's X / Z in the projector frame (same orientation, shifted by tx)
        # Pattern (bilinear) and projector shadow (nearest; 0 = the projector sees nothing there) lookups; the
        # rows' maps depend only on the intrinsics and are cached.
        pattern_rows, shadow_rows = self._row_maps(intr, shadow_intr, f_pattern)
        c = f32(0.5 * (p.pattern_size_px - 1))
        dots = cv2.remap(self._pattern(), xp * f32(f_pattern) + c, pattern_rows, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        zs = cv2.remap(shadow, xp * f32(shadow_intr.fx) + f32(shadow_intr.cx), shadow_rows, cv2.INTER_NEAREST,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        lit = (zs <= 0) | (zs > Z - (f32(0.003) + f32(0.01) * Z))
        # Surface normal from the depth gradient: with P = Z (x, y, 1), n ~ (-gx, -gy, x gx + y gy + Z) where
        # gx = fx dZ/du, gy = fy dZ/dv; then n . (projector - P) = -(gx tx + Z^2) and n . (-P) = -Z^2.
        gx = np.zeros_like(Z)
        gy = np.zeros_like(Z)
        np.subtract(Z[:, 2:], Z[:, :-2], out=gx[:, 1:-1])
        gx *= f32(0.5 * intr.fx)
        np.subtract(Z[2:], Z[:-2], out=gy[1:-1])
        gy *= f32(0.5 * intr.fy)
        nz = xz * gx
        nz += yz * gy
        nz += Z
        n_norm2 = gx * gx
        n_norm2 += gy * gy
        n_norm2 += nz * nz
        X = xz * Z
        z2 = Z * Z
        r_proj2 = X - tx
        r_proj2 *= r_proj2
        r_proj2 += np.square(yz * Z)
        r_proj2 += z2
        # cos(incidence) x (z0 / r)^2 = |n . (projector - P)| / (|n| r) x z0^2 / r^2, with one square root.
        shade = gx * tx
        shade += z2
        np.abs(shade, out=shade)
        denominator = n_norm2 * r_proj2
        np.sqrt(denominator, out=denominator)
        denominator *= r_proj2
        shade /= denominator
        shade *= f32(p.reference_depth_m**2 * p.gain)
        shade *= lit

        present = np.flatnonzero(np.bincount(material.ravel(), minlength=len(IR_MATERIAL_NAMES)))
        if material_table("subsurface")[present].any():
            # Subsurface scattering spreads a dot's light: the pattern's mean fill replaces that share of it.
            sub = material_table("subsurface")[material]
            dots *= 1 - sub
            dots += f32(self._pattern_fill()) * sub
        ir = dots
        ir *= shade
        ir += f32(p.ambient)
        ir *= material_table("reflectance")[material]
        if material_table("specular")[present].any():
            spec = material_table("specular")[material]
            shiny = hit & (spec > 0)
            # Phong lobe about the half vector of the directions to the projector and to this imager.
            Y = (yz * Z)[shiny]
            r_cam = np.sqrt(X[shiny] ** 2 + Y * Y + z2[shiny])
            rp = np.sqrt(r_proj2[shiny])
            n_dot_h = (gx[shiny] * tx + z2[shiny]) / rp + z2[shiny] / r_cam
            h_norm = np.sqrt(np.maximum(2.0 + 2.0 * (r_cam * r_cam - tx * X[shiny]) / (rp * r_cam), 1e-12))
            cos_h = np.clip(np.abs(n_dot_h) / (np.sqrt(n_norm2[shiny]) * h_norm), 0.0, 1.0)
            falloff = f32(p.reference_depth_m**2) / r_proj2[shiny]
            ir[shiny] += (spec[shiny] * f32(p.specular_gain) * lit[shiny] * falloff
                          * cos_h ** f32(p.specular_exponent))
        ir[~hit] = 0.0  # nothing within range returns no light
        # Speckle (multiplicative) and thermal (additive) noise, both Gaussian: one draw of their sum.
        sigma = ir * f32(p.speckle_std)
        sigma *= sigma
        sigma += f32(p.thermal_std**2)
        np.sqrt(sigma, out=sigma)
        sigma *= rng.standard_normal(ir.shape, dtype=np.float32)
        ir += sigma
        np.rint(ir, out=ir)
        np.clip(ir, 0, 255, out=ir)
        return ir.astype(np.uint8)

    def _row_maps(self, intr: CameraIntrinsics, shadow_intr: CameraIntrinsics,
                  f_pattern: float) -> tuple[np.ndarray, np.ndarray]:
        """The remap row coordinates (H x W float32) of the pattern and of the shadow render: a point's
        Y / Z is its pixel row's, the same in the projector frame (the rig is offset along x only)."""
        key = ("rows", intr, shadow_intr, f_pattern)
        maps = self._cache.rays.get(key)
        if maps is None:
            _, yr = self._rays(intr)
            shape = (intr.height, intr.width)
            c = 0.5 * (self.params.pattern_size_px - 1)
            maps = self._cache.rays[key] = (
                np.ascontiguousarray(np.broadcast_to((yr * f_pattern + c).astype(np.float32)[:, None], shape)),
                np.ascontiguousarray(np.broadcast_to((yr * shadow_intr.fy + shadow_intr.cy).astype(np.float32)[:, None],
                                                     shape)))
        return maps

    def _pattern_fill(self) -> float:
        fill = self._cache.rays.get("fill")
        if fill is None:
            fill = self._cache.rays["fill"] = float(self._pattern().mean())
        return fill

    # -- the tier ----------------------------------------------------------------------------------------
    def render_ir(self, instances: Sequence[MeshInstance], left: RenderedFrame, T_world_camera: np.ndarray,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The left and right uint8 IR images; ``left`` is the ray-cast frame of the left imager."""
        intr = self.sensor.intrinsics
        max_range = self.noise_params.max_range_m
        baseline = self.sensor.baseline_m
        px = self.params.projector_offset_m
        right = self.renderer.render(instances, intr, _translate_x(T_world_camera, baseline), max_range, shade=False)
        shadow_intr, f_pattern = self._projector_intrinsics()
        shadow = self.renderer.render(instances, shadow_intr, _translate_x(T_world_camera, px), max_range,
                                      shade=False).depth
        ir_left = self._ir_image(left.depth, instance_materials(instances, left.segmentation), px, shadow,
                                 shadow_intr, f_pattern, rng)
        ir_right = self._ir_image(right.depth, instance_materials(instances, right.segmentation), px - baseline,
                                  shadow, shadow_intr, f_pattern, rng)
        return ir_left, ir_right

    def match(self, ir_left: np.ndarray, ir_right: np.ndarray) -> np.ndarray:
        """Disparity (float32 px, <= 0 = no match) of the left image, with left padding so that the first
        ``num_disparities`` columns are searched too."""
        import cv2

        nd = self.num_disparities
        h, w = ir_left.shape
        pad = np.zeros((h, nd), np.uint8)
        raw = self._matcher().compute(np.hstack([pad, ir_left]), np.hstack([pad, ir_right]))[:, nd:]
        disparity = raw.astype(np.float32) * np.float32(1.0 / 16.0)
        disparity[raw < 0] = 0.0
        # A match reaching into the padding sees nothing real: the D4's invalid band (x - d < 0).
        disparity[np.arange(w)[None, :] - disparity < 0] = 0.0
        if self.params.texture_diff_threshold > 0 and self.params.texture_count > 0:
            disparity[self._texture(ir_left) < np.float32(self.params.texture_count - 0.5)] = 0.0
        if self.params.median_px > 1:
            disparity = cv2.medianBlur(disparity, self.params.median_px)
        return disparity

    def _texture(self, ir: np.ndarray) -> np.ndarray:
        """Per pixel, how many pixels of the ``texture_window_px`` square step by at least
        ``texture_diff_threshold`` grey levels from their left neighbour (wider than the matching block: at
        ~9 px dot spacing many 7 x 7 blocks hold no dot however bright it is)."""
        import cv2

        step = np.zeros(ir.shape, np.float32)
        step[:, 1:] = np.abs(np.diff(ir.astype(np.int16), axis=1)) >= self.params.texture_diff_threshold
        win = self.params.texture_window_px
        return cv2.boxFilter(step, -1, (win, win), normalize=False)

    def capture(self, instances: Sequence[MeshInstance], left: RenderedFrame, T_world_camera: np.ndarray,
                rng: np.random.Generator) -> np.ndarray:
        """The stereo tier's depth (H x W float32 m, 0 = no return) for the scene ``instances``."""
        ir_left, ir_right = self.render_ir(instances, left, T_world_camera, rng)
        disparity = self.match(ir_left, ir_right)
        return disparity_to_depth(disparity, disparity > 0, self.sensor, self.noise_params, quantise_disparity=False)
