"""Errors of the harness. Low-level exceptions are wrapped in one of these."""

from __future__ import annotations


class HilError(Exception):
    """Base of every harness error."""


class ScenarioError(HilError):
    """A scenario file is missing, malformed, or names something that does not exist."""


class FrameTransportError(HilError):
    """The frame stream to the stack broke (bad header, closed socket, protocol violation)."""


class StackProcessError(HilError):
    """The avoidance stack process failed to start, died, or hung."""


class LockstepTimeout(StackProcessError):
    """The stack did not answer a frame within the runner's wall-clock watchdog."""


class FlightSetupError(HilError):
    """A flight could not be set up (world, simulation, autopilot, frame server, recorder);
    whatever was opened before the failure has been released."""
