"""Errors of the onboard avoidance stack, and the process exit codes they map to.

Library code raises these; only ``avoidance.__main__`` turns them into a message and an
exit code (one distinct code per failure, listed in docs/stack.md).
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """Exit status of ``python -m avoidance``."""

    OK = 0
    INTERNAL = 1
    CONFIG = 2
    NO_AUTOPILOT = 3
    ARMING_REFUSED = 4
    TAKEOFF_FAILED = 5
    OFFBOARD_REFUSED = 6
    CAMERAS_NEVER_UP = 7
    OFFBOARD_LOST = 8
    STREAM_ENDED = 9
    LAND_FAILED = 10


class AvoidanceError(Exception):
    """Base of every error the stack raises; carries the exit code it maps to."""

    exit_code: ExitCode = ExitCode.INTERNAL


class ConfigError(AvoidanceError):
    """A config or calibration file is missing, unreadable or invalid."""

    exit_code = ExitCode.CONFIG


class CalibrationError(ConfigError):
    """The rig calibration file is invalid or describes an unusable rig."""


class CameraError(AvoidanceError):
    """A camera source could not be opened or broke its wire format."""

    exit_code = ExitCode.CAMERAS_NEVER_UP


class CamerasNeverUpError(CameraError):
    """No good frame arrived within the start-up timeout."""


class StreamEndedError(CameraError):
    """The frame source ended (HILE, end of bag/folder) before the mission completed."""

    exit_code = ExitCode.STREAM_ENDED


class MonoDepthError(AvoidanceError):
    """A mono-depth estimator is unknown, missing or failed."""

    exit_code = ExitCode.CONFIG


class MavlinkError(AvoidanceError):
    """A MAVLink exchange with the autopilot failed."""


class NoAutopilotError(MavlinkError):
    exit_code = ExitCode.NO_AUTOPILOT


class ArmingRefusedError(MavlinkError):
    exit_code = ExitCode.ARMING_REFUSED


class TakeoffFailedError(MavlinkError):
    exit_code = ExitCode.TAKEOFF_FAILED


class OffboardRefusedError(MavlinkError):
    exit_code = ExitCode.OFFBOARD_REFUSED


class OffboardLostError(MavlinkError):
    exit_code = ExitCode.OFFBOARD_LOST


class LandFailedError(MavlinkError):
    exit_code = ExitCode.LAND_FAILED
