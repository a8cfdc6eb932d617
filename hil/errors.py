"""Errors of the harness. Low-level exceptions are wrapped in one of these."""

from __future__ import annotations

import signal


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


class FlightsInterrupted(KeyboardInterrupt):
    """A signal (SIGINT, SIGTERM or SIGHUP) stopped a run of many flights (a campaign, a fault
    matrix, an acceptance suite): the workers and their stacks are stopped, the flights that had
    finished are on disk (each with its ``outcome.json``), the run's summary is not written.

    A KeyboardInterrupt, not a HilError: like Ctrl-C, it is not a harness failure, and no
    ``except Exception`` swallows it. ``signum`` is the signal; ``finished`` of ``total`` flights
    had finished."""

    def __init__(self, signum: int, finished: int, total: int) -> None:
        self.signum = int(signum)
        self.finished = finished
        self.total = total
        super().__init__(f"interrupted by {signal_name(signum)}; {finished} of {total} flights finished")

    def __reduce__(self) -> tuple[type, tuple[int, int, int]]:
        return (type(self), (self.signum, self.finished, self.total))


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"
