"""Checkpoints of the three models: official files (MinkowskiEngine layout), ours (the same layout), and a report.

Formats (research/grasp_models.md §9):

* GSNet and EconomicGrasp ``.tar``: ``torch.save({'epoch', 'optimizer_state_dict', 'model_state_dict'})``
  (GSNet ``test.py``, ECO ``train.py``). ROL's ``.pth`` keeps the weights under ``model_state``.
* FineGrasp ``.safetensors`` (Hugging Face ``HorizonRobotics/FineGrasp``): the state_dict alone.

A checkpoint is untrusted input: torch files are read with ``torch.load(weights_only=True)`` (no code
runs while unpickling) and safetensors with ``safetensors.torch.load_file``. The format is told from
the file's first bytes, not its name.

Key layout: the official state_dict keys. The backbone's sparse kernels are stored as ME ``kernel``
[K^3, Cin, Cout] and converted to spconv ``weight`` [Cout, K, K, K, Cin] on load (and back on save), with
the permutation of ``backbone.py``; everything else loads key for key. :func:`save_checkpoint` writes
that same layout, so our files and the official ones are interchangeable.
"""

from __future__ import annotations

import functools
import json
import pickle
import struct
from dataclasses import dataclass, field
from pathlib import Path

import torch

from grasp_bench.errors import CheckpointError

__all__ = [
    "CheckpointReport",
    "checkpoint_info",
    "detect_family",
    "format_report",
    "load_model",
    "official_state_dict",
    "read_state_dict",
    "save_checkpoint",
]

FAMILIES = ("gsnet", "economicgrasp", "finegrasp")

# Where the official weights come from (research/grasp_models.md §9).
OFFICIAL_SOURCES = {
    "gsnet": (
        "GSNet: the Google-Drive links under 'Model Weights' in the README of github.com/graspnet/graspness_unofficial "
        "(RealSense or Kinect, a .tar holding 'model_state_dict')"
    ),
    "economicgrasp": (
        "EconomicGrasp: github.com/iSEE-Laboratory/EconomicGrasp/releases/download/v1/economicgrasp_realsense.tar "
        "(or economicgrasp_kinect.tar)"
    ),
    "finegrasp": (
        "FineGrasp: finegrasp_pipeline/model.safetensors from the Hugging Face model "
        "huggingface.co/HorizonRobotics/FineGrasp"
    ),
}

# Older EconomicGrasp snapshots named the modules as GSNet did (models/economicgrasp.py at 008c4d8:
# rotation / crop.attention_module / swad.interaction_module); the release names are view / cy_group /
# grasp_head (§5). Both load.
_ECO_ALIASES = (
    ("rotation.", "view."),
    ("crop.attention_module.", "cy_group.local_interaction_module."),
    ("crop.", "cy_group."),
    ("swad.interaction_module.", "grasp_head.global_interaction_module."),
    ("swad.", "grasp_head."),
)
_MAX_LISTED = 12  # keys listed per category in an error message
_BUFFER_SUFFIXES = ("running_mean", "running_var", "num_batches_tracked")


# ---------------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------------
def _sniff(path: Path) -> str:
    with open(path, "rb") as fh:
        head = fh.read(16)
    if head[:4] == b"PK\x03\x04":
        return "torch-zip"
    if head[:2] in (b"\x80\x02", b"\x80\x03", b"\x80\x04", b"\x80\x05"):
        return "torch-legacy"
    if len(head) >= 9:
        (n,) = struct.unpack("<Q", head[:8])
        if 2 <= n <= 100_000_000 and head[8:9] == b"{":
            return "safetensors"
    return "unknown"


def read_state_dict(path: Path | str) -> tuple[dict[str, torch.Tensor], str, dict]:
    """(state_dict with official keys, format, metadata such as ``epoch``). Raises CheckpointError."""
    path = Path(path)
    check_checkpoint_path(path)
    fmt = _sniff(path)
    meta: dict = {}
    if fmt == "safetensors":
        from safetensors.torch import load_file

        try:
            sd = load_file(str(path), device="cpu")
        except Exception as exc:
            raise CheckpointError(f"{path} looks like a safetensors file but cannot be read: {exc}") from exc
    elif fmt.startswith("torch"):
        try:
            obj = torch.load(path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError:  # weights_only refused pickled code: never retry without it
            raise CheckpointError(
                f"{path} holds pickled objects beyond plain tensors, which grasp-bench refuses to unpickle "
                "(it could run code); ask for a .safetensors export or a plain state_dict"
            ) from None
        except Exception as exc:  # noqa: BLE001 - a damaged archive fails in many ways (zip reader, [Errno 22])
            raise CheckpointError(
                f"{path} starts like a torch checkpoint but is damaged ({type(exc).__name__}); copy or download it again"
            ) from None
        sd = obj
        if isinstance(obj, dict):
            for key in ("model_state_dict", "model_state", "state_dict"):
                if key in obj and isinstance(obj[key], dict):
                    sd = obj[key]
                    meta = {k: v for k, v in obj.items() if isinstance(v, (int, float, str))}
                    break
        if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
            raise CheckpointError(
                f"{path} holds no state_dict: expected a dict of tensors, or one under 'model_state_dict' "
                "(GSNet/EconomicGrasp .tar) or 'model_state' (FineGrasp .pth)"
            )
    else:
        raise CheckpointError(
            f"{path} is neither a torch checkpoint (.tar/.pth zip or pickle) nor a .safetensors file"
        )
    if sd and all(k.startswith("module.") for k in sd):  # saved from DataParallel
        sd = {k[len("module."):]: v for k, v in sd.items()}
    _check_finite(path, sd)
    return dict(sd), fmt, meta


def check_checkpoint_path(path: Path) -> None:
    """Raise CheckpointError unless ``path`` is a file (a folder and a missing path are told apart)."""
    if path.is_dir():
        raise CheckpointError(f"checkpoint {path} is a directory; pass the checkpoint file in it "
                              "(.safetensors, .tar or .pth)")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")


def _check_finite(path: Path, sd: dict) -> None:
    """Non-finite weights make a model that silently proposes nothing: refuse them at the door."""
    bad = sorted(k for k, v in sd.items() if v.is_floating_point() and not bool(torch.isfinite(v).all()))
    if bad:
        raise CheckpointError(
            f"{path} has NaN or inf weights in {len(bad)} tensor(s) (first: {bad[0]}); the training run "
            "diverged: use an earlier checkpoint"
        )


def detect_family(keys) -> str | None:
    """Which model a set of official keys belongs to, from its head modules; None when unknown."""
    keys = set(keys)
    if any(k.startswith(("cy_groups.", "fuse_multi_scale.")) for k in keys):
        return "finegrasp"
    if any(k.startswith(("grasp_head.conv_angle.", "swad.conv_angle.", "cy_group.")) for k in keys):
        return "economicgrasp"
    if any(k.startswith("swad.conv_swad.") for k in keys):
        return "gsnet"
    return None


def _canonical_keys(sd: dict, family: str | None) -> dict:
    if family != "economicgrasp":
        return sd
    out = {}
    for key, value in sd.items():
        for old, new in _ECO_ALIASES:
            if key.startswith(old):
                key = new + key[len(old):]
                break
        out[key] = value
    return out


# ---------------------------------------------------------------------------------------------------
# Layout conversion
# ---------------------------------------------------------------------------------------------------
def _sparse_convs(model) -> dict[str, int]:
    """Internal key of every spconv kernel -> its kernel size."""
    from spconv.pytorch.conv import SparseConvolution

    out = {}
    for name, module in model.named_modules():
        if isinstance(module, SparseConvolution):
            out[f"{name}.weight"] = int(module.kernel_size[0])
    return out


def official_state_dict(model) -> dict[str, torch.Tensor]:
    """The model's state_dict in the official (ME) layout: spconv ``<m>.weight`` -> ``<m>.kernel``."""
    from grasp_bench.policies.neural.backbone import spconv_kernel_to_me

    convs = _sparse_convs(model)
    out = {}
    for key, value in model.state_dict().items():
        if key in convs:
            out[key[: -len("weight")] + "kernel"] = spconv_kernel_to_me(value.detach())
        else:
            out[key] = value.detach()
    return out


@functools.lru_cache(maxsize=8)
def _expected(family: str, in_channels: int) -> tuple[dict[str, tuple[int, ...]], frozenset]:
    """Official keys and shapes of ``family``, and which of them are parameters (not buffers)."""
    from grasp_bench.policies.neural.models import build_model

    model = build_model(family, in_channels)
    shapes = {k: tuple(v.shape) for k, v in official_state_dict(model).items()}
    params = {n for n, _ in model.named_parameters()}
    convs = _sparse_convs(model)
    params = frozenset(k[: -len("weight")] + "kernel" if k in convs else k for k in params)
    return shapes, params


@dataclass
class _Comparison:
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    mismatched: list[tuple[str, tuple, tuple]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.missing or self.unexpected or self.mismatched)


def _compare(sd: dict, expected: dict) -> _Comparison:
    c = _Comparison()
    c.missing = sorted(k for k in expected if k not in sd)
    c.unexpected = sorted(k for k in sd if k not in expected)
    c.mismatched = [(k, tuple(sd[k].shape), expected[k]) for k in sorted(sd) if k in expected and tuple(sd[k].shape) != expected[k]]
    return c


def _in_channels(sd: dict) -> int:
    stem = sd.get("backbone.conv0p1s1.kernel")
    return int(stem.shape[1]) if stem is not None and stem.ndim == 3 else 3


def _listing(c: _Comparison) -> str:
    def cut(items):
        items = list(items)
        more = f", ... ({len(items) - _MAX_LISTED} more)" if len(items) > _MAX_LISTED else ""
        return ", ".join(str(i) for i in items[:_MAX_LISTED]) + more

    parts = []
    if c.missing:
        parts.append(f"{len(c.missing)} missing keys: {cut(c.missing)}")
    if c.unexpected:
        parts.append(f"{len(c.unexpected)} unexpected keys: {cut(c.unexpected)}")
    if c.mismatched:
        parts.append(
            f"{len(c.mismatched)} shape mismatches: "
            + cut(f"{k} {list(found)} (expected {list(want)})" for k, found, want in c.mismatched)
        )
    return "; ".join(parts)


def load_model(path: Path | str, family: str | None = None):
    """Build the model a checkpoint holds (``family`` required to match if given) and load its weights
    exactly. Raises CheckpointError naming missing/unexpected keys and shape mismatches."""
    from grasp_bench.policies.neural.backbone import me_kernel_to_spconv
    from grasp_bench.policies.neural.models import build_model

    sd, fmt, _ = read_state_dict(path)
    found = detect_family(sd)
    target = family or found
    if target is None:
        raise CheckpointError(
            f"{path}: cannot tell which model this is (no GSNet 'swad.conv_swad', EconomicGrasp 'grasp_head' or "
            f"FineGrasp 'cy_groups' keys among {len(sd)} keys); check it with `grasp-bench checkpoint info {path}`"
        )
    if target not in FAMILIES:
        raise CheckpointError(f"unknown model family {target!r}; one of {', '.join(FAMILIES)}")
    sd = _canonical_keys(sd, found)
    expected, _ = _expected(target, _in_channels(sd))
    comparison = _compare(sd, expected)
    if not comparison.ok:
        seen = f" (it looks like a {found} checkpoint)" if found and found != target else ""
        raise CheckpointError(f"{path} does not fit the {target} architecture{seen}: {_listing(comparison)}")
    model = build_model(target, _in_channels(sd))
    convs = _sparse_convs(model)
    internal = {}
    for key, value in sd.items():
        if key.endswith(".kernel") and key[: -len("kernel")] + "weight" in convs:
            k_int = key[: -len("kernel")] + "weight"
            internal[k_int] = me_kernel_to_spconv(value.float(), convs[k_int])
        else:
            internal[key] = value if key.endswith("num_batches_tracked") else value.float()
    model.load_state_dict(internal, strict=True)
    return model.eval()


def save_checkpoint(model, path: Path | str, **metadata) -> Path:
    """Write the model's weights in the official layout: ``.safetensors`` (weights only), otherwise a
    torch file ``{'model_state_dict': ..., **metadata}`` as GSNet and EconomicGrasp save theirs."""
    path = Path(path)
    sd = {k: v.contiguous() for k, v in official_state_dict(model).items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".safetensors":
        _save_safetensors(sd, path, {k: json.dumps(v) for k, v in metadata.items()})
    else:
        torch.save({"model_state_dict": sd, **metadata}, path)
    return path


def _save_safetensors(tensors: dict, path: Path, metadata: dict) -> None:
    """``safetensors.torch.save_file`` with a canonical header, so equal weights and metadata give equal
    bytes (and the sha256 that run.json records). safetensors writes its header JSON from a Rust HashMap,
    whose order changes from one save to the next; the keys are sorted here. The data section and every
    offset stay as written: the sorted header has the same length."""
    from safetensors.torch import save

    blob = bytearray(save(tensors, metadata=metadata or None))
    n = int.from_bytes(blob[:8], "little")
    header = json.dumps(json.loads(bytes(blob[8:8 + n])), sort_keys=True, separators=(",", ":"),
                        ensure_ascii=False).encode()
    if len(header) > n:  # cannot happen for safetensors' compact JSON; never write a shifted file
        raise CheckpointError(f"canonical safetensors header of {path.name} is longer than the original")
    blob[8:8 + n] = header.ljust(n, b" ")
    path.write_bytes(bytes(blob))


def export_half(src: Path | str, dst: Path | str) -> dict:
    """Write ``src``'s weights to ``dst`` (``.safetensors``) in float16, integer buffers kept, the source's
    safetensors metadata kept: half the bytes, for shipping. Checks that ``dst`` loads through
    ``load_model`` and returns sizes, the sha256 and the largest absolute weight change of the cast."""
    import hashlib

    from safetensors import safe_open

    src, dst = Path(src), Path(dst)
    if dst.suffix != ".safetensors":
        raise CheckpointError(f"the half-precision copy is written as safetensors: name it *.safetensors, not {dst.name}")
    model = load_model(src)  # validates the source against its architecture
    sd = {k: v.contiguous() for k, v in official_state_dict(model).items()}
    meta = {}
    if _sniff(src) == "safetensors":
        with safe_open(str(src), "pt") as f:
            meta = dict(f.metadata() or {})
    half = {k: (v.half() if v.is_floating_point() else v).contiguous() for k, v in sd.items()}
    dst.parent.mkdir(parents=True, exist_ok=True)
    _save_safetensors(half, dst, meta)
    back = official_state_dict(load_model(dst, family=model.family))
    change = max((float((back[k].float() - sd[k].float()).abs().max()) for k in sd if sd[k].is_floating_point()),
                 default=0.0)
    return {"path": str(dst), "family": model.family, "tensors": len(half), "bytes": dst.stat().st_size,
            "source_bytes": src.stat().st_size, "sha256": hashlib.sha256(dst.read_bytes()).hexdigest(),
            "max_abs_change": change, "metadata": meta}


# ---------------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CheckpointReport:
    """What a checkpoint file holds and whether it loads (``grasp-bench checkpoint info PATH``)."""

    path: str
    format: str
    """'torch-zip', 'torch-legacy', 'safetensors' or 'unknown'."""
    family: str | None
    """'gsnet', 'economicgrasp', 'finegrasp', or None when the keys match none of them."""
    num_keys: int
    parameter_count: int
    """Elements in the learnable tensors (BatchNorm running statistics excluded)."""
    in_channels: int | None
    """Backbone input channels (3: constant features; 6: FineGrasp's normal prior)."""
    missing_keys: tuple[str, ...] = ()
    unexpected_keys: tuple[str, ...] = ()
    shape_mismatches: tuple[tuple[str, tuple[int, ...], tuple[int, ...]], ...] = ()
    """(key, shape in the file, shape the architecture needs)."""
    loads: bool = False
    error: str | None = None
    metadata: dict = field(default_factory=dict)


def checkpoint_info(path: Path | str) -> CheckpointReport:
    """Inspect a checkpoint without trusting it: format, model family, size, key differences, loads."""
    path = Path(path)
    try:
        sd, fmt, meta = read_state_dict(path)
    except CheckpointError as exc:
        fmt = _sniff(path) if path.is_file() else "directory" if path.is_dir() else "missing"
        return CheckpointReport(str(path), fmt, None, 0, 0, None, loads=False, error=str(exc))
    family = detect_family(sd)
    in_ch = _in_channels(sd) if "backbone.conv0p1s1.kernel" in sd else None
    if family is None:
        count = sum(v.numel() for k, v in sd.items() if not k.endswith(_BUFFER_SUFFIXES))
        return CheckpointReport(str(path), fmt, None, len(sd), count, in_ch, loads=False, metadata=meta,
                                error="the keys match none of GSNet, EconomicGrasp, FineGrasp")
    sd = _canonical_keys(sd, family)
    expected, params = _expected(family, in_ch or 3)
    c = _compare(sd, expected)
    count = sum(v.numel() for k, v in sd.items() if k in params or (k not in expected and not k.endswith(_BUFFER_SUFFIXES)))
    error = None
    loads = c.ok
    if loads:
        try:
            load_model(path, family)
        except CheckpointError as exc:  # e.g. a tensor that does not convert
            loads, error = False, str(exc)
    else:
        error = _listing(c)
    return CheckpointReport(
        str(path), fmt, family, len(sd), int(count), in_ch, tuple(c.missing), tuple(c.unexpected),
        tuple(c.mismatched), loads, error, meta,
    )


def format_report(report: CheckpointReport) -> str:
    """Human-readable lines for the CLI."""
    lines = [
        f"checkpoint: {report.path}",
        f"format:     {report.format}",
        f"model:      {report.family or 'unknown'}" + (f" ({report.in_channels} input channels)" if report.in_channels else ""),
        f"keys:       {report.num_keys}",
        f"parameters: {report.parameter_count:,}",
    ]
    if report.metadata:
        lines.append("metadata:   " + ", ".join(f"{k}={v}" for k, v in sorted(report.metadata.items())))
    for label, items in (("missing", report.missing_keys), ("unexpected", report.unexpected_keys)):
        if items:
            lines.append(f"{label} keys ({len(items)}):")
            lines.extend(f"  {k}" for k in items)
    if report.shape_mismatches:
        lines.append(f"shape mismatches ({len(report.shape_mismatches)}):")
        lines.extend(f"  {k}: file {list(a)}, expected {list(b)}" for k, a, b in report.shape_mismatches)
    lines.append(f"loads:      {'yes' if report.loads else 'no'}")
    if report.error and not report.loads and not (report.missing_keys or report.unexpected_keys or report.shape_mismatches):
        lines.append(f"error:      {report.error}")
    return "\n".join(lines)
