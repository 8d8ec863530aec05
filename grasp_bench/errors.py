"""Typed errors. The library raises these; only the CLI turns them into messages and exit codes."""


class GraspBenchError(Exception):
    """Base class: every error the library raises on bad input derives from it."""


class ConfigError(GraspBenchError, ValueError):
    """A configuration value, option or argument is invalid (the message says which and how to fix it)."""


class ObjectSetError(GraspBenchError, ValueError):
    """An object set folder, manifest, mesh or object name is missing or malformed."""


class SceneError(GraspBenchError, ValueError):
    """A scene cannot be built as specified (unknown suite or scene, impossible object count, ...)."""


class RobotDescriptionError(GraspBenchError, RuntimeError):
    """The robot description or its meshes cannot be found or loaded."""


class PolicyError(GraspBenchError, RuntimeError):
    """A policy cannot be found, constructed or returned an invalid GraspSet."""


class CheckpointError(GraspBenchError, ValueError):
    """A checkpoint file is missing, of an unknown format, or does not match the architecture."""


class ResultsError(GraspBenchError, ValueError):
    """A result folder is corrupt, or does not hold the run that ``--resume`` was asked to finish."""


class SetupError(GraspBenchError, RuntimeError):
    """A library or system package the run needs is missing (the message names the install command)."""
