"""GSNet, EconomicGrasp and FineGrasp: backbone + heads, with the official module names, and their decode.

Sources (research/grasp_models.md): §3 GSNet (graspnet/graspness_unofficial ``models/graspnet.py``,
``models/modules.py``), §5 EconomicGrasp (iSEE-Laboratory/EconomicGrasp ``models/economicgrasp.py``,
``models/modules_economicgrasp.py``), §6 FineGrasp (HorizonRobotics/robo_orchard_lab
``robo_orchard_lab/models/finegrasp/{finegrasp.py,head/head.py}``). Attribute names are the official
ones so a state_dict loads key for key (the backbone's spconv kernels are converted, see
``checkpoint.py``). Inference only: the training-time branches (multinomial view sampling, label
assignment, losses) are not here.

All three share the front half (:class:`_SeedNet`): backbone features per point -> ``graspable``
(objectness logits + graspness) -> seeds = objectness argmax 1 and graspness > 0.1 -> furthest point
sample to 1024 -> view head (argmax of 300 view scores) -> seed features + the view head's residual.
Then GSNet crops one cylinder and regresses 12 angles x 4 depths; EconomicGrasp crops one cylinder
with attention and classifies one angle / depth / score bin; FineGrasp crops four cylinder ranges and
fuses them with a transformer before EconomicGrasp's head.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from grasp_bench.grasp import GRASP_ARRAY_LEN, approach_to_rotation
from grasp_bench.policies.neural.backbone import MinkUNet14D, SparseVoxels
from grasp_bench.policies.neural.ops import cylinder_query, furthest_point_sample, grasp_views, viewpoint_to_matrix

__all__ = ["MODEL_CLASSES", "EconomicGrasp", "FineGrasp", "GSNet", "SeedPrediction", "build_model"]

# Constants of the released models (GSNet utils/loss_utils.py; ECO utils/arguments.py; ROL config, §3, §5, §6).
SEED_FEAT_DIM = 512
NUM_VIEW = 300
NUM_ANGLE = 12
NUM_DEPTH = 4
NUM_SEEDS = 1024  # M_POINT
GRASPNESS_THRESHOLD = 0.1
GRASP_MAX_WIDTH = 0.1
GRASP_HEIGHT = 0.02
CYLINDER_HMIN, CYLINDER_HMAX, CYLINDER_NSAMPLE = -0.02, 0.04, 16
# ECO / FineGrasp composite score: sum_k bin_k * logit_k over the 6 score classes, raw logits, no softmax
# (ECO models/economicgrasp.py::pred_decode, §5).
SCORE_BINS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


# ---------------------------------------------------------------------------------------------------
# Building blocks with the official attribute names
# ---------------------------------------------------------------------------------------------------
class _BatchNorm2d(nn.Module):
    """pointnet2 ``pytorch_utils.BatchNorm2d``: the torch layer kept as ``.bn``."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.bn = nn.BatchNorm2d(channels)

    def forward(self, x):
        return self.bn(x)


class _Conv2dBN(nn.Module):
    """pointnet2 ``pytorch_utils.Conv2d`` with bn=True: 1x1 conv without bias, BN, ReLU."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 1, bias=False)
        self.bn = _BatchNorm2d(cout)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


class SharedMLP(nn.Module):
    """pointnet2 ``pytorch_utils.SharedMLP(widths, bn=True)``: modules ``layer0``, ``layer1``, ...

    Run channels-last (``[..., C]``): each 1x1 Conv2d is a matrix product over the last axis, which on
    CPU avoids torch's slow 1x1 conv2d path and the permute copies around the attention."""

    def __init__(self, widths: list[int]) -> None:
        super().__init__()
        self.num_layers = len(widths) - 1
        for i in range(self.num_layers):
            self.add_module(f"layer{i}", _Conv2dBN(widths[i], widths[i + 1]))

    def _bn_relu(self, layer: _Conv2dBN, x: torch.Tensor) -> torch.Tensor:
        bn = layer.bn.bn
        shape = x.shape
        y = F.batch_norm(x.reshape(-1, shape[-1]), bn.running_mean, bn.running_var, bn.weight, bn.bias,
                         self.training, bn.momentum, bn.eps)
        return F.relu(y).reshape(shape)

    def forward(self, x: torch.Tensor, start: int = 0) -> torch.Tensor:  # x: [..., C] channels-last
        for i in range(start, self.num_layers):
            layer = getattr(self, f"layer{i}")
            x = self._bn_relu(layer, x @ layer.conv.weight[:, :, 0, 0].T)
        return x

    def forward_grouped(self, grouped_xyz: torch.Tensor, seed_features: torch.Tensor, idx: torch.Tensor):
        """The MLP on ``cat([grouped_xyz, seed_features[:, idx]])`` without building that M x S x 515
        tensor: the first 1x1 conv is linear, so its feature part is applied once per seed and then
        gathered (the same sum, 16x fewer multiplications). grouped_xyz M x S x 3, seed_features C x M,
        idx M x S -> M x S x C'."""
        first = self.layer0
        w = first.conv.weight[:, :, 0, 0]  # C' x (3 + C)
        per_seed = seed_features.T @ w[:, 3:].T  # M x C'
        h = grouped_xyz @ w[:, :3].T + per_seed[idx]
        return self.forward(self._bn_relu(first, h), start=1)


class GraspableNet(nn.Module):
    """Objectness logits (channels 0-1) and graspness (channel 2) per point."""

    def __init__(self, seed_feature_dim: int = SEED_FEAT_DIM) -> None:
        super().__init__()
        self.conv_graspable = nn.Conv1d(seed_feature_dim, 3, 1)

    def forward(self, features):  # 1 x C x N
        return self.conv_graspable(features)


class ApproachNet(nn.Module):
    """View head (GSNet ``rotation`` / ECO, FineGrasp ``view``): residual features and 300 view scores."""

    def __init__(self, num_view: int = NUM_VIEW, seed_feature_dim: int = SEED_FEAT_DIM) -> None:
        super().__init__()
        self.num_view = num_view
        self.conv1 = nn.Conv1d(seed_feature_dim, seed_feature_dim, 1)
        self.conv2 = nn.Conv1d(seed_feature_dim, num_view, 1)

    def forward(self, features):  # 1 x C x M -> (residual 1 x C x M, view scores 1 x V x M)
        res = F.relu(self.conv1(features))
        return res, self.conv2(res)


class MultiHeadAttn(nn.Module):
    """ECO ``MultiHeadAttn``: four Linear(dim, dim) as ``linears`` (q, k, v, out), softmax(QK^T/sqrt(d))V."""

    def __init__(self, dim: int, nhead: int = 1, dropout: float = 0.05) -> None:
        super().__init__()
        self.dim, self.nhead, self.head_dim = dim, nhead, dim // nhead
        self.linears = nn.ModuleList([nn.Linear(dim, dim) for _ in range(4)])
        self.dropout = nn.Dropout(dropout)

    def forward(self, q, k, v):  # B x L x D each
        b = q.shape[0]
        if q is k and k is v:  # self-attention (all uses here): one GEMM for the three projections
            w = torch.cat([lin.weight for lin in self.linears[:3]], dim=0)
            bias = torch.cat([lin.bias for lin in self.linears[:3]], dim=0)
            q, k, v = F.linear(q, w, bias).split(self.dim, dim=-1)
        else:
            q, k, v = (lin(x) for lin, x in zip(self.linears[:3], (q, k, v)))
        if self.nhead == 1:
            att = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(self.head_dim), dim=-1)
            out = self.dropout(att) @ v
        else:
            qh, kh, vh = (x.reshape(b, -1, self.nhead, self.head_dim).transpose(1, 2) for x in (q, k, v))
            att = torch.softmax(qh @ kh.transpose(-1, -2) / math.sqrt(self.head_dim), dim=-1)
            out = (self.dropout(att) @ vh).transpose(1, 2).reshape(b, -1, self.dim)
        return self.linears[3](out)


class AttentionModule(nn.Module):
    """ECO ``AttentionModule``: LayerNorm(v + attention(q, k, v)), keys ``msa.*`` and ``norm1.*``."""

    def __init__(self, dim: int, n_head: int = 1, msa_dropout: float = 0.05) -> None:
        super().__init__()
        self.msa = MultiHeadAttn(dim, n_head, msa_dropout)
        self.norm1 = nn.LayerNorm(dim)

    def forward(self, q, k, v):
        return self.norm1(v + self.msa(q, k, v))


def _group(seed_xyz, vp_rot, radius: float):
    """Cylinder grouping over the seeds themselves (query and neighbour sets are both the seeds, §3
    step 4), with normalize_xyz and rotate_xyz: neighbours as R^T (p - c) / r. -> (idx M x S, xyz M x S x 3)."""
    idx, local = cylinder_query(seed_xyz, vp_rot, seed_xyz, radius, CYLINDER_HMIN, CYLINDER_HMAX, CYLINDER_NSAMPLE)
    grouped = torch.gather(local, 1, idx.unsqueeze(-1).expand(-1, -1, 3)) / radius
    return idx, grouped


class CloudCrop(nn.Module):
    """GSNet ``crop``: cylinder grouping (r 0.05) -> SharedMLP [515, 256, 256] -> max over the 16 neighbours."""

    def __init__(self, seed_feature_dim: int = SEED_FEAT_DIM, cylinder_radius: float = 0.05) -> None:
        super().__init__()
        self.cylinder_radius = cylinder_radius
        self.mlps = SharedMLP([3 + seed_feature_dim, 256, 256])

    def forward(self, seed_xyz, seed_features, vp_rot):  # -> 256 x M
        idx, grouped = _group(seed_xyz, vp_rot, self.cylinder_radius)
        return self.mlps.forward_grouped(grouped, seed_features, idx).amax(dim=1).T


class SWADNet(nn.Module):
    """GSNet ``swad``: score and width (x10) for 12 angles x 4 depths, output channels (2, 12, 4)."""

    def __init__(self, num_angle: int = NUM_ANGLE, num_depth: int = NUM_DEPTH) -> None:
        super().__init__()
        self.num_angle, self.num_depth = num_angle, num_depth
        self.conv1 = nn.Conv1d(256, 256, 1)
        self.conv_swad = nn.Conv1d(256, 2 * num_angle * num_depth, 1)

    def forward(self, features):  # 256 x M -> 2 x A x D x M
        x = self.conv_swad(F.relu(self.conv1(features.unsqueeze(0))))[0]
        return x.view(2, self.num_angle, self.num_depth, -1)


class CylinderGroup(nn.Module):
    """ECO ``cy_group`` / FineGrasp ``cy_groups.i``: grouping -> SharedMLP [515, 256, 256] -> append the
    centre seed's xyz to each of the 16 tokens (features first, then xyz) -> single-head attention over the
    tokens (``local_interaction_module``) -> SharedMLP [259, 256, 256] -> max over the tokens."""

    def __init__(self, seed_feature_dim: int = SEED_FEAT_DIM, cylinder_radius: float = 0.05) -> None:
        super().__init__()
        self.cylinder_radius = cylinder_radius
        self.mlps = SharedMLP([3 + seed_feature_dim, 256, 256])
        self.local_interaction_module = AttentionModule(dim=3 + 256, n_head=1, msa_dropout=0.05)
        self.mlps2 = SharedMLP([3 + 256, 256, 256])

    def forward(self, seed_xyz, seed_features, vp_rot):  # -> 256 x M
        idx, grouped = _group(seed_xyz, vp_rot, self.cylinder_radius)
        h = self.mlps.forward_grouped(grouped, seed_features, idx)  # M x S x 256
        m, s = idx.shape
        coords = seed_xyz.unsqueeze(1).expand(-1, s, -1)  # M x S x 3, the centre's (unscaled) xyz
        tokens = torch.cat([h, coords], dim=-1)  # M x S x 259
        tokens = self.local_interaction_module(tokens, tokens, tokens)
        return self.mlps2(tokens).amax(dim=1).T


class GraspHead(nn.Module):
    """ECO ``grasp_head`` / FineGrasp ``grasp_head``: four 64-d tokens (angle, depth, width, score) mixed by
    attention (``global_interaction_module``), then angle 13 / depth 5 / width 1 / score 6 outputs."""

    def __init__(self, num_angle: int = NUM_ANGLE, num_depth: int = NUM_DEPTH) -> None:
        super().__init__()
        self.conv_angle_feature = nn.Conv1d(256, 64, 1)
        self.conv_depth_feature = nn.Conv1d(256, 64, 1)
        self.conv_width_feature = nn.Conv1d(256, 64, 1)
        self.conv_score_feature = nn.Conv1d(256, 64, 1)
        self.global_interaction_module = AttentionModule(dim=64, n_head=1, msa_dropout=0.05)
        self.conv_angle = nn.Conv1d(64, num_angle + 1, 1)
        self.conv_depth = nn.Conv1d(64, num_depth + 1, 1)
        self.conv_width = nn.Conv1d(64, 1, 1)
        self.conv_score = nn.Conv1d(64, len(SCORE_BINS), 1)

    def forward(self, features):  # 256 x M -> dict of (classes x M)
        x = features.unsqueeze(0)
        branches = (self.conv_angle_feature, self.conv_depth_feature, self.conv_width_feature, self.conv_score_feature)
        tokens = torch.stack([conv(x)[0].T for conv in branches], dim=1)  # M x 4 x 64
        tokens = self.global_interaction_module(tokens, tokens, tokens)
        outs = {}
        for k, (name, conv) in enumerate(
            (("angle", self.conv_angle), ("depth", self.conv_depth), ("width", self.conv_width), ("score", self.conv_score))
        ):
            outs[name] = conv(tokens[:, k, :].T.unsqueeze(0))[0]
        return outs


class GroupTransformerFusion(nn.Module):
    """FineGrasp ``fuse_multi_scale``: the G range features of a seed are a length-G sequence (no positional
    encoding) through a 2-layer TransformerEncoder (d 256, 8 heads, ff 1024, post-norm, sequence-first),
    then softmax(Linear(256, 1)) over G weights their sum."""

    def __init__(self, feature_dim: int = 256, num_groups: int = 4) -> None:
        super().__init__()
        layer = nn.TransformerEncoderLayer(d_model=feature_dim, nhead=8, dim_feedforward=feature_dim * 4)
        self.transformer = nn.TransformerEncoder(layer, num_layers=2, enable_nested_tensor=False)
        self.attn = nn.Linear(feature_dim, 1)

    def forward(self, x):  # G x 256 x M -> 256 x M
        seq = x.permute(0, 2, 1)  # G x M x 256 (sequence, batch, feature)
        out = self.transformer(seq)
        w = torch.softmax(self.attn(out), dim=0)
        return (out * w).sum(dim=0).T


# ---------------------------------------------------------------------------------------------------
# Models
# ---------------------------------------------------------------------------------------------------
@dataclass
class SeedPrediction:
    """Raw outputs for the 1024 seeds of one cloud (torch tensors, float32)."""

    seed_xyz: torch.Tensor
    """M x 3 grasp centres (camera frame, m)."""
    view_xyz: torch.Tensor
    """M x 3 chosen template views (the approach is minus this)."""
    head: dict
    """Head outputs: GSNet ``score``/``width`` (A x D x M); ECO/FineGrasp ``angle``/``depth``/``width``/``score``."""
    num_graspable: int
    """Points that passed the objectness and graspness masks (before sampling to M)."""
    view_scores: torch.Tensor | None = None
    """M x 300 raw view-head scores (the chosen view is their argmax); for diagnostics."""
    seed_graspness: torch.Tensor | None = None
    """M graspness-head values at the seeds (the regression output the seeds were thresholded on)."""


class _SeedNet(nn.Module):
    family = ""
    view_attr = "view"
    default_num_points = 20000

    def __init__(self, in_channels: int = 3) -> None:
        super().__init__()
        self.backbone = MinkUNet14D(in_channels=in_channels, out_channels=SEED_FEAT_DIM)
        self.graspable = GraspableNet(SEED_FEAT_DIM)
        setattr(self, self.view_attr, ApproachNet(NUM_VIEW, SEED_FEAT_DIM))
        self.register_buffer("template_views", torch.from_numpy(grasp_views(NUM_VIEW)), persistent=False)

    @property
    def in_channels(self) -> int:
        return self.backbone.in_channels

    def _grasp_features(self, seed_xyz, seed_features, vp_rot):
        raise NotImplementedError

    def forward(self, points: torch.Tensor, voxel_features: torch.Tensor, voxels: SparseVoxels) -> SeedPrediction | None:
        """points N x 3 (camera frame, m), voxel_features V x in_channels (rows as voxels.indices).
        None when no point is both an object point and graspable."""
        feats = self.backbone(voxel_features, voxels)[torch.from_numpy(voxels.inverse).to(voxel_features.device)]  # N x 512
        feats = feats.T.unsqueeze(0)  # 1 x 512 x N
        g = self.graspable(feats)[0]
        objectness = torch.argmax(g[:2], dim=0) == 1
        mask = objectness & (g[2] > GRASPNESS_THRESHOLD)
        num = int(mask.sum())
        if num == 0:
            return None
        cand = torch.nonzero(mask, as_tuple=True)[0]
        pick = cand[furthest_point_sample(points[cand], NUM_SEEDS)]
        seed_xyz = points[pick]
        seed_features = feats[0][:, pick]  # 512 x M
        res, view_score = getattr(self, self.view_attr)(seed_features.unsqueeze(0))
        view_xyz = self.template_views[torch.argmax(view_score[0], dim=0)]  # argmax at test time
        vp_rot = viewpoint_to_matrix(-view_xyz, torch.zeros(len(view_xyz), device=view_xyz.device))
        seed_features = seed_features + res[0]
        head = self._grasp_features(seed_xyz, seed_features, vp_rot)
        return SeedPrediction(seed_xyz=seed_xyz, view_xyz=view_xyz, head=head, num_graspable=num,
                              view_scores=view_score[0].T, seed_graspness=g[2][pick])

    def decode(self, pred: SeedPrediction) -> np.ndarray:
        raise NotImplementedError


def _rows(score, width, depth, angle, pred: SeedPrediction) -> np.ndarray:
    m = len(score)
    rows = np.zeros((m, GRASP_ARRAY_LEN))
    rows[:, 0] = score
    rows[:, 1] = np.clip(width, 0.0, GRASP_MAX_WIDTH)
    rows[:, 2] = GRASP_HEIGHT
    rows[:, 3] = depth
    approach = -pred.view_xyz.double().numpy()
    rows[:, 4:13] = approach_to_rotation(approach, angle).reshape(m, 9)
    rows[:, 13:16] = pred.seed_xyz.double().numpy()
    rows[:, 16] = -1
    return rows


class GSNet(_SeedNet):
    """GSNet (graspnet/graspness_unofficial ``GraspNet``): ``backbone``, ``graspable``, ``rotation``,
    ``crop``, ``swad``; 15,353,775 parameters, 216 state_dict keys."""

    family = "gsnet"
    view_attr = "rotation"
    default_num_points = 15000

    def __init__(self, in_channels: int = 3, cylinder_radius: float = 0.05) -> None:
        super().__init__(in_channels)
        self.crop = CloudCrop(SEED_FEAT_DIM, cylinder_radius)
        self.swad = SWADNet(NUM_ANGLE, NUM_DEPTH)

    def _grasp_features(self, seed_xyz, seed_features, vp_rot):
        out = self.swad(self.crop(seed_xyz, seed_features, vp_rot))
        return {"score": out[0], "width": out[1]}

    def decode(self, pred: SeedPrediction) -> np.ndarray:
        """``pred_decode`` (§3): best of the 12 x 4 cells, angle = (i // 4) pi/12, depth = (i % 4 + 1) cm,
        width = 1.2 w / 10 clamped to [0, 0.1]."""
        score = pred.head["score"].permute(2, 0, 1).reshape(-1, NUM_ANGLE * NUM_DEPTH).double()
        width = pred.head["width"].permute(2, 0, 1).reshape(-1, NUM_ANGLE * NUM_DEPTH).double()
        best, cell = torch.max(score, dim=1)
        w = torch.gather(width, 1, cell[:, None])[:, 0]
        cell = cell.numpy()
        return _rows(best.numpy(), 1.2 * w.numpy() / 10.0, (cell % NUM_DEPTH + 1) * 0.01,
                     (cell // NUM_DEPTH) * np.pi / 12, pred)


class _ClassifyingNet(_SeedNet):
    def decode(self, pred: SeedPrediction) -> np.ndarray:
        """ECO ``pred_decode`` (§5): argmax angle class x pi/12 (class 12 = pi), (argmax depth class + 1) cm,
        width 1.2 w / 10 clamped, score = sum of SCORE_BINS x raw score logits."""
        h = pred.head
        bins = torch.tensor(SCORE_BINS, dtype=torch.float64)[:, None]
        score = (bins * h["score"].double()).sum(dim=0).numpy()
        angle = torch.argmax(h["angle"], dim=0).numpy() * np.pi / 12
        depth = (torch.argmax(h["depth"], dim=0).numpy() + 1) * 0.01
        width = 1.2 * h["width"][0].double().numpy() / 10.0
        return _rows(score, width, depth, angle, pred)


class EconomicGrasp(_ClassifyingNet):
    """EconomicGrasp (iSEE-Laboratory ``economicgrasp``): ``backbone``, ``graspable``, ``view``,
    ``cy_group``, ``grasp_head``; 15,750,238 parameters."""

    family = "economicgrasp"

    def __init__(self, in_channels: int = 3, cylinder_radius: float = 0.05) -> None:
        super().__init__(in_channels)
        self.cy_group = CylinderGroup(SEED_FEAT_DIM, cylinder_radius)
        self.grasp_head = GraspHead(NUM_ANGLE, NUM_DEPTH)

    def _grasp_features(self, seed_xyz, seed_features, vp_rot):
        return self.grasp_head(self.cy_group(seed_xyz, seed_features, vp_rot))


class FineGrasp(_ClassifyingNet):
    """FineGrasp (robo_orchard_lab ``FineGrasp``): EconomicGrasp with ``cy_groups.0..3`` at radii
    0.07 x (0.25, 0.5, 0.75, 1.0) fused by ``fuse_multi_scale``; 19,133,441 parameters with
    ``use_normal=False`` (3 input channels; 6 with the normal prior)."""

    family = "finegrasp"
    CYLINDER_RADIUS = 0.07
    CYLINDER_GROUPS = (0.25, 0.5, 0.75, 1.0)

    def __init__(self, in_channels: int = 3) -> None:
        super().__init__(in_channels)
        self.cy_groups = nn.ModuleList(
            [CylinderGroup(SEED_FEAT_DIM, self.CYLINDER_RADIUS * g) for g in self.CYLINDER_GROUPS]
        )
        self.fuse_multi_scale = GroupTransformerFusion(256, len(self.CYLINDER_GROUPS))
        self.grasp_head = GraspHead(NUM_ANGLE, NUM_DEPTH)

    def _grasp_features(self, seed_xyz, seed_features, vp_rot):
        ranges = torch.stack([g(seed_xyz, seed_features, vp_rot) for g in self.cy_groups], dim=0)
        return self.grasp_head(self.fuse_multi_scale(ranges))


MODEL_CLASSES = {cls.family: cls for cls in (GSNet, EconomicGrasp, FineGrasp)}


def build_model(family: str, in_channels: int = 3) -> _SeedNet:
    """A randomly initialised model of ``family`` ("gsnet", "economicgrasp", "finegrasp"), in eval mode."""
    model = MODEL_CLASSES[family](in_channels=in_channels)
    return model.eval()
