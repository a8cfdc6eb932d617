"""Errors of the vehicle package. Low-level (PyBullet, pydantic, I/O) exceptions are wrapped in these."""

from __future__ import annotations


class VehicleError(Exception):
    """Base class of every error raised by ``vehicle``."""


class ConfigError(VehicleError):
    """A configuration value or preset file is invalid; the message names the file, key and what was expected."""


class WorldError(VehicleError):
    """A world cannot be generated as specified (e.g. density too high for the spacing, not passable)."""


class SimulationError(VehicleError):
    """The physics simulation failed or was used wrongly (closed, bad command)."""
