"""Errors of the autopilot emulator (one small hierarchy; low-level errors are wrapped)."""

from __future__ import annotations


class AutopilotError(Exception):
    """Base class of every error the autopilot emulator raises."""


class AutopilotConfigError(AutopilotError):
    """The autopilot configuration is invalid (names the key and what was expected)."""


class ParamError(AutopilotError):
    """A parameter name, type or value was refused."""


class LinkError(AutopilotError):
    """A MAVLink link could not be opened or used (names the link and the address)."""


class TlogError(AutopilotError):
    """A telemetry log could not be written or read."""
