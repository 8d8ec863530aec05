"""MinkUNet14D, the sparse 3-D U-Net all three models share, on spconv 2.x instead of MinkowskiEngine.

Layer table, key names and forward order: research/grasp_models.md §2 (GSNet
``models/backbone_resunet14.py`` ``MinkUNet14D``; EconomicGrasp ``models/backbone.py`` ``TDUnet``;
FineGrasp ``robo_orchard_lab/models/finegrasp/backbone/minkunet.py`` ``MinkUNet``). MinkowskiEngine
(ME) equivalents (§10.3): a stride-1 k3/k5 ME conv keeps the coordinates, so it is a ``SubMConv3d``; a
k2 s2 conv is ``SparseConv3d(k=2, s=2, padding=0)``; its transpose is ``SparseInverseConv3d`` with the
same indice key, which returns the strided conv's input voxels in their order, so decoder and skip
features concatenate row by row. Kernel-size-1 convs (block downsample, ``final``) are plain matrix
products and keep ME's parameter layout (``kernel`` [Cin, Cout], ``bias`` [1, Cout]).

Module and attribute names follow ME's so that the state_dict keys are the official ones; only the
spconv kernels differ, as ``<name>.weight`` [Cout, K, K, K, Cin] instead of ME's ``<name>.kernel``
[K^3, Cin, Cout]. :func:`me_kernel_to_spconv` / :func:`spconv_kernel_to_me` convert exactly.

spconv 2.3.8 on CPU computes wrong, run-to-run different features for a few voxels when torch uses
more than one thread (research/grasp_models.md §10.4, pitfall 1), so every forward runs inside
:func:`single_thread`, which restores the caller's thread count afterwards.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

__all__ = [
    "BACKBONE_PLANES",
    "MinkUNet14D",
    "SparseVoxels",
    "me_kernel_to_spconv",
    "single_thread",
    "spconv_kernel_to_me",
    "torch_threads",
    "voxelize",
]

# MinkUNet14D: PLANES and one BasicBlock per stage (GSNet models/backbone_resunet14.py, §2).
BACKBONE_PLANES = (32, 64, 128, 256, 192, 192, 192, 192)
INIT_DIM = 32
TOTAL_STRIDE = 16  # four stride-2 levels: voxel coordinates are aligned to multiples of 2^4 (§10.4, pitfall 2)


def _spconv():
    try:
        import spconv.pytorch as spconv
    except ImportError as exc:  # an optional heavy dependency: say what to install
        from grasp_bench.errors import PolicyError

        raise PolicyError(
            "the neural policies need spconv 2.x for their sparse backbone: pip install 'spconv==2.3.8' cumm "
            f"(CPU build; import failed: {exc})"
        ) from exc
    return spconv


@contextlib.contextmanager
def torch_threads(num_threads: int):
    """Run the enclosed torch code on ``num_threads`` intra-op threads, then restore the caller's setting."""
    previous = torch.get_num_threads()
    if previous == num_threads:
        yield
        return
    torch.set_num_threads(num_threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def single_thread():
    """``torch_threads(1)``: needed around every spconv call on CPU, where with more than one thread
    spconv 2.3.8's native gather / GEMM / scatter races (research/grasp_models.md §10.4)."""
    return torch_threads(1)


# ---------------------------------------------------------------------------------------------------
# Kernel layout conversion (research/grasp_models.md §10.1-10.3)
# ---------------------------------------------------------------------------------------------------
def me_kernel_to_spconv(kernel: torch.Tensor, kernel_size: int) -> torch.Tensor:
    """ME ``kernel`` [K^3, Cin, Cout] -> spconv ``weight`` [Cout, K, K, K, Cin].

    ME's hyper-cube kernel index is ``k = i0 + K*i1 + K^2*i2`` with i0 on the first coordinate axis
    (``kernel_region.hpp::coordinate_at``), so a row-major reshape gives axes (i2, i1, i0); spconv's
    kernel axes follow the index columns (x, y, z) = (i0, i1, i2)."""
    K = int(kernel_size)
    k3, cin, cout = kernel.shape
    if k3 != K**3:
        raise ValueError(f"an ME kernel of size {K} has {K**3} offsets, got {k3}")
    return kernel.reshape(K, K, K, cin, cout).permute(4, 2, 1, 0, 3).contiguous()


def spconv_kernel_to_me(weight: torch.Tensor) -> torch.Tensor:
    """spconv ``weight`` [Cout, K, K, K, Cin] -> ME ``kernel`` [K^3, Cin, Cout] (inverse of the above)."""
    cout, K, _, _, cin = weight.shape
    return weight.permute(3, 2, 1, 4, 0).reshape(K**3, cin, cout).contiguous()


# ---------------------------------------------------------------------------------------------------
# Voxelisation
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SparseVoxels:
    """One cloud quantised for the backbone."""

    indices: np.ndarray
    """V x 3 int32 voxel coordinates (x, y, z), shifted by a multiple of 16 so all are >= 0."""
    inverse: np.ndarray
    """N int64: the voxel row of every input point (ME ``quantize2original``)."""
    first_point: np.ndarray
    """V int64: the first input point of each voxel (its feature representative)."""
    spatial_shape: tuple[int, int, int]
    """Grid size per axis, a multiple of 16 beyond the largest index."""


def voxelize(points: np.ndarray, voxel_size: float = 0.005) -> SparseVoxels:
    """Quantise camera-frame points as ME does for these models (research/grasp_models.md §1, §13):
    ``floor(xyz / voxel)`` (``sparse_collate`` floors float coordinates), deduplicated with an inverse
    map, then shifted by ``16 * floor(min / 16)`` so spconv's non-negative grid keeps ME's floor-aligned
    2x2x2 groupings at every level."""
    q = np.floor(np.asarray(points, dtype=np.float64) / float(voxel_size)).astype(np.int64)
    uniq, first, inverse = np.unique(q, axis=0, return_index=True, return_inverse=True)
    shift = TOTAL_STRIDE * np.floor_divide(uniq.min(axis=0), TOTAL_STRIDE)
    idx = uniq - shift
    shape = TOTAL_STRIDE * (idx.max(axis=0) // TOTAL_STRIDE + 2)  # a multiple of 16 with a margin
    return SparseVoxels(
        indices=idx.astype(np.int32),
        inverse=inverse.reshape(-1).astype(np.int64),
        first_point=first.astype(np.int64),
        spatial_shape=tuple(int(s) for s in shape),
    )


# ---------------------------------------------------------------------------------------------------
# Layers
# ---------------------------------------------------------------------------------------------------
class MEBatchNorm(nn.Module):
    """MinkowskiBatchNorm: an ``nn.BatchNorm1d`` kept as ``.bn`` (keys ``<name>.bn.*``), on voxel features."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.bn = nn.BatchNorm1d(channels, eps=1e-5, momentum=0.1)

    def forward(self, x):
        return x.replace_feature(self.bn(x.features))


class MELinear(nn.Module):
    """ME convolution with kernel size 1 and stride 1 (a per-voxel matrix product, ``use_mm`` in ME's
    MinkowskiConvolution): parameters in ME's layout, ``kernel`` [Cin, Cout] and optional ``bias`` [1, Cout]."""

    def __init__(self, in_channels: int, out_channels: int, bias: bool = False) -> None:
        super().__init__()
        self.kernel = nn.Parameter(torch.empty(in_channels, out_channels))
        self.bias = nn.Parameter(torch.zeros(1, out_channels)) if bias else None
        # ME initialises kernels with kaiming_uniform (MinkowskiConvolution.reset_parameters).
        nn.init.kaiming_uniform_(self.kernel.T, a=5**0.5)

    def forward(self, x):
        out = x.features @ self.kernel
        if self.bias is not None:
            out = out + self.bias
        return x.replace_feature(out)


def _relu(x):
    return x.replace_feature(torch.relu(x.features))


def _cat(a, b):
    """ME.cat(decoder, skip): channel concatenation on the same voxels (decoder first, §2 notes)."""
    return a.replace_feature(torch.cat([a.features, b.features], dim=1))


class BasicBlock(nn.Module):
    """ME ``modules/resnet_block.py::BasicBlock``: conv3-BN-ReLU-conv3-BN (+ downsample) -ReLU."""

    def __init__(self, inplanes: int, planes: int, indice_key: str) -> None:
        super().__init__()
        sp = _spconv()
        self.conv1 = sp.SubMConv3d(inplanes, planes, 3, padding=1, bias=False, indice_key=indice_key)
        self.norm1 = MEBatchNorm(planes)
        self.conv2 = sp.SubMConv3d(planes, planes, 3, padding=1, bias=False, indice_key=indice_key)
        self.norm2 = MEBatchNorm(planes)
        # downsample = 1x1 conv + BN, only when the width changes (ResNetBase._make_layer).
        self.downsample = nn.Sequential(MELinear(inplanes, planes), MEBatchNorm(planes)) if inplanes != planes else None

    def forward(self, x):
        out = _relu(self.norm1(self.conv1(x)))
        out = self.norm2(self.conv2(out))
        residual = self.downsample(x) if self.downsample is not None else x
        return out.replace_feature(torch.relu(out.features + residual.features))


class MinkUNet14D(nn.Module):
    """The shared backbone: voxel features (V x in_channels) -> V x 512 (research/grasp_models.md §2)."""

    def __init__(self, in_channels: int = 3, out_channels: int = 512) -> None:
        super().__init__()
        sp = _spconv()
        P = BACKBONE_PLANES
        self.in_channels = in_channels
        # Stem: ME conv k5 s1 (a submanifold conv: output coordinates = input coordinates).
        self.conv0p1s1 = sp.SubMConv3d(in_channels, INIT_DIM, 5, padding=2, bias=False, indice_key="k5p1")
        self.bn0 = MEBatchNorm(INIT_DIM)
        # Encoder: k2 s2 down-sampling, then one BasicBlock per level.
        widths_in = (INIT_DIM, P[0], P[1], P[2])  # out_p1, out_b1p2, out_b2p4, out_b3p8
        for level in range(4):
            stride_in = 2**level
            setattr(self, f"conv{level + 1}p{stride_in}s2",
                    sp.SparseConv3d(widths_in[level], widths_in[level], 2, stride=2, padding=0, bias=False,
                                    indice_key=f"down{stride_in}"))
            setattr(self, f"bn{level + 1}", MEBatchNorm(widths_in[level]))
            setattr(self, f"block{level + 1}", nn.Sequential(BasicBlock(widths_in[level], P[level], f"subm{2 * stride_in}")))
        # Decoder: transposed k2 s2 back onto the skip's voxels, concatenation (decoder, skip), block.
        skips = (P[2], P[1], P[0], INIT_DIM)  # out_b3p8, out_b2p4, out_b1p2, out_p1
        dec_in = (P[3], P[4], P[5], P[6])
        for j, level in enumerate((4, 5, 6, 7)):
            stride = 2 ** (4 - j)  # 16, 8, 4, 2
            setattr(self, f"convtr{level}p{stride}s2",
                    sp.SparseInverseConv3d(dec_in[j], P[4 + j], 2, bias=False, indice_key=f"down{stride // 2}"))
            setattr(self, f"bntr{level}", MEBatchNorm(P[4 + j]))
            setattr(self, f"block{level + 1}",
                    nn.Sequential(BasicBlock(P[4 + j] + skips[j], P[4 + j], f"subm{stride // 2}" if stride > 2 else "subm1")))
        self.final = MELinear(P[7], out_channels, bias=True)

    def forward(self, features: torch.Tensor, voxels: SparseVoxels) -> torch.Tensor:
        """Voxel features (V x in_channels, rows as ``voxels.indices``) -> V x out_channels."""
        sp = _spconv()
        with single_thread():
            idx = torch.from_numpy(voxels.indices)
            idx = torch.cat([torch.zeros(len(idx), 1, dtype=torch.int32), idx], dim=1).to(features.device)
            x = sp.SparseConvTensor(features, idx, list(voxels.spatial_shape), batch_size=1)
            out_p1 = _relu(self.bn0(self.conv0p1s1(x)))
            out_b1p2 = self.block1(_relu(self.bn1(self.conv1p1s2(out_p1))))
            out_b2p4 = self.block2(_relu(self.bn2(self.conv2p2s2(out_b1p2))))
            out_b3p8 = self.block3(_relu(self.bn3(self.conv3p4s2(out_b2p4))))
            out = self.block4(_relu(self.bn4(self.conv4p8s2(out_b3p8))))
            out = self.block5(_cat(_relu(self.bntr4(self.convtr4p16s2(out))), out_b3p8))
            out = self.block6(_cat(_relu(self.bntr5(self.convtr5p8s2(out))), out_b2p4))
            out = self.block7(_cat(_relu(self.bntr6(self.convtr6p4s2(out))), out_b1p2))
            out = self.block8(_cat(_relu(self.bntr7(self.convtr7p2s2(out))), out_p1))
            return self.final(out).features
