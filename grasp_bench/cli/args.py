"""Command-line arguments shared by `evaluate` and `compare`: seeds, and the settings of the config tree.

The settings flags are generated from ``grasp_bench.config.SHORTHANDS`` (their defaults are the
tree's, never repeated here), and ``--set section.field=VALUE`` reaches every other field.
"""

from __future__ import annotations

import argparse

from grasp_bench.config import SHORTHANDS, BenchConfig, flatten, with_overrides
from grasp_bench.errors import ConfigError

# Older, shorter spellings kept so existing scripts and docs keep working.
_FLAG_ALIASES = {"executor_mode": ("--executor",), "grip_force_n": ("--grip-force",)}

# Settings with a flag of their own on `evaluate` only: they bound how a run proceeds, not what an env is.
RUN_FLAGS = {"plan_timeout": "protocol.plan_timeout_s"}


def choices_text(name: str) -> str:
    """The accepted values of a setting or of ``--policy``, comma-separated, read from where they are
    defined (the library checks them; the help only lists them)."""
    if name == "policy":
        from grasp_bench.policies.registry import available_policies

        values = tuple(available_policies())
    elif name == "suite":
        from grasp_bench.scene.suites import SUITES

        values = (*sorted(SUITES), "pile")
    elif name == "noise":
        from grasp_bench.sensors.noise import SENSOR_TIERS as values
    elif name == "camera":
        from grasp_bench.sensors.intrinsics import INTRINSICS_PRESETS as values
    elif name == "backend":
        from grasp_bench.sim.config import BACKENDS as values
    elif name == "executor_mode":
        from grasp_bench.robot.config import MODES as values
    else:
        raise KeyError(name)
    return ", ".join(values)


_CHOICES = ("suite", "noise", "camera", "backend", "executor_mode")
"""Shorthand settings whose help lists their accepted values."""


def parse_seeds(text: list[str]) -> tuple[int, ...]:
    """Seeds as "0 1 2", "0,1,2" or a range "0-4"; raises ArgumentTypeError on anything else."""
    seeds: list[int] = []
    for chunk in text:
        for part in chunk.split(","):
            part = part.strip()
            if not part:
                continue
            try:
                if "-" in part[1:]:
                    lo, hi = (int(end) for end in part.split("-", 1))
                    if hi < lo:
                        raise argparse.ArgumentTypeError(f"seed range {part!r} is reversed; write {hi}-{lo}")
                    seeds.extend(range(lo, hi + 1))
                else:
                    seeds.append(int(part))
            except ValueError:
                raise argparse.ArgumentTypeError(f"seeds are whole numbers >= 0 (e.g. 0 1 2 or 0-4), got {part!r}")
    if not seeds or any(s < 0 for s in seeds):
        raise argparse.ArgumentTypeError("seeds are whole numbers >= 0 (e.g. 0 1 2 or 0-4)")
    return tuple(dict.fromkeys(seeds))


def positive_int(text: str) -> int:
    """A whole number >= 1 for an argparse option; raises ArgumentTypeError on anything else."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one flag per shorthand setting (``--noise``, ``--grip-force-n``, ...) and ``--set``."""
    defaults = flatten(BenchConfig())
    for name, path in SHORTHANDS.items():
        flags = ("--" + name.replace("_", "-"), *_FLAG_ALIASES.get(name, ()))
        listed = f": {choices_text(name)}" if name in _CHOICES else ""
        parser.add_argument(*flags, dest=f"config_{name}", default=None, metavar="VALUE",
                            help=f"{path}{listed} (default: {defaults[path]})")
    parser.add_argument("--set", dest="config_set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                        help="any setting of the config tree, e.g. executor.lift_height_m=0.15 (repeatable)")
    from grasp_bench.sensors.mount import MOUNT_PRESETS

    parser.add_argument("--mount", dest="config_mount", default=None, metavar="NAME",
                        help=f"a named camera mount, sets sensor.mount: {', '.join(MOUNT_PRESETS)} "
                             "(default: tripod_30deg; docs/sensors.md)")


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the flags of ``RUN_FLAGS`` (``--plan-timeout``), read by ``config_from_args`` like the others."""
    defaults = flatten(BenchConfig())
    for name, path in RUN_FLAGS.items():
        parser.add_argument("--" + name.replace("_", "-"), dest=f"config_{name}", default=None, metavar="VALUE",
                            help=f"{path} (default: {defaults[path]})")


def config_from_args(args: argparse.Namespace) -> BenchConfig:
    """The BenchConfig that the flags of ``add_config_arguments`` describe (checked and typed)."""
    assignments: dict[str, str] = {}
    mount = getattr(args, "config_mount", None)
    if mount is not None:
        from grasp_bench.sensors.mount import mount_preset

        assignments.update(mount_preset(mount).overrides())  # --set sensor.mount.* below may refine it
    for pair in args.config_set:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set takes SECTION.FIELD=VALUE (e.g. executor.lift_height_m=0.15), got {pair!r}")
        assignments[key.strip()] = value.strip()
    for name, path in {**SHORTHANDS, **RUN_FLAGS}.items():
        value = getattr(args, f"config_{name}", None)
        if value is None:
            continue
        if path in assignments and assignments[path] != value:
            raise ConfigError(f"--{name.replace('_', '-')} {value} and --set {path}={assignments[path]} disagree")
        assignments[path] = value
    return with_overrides(BenchConfig(), assignments)
