"""The closed-loop flight runner: harness in this process, the stack as a subprocess, in lockstep."""

from hil.runner.flight import FlightOptions, FlightResult, fly

__all__ = ["FlightOptions", "FlightResult", "fly"]
